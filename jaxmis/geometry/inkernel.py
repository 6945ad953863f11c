"""Closest hits and occlusion inside jitted kernels, for scenes of a few dozen primitives.

A loop over the primitives (`lax.scan` over triangles, spheres unrolled) carries each ray's
nearest `t` and primitive, written per component (Möller–Trumbore with precomputed edges).
Its cost grows with the primitive count, Embree's barely; for small scenes it beats the Embree
round trip and fuses with the shading kernels (see `benchmarks/bench_budget.py`). Results
follow [`RayTracer`][jaxmis.geometry.RayTracer]: global primitive ids (triangles
`0..F-1`, spheres `F..F+S-1`, `-1` for none) and hits with `0 < t < tmax`.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from .sphere import ray_sphere

__all__ = ["closest_hits", "triangle_rows"]


def triangle_rows(vertices, faces):
    """`[F, 9]` rows `(p0, e1, e2)` per triangle (no gradient: only which triangle counts)."""
    v = lax.stop_gradient(jnp.asarray(vertices))[jnp.asarray(faces)]
    return jnp.concatenate([v[:, 0], v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]], axis=1)


def _triangle_t(row, o, d):
    """Möller–Trumbore `t` of one triangle (`inf` where missed) for component tuples."""
    p0, e1, e2 = row[0:3], row[3:6], row[6:9]
    px = d[1] * e2[2] - d[2] * e2[1]
    py = d[2] * e2[0] - d[0] * e2[2]
    pz = d[0] * e2[1] - d[1] * e2[0]
    det = e1[0] * px + e1[1] * py + e1[2] * pz
    inv = 1.0 / jnp.where(det == 0, 1.0, det)
    tx, ty, tz = o[0] - p0[0], o[1] - p0[1], o[2] - p0[2]
    u = (tx * px + ty * py + tz * pz) * inv
    qx = ty * e1[2] - tz * e1[1]
    qy = tz * e1[0] - tx * e1[2]
    qz = tx * e1[1] - ty * e1[0]
    v = (d[0] * qx + d[1] * qy + d[2] * qz) * inv
    t = (e2[0] * qx + e2[1] * qy + e2[2] * qz) * inv
    hit = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    return jnp.where(hit, t, jnp.inf)


def closest_hits(rows, centers, radii, rays, *, num_triangles=None, unroll: int = 2):
    """Nearest hit of each ray set in `rays`, a sequence of `(origin, direction, tmax, prim)`
    with component tuples `(x, y, z)` of `[K]` arrays, `tmax` `[K]` (`inf`: closest hit;
    finite: occlusion, `prim >= 0` means blocked) and `prim` `[K]` a hit already found at
    `tmax` (or None). Returns `[(t, prim)]`, `t = tmax` where nothing nearer is hit.

    `rows=None` skips the triangles (Embree found theirs): sphere `s` is then primitive
    `num_triangles + s`.
    """
    rays = [(tuple(o), tuple(d), tmax, prim) for o, d, tmax, prim in rays]
    num_tri = rows.shape[0] if rows is not None else num_triangles
    carry = tuple((tmax, jnp.full(tmax.shape, -1, jnp.int32) if prim is None else prim)
                  for _, _, tmax, prim in rays)

    def step(carry, xs):
        row, index = xs
        out = []
        for (o, d, _, _), (best, prim) in zip(rays, carry):
            t = _triangle_t(row, o, d).astype(best.dtype)
            closer = t < best
            out.append((jnp.where(closer, t, best), jnp.where(closer, index, prim)))
        return tuple(out), None

    if rows is not None and num_tri:
        carry, _ = lax.scan(step, carry, (rows, jnp.arange(num_tri, dtype=jnp.int32)),
                            unroll=min(unroll, num_tri))
    centers, radii = lax.stop_gradient(centers), lax.stop_gradient(radii)
    out = []
    for (o, d, _, _), (best, prim) in zip(rays, carry):
        for s in range(radii.shape[0]):
            t, hit = ray_sphere(tuple(centers[s]), radii[s], o, d)
            closer = hit & (t < best)
            best, prim = jnp.where(closer, t, best), jnp.where(closer, num_tri + s, prim)
        out.append((best, prim))
    return out


"""Closest hits and occlusion inside jitted kernels, for scenes of a few dozen primitives.

A loop over the primitives (`lax.scan` over triangle rows, spheres unrolled) carries each
ray's nearest `t` and primitive, written per component (Möller–Trumbore with precomputed
edges). Two triangles that form a parallelogram (a rectangle or a cube face, most of the
validation scenes) are one row, tested once: `p0 + u e1 + v e2` with `u, v` in [0, 1], the
first triangle where `u + v <= 1`. Its cost grows with the row count, Embree's barely; for
small scenes it beats the Embree round trip and fuses with the shading kernels (see
`benchmarks/bench_render.py`). Results follow [`RayTracer`][jaxmis.geometry.RayTracer]:
global primitive ids (triangles `0..F-1`, spheres `F..F+S-1`, `-1` for none) and hits with
`0 < t < tmax`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import lax

from .._fusion import materialize
from .sphere import direction_terms, nearest_root

__all__ = ["TriangleLayout", "closest_hits", "pair_parallelograms", "triangle_rows"]

#: relative distance (to the pair's longest edge) within which a fourth corner counts as
#: completing a parallelogram
PARALLELOGRAM_TOL = 1e-9


class TriangleLayout(NamedTuple):
    """Static rows of the in-kernel loops: `quads[q] = (a, b, y, x, z)`, triangles `a` =
    (y, x, z) and `b` (x, w, z or a rotation) with `w = x + z - y`, as vertex ids; `singles`:
    the unpaired triangles."""

    quads: tuple[tuple[int, int, int, int, int], ...]
    singles: tuple[int, ...]

    @staticmethod
    def unpaired(num_triangles: int) -> TriangleLayout:
        return TriangleLayout((), tuple(range(num_triangles)))


def pair_parallelograms(vertices, faces, key) -> TriangleLayout:
    """Pair triangles sharing an edge into parallelograms, greedily in face order; only
    triangles with equal `key[f]` pair (say, the same material and emitter status)."""
    v, faces = np.asarray(vertices, np.float64), np.asarray(faces)
    edges = {}
    for f, tri in enumerate(faces):
        for i in range(3):
            edges.setdefault(frozenset((tri[i], tri[(i + 1) % 3])), []).append(f)
    used, quads = np.zeros(len(faces), bool), []
    for a, tri in enumerate(faces):
        if used[a]:
            continue
        for i in range(3):  # corner y of a, diagonal x-z opposite it
            y, x, z = tri[i], tri[(i + 1) % 3], tri[(i + 2) % 3]
            match = [b for b in edges[frozenset((x, z))]
                     if b != a and not used[b] and key[b] == key[a]]
            for b in match:
                w = (set(faces[b]) - {x, z}).pop() if len(set(faces[b])) == 3 else None
                scale = max(np.linalg.norm(v[x] - v[y]), np.linalg.norm(v[z] - v[y]))
                if w is not None and np.linalg.norm(v[w] - (v[x] + v[z] - v[y])) <= (
                        PARALLELOGRAM_TOL * scale):
                    used[a] = used[b] = True
                    quads.append((a, b, int(y), int(x), int(z)))
                    break
            if used[a]:
                break
    return TriangleLayout(tuple(quads), tuple(int(f) for f in np.flatnonzero(~used)))


class Rows(NamedTuple):
    """The loops' rows, `[Q or T, 9]` of `(p0, e1, e2)`, and their triangle ids."""

    quads: jnp.ndarray
    quad_ids: np.ndarray  # [Q, 2]
    singles: jnp.ndarray
    single_ids: np.ndarray  # [T]


def triangle_rows(vertices, faces, layout: TriangleLayout | None = None) -> Rows:
    """The rows of `layout` (default: every triangle its own row); no gradient (only which
    triangle is hit counts)."""
    v = lax.stop_gradient(jnp.asarray(vertices))
    layout = layout or TriangleLayout.unpaired(jnp.shape(faces)[0])
    q = np.array(layout.quads, np.int32).reshape(-1, 5)
    singles = np.array(layout.singles, np.int32)
    corners = jnp.asarray(faces)[singles]
    tri = v[corners]

    def rows(p0, p1, p2):
        return jnp.concatenate([p0, p1 - p0, p2 - p0], axis=-1)

    return Rows(rows(v[q[:, 2]], v[q[:, 3]], v[q[:, 4]]), q[:, :2],
                rows(tri[:, 0], tri[:, 1], tri[:, 2]), singles)


def _triangle_t(row, o, d, quad: bool):
    """Möller–Trumbore `t` (`inf` where missed) of one triangle or parallelogram row, and
    whether the hit lies in its second triangle (`u + v > 1`)."""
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
    far = u + v > 1
    inside = (u <= 1) & (v <= 1) if quad else ~far
    hit = (det != 0) & (u >= 0) & (v >= 0) & inside & (t > 0)
    return jnp.where(hit, t, jnp.inf), far


def closest_hits(rows: Rows | None, centers, radii, rays, *, num_triangles=None,
                 unroll: int = 2):
    """Nearest hit of each ray set in `rays`, a sequence of `(origin, direction, tmax, prim)`
    with component tuples `(x, y, z)` of `[K]` arrays, `tmax` `[K]` (`inf`: closest hit;
    finite: occlusion, `prim >= 0` means blocked) and `prim` `[K]` a hit already found at
    `tmax` (or None). Returns `[(t, prim)]`, `t = tmax` where nothing nearer is hit.

    `rows` (`triangle_rows`) `None` skips the triangles (Embree found theirs). Sphere `s` is
    primitive `num_triangles + s` (default: all triangles are in `rows`).
    """
    rays = [(tuple(o), tuple(d), tmax, prim) for o, d, tmax, prim in rays]
    if num_triangles is None:
        num_triangles = 2 * len(rows.quad_ids) + len(rows.single_ids)
    carry = tuple((tmax, jnp.full(tmax.shape, -1, jnp.int32) if prim is None else prim)
                  for _, _, tmax, prim in rays)

    def loop(carry, table, ids, quad):
        def step(carry, xs):
            row, (first, second) = xs
            out = []
            for (o, d, _, _), (best, prim) in zip(rays, carry):
                t, far = _triangle_t(row, o, d, quad)
                t = t.astype(best.dtype)
                closer = t < best
                index = jnp.where(far, second, first) if quad else first
                out.append((jnp.where(closer, t, best), jnp.where(closer, index, prim)))
            return tuple(out), None

        ids = jnp.asarray(ids.reshape(len(ids), -1), jnp.int32)
        return lax.scan(step, carry, (table, (ids[:, 0], ids[:, -1])),
                        unroll=min(unroll, len(ids)))[0]

    if rows is not None:
        if len(rows.quad_ids):
            carry = loop(carry, rows.quads, rows.quad_ids, True)
        if len(rows.single_ids):
            carry = loop(carry, rows.singles, rows.single_ids, False)
    if not radii.shape[0]:
        return list(carry)

    def spheres(carry, centers, radii):
        out = []
        for (o, d, _, _), (best, prim) in zip(rays, carry):
            terms = direction_terms(d)  # shared by the spheres: one division per sphere
            for s in range(radii.shape[0]):
                f = tuple(oi - ci for oi, ci in zip(o, centers[s]))
                t, hit = nearest_root(f, d, radii[s] * radii[s], *terms)
                closer = hit & (t < best)
                best = jnp.where(closer, t, best)
                prim = jnp.where(closer, num_triangles + s, prim)
            out.append((best, prim))
        return out

    # computed once: the results feed several consumers, which XLA's CPU fusion would
    # each give a copy of the whole sphere loop
    return materialize(spheres, carry, lax.stop_gradient(centers), lax.stop_gradient(radii))

"""Differentiable recomputation of known ray hits in JAX.

The tracer decides *which* primitive a ray hits (no derivatives); these functions recompute the
hit from the primitive's parameters so gradients flow to vertices, centers and radii for the
fixed intersection. Arithmetic is written per component (x, y, z as separate arrays), which
XLA runs far faster on the CPU than reductions over a trailing axis of length 3.

Primitive ids are global, as returned by `RayTracer`: triangles `0..F-1`, spheres
`F..F+S-1`, `-1` for a miss.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .sphere import ray_sphere

__all__ = ["SurfaceHit", "moller_trumbore", "sphere_hit", "surface_hit", "triangle_hit"]


class SurfaceHit(NamedTuple):
    """A recomputed hit.

    - `p`: `[K, 3]` hit point `o + t d`.
    - `n`: `[K, 3]` unit geometric normal (triangles: from the winding; spheres: outward).
    - `t`: `[K]` ray parameter, in units of the direction's length.
    - `uv`: `[K, 2]` barycentrics of vertices 1 and 2 (triangles), 0 for spheres.
    - `valid`: `[K]` False for misses and degenerate primitives; other fields are then finite
      filler values.
    """

    p: Float[Array, "K 3"]
    n: Float[Array, "K 3"]
    t: Float[Array, " K"]
    uv: Float[Array, "K 2"]
    valid: Bool[Array, " K"]


def _split(a):
    a = jnp.asarray(a)
    return a[..., 0], a[..., 1], a[..., 2]


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _sub(a, b):
    return tuple(x - y for x, y in zip(a, b))


def _unit(a):
    n2 = _dot(a, a)
    inv = jnp.where(n2 > 0, 1.0 / jnp.sqrt(jnp.where(n2 > 0, n2, 1.0)), 0.0)
    return tuple(x * inv for x in a)


def moller_trumbore(p0, p1, p2, origin, direction):
    """Möller–Trumbore on component tuples `(x, y, z)` of broadcastable arrays.

    **Returns:** `(t, u, v, det)` with the point `o + t d = (1-u-v) p0 + u p1 + v p2`; where
    `det == 0` (ray parallel to the plane or degenerate triangle) `t, u, v` are 0.
    """
    e1, e2 = _sub(p1, p0), _sub(p2, p0)
    pvec = _cross(direction, e2)
    det = _dot(e1, pvec)
    inv = 1.0 / jnp.where(det == 0, 1.0, det)
    inv = jnp.where(det == 0, 0.0, inv)
    tvec = _sub(origin, p0)
    qvec = _cross(tvec, e1)
    return _dot(e2, qvec) * inv, _dot(tvec, pvec) * inv, _dot(direction, qvec) * inv, det


def _assemble(o, d, t, n, u, v, valid) -> SurfaceHit:
    t = jnp.where(valid, t, 0.0)
    p = jnp.stack([oi + t * di for oi, di in zip(o, d)], -1)
    n = jnp.stack([jnp.where(valid, ni, 0.0) for ni in n], -1)
    uv = jnp.stack([jnp.where(valid, u, 0.0), jnp.where(valid, v, 0.0)], -1)
    return SurfaceHit(p, n, t, uv, valid)


def _triangle_parts(vertices, faces, face, o, d):
    vertices, faces, face = jnp.asarray(vertices), jnp.asarray(faces), jnp.asarray(face)
    ok = (face >= 0) & (face < faces.shape[0])
    tri = faces[jnp.clip(face, 0, faces.shape[0] - 1)]
    p0, p1, p2 = (_split(vertices[tri[..., i]]) for i in range(3))
    t, u, v, det = moller_trumbore(p0, p1, p2, o, d)
    n = _unit(_cross(_sub(p1, p0), _sub(p2, p0)))
    return t, n, u, v, ok & (det != 0)


def _sphere_parts(centers, radii, sphere, o, d):
    centers, radii, sphere = jnp.asarray(centers), jnp.asarray(radii), jnp.asarray(sphere)
    ok = (sphere >= 0) & (sphere < radii.shape[0])
    k = jnp.clip(sphere, 0, radii.shape[0] - 1)
    c, r = _split(centers[k]), radii[k]
    t, hit = ray_sphere(c, r, o, d)
    n = tuple((oi + t * di - ci) / r for oi, di, ci in zip(o, d, c))
    zero = jnp.zeros_like(t)
    return t, n, zero, zero, ok & hit


def triangle_hit(
    vertices: Float[ArrayLike, "V 3"],
    faces: Int[ArrayLike, "F 3"],
    face: Int[ArrayLike, " K"],
    origins: Float[ArrayLike, "K 3"],
    dirs: Float[ArrayLike, "K 3"],
) -> SurfaceHit:
    """Recompute hits of rays `origins + t dirs` on triangles `faces[face]`."""
    o, d = _split(origins), _split(dirs)
    return _assemble(o, d, *_triangle_parts(vertices, faces, face, o, d))


def sphere_hit(
    centers: Float[ArrayLike, "S 3"],
    radii: Float[ArrayLike, " S"],
    sphere: Int[ArrayLike, " K"],
    origins: Float[ArrayLike, "K 3"],
    dirs: Float[ArrayLike, "K 3"],
) -> SurfaceHit:
    """Recompute hits on spheres `sphere` (nearest root with `t > 0`)."""
    o, d = _split(origins), _split(dirs)
    return _assemble(o, d, *_sphere_parts(centers, radii, sphere, o, d))


def surface_hit(
    vertices: Float[ArrayLike, "V 3"],
    faces: Int[ArrayLike, "F 3"],
    centers: Float[ArrayLike, "S 3"],
    radii: Float[ArrayLike, " S"],
    prim: Int[ArrayLike, " K"],
    origins: Float[ArrayLike, "K 3"],
    dirs: Float[ArrayLike, "K 3"],
) -> SurfaceHit:
    """Recompute hits given global primitive ids (triangles first, then spheres; -1 = miss)."""
    o, d = _split(origins), _split(dirs)
    prim = jnp.asarray(prim)
    nf, ns = jnp.shape(faces)[0], jnp.shape(radii)[0]
    parts = []
    if nf:
        parts.append(_triangle_parts(vertices, faces, jnp.where(prim < nf, prim, -1), o, d))
    if ns:
        parts.append(_sphere_parts(centers, radii, jnp.where(prim >= nf, prim - nf, -1), o, d))
    if not parts:
        zero = jnp.zeros(prim.shape, o[0].dtype)
        return _assemble(o, d, zero, (zero,) * 3, zero, zero, jnp.zeros(prim.shape, bool))
    t, n, u, v, valid = parts[0]
    if len(parts) == 2:
        t2, n2, u2, v2, valid2 = parts[1]
        tri = prim < nf
        t, u, v = jnp.where(tri, t, t2), jnp.where(tri, u, u2), jnp.where(tri, v, v2)
        n = tuple(jnp.where(tri, a, b) for a, b in zip(n, n2))
        valid = jnp.where(tri, valid, valid2)
    return _assemble(o, d, t, n, u, v, valid)

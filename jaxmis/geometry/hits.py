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

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._fusion import materialize
from ._vec import cross, dot, split, sub, unit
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


def moller_trumbore(p0, p1, p2, origin, direction):
    """Möller–Trumbore on component tuples `(x, y, z)` of broadcastable arrays.

    **Returns:** `(t, u, v, det)` with the point `o + t d = (1-u-v) p0 + u p1 + v p2`; where
    `det == 0` (ray parallel to the plane or degenerate triangle) `t, u, v` are 0.
    """
    e1, e2 = sub(p1, p0), sub(p2, p0)
    pvec = cross(direction, e2)
    det = dot(e1, pvec)
    inv = 1.0 / jnp.where(det == 0, 1.0, det)
    inv = jnp.where(det == 0, 0.0, inv)
    tvec = sub(origin, p0)
    qvec = cross(tvec, e1)
    return dot(e2, qvec) * inv, dot(tvec, pvec) * inv, dot(direction, qvec) * inv, det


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
    p0, p1, p2 = (split(vertices[tri[..., i]]) for i in range(3))
    t, u, v, det = moller_trumbore(p0, p1, p2, o, d)
    n = unit(cross(sub(p1, p0), sub(p2, p0)))
    return t, n, u, v, ok & (det != 0)


def _sphere_parts(centers, radii, sphere, o, d):
    centers, radii, sphere = jnp.asarray(centers), jnp.asarray(radii), jnp.asarray(sphere)
    ok = (sphere >= 0) & (sphere < radii.shape[0])
    k = jnp.clip(sphere, 0, radii.shape[0] - 1)
    c, r = split(centers[k]), radii[k]
    t, hit = ray_sphere(c, r, o, d)
    n = tuple((oi + t * di - ci) / r for oi, di, ci in zip(o, d, c))
    zero = jnp.zeros_like(t)
    return t, n, zero, zero, ok & hit


@jax.jit
def triangle_hit(
    vertices: Float[ArrayLike, "V 3"],
    faces: Int[ArrayLike, "F 3"],
    face: Int[ArrayLike, " K"],
    origins: Float[ArrayLike, "K 3"],
    dirs: Float[ArrayLike, "K 3"],
) -> SurfaceHit:
    """Recompute hits of rays `origins + t dirs` on triangles `faces[face]`."""
    o, d = split(origins), split(dirs)
    return _assemble(o, d, *_triangle_parts(vertices, faces, face, o, d))


@jax.jit
def sphere_hit(
    centers: Float[ArrayLike, "S 3"],
    radii: Float[ArrayLike, " S"],
    sphere: Int[ArrayLike, " K"],
    origins: Float[ArrayLike, "K 3"],
    dirs: Float[ArrayLike, "K 3"],
) -> SurfaceHit:
    """Recompute hits on spheres `sphere` (nearest root with `t > 0`)."""
    o, d = split(origins), split(dirs)
    return _assemble(o, d, *_sphere_parts(centers, radii, sphere, o, d))


@jax.jit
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
    o, d = split(origins), split(dirs)
    parts = materialize(_surface_parts, vertices, faces, centers, radii, jnp.asarray(prim), o, d)
    return _assemble(o, d, *parts)


def _surface_parts(vertices, faces, centers, radii, prim, o, d):
    """`(t, n, u, v, valid)` of the hits on primitives `prim`."""
    nf, ns = jnp.shape(faces)[0], jnp.shape(radii)[0]
    parts = []
    if nf:
        parts.append(_triangle_parts(vertices, faces, jnp.where(prim < nf, prim, -1), o, d))
    if ns:
        parts.append(_sphere_parts(centers, radii, jnp.where(prim >= nf, prim - nf, -1), o, d))
    if not parts:
        zero = jnp.zeros(prim.shape, o[0].dtype)
        return zero, (zero,) * 3, zero, zero, jnp.zeros(prim.shape, bool)
    t, n, u, v, valid = parts[0]
    if len(parts) == 2:
        t2, n2, u2, v2, valid2 = parts[1]
        tri = prim < nf
        t, u, v = jnp.where(tri, t, t2), jnp.where(tri, u, u2), jnp.where(tri, v, v2)
        n = tuple(jnp.where(tri, a, b) for a, b in zip(n, n2))
        valid = jnp.where(tri, valid, valid2)
    return t, n, u, v, valid

"""Brute-force closest hit in JAX (every ray against every primitive): a test oracle."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Int

from ._vec import split
from .hits import moller_trumbore
from .sphere import ray_sphere

__all__ = ["brute_force_closest_hit"]


@jax.jit
def brute_force_closest_hit(
    vertices: Float[ArrayLike, "V 3"],
    faces: Int[ArrayLike, "F 3"],
    centers: Float[ArrayLike, "S 3"],
    radii: Float[ArrayLike, " S"],
    origins: Float[ArrayLike, "N 3"],
    dirs: Float[ArrayLike, "N 3"],
) -> tuple[Float[Array, " N"], Int[Array, " N"]]:
    """Closest hit with `t > 0` over all triangles and spheres; memory is `O(N (F + S))`.

    **Returns:** `(t, prim)`: `t` (`inf` on a miss) and the global primitive id (triangles
    `0..F-1`, spheres `F..F+S-1`, `-1` on a miss).
    """
    o = tuple(x[:, None] for x in split(origins))
    d = tuple(x[:, None] for x in split(dirs))
    vertices, faces = jnp.asarray(vertices), jnp.asarray(faces)
    ts = []
    if faces.shape[0]:
        p0, p1, p2 = (tuple(x[None] for x in split(vertices[faces[:, i]])) for i in range(3))
        t, u, v, det = moller_trumbore(p0, p1, p2, o, d)
        hit = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        ts.append(jnp.where(hit, t, jnp.inf))
    if jnp.shape(radii)[0]:
        c = tuple(x[None] for x in split(centers))
        t, hit = ray_sphere(c, jnp.asarray(radii)[None], o, d)
        ts.append(jnp.where(hit, t, jnp.inf))
    if not ts:
        n = o[0].shape[0]
        return jnp.full(n, jnp.inf), jnp.full(n, -1, jnp.int32)
    t_all = jnp.concatenate(ts, axis=1)
    prim = jnp.argmin(t_all, axis=1).astype(jnp.int32)
    t = jnp.min(t_all, axis=1)
    return t, jnp.where(jnp.isfinite(t), prim, -1)

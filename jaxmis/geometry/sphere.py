"""Analytic spheres: numpy closest hit for the tracer, JAX per-component intersection.

Ray parameters `t` are in units of the direction's length (directions need not be unit).
Only roots with `t > 0` count, so a ray starting inside a sphere hits its far side.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._vec import dot

__all__ = ["Spheres", "ray_sphere", "spheres_closest_hit"]


@dataclasses.dataclass(frozen=True)
class Spheres:
    """A set of spheres: `centers` `[S, 3]` and `radii` `[S]` (> 0), stored as float64."""

    centers: Float[np.ndarray, "S 3"]
    radii: Float[np.ndarray, " S"]

    def __post_init__(self):
        c = np.array(self.centers, dtype=np.float64).reshape(-1, 3)
        r = np.array(self.radii, dtype=np.float64).reshape(-1)
        if len(c) != len(r):
            raise ValueError(f"{len(c)} centers but {len(r)} radii")
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(r)) and np.all(r > 0)):
            raise ValueError("sphere centers must be finite and radii finite and positive")
        c.setflags(write=False)
        r.setflags(write=False)
        object.__setattr__(self, "centers", c)
        object.__setattr__(self, "radii", r)

    def __len__(self) -> int:
        return len(self.radii)

    def area(self) -> Float[np.ndarray, " S"]:
        """Per-sphere surface areas."""
        return 4 * np.pi * self.radii**2


def direction_terms(d):
    """`(|d|^2, 1 / |d|^2)` of ray directions `d` (the inverse 1 for a zero direction): shared
    by every sphere a ray is tested against."""
    a = dot(d, d)
    return a, 1.0 / jnp.where(a == 0, 1.0, a)


def nearest_root(f, d, r2, a, inv_a):
    """Smallest root `t > 0` of $|f + t d|^2 = r^2$ and whether there is one, for `f` the ray
    origin minus the center and `(a, inv_a) = direction_terms(d)`: one division besides
    `inv_a`. The discriminant and the near root are computed without cancellation (Ray
    Tracing Gems, ch. 7)."""
    b = dot(f, d)
    c = dot(f, f) - r2
    ratio = b * inv_a
    g = [fi - ratio * di for fi, di in zip(f, d)]
    disc = a * (r2 - dot(g, g))  # = b^2 - a c
    ok = disc >= 0
    sq = jnp.sqrt(jnp.where(ok, disc, 1.0))
    q = -(b + jnp.where(b >= 0, sq, -sq))
    t0, t1 = q * inv_a, c / jnp.where(q == 0, 1.0, q)
    near, far = jnp.minimum(t0, t1), jnp.maximum(t0, t1)
    t = jnp.where(near > 0, near, far)
    return t, ok & (q != 0) & (a != 0) & (t > 0)


def spheres_closest_hit(
    spheres: Spheres,
    origins: Float[np.ndarray, "N 3"],
    dirs: Float[np.ndarray, "N 3"],
    tmax: Float[np.ndarray, " N"] | None = None,
) -> tuple[Float[np.ndarray, " N"], Int[np.ndarray, " N"]]:
    """Closest sphere hit per ray with `0 < t < tmax`, computed by a jitted JAX kernel in
    the rays' own float dtype (several times faster than numpy for a handful of spheres).

    **Returns:** `(t, index)`: `t` float64 (`inf` on a miss), `index` int32 into `spheres`
    (`-1` on a miss).
    """
    o, d = np.asarray(origins), np.asarray(dirs)
    dtype = np.result_type(o.dtype, d.dtype, np.float32)
    far = np.full(len(o), np.inf) if tmax is None else np.asarray(tmax)
    t, idx = _closest_sphere(spheres.centers.astype(dtype), spheres.radii.astype(dtype),
                             o.astype(dtype), d.astype(dtype), far.astype(dtype))
    return np.asarray(t, np.float64), np.asarray(idx)


@jax.jit
def _closest_sphere(centers, radii, o, d, tmax):
    origin, direction = (o[:, 0], o[:, 1], o[:, 2]), (d[:, 0], d[:, 1], d[:, 2])
    best, idx = tmax, jnp.full(tmax.shape, -1, jnp.int32)
    for s in range(radii.shape[0]):
        t, hit = ray_sphere(tuple(centers[s]), radii[s], origin, direction)
        hit = hit & (t < best)
        best, idx = jnp.where(hit, t, best), jnp.where(hit, s, idx)
    return jnp.where(idx >= 0, best, jnp.inf), idx


def ray_sphere(center, radius, origin, direction) -> tuple[Array, Array]:
    """Differentiable ray–sphere intersection in JAX, written per component.

    **Arguments:** `center`, `origin`, `direction`: tuples `(x, y, z)` of broadcastable
    arrays; `radius`: array.

    **Returns:** `(t, hit)`: the smallest root with `t > 0` (finite filler 0 where `hit` is
    False, so gradients stay finite) and the boolean hit mask.
    """
    f = tuple(o - c for o, c in zip(origin, center))
    t, hit = nearest_root(f, direction, radius * radius, *direction_terms(direction))
    return jnp.where(hit, t, 0.0), hit

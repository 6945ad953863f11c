"""Small-vector arithmetic written out per component.

A 3-vector is a `Vec3` of three arrays of the same shape (usually a batch axis `[K]`); an RGB
colour is an `RGB` of three arrays. Writing dot products as `a.x*b.x + a.y*b.y + a.z*b.z`
instead of `jnp.sum(a * b, axis=-1)` on `(K, 3)` arrays is about 10x faster in jitted CPU
kernels (see MEASURED.md), so every kernel in `jaxmis.render` uses these helpers.

All helpers are plain functions of NamedTuples, hence pytrees: they jit, vmap and differentiate.
The `safe_*` helpers never produce NaN or inf, neither in the value nor in the gradient
(double-`where` trick): a zero-length vector normalises to zero.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array


class Vec3(NamedTuple):
    """A batch of 3-vectors stored as three component arrays."""

    x: Array
    y: Array
    z: Array


class RGB(NamedTuple):
    """A batch of RGB triples stored as three channel arrays."""

    r: Array
    g: Array
    b: Array


def vec3(x, y, z) -> Vec3:
    """Build a `Vec3`, converting the components to arrays and broadcasting them."""
    x, y, z = jnp.broadcast_arrays(jnp.asarray(x), jnp.asarray(y), jnp.asarray(z))
    return Vec3(x, y, z)


def from_array(a) -> Vec3:
    """`(..., 3)` array to `Vec3` (for setting up inputs; not for use inside kernels)."""
    a = jnp.asarray(a)
    return Vec3(a[..., 0], a[..., 1], a[..., 2])


def to_array(v) -> Array:
    """`Vec3`/`RGB` to a stacked `(..., 3)` array (for outputs and tests)."""
    return jnp.stack(jnp.broadcast_arrays(*v), axis=-1)


def to_numpy(v) -> np.ndarray:
    """`Vec3`/`RGB` to a stacked `(..., 3)` numpy array."""
    return np.stack(np.broadcast_arrays(*[np.asarray(c) for c in v]), axis=-1)


def add(a: Vec3, b: Vec3) -> Vec3:
    return Vec3(a.x + b.x, a.y + b.y, a.z + b.z)


def sub(a: Vec3, b: Vec3) -> Vec3:
    return Vec3(a.x - b.x, a.y - b.y, a.z - b.z)


def neg(a: Vec3) -> Vec3:
    return Vec3(-a.x, -a.y, -a.z)


def scale(a: Vec3, s) -> Vec3:
    return Vec3(a.x * s, a.y * s, a.z * s)


def madd(a: Vec3, b: Vec3, s) -> Vec3:
    """`a + s * b`."""
    return Vec3(a.x + s * b.x, a.y + s * b.y, a.z + s * b.z)


def dot(a: Vec3, b: Vec3) -> Array:
    return a.x * b.x + a.y * b.y + a.z * b.z


def cross(a: Vec3, b: Vec3) -> Vec3:
    return Vec3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x)


def squared_norm(a: Vec3) -> Array:
    return a.x * a.x + a.y * a.y + a.z * a.z


def safe_sqrt(x: Array) -> Array:
    """`sqrt(max(x, 0))` with a finite (zero) gradient at and below zero."""
    ok = x > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, x, 1.0)), 0.0)


def safe_div(a: Array, b: Array) -> Array:
    """`a / b` where `b != 0`, else 0 (finite gradients)."""
    ok = b != 0
    return jnp.where(ok, a / jnp.where(ok, b, 1.0), 0.0)


def norm(a: Vec3) -> Array:
    return safe_sqrt(squared_norm(a))


def safe_normalize(a: Vec3) -> tuple[Vec3, Array]:
    """Unit vector and length; the zero vector gives `(0, 0)` without NaN."""
    n2 = squared_norm(a)
    ok = n2 > 0
    inv = jnp.where(ok, 1.0 / jnp.sqrt(jnp.where(ok, n2, 1.0)), 0.0)
    length = jnp.where(ok, n2 * inv, 0.0)
    return scale(a, inv), length


def normalize(a: Vec3) -> Vec3:
    return safe_normalize(a)[0]


def select(mask: Array, a, b):
    """Per-component `where` over two `Vec3`/`RGB` (or any equal NamedTuples)."""
    return type(a)(*(jnp.where(mask, ai, bi) for ai, bi in zip(a, b, strict=True)))


def rgb(r, g, b) -> RGB:
    r, g, b = jnp.broadcast_arrays(jnp.asarray(r), jnp.asarray(g), jnp.asarray(b))
    return RGB(r, g, b)


def rgb_scale(c: RGB, s) -> RGB:
    return RGB(c.r * s, c.g * s, c.b * s)


def rgb_mul(a: RGB, b: RGB) -> RGB:
    return RGB(a.r * b.r, a.g * b.g, a.b * b.b)


def rgb_add(a: RGB, b: RGB) -> RGB:
    return RGB(a.r + b.r, a.g + b.g, a.b + b.b)


def luminance(c: RGB) -> Array:
    """Rec. 709 luminance (Mitsuba's `luminance` for RGB)."""
    return 0.2126 * c.r + 0.7152 * c.g + 0.0722 * c.b

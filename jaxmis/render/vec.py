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

from .._fusion import materialize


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


#: Tables up to this many rows are read per sample by a chain of selects instead of a
#: gather: XLA's CPU gathers do not vectorize (20 material fields of 6 materials for 65,536
#: samples: 1.37 ms gathered, 0.54 ms selected; 16 rows: 2.31 vs 1.73 ms).
SELECT_MAX_ROWS = 16


def take(table: Array, ids: Array) -> Array:
    """`table[ids]` for a 1-D `table` and in-range `ids` (selects for a short table)."""
    n = table.shape[0]
    if n > SELECT_MAX_ROWS:
        return table[ids]
    out = jnp.broadcast_to(table[n - 1], jnp.shape(ids))
    for i in range(n - 1):
        out = jnp.where(ids == i, table[i], out)
    return out


# Cephes `sinf`/`cosf`: minimax polynomials on [-pi/4, pi/4] after a three-part (Cody-Waite)
# reduction by pi/2; about 1 ulp for |a| < 1e4. XLA's CPU sine and cosine cost about 3 ns per
# element each, these together about a tenth of that.
_PIO2 = (1.5703125, 4.837512969970703125e-4, 7.54978995489188216e-8)
_SIN = (-1.9515295891e-4, 8.3321608736e-3, -1.6666654611e-1)
_COS = (2.443315711809948e-5, -1.388731625493765e-3, 4.166664568298827e-2)


def _sincos_f32(a: Array) -> tuple[Array, Array]:
    j = jnp.round(a * (2.0 / np.pi))
    r = a - j * _PIO2[0] - j * _PIO2[1] - j * _PIO2[2]
    z = r * r
    s = r + r * z * ((_SIN[0] * z + _SIN[1]) * z + _SIN[2])
    c = 1.0 - 0.5 * z + z * z * ((_COS[0] * z + _COS[1]) * z + _COS[2])
    q = j.astype(jnp.int32) & 3
    swap = (q & 1) == 1
    sin, cos = jnp.where(swap, c, s), jnp.where(swap, s, c)
    return jnp.where(q >= 2, -sin, sin), jnp.where((q == 1) | (q == 2), -cos, cos)


def sincos(a: Array) -> tuple[Array, Array]:
    """`(sin a, cos a)`, computed once however many consumers read them (see `materialize`);
    float32 by polynomials (see `_SIN`), float64 by XLA."""
    if a.dtype == jnp.float32:
        return materialize(_sincos_f32, a)
    return materialize(lambda a: (jnp.sin(a), jnp.cos(a)), a)


# ----------------------------------------------------------------------------------------
# Fast inverse trigonometry: XLA's CPU atan/atan2/acos cost ~40-50 ms per 1M floats (about
# 50x an add), these polynomial versions (Cephes `atanf` for float32, Cephes `atan`'s
# rational approximation for float64) cost a few ms and are accurate to about 1 ulp.
# ----------------------------------------------------------------------------------------

_ATAN_P64 = (-8.750608600031904122785e-1, -1.615753718733365076637e1,
             -7.500855792314704667340e1, -1.228866684490136173410e2,
             -6.485021904942025371773e1)
_ATAN_Q64 = (2.485846490142306297962e1, 1.650270098316988542046e2,
             4.328810604912902668951e2, 4.853903996359136964868e2,
             1.945506571482613964425e2)


def _atan_unit(t: Array) -> Array:
    """`atan(t)` for `t` in `[0, 1]`."""
    if t.dtype == jnp.float64:
        red = t > 0.66
        x = jnp.where(red, (t - 1.0) / (t + 1.0), t)
        z = x * x
        p = _ATAN_P64[0]
        for c in _ATAN_P64[1:]:
            p = p * z + c
        q = z + _ATAN_Q64[0]
        for c in _ATAN_Q64[1:]:
            q = q * z + c
        r = x + x * (z * p / q)
        return jnp.where(red, 0.25 * np.pi + (r + 0.5 * 6.123233995736765886130e-17), r)
    red = t > 0.4142135623730950
    x = jnp.where(red, (t - 1.0) / (t + 1.0), t)
    z = x * x
    r = (((8.05374449538e-2 * z - 1.38776856032e-1) * z + 1.99777106478e-1) * z
         - 3.33329491539e-1) * z * x + x
    return jnp.where(red, 0.25 * np.pi + r, r)


def atan2(y: Array, x: Array) -> Array:
    """Fast `arctan2(y, x)` (branch-free; 0 at the origin with a zero gradient)."""
    y, x = jnp.broadcast_arrays(y, x)
    ax, ay = jnp.abs(x), jnp.abs(y)
    swap = ay > ax
    t = safe_div(jnp.where(swap, ax, ay), jnp.where(swap, ay, ax))
    r = _atan_unit(t)
    r = jnp.where(swap, 0.5 * np.pi - r, r)
    r = jnp.where(x < 0, np.pi - r, r)
    return jnp.where(y < 0, -r, r)


def atan(x: Array) -> Array:
    """Fast `arctan(x)`."""
    return atan2(x, jnp.ones_like(x))


def acos(c: Array) -> Array:
    """Fast `arccos(c)` for `c` in `[-1, 1]` (clipped)."""
    c = jnp.clip(c, -1.0, 1.0)
    return atan2(safe_sqrt((1.0 - c) * (1.0 + c)), c)

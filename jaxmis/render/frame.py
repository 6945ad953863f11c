"""Orthonormal shading frames built from a normal, per component.

Convention (Mitsuba 3's `Frame3f`): the local frame has tangent `s`, bitangent `t` and normal
`n` as its x, y and z axes, so a local direction `v` has `cos θ = v.z`. `frame_from_normal`
uses Duff et al. 2017 ("Building an orthonormal basis, revisited"), exactly like Mitsuba's
`coordinate_system`, so a `Frame(n)` here equals `mi.Frame3f(n)` and anisotropic roughness
axes agree with Mitsuba's.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from .vec import Vec3, dot


class Frame(NamedTuple):
    """Orthonormal frame `(s, t, n)`; each axis a `Vec3` of arrays."""

    s: Vec3
    t: Vec3
    n: Vec3


def frame_from_normal(n: Vec3) -> Frame:
    """Frame with `n` (unit) as its z axis; continuous except where `n.z` changes sign."""
    sign = jnp.where(n.z >= 0, 1.0, -1.0).astype(n.z.dtype)
    a = -1.0 / (sign + n.z)
    b = n.x * n.y * a
    s = Vec3(n.x * n.x * a * sign + 1.0, b * sign, -n.x * sign)
    t = Vec3(b, sign + n.y * n.y * a, -n.y)
    return Frame(s, t, n)


def to_local(f: Frame, v: Vec3) -> Vec3:
    """World direction to local coordinates `(v·s, v·t, v·n)`."""
    return Vec3(dot(v, f.s), dot(v, f.t), dot(v, f.n))


def to_world(f: Frame, v: Vec3) -> Vec3:
    """Local coordinates to a world direction `v.x s + v.y t + v.z n`."""
    return Vec3(
        f.s.x * v.x + f.t.x * v.y + f.n.x * v.z,
        f.s.y * v.x + f.t.y * v.y + f.n.y * v.z,
        f.s.z * v.x + f.t.z * v.y + f.n.z * v.z,
    )

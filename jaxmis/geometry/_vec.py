"""Per-component vector helpers: a vector is a tuple `(x, y, z)` of broadcastable arrays."""

import jax.numpy as jnp


def split(a):
    """`[..., 3]` array -> `(x, y, z)`."""
    a = jnp.asarray(a)
    return a[..., 0], a[..., 1], a[..., 2]


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def sub(a, b):
    return tuple(x - y for x, y in zip(a, b))


def unit(a):
    n2 = dot(a, a)
    inv = jnp.where(n2 > 0, 1.0 / jnp.sqrt(jnp.where(n2 > 0, n2, 1.0)), 0.0)
    return tuple(x * inv for x in a)

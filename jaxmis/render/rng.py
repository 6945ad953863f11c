"""Counter-based random numbers keyed by (seed, pass, pixel, dimension).

A pixel's samples depend only on the seed, the pass and the pixel, never on how the film is
cut into tiles or batched into kernel calls, so an image is the same for every tile size and
thread count. The hash is Wellons' `lowbias32` on uint32 (a few integer ops per number, which
XLA fuses into the kernels; `jax.random` per pixel costs several times more on the CPU).
"""

import jax.numpy as jnp
import numpy as np

from .._fusion import materialize

_GOLDEN = 0x9E3779B9


def _mix(x, mul=lambda a, b: a * jnp.uint32(b)):
    x = mul(x ^ (x >> 16), 0x7FEB352D)
    x = mul(x ^ (x >> 15), 0x846CA68B)
    return x ^ (x >> 16)


def _mix_int(x: int) -> int:
    return _mix(x, lambda a, b: a * b & 0xFFFFFFFF)


def seed_word(seed: int) -> np.uint32:
    """A uint32 key of an integer seed of any size (all its bits count)."""
    word, seed = 0x2545F491, int(seed)
    for chunk in (seed & 0xFFFFFFFF, (abs(seed) >> 32) & 0xFFFFFFFF, int(seed < 0)):
        word = _mix_int((word ^ chunk) + _GOLDEN & 0xFFFFFFFF)
    return np.uint32(word)


def uniforms(seed, pass_index, pixel, dims: int, dtype) -> tuple:
    """`dims` arrays of uniform numbers in `[0, 1)` (24 bits), one per dimension, shaped like
    `pixel`; `seed` from `seed_word`, `pass_index` and `pixel` integer arrays (broadcast)."""
    key = _mix(jnp.asarray(seed, jnp.uint32) ^ _mix(jnp.asarray(pass_index, jnp.uint32)
                                                     + jnp.uint32(_GOLDEN)))
    key = _mix(key + jnp.asarray(pixel, jnp.uint32) * jnp.uint32(0x85EBCA6B))
    scale = jnp.asarray(2.0**-24, dtype)
    return materialize(lambda key: tuple(
        (_mix(key + jnp.uint32((d + 1) * _GOLDEN & 0xFFFFFFFF)) >> 8).astype(dtype) * scale
        for d in range(dims)), key)

"""Control of XLA's CPU fusion inside the render kernels."""

import jax
import jax.numpy as jnp
from jax import lax


def materialize(tree):
    """`tree`'s arrays, each computed once into a buffer before any consumer runs.

    XLA's CPU fusion copies a cheap producer into every consumer that reads it, so a value
    read by many later computations (a sampled direction, the shading frame) is otherwise
    recomputed in each of them, with everything it depends on: the kernels did several times
    the work their maths needs. `lax.optimization_barrier` does not stop this on the CPU; the
    operands and results of a conditional are always buffers, so the tree goes through one
    whose predicate is true at run time but not known to be at compile time.
    """
    leaves = jax.tree.leaves(tree)
    if not leaves:
        return tree
    probe = jnp.ravel(leaves[0])[:1].astype(jnp.float32).sum()
    always = jnp.isnan(probe) | (probe == probe)
    return lax.cond(always, lambda t: t, lambda t: jax.tree.map(jnp.zeros_like, t), tree)

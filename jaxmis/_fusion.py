"""Control of XLA's CPU fusion inside the render kernels."""

import jax
import jax.numpy as jnp
from jax import lax


def materialize(fn, *args):
    """`fn(*args)`, its results computed once into buffers before any consumer runs.

    XLA's CPU fusion copies a cheap producer into every consumer that reads it, so a value
    read by many later computations (a sampled direction, the shading frame) is otherwise
    recomputed in each of them, with everything it depends on: the kernels did several times
    the work their maths needs. `lax.optimization_barrier` does not stop this on the CPU; the
    operands and results of a conditional are always buffers, so `fn` runs as the branch of
    one whose predicate is true at run time but not known to be at compile time (computed
    inside the branch, the results need no copy). `args` holds at least one array.
    """
    probe = jnp.ravel(jax.tree.leaves(args)[0])[0].astype(jnp.float32)
    always = jnp.isnan(probe) | (probe == probe)

    def zeros(*a):
        return jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(fn, *a))

    return lax.cond(always, fn, zeros, *args)

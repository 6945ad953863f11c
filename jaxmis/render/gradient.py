"""Gradients of a pass with respect to the scene arrays, with the intersections held fixed."""

import jax.numpy as jnp

from ..estimators import Power
from .integrator import SceneArrays, evaluate, shade, stack_evaluation
from .passes import pass_samples, trace_pass
from .prepare import PreparedScene


def fixed_intersection_estimate(prepared: PreparedScene, pixels, seed: int, pass_index: int = 0,
                                *, beta: float = 2.0):
    """One pass's per-pixel power-heuristic estimate as a function of the scene arrays.

    Traces pass `pass_index` of a render with seed `seed` over `pixels` once with
    `prepared.arrays` and returns `fn(arrays) -> [K, 3]`, which recomputes camera hits,
    sampled directions, light points, integrand and densities in JAX with the intersections
    (which primitive each ray hits, which light samples are occluded) held fixed:
    differentiable with respect to materials, lights and geometry. Finite differences of full
    renders with the same seed (common random numbers) converge to its derivatives.
    """
    tech, eps = prepared.techniques, prepared.tracer.epsilon
    pixels = jnp.asarray(pixels, jnp.int32)
    _, _, (prim, hit_prim, visible) = trace_pass(prepared, prepared.arrays, pixels, seed,
                                                 pass_index, {})
    strategy, counts = Power(beta), (1,) * len(tech)

    def estimate(arrays: SceneArrays):
        o, d, u = pass_samples(prepared, arrays, pixels, seed, pass_index)
        sh = shade(arrays, tech, o, d, jnp.asarray(prim), u, pixels,
                   densities=prepared.densities)
        ev = stack_evaluation(evaluate(arrays, tech, sh, jnp.asarray(hit_prim),
                                       jnp.asarray(visible), eps,
                                       densities=prepared.densities), prepared.densities)
        state = strategy.add(counts, strategy.init(counts, (pixels.shape[0],), 3, o.x.dtype),
                             ev.pdfs, ev.f)
        return state["sum"] + jnp.stack(sh.emission, -1)

    return estimate

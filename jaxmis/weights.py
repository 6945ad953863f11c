"""MIS weighting heuristics.

Every function takes the densities of all $N$ techniques at the same points, `pdfs` with the
technique axis last (any leading batch axes), and the per-technique sample counts `counts`
($n_i$). They return weights of the same shape, summing to one over the technique axis wherever
at least one density is positive. Where every density is zero the weights are zero (no technique
can produce such a point, so no sample ever needs a weight there). Values and gradients stay
finite for zero densities (double-`where`).
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

#: Reductions over a technique axis at most this long are written out as elementwise ops:
#: XLA's CPU loops reduce a short minor axis several times slower (power weights of 65,536
#: points with 2 techniques: 1.03 ms as `jnp.max`/`jnp.sum`, 0.27 ms written out).
UNROLL_MAX = 16


def reduce_last(op, x, keepdims=True):
    """`x` reduced over its last axis by the elementwise `op` (`jnp.add`, `jnp.maximum`,
    `jnp.logical_and`), written out for a short axis (see `UNROLL_MAX`)."""
    x = jnp.asarray(x)
    n = x.shape[-1]
    if n > UNROLL_MAX:
        full = {jnp.add: jnp.sum, jnp.maximum: jnp.max, jnp.logical_and: jnp.all}[op]
        return full(x, axis=-1, keepdims=keepdims)
    out = functools.reduce(op, [x[..., i] for i in range(n)])
    return out[..., None] if keepdims else out


def _safe_divide(num, den):
    """num / den where den > 0, else 0 (for non-negative denominators such as densities)."""
    ok = den > 0
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), 0.0)


def _normalize(scores):
    return _safe_divide(scores, reduce_last(jnp.add, scores))


def balance(
    pdfs: Float[ArrayLike, "... techniques"], counts: Float[ArrayLike, " techniques"]
) -> Float[Array, "... techniques"]:
    r"""Veach's balance heuristic $w_i = n_i p_i / \sum_k n_k p_k$."""
    return _normalize(jnp.asarray(counts) * jnp.asarray(pdfs))


def power(
    pdfs: Float[ArrayLike, "... techniques"],
    counts: Float[ArrayLike, " techniques"],
    beta: float = 2.0,
) -> Float[Array, "... techniques"]:
    r"""Power heuristic $w_i = q_i^\beta / \sum_k q_k^\beta$ with $q_i = n_i p_i$.

    $q$ is first divided by its maximum so that large densities do not overflow $q^\beta$.
    The maximum's own ratio is exactly 1: a computed $q_{\max}/q_{\max}$ may round below 1
    (XLA compiles the division as a multiplication by the reciprocal), and for a huge
    $\beta$ (say 1e300) its power would then underflow to 0 with every other one, leaving
    weights that do not sum to one.

    The weights are invariant to a common scale of $q$, so the scale $c = q_{\max}$ is held
    constant for differentiation (exact gradients, and no $q/q_{\max}^2$ term, which
    overflows for tiny densities); the maximum's ratio is $1 + (q - q)/c$, exactly 1 with
    the derivative $1/c$.
    """
    q = jnp.asarray(counts) * jnp.asarray(pdfs)
    q_max = jax.lax.stop_gradient(reduce_last(jnp.maximum, q))
    top = (q == q_max) & (q > 0)
    ratio = jnp.where(top, 1.0 + _safe_divide(q - jax.lax.stop_gradient(q), q_max),
                      _safe_divide(q, q_max))
    pos = ratio > 0
    safe = jnp.where(pos, ratio, 1.0)
    # an integer exponent as multiplications (XLA's CPU `pow` costs about 4x the rest)
    static = isinstance(beta, int | float) and float(beta).is_integer() and 0 < beta <= 8
    raised = jax.lax.integer_pow(safe, int(beta)) if static else safe**beta
    return _normalize(jnp.where(pos, raised, 0.0))


def cutoff(
    pdfs: Float[ArrayLike, "... techniques"],
    counts: Float[ArrayLike, " techniques"],
    c: float = 0.1,
) -> Float[Array, "... techniques"]:
    r"""Cutoff heuristic: balance among the techniques with $q_i \ge c\, q_{\max}$, others 0."""
    q = jnp.asarray(counts) * jnp.asarray(pdfs)
    q_max = reduce_last(jnp.maximum, q)
    return _normalize(jnp.where(q >= c * q_max, q, 0.0))


#: relative tolerance within which densities count as equal in `maximum`
MAXIMUM_TIE = 1e-4


def maximum(
    pdfs: Float[ArrayLike, "... techniques"], counts: Float[ArrayLike, " techniques"]
) -> Float[Array, "... techniques"]:
    r"""Maximum heuristic: all weight on the technique with the largest $q_i$, ties split.

    $q_i$ within a relative `MAXIMUM_TIE` of the maximum count as tied: a renderer computes
    each technique's density along a different path, so mathematically equal densities (area
    and parallel sampling of a light parallel to the surface) differ by rounding, and each
    technique would otherwise claim the weight at its own samples (measured +4.5% bias).
    """
    q = jnp.asarray(counts) * jnp.asarray(pdfs)
    q_max = reduce_last(jnp.maximum, q)
    return _normalize(jnp.where((q >= q_max * (1 - MAXIMUM_TIE)) & (q > 0), 1.0, 0.0))


def best_technique(
    pdfs: Float[ArrayLike, "... techniques"], best: int
) -> Float[Array, "... techniques"]:
    r"""All weight on technique `best` (the one whose own estimator has the lowest variance).

    The other techniques' samples are discarded. Zero where `best` has zero density.
    """
    pdfs = jnp.asarray(pdfs)
    one_hot = jnp.arange(pdfs.shape[-1]) == best
    return jnp.where(one_hot & (pdfs[..., best : best + 1] > 0), 1.0, 0.0) * jnp.ones_like(pdfs)


def optimal(
    pdfs: Float[ArrayLike, "... techniques"],
    f: Float[ArrayLike, "..."],
    alpha: Float[ArrayLike, "... techniques"],
    counts: Float[ArrayLike, " techniques"],
) -> Float[Array, "... techniques"]:
    r"""The optimal weights of Kondapaneni et al. (2019) for given $\alpha$:

    $w_i = \alpha_i p_i / f + \frac{n_i p_i}{\sum_k n_k p_k}\,(1 - \sum_k \alpha_k p_k / f)$.

    They may be negative and sum to one where $f \neq 0$. Where $f = 0$ the formula is
    undefined and the balance weights are returned; estimators never need the weights there,
    they use `optimal_contribution`, whose value $w_i f / p_i$ stays finite.
    """
    pdfs, f, alpha = jnp.asarray(pdfs), jnp.asarray(f), jnp.asarray(alpha)
    bal = balance(pdfs, counts)
    nonzero = (f != 0)[..., None]
    ratio = jnp.where(nonzero, pdfs / jnp.where(nonzero, f[..., None], 1.0), 0.0)
    fitted = reduce_last(jnp.add, alpha * ratio)
    w = alpha * ratio + bal * (1.0 - fitted)
    return jnp.where(nonzero, w, bal)


def optimal_contribution(
    pdfs: Float[ArrayLike, "... techniques"],
    f: Float[ArrayLike, "..."],
    alpha: Float[ArrayLike, "... techniques"],
    counts: Float[ArrayLike, " techniques"],
) -> Float[Array, "... techniques"]:
    r"""$w_i^\circ f / (n_i p_i)$ for every technique $i$, written in control-variate form

    $\alpha_i / n_i + (f - \sum_k \alpha_k p_k) / \sum_k n_k p_k$,

    zero where $p_i = 0$ (technique $i$ cannot have produced the point).
    """
    pdfs, f, alpha = jnp.asarray(pdfs), jnp.asarray(f), jnp.asarray(alpha)
    counts = jnp.asarray(counts)
    mixture = reduce_last(jnp.add, counts * pdfs)
    residual = f[..., None] - reduce_last(jnp.add, alpha * pdfs)
    value = alpha / counts + _safe_divide(residual, mixture)
    return jnp.where(pdfs > 0, value, 0.0)


def own_technique(values, technique):
    """`values[..., s, technique[s]]`: each sample's entry for the technique that drew it
    (static slices for a short numpy `technique`, a gather otherwise)."""
    if isinstance(technique, np.ndarray) and len(technique) <= UNROLL_MAX:
        return jnp.stack([values[..., s, t] for s, t in enumerate(technique)], axis=-1)
    technique = jnp.asarray(technique)
    return values[..., jnp.arange(technique.shape[0]), technique]


def sample_factors(
    pdfs: Float[ArrayLike, "... samples techniques"],
    technique: Int[ArrayLike, " samples"],
    counts: Float[ArrayLike, " techniques"],
    weight_fn=balance,
) -> Float[Array, "... samples"]:
    r"""$w_t / (n_t p_t)$ at each sample, $t$ the technique that drew it (0 where $p_t = 0$):
    the factor that multiplies $f$ in the multi-sample MIS estimator. `weight_fn(pdfs,
    counts)` gives all techniques' weights at a point."""
    pdfs = jnp.asarray(pdfs)
    counts = jnp.asarray(counts, dtype=pdfs.dtype)
    w = own_technique(weight_fn(pdfs, counts), technique)
    own_q = counts[jnp.asarray(technique)] * own_technique(pdfs, technique)
    return _safe_divide(w, own_q)


def isolate_zero_samples(
    pdfs: Float[ArrayLike, "... samples techniques"],
    f: Float[ArrayLike, "... samples"],
    technique: Int[ArrayLike, " samples"],
) -> Float[Array, "... samples techniques"]:
    r"""Densities that keep every optimal-MIS estimator unbiased where the densities a renderer
    can evaluate are not the ones it samples with (occlusion, failed samples).

    At a sample with $f = 0$ (every channel, if `f` has a trailing channel axis: then `f` is
    `[..., S, C]`), every technique's density but the drawing one's is set to 0, and the
    drawing one's to 1 where it was 0 (a failed sample: no direction at all).

    Why this is right: split the domain into the shared part $S = \{f \ne 0\}$ and, for each
    technique $i$, a private copy $Z_i$ of the points where its samples have $f = 0$. On $Z_i$
    only technique $i$ has density. If on $S$ every density is the true one, the exact system
    has $A_{ik} = \int_S p_i p_k / \sum_j n_j p_j + \delta_{ik} P_i(Z_i) / n_i$, hence
    $\sum_i n_i A_{ik} = P_k(S) + P_k(Z_k) = 1$ and $\sum_k \alpha_k = F$ for its solution.
    The control-variate estimator has expectation, for *any* $\alpha$,
    $\sum_k \alpha_k + \int_S f - \sum_k \alpha_k P_k(S) - \sum_i n_i P_i(Z_i)\,\alpha_i/n_i
    = F$: a sample on $Z_i$ contributes $(0 - \alpha_i q_i)/(n_i q_i) = -\alpha_i / n_i$,
    whatever $q_i > 0$. So only the densities at samples with $f \ne 0$ must be true ones,
    which a first-hit renderer gives (there the sample is an unoccluded light point, the same
    point whichever technique drew it). Heuristic weights only matter where $f \ne 0$: they
    are unchanged.
    """
    pdfs = jnp.asarray(pdfs)
    f = jnp.asarray(f)
    zero = reduce_last(jnp.logical_and, f == 0, keepdims=False) if f.ndim == pdfs.ndim else f == 0
    own = own_technique(pdfs, technique)
    own = jnp.where(own > 0, own, 1.0)
    s_count, n = pdfs.shape[-2:]
    if isinstance(technique, np.ndarray) and s_count * n <= UNROLL_MAX:  # written out
        return jnp.stack([jnp.stack(
            [jnp.where(zero[..., s], own[..., s] if technique[s] == i else 0.0, pdfs[..., s, i])
             for i in range(n)], -1) for s in range(s_count)], -2)
    mine = jnp.asarray(technique)[:, None] == jnp.arange(n)
    isolated = jnp.where(mine, own[..., None], 0.0)
    return jnp.where(zero[..., None], isolated, pdfs)

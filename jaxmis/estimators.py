r"""Multi-sample MIS estimators, including the paper's practical optimal-MIS estimators.

Samples come in iterations (sets): `pdfs[..., t, s, i]` is technique $i$'s density at sample
$s$ of iteration $t$, `f[..., t, s]` the integrand there. Every iteration has the same layout:
`technique[s]` tells which technique drew sample $s$, and `counts[i]` = $n_i$ how many samples
of each technique one iteration holds (`technique_index(counts)` builds the layout). Estimators
return the estimate of $F = \int f$ (mean over iterations), batched over the leading axes, and
are jittable (`technique`/`counts` may be static).
"""

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from . import weights as _weights
from .solve import AlphaSolution, SolveStatus, accumulate_system, solve_alpha
from .weights import own_technique as _own
from .weights import sample_factors as sample_factors

WeightFn = Callable[[Array, Array], Array]  # (pdfs [..., N], counts [N]) -> weights [..., N]


def technique_index(counts) -> np.ndarray:
    """The sample layout of one iteration: technique 0 `counts[0]` times, then 1, ..."""
    counts = np.asarray(counts)
    if counts.ndim != 1 or np.any(counts < 1) or np.any(counts != np.round(counts)):
        raise ValueError(f"counts must be positive integers per technique, got {counts}")
    return np.repeat(np.arange(len(counts)), counts.astype(int))


def heuristic(
    pdfs: Float[ArrayLike, "... iterations samples techniques"],
    f: Float[ArrayLike, "... iterations samples"],
    technique: Int[ArrayLike, " samples"],
    counts: Float[ArrayLike, " techniques"],
    weight_fn: WeightFn = _weights.balance,
) -> Float[Array, "..."]:
    r"""The multi-sample MIS estimator $\sum_i \frac{1}{n_i}\sum_j w_i f / p_i$ for any weights.

    `weight_fn(pdfs, counts)` gives all techniques' weights at a point, e.g.
    `functools.partial(jaxmis.weights.power, beta=3.0)`. A sample whose own density is zero
    contributes nothing.
    """
    pdfs = jnp.asarray(pdfs)
    per_sample = sample_factors(pdfs, technique, counts, weight_fn) * jnp.asarray(f, pdfs.dtype)
    return jnp.mean(jnp.sum(per_sample, axis=-1), axis=-1)


def optimal_cv(
    pdfs: Float[ArrayLike, "... iterations samples techniques"],
    f: Float[ArrayLike, "... iterations samples"],
    technique: Int[ArrayLike, " samples"],
    counts: Float[ArrayLike, " techniques"],
    alpha: Float[ArrayLike, "... techniques"],
) -> Float[Array, "..."]:
    r"""The optimal-weight estimator for a given $\alpha$, in control-variate form
    $\sum_k \alpha_k + \sum_{i,j} (f - \sum_k \alpha_k p_k) / \sum_k n_k p_k$.

    Unbiased for any $\alpha$ independent of the samples; minimal variance at $A\alpha = b$.
    """
    pdfs = jnp.asarray(pdfs)
    alpha = jnp.asarray(alpha, dtype=pdfs.dtype)[..., None, None, :]
    contrib = _weights.optimal_contribution(pdfs, jnp.asarray(f, pdfs.dtype), alpha, counts)
    return jnp.mean(jnp.sum(_own(contrib, technique), axis=-1), axis=-1)


def _system(pdfs, f, technique, counts, heuristic="balance", beta=2.0):
    A, b = accumulate_system(pdfs, f, technique, counts, heuristic=heuristic, beta=beta)
    return jnp.sum(A, axis=-3), jnp.sum(b, axis=-2)  # sum over iterations


def _alpha_sum(solution: AlphaSolution, fallback):
    estimate = jnp.sum(solution.alpha, axis=-1)
    return jnp.where(solution.status == SolveStatus.FAILED, fallback, estimate)


def direct(
    pdfs: Float[ArrayLike, "... iterations samples techniques"],
    f: Float[ArrayLike, "... iterations samples"],
    technique: Int[ArrayLike, " samples"],
    counts: Float[ArrayLike, " techniques"],
    *,
    heuristic: str = "balance",
    beta: float = 2.0,
) -> tuple[Float[Array, "..."], AlphaSolution]:
    r"""The paper's default estimator: solve $\hat A \hat\alpha = \hat b$ from all samples and
    return $\sum_k \hat\alpha_k$ (consistent, slightly biased), with the solution.

    $\hat A, \hat b$ are estimated with balance weights, or with power weights
    (`heuristic='power'`, the paper's "A/b from power weights"). Where the system fails (no
    sample with a positive density, or non-finite input) the balance estimate is returned.
    """
    pdfs = jnp.asarray(pdfs)
    A, b = _system(pdfs, f, technique, counts, heuristic, beta)
    solution = solve_alpha(A, b)
    return _alpha_sum(solution, _balance(pdfs, f, technique, counts)), solution


def _balance(pdfs, f, technique, counts):
    return heuristic(pdfs, f, technique, counts, _weights.balance)


def independent(
    pdfs: Float[ArrayLike, "... iterations samples techniques"],
    f: Float[ArrayLike, "... iterations samples"],
    technique: Int[ArrayLike, " samples"],
    counts: Float[ArrayLike, " techniques"],
) -> Float[Array, "..."]:
    r"""Direct estimator with $\hat A$ and $\hat b$ from disjoint samples: $\hat A$ from the
    even iterations, $\hat b$ from the odd ones."""
    pdfs, f = jnp.asarray(pdfs), jnp.asarray(f, dtype=jnp.asarray(pdfs).dtype)
    if pdfs.shape[-3] < 2:
        raise ValueError("independent A/b needs at least 2 iterations")
    A, _ = _system(pdfs[..., 0::2, :, :], f[..., 0::2, :], technique, counts)
    _, b = _system(pdfs[..., 1::2, :, :], f[..., 1::2, :], technique, counts)
    scale = pdfs[..., 0::2, :, :].shape[-3] / pdfs[..., 1::2, :, :].shape[-3]
    solution = solve_alpha(A, b * scale)
    return _alpha_sum(solution, _balance(pdfs, f, technique, counts))


def trained(
    pilot_pdfs: Float[ArrayLike, "... pilot samples techniques"],
    pilot_f: Float[ArrayLike, "... pilot samples"],
    pdfs: Float[ArrayLike, "... iterations samples techniques"],
    f: Float[ArrayLike, "... iterations samples"],
    technique: Int[ArrayLike, " samples"],
    counts: Float[ArrayLike, " techniques"],
) -> Float[Array, "..."]:
    r"""Training pass + full optimal weights: $\hat\alpha$ solved from the pilot samples, then
    the unbiased `optimal_cv` estimator on the fresh samples (pilot samples are not reused)."""
    A, b = _system(jnp.asarray(pilot_pdfs), pilot_f, technique, counts)
    solution = solve_alpha(A, b)
    alpha = jnp.where((solution.status == SolveStatus.FAILED)[..., None], 0.0, solution.alpha)
    return optimal_cv(pdfs, f, technique, counts, alpha)


def progressive(
    pdfs: Float[ArrayLike, "... iterations samples techniques"],
    f: Float[ArrayLike, "... iterations samples"],
    technique: Int[ArrayLike, " samples"],
    counts: Float[ArrayLike, " techniques"],
    *,
    update: int = 1,
) -> Float[Array, "..."]:
    r"""The progressive estimator: iteration $t$ is weighted by the optimal weights with
    $\hat\alpha$ solved from iterations before the last multiple of `update` ($U$) below $t$.

    The first $U$ iterations use $\alpha = 0$ (the balance heuristic). Unbiased, because each
    iteration's $\alpha$ is independent of its own samples.
    """
    pdfs = jnp.asarray(pdfs)
    f = jnp.asarray(f, dtype=pdfs.dtype)
    n_tech = pdfs.shape[-1]
    batch = pdfs.shape[:-3]
    A0, b0 = _system(pdfs[..., :1, :, :], f[..., :1, :], technique, counts)

    def step(carry, xs):
        A, b, alpha = carry
        t, p_t, f_t = xs
        estimate = optimal_cv(p_t[..., None, :, :], f_t[..., None, :], technique, counts, alpha)
        dA, db = _system(p_t[..., None, :, :], f_t[..., None, :], technique, counts)
        A, b = A + dA, b + db
        solution = solve_alpha(A, b)
        fresh = jnp.where((solution.status == SolveStatus.FAILED)[..., None], 0.0, solution.alpha)
        alpha = jnp.where((t + 1) % update == 0, fresh, alpha)
        return (A, b, alpha), estimate

    init = (jnp.zeros_like(A0), jnp.zeros_like(b0), jnp.zeros(batch + (n_tech,), pdfs.dtype))
    xs = (jnp.arange(pdfs.shape[-3]), jnp.moveaxis(pdfs, -3, 0), jnp.moveaxis(f, -2, 0))
    _, estimates = jax.lax.scan(step, init, xs)
    return jnp.mean(estimates, axis=0)

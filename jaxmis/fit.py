r"""Fits by variance minimization: $\alpha$, heuristic parameters, a learned weight family and
the sample allocation, on one integral or batched over pixels.

Everything here works on `Nodes`: points $x_q$ with every technique's density, the integrand
and a measure $m_q$ such that $\int h \approx \sum_q m_q h(x_q)$. Two sources give them:

- `quadrature_nodes(problem)`: a 1D `jaxmis.toy.Problem`'s quadrature rule, so the objectives
  below are the *exact* variances (those of `jaxmis.toy`);
- `sample_nodes(pdfs, f, counts)`: MIS samples laid out as in `jaxmis.estimators`, with the
  balance-heuristic measure $m = 1 / (T \sum_k n_k p_k)$ ($T$ iterations), so the objectives are
  their unbiased sample estimates. For $\alpha$ that is the empirical second moment
  $\sum_s (f - \alpha^T p)^2 / d^2$, whose minimiser is the direct estimator's
  $\hat A \hat\alpha = \hat b$.

Leading axes of the node arrays (`pdfs[*batch, nodes, techniques]`) are batch axes: every fit
is `vmap`ped over them, e.g. one fit per pixel.

Every fit returns a `FitResult(value, status, steps, objective)`: `status` holds `FitStatus`
codes (`describe(status)` gives the messages), `objective` the variance at `value` (summed
over channels) for one iteration of the sampling counts (cost-weighted for the allocation).
"""

import enum
from collections.abc import Callable
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, ArrayLike, Float

from . import solve as _solve
from . import weights as _weights

__all__ = [
    "FitResult", "FitStatus", "Nodes", "allocation_objective", "closed_form_alpha",
    "cv_objective", "describe", "fit_allocation", "fit_alpha", "fit_cutoff", "fit_learned",
    "fit_power", "learned_weights", "quadrature_nodes", "sample_nodes", "system",
    "weights_variance",
]


class FitStatus(enum.IntEnum):
    """Outcome of one fit (one per integral / pixel)."""

    OK = 0  # converged
    ZERO_VARIANCE = 1  # converged to (numerically) zero variance: nothing left to fit
    NOT_UNIQUE = 2  # converged, but the minimiser is not unique (singular A): one of them
    MAX_STEPS = 3  # stopped at max_steps: the last iterate
    NONFINITE_INPUT = 4  # nodes with non-finite values were dropped before fitting
    FAILED = 5  # the solver failed (or the objective was not finite): the initial guess


MESSAGES = {
    FitStatus.OK: "converged",
    FitStatus.ZERO_VARIANCE: "converged to zero variance (f is in the span of the densities, "
    "or f = 0)",
    FitStatus.NOT_UNIQUE: "converged; the minimiser is not unique (linearly dependent "
    "densities, singular A): any minimiser gives the same variance and sum(alpha)",
    FitStatus.MAX_STEPS: "max_steps reached before convergence: value is the last iterate",
    FitStatus.NONFINITE_INPUT: "non-finite nodes (densities, integrand or measure) were "
    "dropped before fitting",
    FitStatus.FAILED: "the solver failed or the objective was not finite: value is the "
    "initial guess",
}


def describe(status: ArrayLike) -> str | np.ndarray:
    """The readable message of a status code, or an array of messages for a batch."""
    status = np.asarray(status)
    if status.ndim == 0:
        return f"{FitStatus(int(status)).name}: {MESSAGES[FitStatus(int(status))]}"
    return np.vectorize(lambda s: FitStatus(int(s)).name, otypes=[object])(status)


class FitResult(NamedTuple):
    """`value`: the fitted parameters (`[*batch, ...]`); `status`: `FitStatus` codes
    `[*batch]`; `steps`: solver steps `[*batch]`; `objective`: the variance at `value`."""

    value: Array
    status: Array
    steps: Array
    objective: Array

    @property
    def message(self):
        return describe(self.status)


class Nodes(eqx.Module):
    r"""Points $x_q$ with densities `pdfs[..., q, i]`, integrand `f[..., q, c]` (channel axis
    always present; `channels=False` means one channel that outputs drop) and measure
    `measure[..., q]` ($\int h \approx \sum_q m_q h(x_q)$). `counts` are the $n_i$ the nodes
    were made for (the variance of one iteration)."""

    pdfs: Float[Array, "*batch nodes techniques"]
    f: Float[Array, "*batch nodes channels"]
    measure: Float[Array, "*batch nodes"]
    counts: Float[Array, " techniques"]  # shared by the batch
    channels: bool = eqx.field(static=True, default=False)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.pdfs.shape[:-2]

    @property
    def num_techniques(self) -> int:
        return self.pdfs.shape[-1]


def quadrature_nodes(problem, rule=None, *, order: int = 20) -> Nodes:
    """The nodes of `jaxmis.toy.quadrature_rule(problem)` (or `rule`): exact objectives."""
    from . import toy

    rule = toy.quadrature_rule(problem, order=order) if rule is None else rule
    dtype = rule.nodes.dtype
    return Nodes(problem.pdfs(rule.nodes), problem.f(rule.nodes)[:, None], rule.weights,
                 jnp.asarray(problem.counts, dtype), False)


def sample_nodes(
    pdfs: Float[ArrayLike, "*batch iterations samples techniques"],
    f: Float[ArrayLike, "..."],
    counts,
) -> Nodes:
    r"""Nodes from MIS samples (`jaxmis.estimators` layout; `f` may have a trailing channel
    axis, e.g. RGB) with the balance measure $1 / (T \sum_k n_k p_k)$: sample estimates of the
    integrals. Samples where every density is zero get measure 0. With few samples a
    heuristic's estimated variance (`weights_variance`) can come out negative: its
    $(\int w_i f)^2$ term is the square of an estimate.
    """
    pdfs = jnp.asarray(pdfs)
    f = jnp.asarray(f, dtype=pdfs.dtype)
    channels = f.ndim == pdfs.ndim
    if not channels:
        f = f[..., None]
    iterations = pdfs.shape[-3]
    batch = pdfs.shape[:-3]
    pdfs = pdfs.reshape(*batch, -1, pdfs.shape[-1])
    f = f.reshape(*batch, -1, f.shape[-1])
    counts = jnp.asarray(counts, pdfs.dtype)
    mixture = jnp.sum(counts * pdfs, axis=-1)
    measure = _weights._safe_divide(jnp.ones_like(mixture), iterations * mixture)
    return Nodes(pdfs, f, measure, counts, channels)


# --------------------------------------------------------------------------- objectives


def _counts(nodes: Nodes, counts):
    return jnp.asarray(nodes.counts if counts is None else counts, dtype=nodes.pdfs.dtype)


def _inv_mixture(nodes: Nodes, counts):
    return _weights._safe_divide(1.0, jnp.sum(_counts(nodes, counts) * nodes.pdfs, axis=-1))


def system(nodes: Nodes, counts=None) -> tuple[Array, Array]:
    r"""$A_{ik} = \int p_i p_k / d$, $b_{ic} = \int f_c p_i / d$ with $d = \sum_j n_j p_j$
    (`counts` default: the nodes' $n$). Batched; `b` keeps the channel axis."""
    g = nodes.measure * _inv_mixture(nodes, counts)
    gp = g[..., None] * nodes.pdfs
    A = jnp.einsum("...qi,...qk->...ik", gp, nodes.pdfs)
    b = jnp.einsum("...qi,...qc->...ic", gp, nodes.f)
    return A, b


def _second(nodes: Nodes, counts=None):
    """$\\int \\sum_c f_c^2 / d$."""
    g = nodes.measure * _inv_mixture(nodes, counts)
    return jnp.einsum("...q,...qc->...", g, nodes.f**2)


def cv_objective(
    alpha: Float[ArrayLike, "... techniques"], nodes: Nodes, counts=None
) -> Float[Array, "*batch"]:
    r"""$\int \sum_c (f_c - \sum_k \alpha_{kc} p_k)^2 / d$: the variance of the optimal-weight
    (control-variate) estimator at the optimum, and an upper bound on it elsewhere (with
    quadrature nodes it is `jaxmis.toy.cv_variance`). Minimal exactly at $A\alpha = b$."""
    alpha = jnp.asarray(alpha, nodes.pdfs.dtype)
    if not nodes.channels:
        alpha = alpha[..., None]
    residual = nodes.f - jnp.einsum("...qi,...ic->...qc", nodes.pdfs, alpha)
    g = nodes.measure * _inv_mixture(nodes, counts)
    return jnp.einsum("...q,...qc->...", g, residual**2)


def weights_variance(
    w: Float[ArrayLike, "*batch nodes techniques"], nodes: Nodes, counts=None
) -> Float[Array, "*batch"]:
    r"""Variance of the multi-sample MIS estimator with weights `w` at the nodes:
    $\sum_c \sum_i \frac{1}{n_i}\left[\int w_i^2 f_c^2 / p_i - (\int w_i f_c)^2\right]$
    (`jaxmis.toy.mis_variance` for quadrature nodes). Terms where $p_i = 0$ count 0: the
    weights must vanish there and sum to one where $f \ne 0$ (not checked)."""
    n = _counts(nodes, counts)
    w = jnp.asarray(w, nodes.pdfs.dtype)
    m = nodes.measure[..., None, None]
    wf = w[..., :, None] * nodes.f[..., None, :]  # [..., q, i, c]
    second = jnp.sum(m * _weights._safe_divide(wf**2, nodes.pdfs[..., None]), axis=-3)
    first = jnp.sum(m * wf, axis=-3)
    return jnp.sum((second - first**2) / n[:, None], axis=(-2, -1))


def closed_form_alpha(nodes: Nodes, counts=None) -> _solve.AlphaSolution:
    """`jaxmis.solve.solve_alpha` of the nodes' system (channel axis dropped if absent)."""
    A, b = system(nodes, counts)
    solution = _solve.solve_alpha(A, b)
    if nodes.channels:
        return solution
    return _solve.AlphaSolution(solution.alpha[..., 0], solution.status, solution.rank)


# --------------------------------------------------------------------------- machinery


def _tolerances(dtype, rtol, atol):
    wide = jnp.finfo(dtype).bits == 64
    return (1e-10 if wide else 1e-5) if rtol is None else rtol, (
        1e-13 if wide else 1e-7) if atol is None else atol


def _batched(single: Callable, nodes: Nodes, *args):
    """Apply `single(nodes, *args)` over the nodes' batch axes (args are shared)."""
    axes = Nodes(0, 0, 0, None, nodes.channels)  # counts are shared
    fn = single
    for _ in nodes.batch_shape:
        fn = jax.vmap(fn, in_axes=(axes,) + (None,) * len(args))
    return fn(nodes, *args)


def _clean(nodes: Nodes) -> tuple[Nodes, Array]:
    """Drop (zero the measure of) non-finite nodes; also returns whether any was dropped."""
    ok = (jnp.all(jnp.isfinite(nodes.pdfs), -1) & jnp.all(jnp.isfinite(nodes.f), -1)
          & jnp.isfinite(nodes.measure) & (nodes.measure >= 0))
    clean = Nodes(jnp.where(ok[..., None], nodes.pdfs, 0.0), jnp.where(ok[..., None], nodes.f, 0.0),
                  jnp.where(ok, nodes.measure, 0.0), nodes.counts, nodes.channels)
    return clean, ~jnp.all(ok)


def _solver_status(result) -> Array:
    max_steps = ((result == optx.RESULTS.max_steps_reached)
                 | (result == optx.RESULTS.nonlinear_max_steps_reached))
    return jnp.where(result == optx.RESULTS.successful, FitStatus.OK,
                     jnp.where(max_steps, FitStatus.MAX_STEPS, FitStatus.FAILED))


def _finish(y, y0, status, objective, objective0, dropped, steps, zero_rtol=None):
    """Common post-processing: failed or non-finite fits fall back to `y0`; zero variance
    (`objective <= zero_rtol * objective0`, or `objective0 == 0`) and dropped nodes are
    flagged."""
    finite = jnp.isfinite(objective) & jnp.all(
        jnp.asarray([jnp.all(jnp.isfinite(leaf)) for leaf in jax.tree.leaves(y)]))
    status = jnp.where(finite, status, FitStatus.FAILED)
    failed = status == FitStatus.FAILED
    y = jax.tree.map(lambda a, b: jnp.where(failed, b, a), y, y0)
    objective = jnp.where(failed, objective0, objective)
    converged = (status == FitStatus.OK) | (status == FitStatus.NOT_UNIQUE)
    zero = objective0 == 0
    if zero_rtol is not None:
        zero = zero | (converged & (objective <= zero_rtol * objective0))
    status = jnp.where(zero, FitStatus.ZERO_VARIANCE, status)
    status = jnp.where(dropped & ~failed, FitStatus.NONFINITE_INPUT, status)
    return y, status.astype(jnp.int32), jnp.asarray(steps, jnp.int32), objective


# --------------------------------------------------------------------------- alpha

ALPHA_METHODS = ("bfgs", "levenberg_marquardt", "gauss_newton")


@eqx.filter_jit
def fit_alpha(
    nodes: Nodes,
    *,
    method: str = "bfgs",
    rtol: float | None = None,
    atol: float | None = None,
    max_steps: int = 256,
    adjoint: optx.AbstractAdjoint = optx.ImplicitAdjoint(),
) -> FitResult:
    r"""Fit $\alpha$ by minimizing `cv_objective` with optimistix.

    - `method='bfgs'`: `optx.minimise` with `optx.BFGS` on the variance;
    - `'levenberg_marquardt'` / `'gauss_newton'`: `optx.least_squares` on the residuals
      $\sqrt{m_q / d_q}\,(f_q - \alpha^T p_q)$, whose sum of squares is the same variance.

    The unknowns are Jacobi-scaled ($\alpha_i = y_i \sqrt{\int f^2/d} / \sqrt{A_{ii}}$) and the
    objective is divided by its value at $\alpha = 0$, so the tolerances are relative. The
    minimiser is the closed form $A\alpha = b$ (`closed_form_alpha`); derivatives with respect
    to the nodes go through optimistix's implicit adjoint (`adjoint`).

    **Arguments:**
    - `nodes`: the nodes (batch axes: one fit each).
    - `method`: one of `ALPHA_METHODS`.
    - `rtol`, `atol`: solver tolerances (default 1e-10, 1e-13 in float64; 1e-5, 1e-7 in float32).
    - `max_steps`: solver step limit.

    **Returns:** `FitResult` with `value` $\alpha$ `[*batch, N(, C)]`.
    """
    if method not in ALPHA_METHODS:
        raise ValueError(f"method must be one of {ALPHA_METHODS}, got {method!r}")
    rtol, atol = _tolerances(nodes.pdfs.dtype, rtol, atol)

    def single(nodes):
        nodes, dropped = _clean(nodes)
        A, b = system(nodes)
        second = _second(nodes)
        diag = jnp.diagonal(A)
        pos = diag > 0
        norm = jnp.where(second > 0, second, 1.0)
        scale = jnp.where(pos, jnp.sqrt(norm) * jax.lax.rsqrt(jnp.where(pos, diag, 1.0)), 0.0)
        args = (nodes, scale[:, None], norm)
        y0 = jnp.zeros(b.shape, b.dtype)

        def alpha_of(y, args):
            return args[1] * y

        def alpha_out(alpha):
            return alpha if nodes.channels else alpha[..., 0]

        if method == "bfgs":
            def fn(y, args):
                return cv_objective(alpha_out(alpha_of(y, args)), args[0]) / args[2]

            sol = optx.minimise(fn, optx.BFGS(rtol=rtol, atol=atol), y0, args,
                                max_steps=max_steps, adjoint=adjoint, throw=False)
        else:
            def residuals(y, args):
                nodes = args[0]
                g = nodes.measure * _inv_mixture(nodes, None)
                ok = g > 0
                root = jnp.where(ok, jnp.sqrt(jnp.where(ok, g, 1.0)), 0.0)
                r = nodes.f - nodes.pdfs @ alpha_of(y, args)
                return (root[:, None] * r / jnp.sqrt(args[2])).ravel()

            kind = optx.LevenbergMarquardt if method == "levenberg_marquardt" else optx.GaussNewton
            solver = kind(rtol=rtol, atol=atol)
            sol = optx.least_squares(residuals, solver, y0, args, max_steps=max_steps,
                                     adjoint=adjoint, throw=False)
        alpha = alpha_out(alpha_of(sol.value, args))
        objective = cv_objective(alpha, nodes)
        status = _solver_status(sol.result)
        rank_deficient = _solve.solve_alpha(A, b).status == _solve.SolveStatus.RANK_DEFICIENT
        status = jnp.where((status == FitStatus.OK) & rank_deficient, FitStatus.NOT_UNIQUE,
                           status)
        return FitResult(*_finish(alpha, jnp.zeros_like(alpha), status, objective, second,
                                  dropped, sol.stats["num_steps"], zero_rtol=1e-12))

    return _batched(single, nodes)


# --------------------------------------------------------------------------- heuristics


def _reference(nodes: Nodes):
    """Balance-heuristic variance: the scale the heuristic objectives are divided by."""
    v = weights_variance(_weights.balance(nodes.pdfs, _counts(nodes, None)), nodes)
    return jnp.where(v > 0, v, 1.0)


@eqx.filter_jit
def fit_power(
    nodes: Nodes,
    *,
    beta0: float = 2.0,
    rtol: float | None = None,
    atol: float | None = None,
    max_steps: int = 128,
) -> FitResult:
    r"""Fit the power heuristic's exponent $\beta$ by minimizing `weights_variance`
    (`optx.BFGS` on $\log\beta$, from `beta0`). $\beta \to 0$ gives equal weights among the
    techniques with $p_i > 0$, $\beta \to \infty$ the maximum heuristic.

    **Returns:** `FitResult` with `value` $\beta$ `[*batch]`.
    """
    rtol, atol = _tolerances(nodes.pdfs.dtype, rtol, atol)
    rtol, atol = max(rtol, 1e-8), max(atol, 1e-10)  # 1D: no need for solver-level accuracy

    def objective(beta, nodes):
        w = _weights.power(nodes.pdfs, _counts(nodes, None), beta)
        return weights_variance(w, nodes)

    def single(nodes):
        nodes, dropped = _clean(nodes)
        norm = _reference(nodes)
        y0 = jnp.log(jnp.asarray(beta0, nodes.pdfs.dtype))

        def fn(y, args):
            return objective(jnp.exp(y), args[0]) / args[1]

        sol = optx.minimise(fn, optx.BFGS(rtol=rtol, atol=atol), y0, (nodes, norm),
                            max_steps=max_steps, throw=False)
        beta = jnp.exp(sol.value)
        return FitResult(*_finish(beta, jnp.exp(y0), _solver_status(sol.result),
                                  objective(beta, nodes), objective(jnp.exp(y0), nodes), dropped,
                                  sol.stats["num_steps"]))

    return _batched(single, nodes)


@eqx.filter_jit
def fit_cutoff(
    nodes: Nodes,
    *,
    c_min: float = 1e-4,
    grid: int = 17,
    atol: float = 1e-6,
    max_steps: int = 64,
) -> FitResult:
    r"""Fit the cutoff heuristic's threshold $c \in [c_{\min}, 1]$ by minimizing
    `weights_variance`.

    At fixed nodes the objective is piecewise constant in $c$ (the weights jump where
    $q_i = c\,q_{\max}$), so gradients are useless: a grid of `grid` values of $\log c$ picks
    the bracket around the best one, then `optx.GoldenSearch` refines within it. With
    quadrature nodes the result is accurate to the nodes' resolution; evaluate the fitted $c$
    with `jaxmis.toy.exact_variances(problem, c=c)` for the switch-refined variance.

    **Returns:** `FitResult` with `value` $c$ `[*batch]`; `steps` counts grid points too.
    """
    log_min = float(np.log(c_min))
    ts = jnp.linspace(0.0, 1.0, grid, dtype=nodes.pdfs.dtype)

    def c_of(t):
        return jnp.exp(log_min * (1.0 - t))

    def objective(c, nodes):
        return weights_variance(_weights.cutoff(nodes.pdfs, _counts(nodes, None), c), nodes)

    def single(nodes):
        nodes, dropped = _clean(nodes)
        norm = _reference(nodes)
        values = jax.vmap(lambda t: objective(c_of(t), nodes))(ts)
        best = jnp.argmin(jnp.where(jnp.isfinite(values), values, jnp.inf))
        lo = ts[jnp.maximum(best - 1, 0)]
        hi = ts[jnp.minimum(best + 1, grid - 1)]

        def fn(u, args):
            return objective(c_of(lo + u * (hi - lo)), args) / norm

        zero = jnp.zeros((), nodes.pdfs.dtype)
        sol = optx.minimise(fn, optx.GoldenSearch(rtol=0.0, atol=atol), zero, nodes,
                            options=dict(lower=zero, upper=zero + 1.0), max_steps=max_steps,
                            throw=False)
        c_golden = c_of(lo + sol.value * (hi - lo))
        f_golden = objective(c_golden, nodes)
        use = f_golden <= values[best]
        c = jnp.where(use, c_golden, c_of(ts[best]))
        return FitResult(*_finish(c, c_of(ts[best]), _solver_status(sol.result),
                                  jnp.minimum(f_golden, values[best]), values[best], dropped,
                                  grid + sol.stats["num_steps"]))

    return _batched(single, nodes)


class LearnedParams(NamedTuple):
    """Scores $z_i = a_i + \\sum_k B_{ik} \\ell_k$, $\\ell_k = \\log(q_k / q_{\\max})$."""

    a: Array  # [*batch, N]
    B: Array  # [*batch, N, N]


LOG_FLOOR = -60.0  # log-density ratios below this are clipped (for p_k = 0)


def learned_weights(
    pdfs: Float[ArrayLike, "... techniques"], counts, params: LearnedParams
) -> Float[Array, "... techniques"]:
    r"""A small non-negative weight family: $w_i = \mathrm{softmax}_i(a_i + \sum_k B_{ik}\ell_k)$
    over the techniques with $p_i > 0$, with $\ell_k = \max(\log(q_k/q_{\max}), -60)$,
    $q_k = n_k p_k$. $a = 0, B = \beta I$ is the power heuristic ($\beta = 1$: balance); the
    weights are non-negative, vanish where $p_i = 0$ and sum to one wherever some $p_i > 0$,
    so the estimator stays unbiased."""
    pdfs = jnp.asarray(pdfs)
    q = jnp.asarray(counts, pdfs.dtype) * pdfs
    q_max = jnp.max(q, axis=-1, keepdims=True)
    ratio = _weights._safe_divide(q, q_max)
    pos = ratio > 0
    ell = jnp.maximum(jnp.log(jnp.where(pos, ratio, 1.0)), LOG_FLOOR)
    ell = jnp.where(pos, ell, LOG_FLOOR)
    z = params.a + jnp.einsum("ik,...k->...i", params.B, ell)
    z = jnp.where(pos, z, -jnp.inf)
    z_max = jnp.max(jnp.where(pos, z, -jnp.inf), axis=-1, keepdims=True)
    z_max = jnp.where(jnp.isfinite(z_max), z_max, 0.0)
    scores = jnp.where(pos, jnp.exp(jnp.where(pos, z - z_max, 0.0)), 0.0)
    return _weights._normalize(scores)


@eqx.filter_jit
def fit_learned(
    nodes: Nodes,
    *,
    rtol: float | None = None,
    atol: float | None = None,
    max_steps: int = 256,
) -> FitResult:
    r"""Fit `learned_weights`' $(a, B)$ by minimizing `weights_variance` with `optx.BFGS`,
    starting from the balance heuristic ($a = 0$, $B = I$). Non-negative weights: the fitted
    variance can approach, never beat, the optimal one.

    **Returns:** `FitResult` with `value` a `LearnedParams` (`a [*batch, N]`, `B [*batch, N, N]`).
    """
    rtol, atol = _tolerances(nodes.pdfs.dtype, rtol, atol)
    rtol, atol = max(rtol, 1e-8), max(atol, 1e-10)
    n_tech = nodes.num_techniques

    def objective(params, nodes):
        return weights_variance(learned_weights(nodes.pdfs, _counts(nodes, None), params), nodes)

    def expand(y):  # technique 0's scores are fixed to 0 (softmax is shift invariant)
        return LearnedParams(jnp.concatenate([jnp.zeros_like(y.a[:1]), y.a]),
                             jnp.concatenate([jnp.zeros_like(y.B[:1]), y.B]))

    def single(nodes):
        nodes, dropped = _clean(nodes)
        norm = _reference(nodes)
        dtype = nodes.pdfs.dtype
        eye = jnp.eye(n_tech, dtype=dtype)
        y0 = LearnedParams(jnp.zeros(n_tech - 1, dtype), eye[1:] - eye[:1])  # balance

        def fn(y, args):
            return objective(expand(y), args[0]) / args[1]

        sol = optx.minimise(fn, optx.BFGS(rtol=rtol, atol=atol), y0, (nodes, norm),
                            max_steps=max_steps, throw=False)
        value = expand(sol.value)
        return FitResult(*_finish(value, expand(y0), _solver_status(sol.result),
                                  objective(value, nodes), objective(expand(y0), nodes), dropped,
                                  sol.stats["num_steps"]))

    return _batched(single, nodes)


# --------------------------------------------------------------------------- allocation

WEIGHTINGS = ("balance", "optimal")


def allocation_objective(
    nodes: Nodes, counts: Float[ArrayLike, "*batch techniques"], cost: Float[ArrayLike,
                                                                           " techniques"],
    weighting: str = "balance",
) -> Float[Array, "*batch"]:
    r"""Variance $\times$ cost of one iteration with (continuous) sample counts `counts`:
    $V(n) \sum_i c_i n_i$, invariant to scaling $n$ (the inverse efficiency).

    $V$ is the balance heuristic's, $\int f^2/d - \sum_i n_i b_i^2$, or the optimal weights',
    $\int f^2/d - \alpha^T b$ with $A\alpha = b$; here $d = \sum_i n_i p_i$ with the new
    counts while the nodes' measure stays that of the sampling they came from.
    """
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {weighting!r}")
    cost = jnp.asarray(cost, nodes.pdfs.dtype)

    def single(nodes, counts):
        counts = jnp.asarray(counts, nodes.pdfs.dtype)
        A, b = system(nodes, counts)
        second = _second(nodes, counts)
        if weighting == "balance":
            variance = second - jnp.sum(counts[:, None] * b**2)
        else:
            alpha = _solve.solve_alpha(A, b).alpha
            variance = second - jnp.sum(alpha * b)
        return jnp.maximum(variance, 0.0) * jnp.sum(cost * counts)

    counts = jnp.broadcast_to(jnp.asarray(counts, nodes.pdfs.dtype),
                              nodes.batch_shape + (nodes.num_techniques,))
    axes = Nodes(0, 0, 0, None, nodes.channels)
    fn = single
    for _ in nodes.batch_shape:
        fn = jax.vmap(fn, in_axes=(axes, 0))
    return fn(nodes, counts)


@eqx.filter_jit
def fit_allocation(
    nodes: Nodes,
    cost: Float[ArrayLike, " techniques"],
    *,
    weighting: str = "balance",
    rtol: float | None = None,
    atol: float | None = None,
    max_steps: int = 256,
) -> FitResult:
    r"""Fit continuous sample counts $n$ minimizing `allocation_objective` (variance $\times$
    cost) for the `weighting` ('balance' or 'optimal'), with `optx.BFGS` on
    $n_i = N y_i^2 / \lVert y \rVert^2$ from equal counts (so a technique can be dropped,
    $n_i = 0$).

    **Returns:** `FitResult` with `value` the counts `[*batch, N]`, normalized to sum to $N$
    (equal counts are all ones); `objective` the variance $\times$ cost there. Compare with
    `allocation_objective(nodes, ones, cost)`.
    """
    rtol, atol = _tolerances(nodes.pdfs.dtype, rtol, atol)
    rtol, atol = max(rtol, 1e-8), max(atol, 1e-10)
    n_tech = nodes.num_techniques
    cost = jnp.asarray(cost, nodes.pdfs.dtype)

    def counts_of(y):  # n_i = N y_i^2 / |y|^2: a technique may be dropped at finite y
        return n_tech * y**2 / jnp.sum(y**2)

    def single(nodes):
        nodes, dropped = _clean(nodes)
        y0 = jnp.full(n_tech, 1.0 / np.sqrt(n_tech), nodes.pdfs.dtype)
        ref = allocation_objective(nodes, counts_of(y0), cost, weighting)
        norm = jnp.where(ref > 0, ref, 1.0)

        def fn(y, args):
            nodes, norm = args
            gauge = (jnp.sum(y**2) - 1.0) ** 2  # fixes the (flat) scale of y
            return allocation_objective(nodes, counts_of(y), cost, weighting) / norm + gauge

        sol = optx.minimise(fn, optx.BFGS(rtol=rtol, atol=atol), y0, (nodes, norm),
                            max_steps=max_steps, throw=False)
        counts = counts_of(sol.value)
        return FitResult(*_finish(counts, counts_of(y0), _solver_status(sol.result),
                                  allocation_objective(nodes, counts, cost, weighting), ref,
                                  dropped, sol.stats["num_steps"]))

    return _batched(single, nodes)

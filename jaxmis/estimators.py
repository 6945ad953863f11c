r"""Multi-sample MIS estimators as streaming strategies, and their batch folds.

Samples come in iterations (sets): `pdfs[..., s, i]` is technique $i$'s density at sample $s$
of one iteration, `f[..., s, c]` the integrand there (channel axis `c`: RGB in the renderer).
Every iteration has the same layout: `counts[i]` = $n_i$ samples of technique $i$, technique 0
first (`technique_index(counts)`).

A *strategy* is a small frozen dataclass holding only its own parameters, with three methods
that are the whole estimator:

- `init(counts, batch, channels, dtype) -> state` (a dict of fixed-shape arrays),
- `add(counts, state, pdfs, f) -> state` (one iteration, jitted; batch axes leading),
- `finalize(counts, state) -> Estimate(value, layers)`.

The renderer calls them per pixel tile and pass; the batch functions at the end of this module
(`heuristic`, `direct`, `independent`, `trained`, `progressive`, `fan`) fold `add` over the
iterations of recorded samples (`run`). So the two cannot drift apart.

Zero-density handling: a sample whose own density is zero contributes nothing to heuristic
estimates; the optimal strategies need every technique's density at every sample (see
`weights.isolate_zero_samples` for samples where the densities a renderer can give are not the
ones it samples with).
"""

import abc
import dataclasses
import functools
import math
from collections.abc import Callable
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from . import weights as _weights
from .solve import SolveStatus, accumulate_system, fan_system, solve_alpha
from .weights import own_technique as _own
from .weights import sample_factors as sample_factors

WeightFn = Callable[[Array, Array], Array]  # (pdfs [..., N], counts [N]) -> weights [..., N]
Counts = tuple[int, ...]


def technique_index(counts) -> np.ndarray:
    """The sample layout of one iteration: technique 0 `counts[0]` times, then 1, ..."""
    counts = np.asarray(counts)
    if counts.ndim != 1 or np.any(counts < 1) or np.any(counts != np.round(counts)):
        raise ValueError(f"counts must be positive integers per technique, got {counts}")
    return np.repeat(np.arange(len(counts)), counts.astype(int))


class Estimate(NamedTuple):
    """`value[..., c]` estimates $F$; `layers` holds per-pixel extras: always `variance` (of
    `value`), `status` (a `SolveStatus` per system) for the strategies that solve for
    $\\alpha$, `alpha`, `weight` (mean own weight per technique) where they apply."""

    value: Array
    layers: dict


def _finite(name: str, value: float, *, low: float, low_inclusive: bool, high=math.inf):
    ok = math.isfinite(value) and (value >= low if low_inclusive else value > low)
    if not (ok and value <= high):
        bracket = "[" if low_inclusive else "("
        hi = "]" if math.isfinite(high) else ")"
        raise ValueError(f"{name} must be a finite number in {bracket}{low}, {high}{hi}, "
                         f"got {value}")


def _positive_int(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")


def _mean_and_variance(total, squares, n):
    """Mean of `n` iid estimates and the variance of that mean (NaN for n < 2)."""
    mean = total / jnp.maximum(n, 1)
    spread = jnp.maximum(squares / jnp.maximum(n, 1) - mean**2, 0.0)
    return mean, jnp.where(n > 1, spread / jnp.maximum(n - 1, 1), jnp.nan)


def _per_technique_mean(counts: Counts, x) -> Array:
    """`x[..., S]` averaged over each technique's samples: `[..., N]` (written out)."""
    technique = technique_index(counts)
    return jnp.stack([_weights.reduce_last(jnp.add, x[..., technique == i], keepdims=False)
                      / counts[i] for i in range(len(counts))], axis=-1)


def _weighted_sum(g, f):
    """`sum_s g[..., s] f[..., s, c]` (written out: see `weights.UNROLL_MAX`)."""
    return _weights.reduce_last(jnp.add, jnp.swapaxes(g[..., None] * f, -1, -2),
                                keepdims=False)


def _mis_estimate(counts: Counts, pdfs, f, weight_fn=_weights.balance):
    """One iteration's multi-sample MIS estimate `[..., C]` with `weight_fn`."""
    return _weighted_sum(sample_factors(pdfs, technique_index(counts), counts, weight_fn), f)


def _cv_estimate(counts: Counts, pdfs, f, alpha):
    r"""One iteration's optimal-weight estimate in control-variate form for a given
    $\alpha$ `[..., N, C]`: $\sum_k \alpha_k + \sum_{s} (f - \sum_k \alpha_k p_k) / \sum_k n_k
    p_k$, each sample counted only where its own density is positive."""
    contrib = _weights.optimal_contribution(
        pdfs[..., None, :, :], jnp.moveaxis(f, -1, -2), jnp.moveaxis(alpha, -1, -2)[..., None, :],
        jnp.asarray(counts, pdfs.dtype))  # [..., C, S, N]
    return _weights.reduce_last(jnp.add, _own(contrib, technique_index(counts)),
                                keepdims=False)


def _system(counts: Counts, pdfs, f, heuristic="balance", beta=2.0):
    return accumulate_system(pdfs, f, technique_index(counts), counts, heuristic=heuristic,
                             beta=beta)


def _second_moment(counts: Counts, pdfs, f):
    r"""One iteration's balance estimate of $\int f^2 / \sum_j n_j p_j$ `[..., C]`."""
    mixture = _weights.reduce_last(jnp.add, jnp.asarray(counts, pdfs.dtype) * pdfs,
                                   keepdims=False)
    g = sample_factors(pdfs, technique_index(counts), counts) * _weights._safe_divide(
        1.0, mixture)
    return _weighted_sum(g, f**2)


def _fresh_alpha(counts: Counts, state: dict, previous, shrink: float):
    r"""$\alpha$ for samples not yet drawn, from the system accumulated in `state`, or
    `previous` where the solve fails.

    Any $\alpha$ independent of the new samples keeps the estimator unbiased; its excess
    variance is $(\alpha - \alpha^*)^T A (\alpha - \alpha^*)$, which the noise of $\hat A$
    along its small eigenvalues blows up when few samples (or nearly dependent techniques)
    determine it. So solve with a Tikhonov weight `shrink` $\cdot N / m$ relative to the
    diagonal ($m$ samples accumulated), which shrinks ill-determined directions toward
    $\alpha = 0$ (the balance heuristic) and vanishes as $m$ grows.
    """
    samples = jnp.maximum(state["n"], 1) * sum(counts)
    sol = solve_alpha(state["A"], state["b"], ridge=shrink * len(counts) / samples)
    return jnp.where((sol.status == SolveStatus.FAILED)[..., None, None], previous, sol.alpha)


#: default Tikhonov weight of the alpha solved for fresh samples (see `_fresh_alpha`)
SHRINK = 4.0


def _add_estimate(state: dict, estimate) -> dict:
    return state | {"sum": state["sum"] + estimate, "sq": state["sq"] + estimate**2}


@dataclasses.dataclass(frozen=True)
class Strategy(abc.ABC):
    """A combination strategy: its parameters, and `init` / `add` / `finalize`."""

    name: ClassVar[str]

    def check(self, iterations: int) -> None:
        """Raise unless `iterations` suits the strategy (call before any work starts)."""
        if iterations < self.min_iterations:
            raise ValueError(f"{self.name}: needs at least {self.min_iterations} passes "
                             f"(spp), got {iterations}")

    @property
    def min_iterations(self) -> int:
        return 1

    @property
    def granule(self) -> int:
        """The number of iterations must be a multiple of this (Fan et al.'s batches)."""
        return 1

    def _base_state(self, counts, batch, channels, dtype) -> dict:
        z = functools.partial(jnp.zeros, dtype=dtype)
        return {"n": jnp.zeros((), jnp.int32), "sum": z(batch + (channels,)),
                "sq": z(batch + (channels,))}

    @abc.abstractmethod
    def init(self, counts: Counts, batch: tuple[int, ...], channels: int, dtype) -> dict:
        ...

    @functools.partial(jax.jit, static_argnums=(0, 1))
    def add(self, counts: Counts, state: dict, pdfs: Array, f: Array) -> dict:
        r"""Add one iteration: `pdfs[..., S, N]`, `f[..., S, C]` (cast to the state's dtype).

        A sample whose own density is zero is a failed one (its technique produced no
        point): it counts as a sample with $f = 0$ at which only its own technique has a
        density (any positive value), so that $\sum_i n_i A_{ik} = 1$ and $\sum\alpha = F$
        hold for techniques that can fail (see `weights.isolate_zero_samples`).
        """
        dtype = state["sum"].dtype
        pdfs, f = jnp.asarray(pdfs, dtype), jnp.asarray(f, dtype)
        failed = _own(pdfs, technique_index(counts)) == 0
        f = jnp.where(failed[..., None], 0.0, f)
        pdfs = _weights.isolate_zero_samples(pdfs, jnp.where(failed, 0.0, 1.0),
                                             technique_index(counts))
        return self._add(counts, state, pdfs, f)

    @functools.partial(jax.jit, static_argnums=(0, 1))
    def add_passes(self, counts: Counts, state: dict, pdfs: Array, f: Array, count) -> dict:
        """Add the first `count` iterations of the stacks `pdfs[T, ..., S, N]`,
        `f[T, ..., S, C]` (one compiled call for a kernel call's passes)."""
        def added(state, p, v):  # in the state's dtypes
            return jax.tree.map(lambda new, old: new.astype(old.dtype),
                                self.add(counts, state, p, v), state)

        if pdfs.shape[0] == 1:  # a select, not a loop (which copies the state in and out)
            return jax.tree.map(lambda new, old: jnp.where(count > 0, new, old),
                                added(state, pdfs[0], f[0]), state)

        def step(state, x):
            j, p, v = x
            return jax.lax.cond(j < count, lambda s: added(s, p, v), lambda s: s, state), None

        return jax.lax.scan(step, state, (jnp.arange(pdfs.shape[0]), pdfs, f))[0]

    @abc.abstractmethod
    def _add(self, counts: Counts, state: dict, pdfs: Array, f: Array) -> dict:
        ...

    @abc.abstractmethod
    def finalize(self, counts: Counts, state: dict) -> Estimate:
        ...


# ------------------------------------------------------------------------------ heuristics


@dataclasses.dataclass(frozen=True)
class Heuristic(Strategy):
    """Multi-sample MIS with fixed weights; layers: variance and mean own weight."""

    @abc.abstractmethod
    def weights(self, pdfs: Array, counts) -> Array:
        """All techniques' weights at points with densities `pdfs[..., N]`."""

    def init(self, counts, batch, channels, dtype):
        return self._base_state(counts, batch, channels, dtype) | {
            "weight": jnp.zeros(batch + (len(counts),), dtype)}

    def _add(self, counts, state, pdfs, f):
        own = _own(self.weights(pdfs, jnp.asarray(counts, pdfs.dtype)), technique_index(counts))
        state = _add_estimate(state, _mis_estimate(counts, pdfs, f, self.weights))
        return state | {"n": state["n"] + 1,
                        "weight": state["weight"] + _per_technique_mean(counts, own)}

    @functools.partial(jax.jit, static_argnums=(0, 1))
    def finalize(self, counts, state):
        mean, variance = _mean_and_variance(state["sum"], state["sq"], state["n"])
        return Estimate(mean, {"variance": variance,
                               "weight": state["weight"] / jnp.maximum(state["n"], 1)})


@dataclasses.dataclass(frozen=True)
class Balance(Heuristic):
    r"""Veach's balance heuristic $w_i = n_i p_i / \sum_k n_k p_k$."""

    name: ClassVar[str] = "balance"

    def weights(self, pdfs, counts):
        return _weights.balance(pdfs, counts)


@dataclasses.dataclass(frozen=True)
class Single(Balance):
    """One technique type alone (the renderer may still have several slots of it, one per
    light under light selection 'all'; they are combined by the balance heuristic)."""

    name: ClassVar[str] = "single"


@dataclasses.dataclass(frozen=True)
class Power(Heuristic):
    r"""The power heuristic with exponent `beta` ($\beta > 0$)."""

    name: ClassVar[str] = "power"
    beta: float = 2.0

    def __post_init__(self):
        _finite("beta", self.beta, low=0.0, low_inclusive=False)

    def weights(self, pdfs, counts):
        return _weights.power(pdfs, counts, self.beta)


@dataclasses.dataclass(frozen=True)
class Cutoff(Heuristic):
    r"""The cutoff heuristic with threshold `cutoff` $= c \in (0, 1]$."""

    name: ClassVar[str] = "cutoff"
    cutoff: float = 0.1

    def __post_init__(self):
        _finite("cutoff", self.cutoff, low=0.0, low_inclusive=False, high=1.0)

    def weights(self, pdfs, counts):
        return _weights.cutoff(pdfs, counts, self.cutoff)


@dataclasses.dataclass(frozen=True)
class Maximum(Heuristic):
    """The maximum heuristic."""

    name: ClassVar[str] = "maximum"

    def weights(self, pdfs, counts):
        return _weights.maximum(pdfs, counts)


@dataclasses.dataclass(frozen=True)
class BestTechnique(Heuristic):
    """All weight on technique `best`; the other techniques' samples are discarded."""

    name: ClassVar[str] = "best-technique"
    best: int = 0

    def weights(self, pdfs, counts):
        return _weights.best_technique(pdfs, self.best)


@dataclasses.dataclass(frozen=True)
class WeightFunction(Heuristic):
    """Any weighting function `weight_fn(pdfs, counts)` (hashable: a function or partial)."""

    name: ClassVar[str] = "weights"
    weight_fn: WeightFn = _weights.balance

    def weights(self, pdfs, counts):
        return self.weight_fn(pdfs, counts)


# ------------------------------------------------------------------------ optimal weights


def _solving_state(counts, batch, channels, dtype) -> dict:
    n = len(counts)
    return {"A": jnp.zeros(batch + (n, n), dtype), "b": jnp.zeros(batch + (n, channels), dtype)}


@dataclasses.dataclass(frozen=True)
class Optimal(Strategy):
    r"""The paper's direct estimator: $\hat A\hat\alpha = \hat b$ from every sample, the pixel
    value $\sum_k \hat\alpha_k$ (consistent, slightly biased).

    $\hat A, \hat b$ are estimated with balance weights, or with power weights (`ab='power'`,
    exponent `beta`). Where the solve fails (`SolveStatus.FAILED`: no sample with a positive
    density, or non-finite input) the pixel falls back to the balance heuristic on the same
    samples, and its status layer says so. The variance layer estimates
    $\mathrm{Var}^\circ / T = (\int f^2/\sum_j n_j p_j - \alpha^T b) / T$ after $T$ iterations.
    """

    name: ClassVar[str] = "optimal"
    ab: str = "balance"
    beta: float = 2.0

    def __post_init__(self):
        if self.ab not in ("balance", "power"):
            raise ValueError(f"ab must be 'balance' or 'power', got {self.ab!r}")
        _finite("beta", self.beta, low=0.0, low_inclusive=False)

    def init(self, counts, batch, channels, dtype):
        return (self._base_state(counts, batch, channels, dtype)
                | _solving_state(counts, batch, channels, dtype)
                | {"f2": jnp.zeros(batch + (channels,), dtype)})

    def _add(self, counts, state, pdfs, f):
        A, b = _system(counts, pdfs, f, self.ab, self.beta)
        state = _add_estimate(state, _mis_estimate(counts, pdfs, f))  # the fallback
        return state | {"n": state["n"] + 1, "A": state["A"] + A, "b": state["b"] + b,
                        "f2": state["f2"] + _second_moment(counts, pdfs, f)}

    @functools.partial(jax.jit, static_argnums=(0, 1))
    def finalize(self, counts, state):
        n = jnp.maximum(state["n"], 1)
        sol = solve_alpha(state["A"], state["b"])
        failed = (sol.status == SolveStatus.FAILED)[..., None]
        fallback, fallback_var = _mean_and_variance(state["sum"], state["sq"], state["n"])
        second = state["f2"] / n - jnp.sum(sol.alpha * state["b"], axis=-2) / n
        variance = jnp.where(failed, fallback_var, jnp.maximum(second, 0.0) / n)
        value = jnp.where(failed, fallback, jnp.sum(sol.alpha, axis=-2))
        return Estimate(value, {"variance": variance, "alpha": sol.alpha, "status": sol.status})


@dataclasses.dataclass(frozen=True)
class OptimalIndependent(Strategy):
    r"""Direct estimator with $\hat A$ from the even iterations and $\hat b$ from the odd ones.

    Variance layer (first-order delta method at the exact system, where $A^{-1}\mathbf 1 = n$
    because $\sum_i n_i A_{ik} = 1$): $\sum\hat\alpha = \mathbf 1^T \hat A^{-1}\hat b$ varies
    as $n^T\delta b - n^T \delta A\,\alpha$, so
    $\mathrm{Var} \approx \mathrm{Var}_t(n^T b_t)/T_b + \alpha^T \mathrm{Cov}_t(n^T A_t)\,\alpha
    / T_A$, with $n^T b_t$ (the balance estimate of iteration $t$) and $n^T A_t$ accumulated
    per iteration.
    """

    name: ClassVar[str] = "optimal-indep"

    @property
    def min_iterations(self) -> int:
        return 2

    def init(self, counts, batch, channels, dtype):
        n = len(counts)
        return (self._base_state(counts, batch, channels, dtype)
                | _solving_state(counts, batch, channels, dtype)
                | {"u": jnp.zeros(batch + (n,), dtype), "uu": jnp.zeros(batch + (n, n), dtype)})

    def _add(self, counts, state, pdfs, f):
        A, b = _system(counts, pdfs, f)
        even = (state["n"] % 2 == 0).astype(pdfs.dtype)
        odd = 1 - even
        u = jnp.einsum("i,...ik->...k", jnp.asarray(counts, pdfs.dtype), A)
        estimate = _mis_estimate(counts, pdfs, f)  # = n^T b_t
        return state | {
            "n": state["n"] + 1, "A": state["A"] + even * A, "b": state["b"] + odd * b,
            "u": state["u"] + even * u,
            "uu": state["uu"] + even * u[..., :, None] * u[..., None, :],
            "sum": state["sum"] + odd * estimate, "sq": state["sq"] + odd * estimate**2}

    @functools.partial(jax.jit, static_argnums=(0, 1))
    def finalize(self, counts, state):
        n_a = (state["n"] + 1) // 2
        n_b = state["n"] // 2
        sol = solve_alpha(state["A"] / jnp.maximum(n_a, 1), state["b"] / jnp.maximum(n_b, 1))
        failed = (sol.status == SolveStatus.FAILED)[..., None]
        fallback, var_b = _mean_and_variance(state["sum"], state["sq"], n_b)
        u_mean = state["u"] / jnp.maximum(n_a, 1)
        cov = (state["uu"] / jnp.maximum(n_a, 1) - u_mean[..., :, None] * u_mean[..., None, :])
        cov = jnp.where(n_a > 1, cov / jnp.maximum(n_a - 1, 1), jnp.nan)
        var_a = jnp.einsum("...ic,...ij,...jc->...c", sol.alpha, cov, sol.alpha)
        value = jnp.where(failed, fallback, jnp.sum(sol.alpha, axis=-2))
        variance = jnp.where(failed, var_b, var_b + var_a)
        return Estimate(value, {"variance": variance, "alpha": sol.alpha, "status": sol.status})


@dataclasses.dataclass(frozen=True)
class OptimalProgressive(Strategy):
    r"""Progressive optimal weights: iteration $t$ uses $\hat\alpha$ solved from the
    iterations before the last multiple of `update` ($U$) at or below $t$; the first $U$ use
    $\alpha = 0$ (balance). Unbiased. Solves run only on update iterations."""

    name: ClassVar[str] = "optimal-progressive"
    update: int = 1
    shrink: float = SHRINK

    def __post_init__(self):
        _positive_int("update", self.update)
        _finite("shrink", self.shrink, low=0.0, low_inclusive=True)

    def init(self, counts, batch, channels, dtype):
        return (self._base_state(counts, batch, channels, dtype)
                | _solving_state(counts, batch, channels, dtype)
                | {"alpha": jnp.zeros(batch + (len(counts), channels), dtype)})

    def _add(self, counts, state, pdfs, f):
        state = _add_estimate(state, _cv_estimate(counts, pdfs, f, state["alpha"]))
        A, b = _system(counts, pdfs, f)
        state = state | {"n": state["n"] + 1, "A": state["A"] + A, "b": state["b"] + b}
        alpha = jax.lax.cond(state["n"] % self.update == 0,
                             lambda s: _fresh_alpha(counts, s, s["alpha"], self.shrink),
                             lambda s: s["alpha"], state)
        return state | {"alpha": alpha}

    @functools.partial(jax.jit, static_argnums=(0, 1))
    def finalize(self, counts, state):
        mean, variance = _mean_and_variance(state["sum"], state["sq"], state["n"])
        return Estimate(mean, {"variance": variance, "alpha": state["alpha"]})


@dataclasses.dataclass(frozen=True)
class OptimalTrained(Strategy):
    r"""Training pass + full optimal weights: the first `train` iterations only estimate
    $\hat A, \hat b$; $\hat\alpha$ is solved once after them ($\alpha = 0$, balance, where that
    fails) and the unbiased control-variate estimator runs on the remaining iterations."""

    name: ClassVar[str] = "optimal-trained"
    train: int = 4
    shrink: float = SHRINK

    def __post_init__(self):
        _positive_int("train", self.train)
        _finite("shrink", self.shrink, low=0.0, low_inclusive=True)

    @property
    def min_iterations(self) -> int:
        return self.train + 1

    def init(self, counts, batch, channels, dtype):
        return (self._base_state(counts, batch, channels, dtype)
                | _solving_state(counts, batch, channels, dtype)
                | {"alpha": jnp.zeros(batch + (len(counts), channels), dtype)})

    def _add(self, counts, state, pdfs, f):
        def training(state):
            A, b = _system(counts, pdfs, f)
            state = state | {"A": state["A"] + A, "b": state["b"] + b}
            alpha = jax.lax.cond(state["n"] + 1 == self.train,
                                 lambda s: _fresh_alpha(counts, s | {"n": s["n"] + 1},
                                                        s["alpha"], self.shrink),
                                 lambda s: s["alpha"], state)
            return state | {"alpha": alpha}

        def estimating(state):
            return _add_estimate(state, _cv_estimate(counts, pdfs, f, state["alpha"]))

        state = jax.lax.cond(state["n"] < self.train, training, estimating, state)
        return state | {"n": state["n"] + 1}

    @functools.partial(jax.jit, static_argnums=(0, 1))
    def finalize(self, counts, state):
        used = jnp.maximum(state["n"] - self.train, 0)
        mean, variance = _mean_and_variance(state["sum"], state["sq"], used)
        return Estimate(mean, {"variance": variance, "alpha": state["alpha"]})


@dataclasses.dataclass(frozen=True)
class Fan(Strategy):
    r"""Fan et al.'s ridge-regularized regression (supplement Alg. 3) per batch of `batch`
    iterations, ridge weight `ridge` ($\lambda \ge 0$); the value is the mean over batches.

    Biased by design: the coefficients are fitted on the samples they correct (Owen & Zhou's
    regression per batch for $\lambda \to 0$, bias $O(1/M)$ with $M$ samples per batch) and the
    ridge shrinks them. Each batch is solved once, when its last iteration arrives.
    """

    name: ClassVar[str] = "fan"
    batch: int = 4
    ridge: float = 1.0

    def __post_init__(self):
        _positive_int("batch", self.batch)
        _finite("ridge", self.ridge, low=0.0, low_inclusive=True)

    @property
    def granule(self) -> int:
        return self.batch

    def check(self, iterations):
        super().check(iterations)
        if iterations % self.batch:
            raise ValueError(f"fan: spp ({iterations}) must be a multiple of the batch size "
                             f"({self.batch})")

    def init(self, counts, batch, channels, dtype):
        n = len(counts)
        return self._base_state(counts, batch, channels, dtype) | {
            "gram": jnp.zeros(batch + (n, n), dtype),
            "rhs": jnp.zeros(batch + (n, channels), dtype)}

    def _add(self, counts, state, pdfs, f):
        batch_counts = tuple(c * self.batch for c in counts)
        gram, rhs = fan_system(pdfs, f, batch_counts)
        state = state | {"n": state["n"] + 1, "gram": state["gram"] + gram,
                         "rhs": state["rhs"] + rhs}

        def close(state):
            eye = jnp.eye(len(counts), dtype=pdfs.dtype)
            h = solve_alpha(state["gram"] + self.ridge * eye, state["rhs"]).alpha
            state = _add_estimate(state, jnp.sum(h, axis=-2))
            return state | {"gram": jnp.zeros_like(state["gram"]),
                            "rhs": jnp.zeros_like(state["rhs"])}

        return jax.lax.cond(state["n"] % self.batch == 0, close, lambda s: s, state)

    @functools.partial(jax.jit, static_argnums=(0, 1))
    def finalize(self, counts, state):
        mean, variance = _mean_and_variance(state["sum"], state["sq"], state["n"] // self.batch)
        return Estimate(mean, {"variance": variance})


#: every strategy by its name (the renderer's `--strategy`)
STRATEGIES: dict[str, type[Strategy]] = {
    cls.name: cls for cls in (Balance, Power, Cutoff, Maximum, Single, Optimal,
                              OptimalProgressive, OptimalTrained, OptimalIndependent, Fan)}


def strategy_options(name: str) -> tuple[str, ...]:
    """The parameters strategy `name` takes (its dataclass fields)."""
    return tuple(field.name for field in dataclasses.fields(STRATEGIES[name]))


def make_strategy(name: str, **options) -> Strategy:
    """Strategy `name` with `options`; raises naming an option the strategy doesn't take."""
    if name not in STRATEGIES:
        raise ValueError(f"strategy {name!r}: expected one of {', '.join(STRATEGIES)}")
    unknown = sorted(set(options) - set(strategy_options(name)))
    if unknown:
        takes = ", ".join(strategy_options(name)) or "no options"
        raise ValueError(f"strategy {name!r} does not take {', '.join(unknown)} "
                         f"(it takes {takes})")
    return STRATEGIES[name](**options)


# ------------------------------------------------------------------------- batch folds


def run(
    strategy: Strategy,
    pdfs: Float[ArrayLike, "... iterations samples techniques"],
    f: Float[ArrayLike, "... iterations samples"],
    counts,
) -> Estimate:
    """Fold `strategy.add` over the iterations of recorded samples, then `finalize`.

    `f` may carry a trailing channel axis (`[..., T, S, C]`); without one, the estimate's
    value and layers have none either.
    """
    pdfs = jnp.asarray(pdfs)
    f = jnp.asarray(f, pdfs.dtype)
    counts = tuple(int(c) for c in np.asarray(counts))
    technique_index(counts)
    channel = f.ndim == pdfs.ndim
    if not channel:
        f = f[..., None]
    strategy.check(pdfs.shape[-3])
    est = _fold(strategy, pdfs, f, counts)
    if channel:
        return est
    squeeze = {k: (v[..., 0] if k in ("variance", "alpha") else v) for k, v in est.layers.items()}
    return Estimate(est.value[..., 0], squeeze)


@functools.partial(jax.jit, static_argnums=(0, 3))
def _fold(strategy: Strategy, pdfs, f, counts: Counts) -> Estimate:
    state = strategy.init(counts, pdfs.shape[:-3], f.shape[-1], pdfs.dtype)
    state, _ = jax.lax.scan(lambda s, x: (strategy.add(counts, s, *x), None), state,
                            (jnp.moveaxis(pdfs, -3, 0), jnp.moveaxis(f, -3, 0)))
    return strategy.finalize(counts, state)


def heuristic(
    pdfs: Float[ArrayLike, "... iterations samples techniques"],
    f: Float[ArrayLike, "... iterations samples"],
    technique: Int[ArrayLike, " samples"],
    counts: Float[ArrayLike, " techniques"],
    weight_fn: WeightFn = _weights.balance,
) -> Float[Array, "..."]:
    r"""The multi-sample MIS estimator $\sum_i \frac{1}{n_i}\sum_j w_i f / p_i$ for any weights
    `weight_fn(pdfs, counts)` (e.g. `functools.partial(jaxmis.weights.power, beta=3.0)`),
    averaged over iterations. A sample whose own density is zero contributes nothing."""
    return run(WeightFunction(weight_fn), pdfs, f, _layout(technique, counts)).value


def _layout(technique, counts) -> Counts:
    counts = tuple(int(c) for c in np.asarray(counts))
    if not np.array_equal(np.asarray(technique), technique_index(counts)):
        raise ValueError(f"technique {technique} is not the layout of counts {counts} "
                         "(technique_index(counts))")
    return counts


def optimal_cv(
    pdfs: Float[ArrayLike, "... iterations samples techniques"],
    f: Float[ArrayLike, "... iterations samples"],
    technique: Int[ArrayLike, " samples"],
    counts: Float[ArrayLike, " techniques"],
    alpha: Float[ArrayLike, "... techniques"],
) -> Float[Array, "..."]:
    r"""The optimal-weight estimator for a given $\alpha$, in control-variate form
    $\sum_k \alpha_k + \sum_{i,j} (f - \sum_k \alpha_k p_k) / \sum_k n_k p_k$, averaged over
    iterations. Unbiased for any $\alpha$ independent of the samples; minimal variance at
    $A\alpha = b$."""
    pdfs = jnp.asarray(pdfs)
    counts = _layout(technique, counts)
    alpha = jnp.asarray(alpha, pdfs.dtype)[..., None, :, None]  # [..., 1, N, 1]
    per_iteration = _cv_estimate(counts, pdfs, jnp.asarray(f, pdfs.dtype)[..., None], alpha)
    return jnp.mean(per_iteration[..., 0], axis=-1)


def direct(
    pdfs: Float[ArrayLike, "... iterations samples techniques"],
    f: Float[ArrayLike, "... iterations samples"],
    technique: Int[ArrayLike, " samples"],
    counts: Float[ArrayLike, " techniques"],
    *,
    heuristic: str = "balance",
    beta: float = 2.0,
) -> tuple[Float[Array, "..."], Array]:
    r"""The paper's default estimator (`Optimal`): $\sum_k \hat\alpha_k$ from all iterations,
    with the per-system `SolveStatus`. `heuristic='power'` estimates $\hat A, \hat b$ with
    power weights."""
    est = run(Optimal(heuristic, beta), pdfs, f, _layout(technique, counts))
    return est.value, est.layers["status"]


def independent(
    pdfs: Float[ArrayLike, "... iterations samples techniques"],
    f: Float[ArrayLike, "... iterations samples"],
    technique: Int[ArrayLike, " samples"],
    counts: Float[ArrayLike, " techniques"],
) -> Float[Array, "..."]:
    r"""Direct estimator with $\hat A$ from the even iterations, $\hat b$ from the odd ones
    (`OptimalIndependent`)."""
    return run(OptimalIndependent(), pdfs, f, _layout(technique, counts)).value


def trained(
    pdfs: Float[ArrayLike, "... iterations samples techniques"],
    f: Float[ArrayLike, "... iterations samples"],
    technique: Int[ArrayLike, " samples"],
    counts: Float[ArrayLike, " techniques"],
    *,
    train: int = 1,
) -> Float[Array, "..."]:
    r"""Training pass + full weights (`OptimalTrained`): $\hat\alpha$ from the first `train`
    iterations, the control-variate estimate from the others (pilot samples not reused)."""
    return run(OptimalTrained(train), pdfs, f, _layout(technique, counts)).value


def progressive(
    pdfs: Float[ArrayLike, "... iterations samples techniques"],
    f: Float[ArrayLike, "... iterations samples"],
    technique: Int[ArrayLike, " samples"],
    counts: Float[ArrayLike, " techniques"],
    *,
    update: int = 1,
) -> Float[Array, "..."]:
    r"""The progressive estimator (`OptimalProgressive`) with update step `update` ($U$)."""
    return run(OptimalProgressive(update), pdfs, f, _layout(technique, counts)).value


def fan(
    pdfs: Float[ArrayLike, "... iterations samples techniques"],
    f: Float[ArrayLike, "... iterations samples"],
    technique: Int[ArrayLike, " samples"],
    counts: Float[ArrayLike, " techniques"],
    *,
    batch: int = 1,
    ridge: float = 1.0,
) -> Float[Array, "..."]:
    r"""Fan et al.'s ridge regression (`Fan`) on batches of `batch` iterations."""
    return run(Fan(batch, ridge), pdfs, f, _layout(technique, counts)).value

r"""MIS combination strategies as per-pixel accumulators over render passes.

Each pass hands every strategy the same per-pixel samples, `pdfs[k, s, i]` and `f[k, s, c]`
(one sample of each technique per pass, RGB). A strategy keeps a state of fixed-shape arrays
for a tile of pixels, updates it pass by pass (jitted), and turns it into the pixel estimate at
the end. The optimal strategies share $\hat A$ between the RGB channels ($\hat b$ has one column
per channel, so $\alpha$ does too).
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from .. import estimators, solve, weights

HEURISTICS = ("balance", "power", "cutoff", "maximum", "single")
OPTIMAL = ("optimal", "optimal-progressive", "optimal-trained", "optimal-indep")
STRATEGIES = HEURISTICS + OPTIMAL + ("fan",)


@dataclasses.dataclass(frozen=True)
class Strategy:
    r"""A combination strategy and its parameters (hashable: the jitted update is cached).

    - `beta`: power-heuristic exponent; `cutoff`: cutoff threshold $c$.
    - `ab_heuristic`: weights used to estimate $\hat A, \hat b$ ('balance' or 'power').
    - `update`: progressive update step $U$ (passes between solves).
    - `train_passes`: training passes of 'optimal-trained' (not part of the image).
    - `fan_batch`: passes per Fan et al. batch; `ridge`: their $\lambda$.
    """

    name: str
    num_techniques: int
    beta: float = 2.0
    cutoff: float = 0.1
    ab_heuristic: str = "balance"
    update: int = 1
    train_passes: int = 4
    fan_batch: int = 4
    ridge: float = 1.0

    def __post_init__(self):
        if self.name not in STRATEGIES:
            raise ValueError(f"strategy {self.name!r}: expected one of {', '.join(STRATEGIES)}")
        if self.ab_heuristic not in ("balance", "power"):
            raise ValueError(
                f"ab_heuristic must be 'balance' or 'power', got {self.ab_heuristic!r}")
        for field in ("update", "train_passes", "fan_batch"):
            if getattr(self, field) < 1:
                raise ValueError(f"{field} must be >= 1, got {getattr(self, field)}")
        if not 0 < self.cutoff <= 1:
            raise ValueError(f"cutoff must lie in (0, 1], got {self.cutoff}")

    def check_passes(self, passes: int) -> None:
        """Raise unless `passes` suits the strategy (before any work starts)."""
        if passes < 1:
            raise ValueError(f"spp must be positive, got {passes}")
        if self.name == "fan" and passes % self.fan_batch:
            raise ValueError(f"fan: spp ({passes}) must be a multiple of the batch size "
                             f"({self.fan_batch})")
        if self.name == "optimal-trained" and passes <= self.train_passes:
            raise ValueError(f"optimal-trained: spp ({passes}) must exceed the training "
                             f"passes ({self.train_passes})")
        if self.name == "optimal-indep" and passes < 2:
            raise ValueError("optimal-indep needs spp >= 2 (A and b from disjoint passes)")

    # -- helpers ------------------------------------------------------------------------

    @property
    def technique(self):
        return jnp.arange(self.num_techniques)

    @property
    def counts(self):
        return np.ones(self.num_techniques)

    def _weight_fn(self):
        if self.name == "power":
            return functools.partial(weights.power, beta=self.beta)
        if self.name == "cutoff":
            return functools.partial(weights.cutoff, c=self.cutoff)
        if self.name == "maximum":
            return weights.maximum
        return weights.balance

    def _system(self, pdfs, f):
        return solve.accumulate_system(pdfs, f, self.technique, self.counts,
                                       heuristic=self.ab_heuristic, beta=self.beta)

    def _heuristic_estimate(self, pdfs, f, weight_fn=weights.balance):
        g = estimators.sample_factors(pdfs, self.technique, self.counts, weight_fn)
        return jnp.einsum("ks,ksc->kc", g, f)

    def _optimal_estimate(self, pdfs, f, alpha):
        """Optimal-weight (control-variate) estimate per channel; `alpha` `[K, N, C]`."""
        contrib = weights.optimal_contribution(
            pdfs[:, None], jnp.moveaxis(f, -1, 1), jnp.moveaxis(alpha, -1, 1)[:, :, None],
            self.counts)  # [K, C, S, N]
        own = contrib[..., self.technique, self.technique]
        return jnp.sum(own, axis=-1)

    # -- the accumulator ----------------------------------------------------------------

    def init(self, pixels: int, dtype) -> dict:
        n, z = self.num_techniques, functools.partial(jnp.zeros, dtype=dtype)
        state = {"sum": z((pixels, 3)), "sq": z((pixels, 3))}
        if self.name in HEURISTICS:
            state["weight"] = z((pixels, n))
        if self.name in OPTIMAL:
            state |= {"A": z((pixels, n, n)), "b": z((pixels, n, 3)), "f2": z((pixels, 3)),
                      "alpha": z((pixels, n, 3))}
        if self.name == "optimal-indep":
            state["b_passes"] = z(())
        if self.name == "fan":
            state |= {"buf_pdfs": z((pixels, self.fan_batch, n, n)),
                      "buf_f": z((pixels, self.fan_batch, n, 3))}
        return state

    @functools.partial(jax.jit, static_argnums=0)
    def add_pass(self, state: dict, pdfs, f, step) -> dict:
        """Add pass number `step` (0-based) with samples `pdfs` `[K, S, N]`, `f` `[K, S, 3]`."""
        s = dict(state)
        if self.name in HEURISTICS:
            fn = self._weight_fn()
            estimate = self._heuristic_estimate(pdfs, f, fn)
            own = fn(pdfs, self.counts)[:, self.technique, self.technique]
            s["weight"] = s["weight"] + own
            return _add_estimate(s, estimate)
        if self.name == "fan":
            slot = step % self.fan_batch
            s["buf_pdfs"] = s["buf_pdfs"].at[:, slot].set(pdfs)
            s["buf_f"] = s["buf_f"].at[:, slot].set(f)
            batch_pdfs = s["buf_pdfs"].reshape(pdfs.shape[0], 1, -1, self.num_techniques)
            batch_f = s["buf_f"].reshape(pdfs.shape[0], 1, -1, 3)
            counts = self.counts * self.fan_batch
            estimate = jnp.stack([solve.fan_ridge(batch_pdfs, batch_f[..., c], counts,
                                                  ridge=self.ridge) for c in range(3)], -1)
            done = slot == self.fan_batch - 1
            return jax.tree.map(lambda new, old: jnp.where(done, new, old),
                                _add_estimate(dict(s), estimate), s)
        A, b = self._system(pdfs, f)
        mixture = jnp.sum(pdfs, axis=-1)
        f2 = jnp.einsum("ks,ksc->kc", estimators.sample_factors(
            pdfs, self.technique, self.counts) * weights._safe_divide(1.0, mixture), f**2)
        if self.name == "optimal":
            s["sum"] = s["sum"] + self._heuristic_estimate(pdfs, f)  # fallback: balance
            return s | {"A": s["A"] + A, "b": s["b"] + b, "f2": s["f2"] + f2}
        if self.name == "optimal-indep":
            even = (step % 2 == 0).astype(A.dtype)
            s["sum"] = s["sum"] + self._heuristic_estimate(pdfs, f)
            return s | {"A": s["A"] + even * A, "b": s["b"] + (1 - even) * b,
                        "b_passes": s["b_passes"] + 1 - even, "f2": s["f2"] + f2}
        if self.name == "optimal-progressive":
            estimate = self._optimal_estimate(pdfs, f, s["alpha"])
            s |= {"A": s["A"] + A, "b": s["b"] + b, "f2": s["f2"] + f2}
            fresh = _solved_alpha(s["A"], s["b"], s["alpha"])
            s["alpha"] = jnp.where((step + 1) % self.update == 0, fresh, s["alpha"])
            return _add_estimate(s, estimate)
        # optimal-trained: passes < train_passes only train; alpha is frozen after them
        training = step < self.train_passes
        alpha = jnp.where(step == self.train_passes,
                          _solved_alpha(s["A"], s["b"], s["alpha"]), s["alpha"])
        keep = training.astype(A.dtype)
        s |= {"A": s["A"] + keep * A, "b": s["b"] + keep * b, "f2": s["f2"] + keep * f2,
              "alpha": alpha}
        estimate = self._optimal_estimate(pdfs, f, alpha)
        updated = _add_estimate(dict(s), estimate)
        return jax.tree.map(lambda new, old: jnp.where(training, old, new), updated, s)

    def finalize(self, state: dict, passes: int) -> tuple[jnp.ndarray, dict]:
        """Pixel estimates `[K, 3]` and per-pixel layers (variance of the estimate, alpha…)."""
        if self.name in ("optimal", "optimal-indep"):
            b = state["b"]
            if self.name == "optimal-indep":
                b = b * (np.ceil(passes / 2) / state["b_passes"])
            sol = solve.solve_alpha(state["A"], b)
            failed = (sol.status == solve.SolveStatus.FAILED)[:, None]
            image = jnp.where(failed, state["sum"] / passes, jnp.sum(sol.alpha, axis=1))
            second = state["f2"] / passes - jnp.sum(sol.alpha * b, axis=1) / passes
            variance = jnp.where(failed, jnp.nan, jnp.maximum(second, 0.0) / passes)
            return image, {"variance": variance, "alpha": sol.alpha, "status": sol.status}
        used = {"fan": passes // self.fan_batch,
                "optimal-trained": passes - self.train_passes}.get(self.name, passes)
        mean = state["sum"] / used
        variance = (jnp.maximum(state["sq"] / used - mean**2, 0.0) / max(used - 1, 1)
                    if used > 1 else jnp.full_like(mean, jnp.nan))
        layers = {"variance": variance}
        if self.name in HEURISTICS:
            layers["weight"] = state["weight"] / passes
        if self.name in ("optimal-progressive", "optimal-trained"):
            layers["alpha"] = state["alpha"]
        return mean, layers


def _add_estimate(s: dict, estimate) -> dict:
    s["sum"] = s["sum"] + estimate
    s["sq"] = s["sq"] + estimate**2
    return s


def _solved_alpha(A, b, previous):
    sol = solve.solve_alpha(A, b)
    failed = (sol.status == solve.SolveStatus.FAILED)[:, None, None]
    return jnp.where(failed, previous, sol.alpha)

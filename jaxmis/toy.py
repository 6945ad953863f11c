r"""1D integration problems in the spirit of the paper's Fig. 2: exact and empirical variances.

A problem is data (JSON, see `parse_problem`): an interval $[a, b]$, an integrand
$f(x) = \sum_g w_g\,\mathcal N(x; \mu_g, \sigma_g) + c$ (normal pdfs, not truncated), and $N$
techniques whose densities are normals truncated to $[a, b]$, uniforms or mixtures of these,
with $n_i$ samples each. `Problem` holds the parameters as JAX arrays, so everything below is
differentiable with respect to them.

Exact quantities (the $\alpha$ system and every variance) come from a fixed composite
Gauss–Legendre rule whose breakpoints follow the Gaussians and the uniforms' ends
(`quadrature_rule`). `empirical_study` runs every estimator of `jaxmis.estimators` on many
independent repetitions.
"""

import functools
import json
import math
import os
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import ndtr, ndtri
from jaxtyping import Array, ArrayLike, Float, Int, PRNGKeyArray
from tqdm.auto import tqdm

from . import estimators as _est
from . import interrupt
from . import solve as _solve
from . import weights as _weights

HEURISTICS = ("balance", "power", "cutoff", "maximum", "best_technique")
EXACT = (*HEURISTICS, "optimal")
PRACTICAL = ("direct", "power_ab", "independent", "trained", "progressive", "fan", "owen_zhou")
METHODS = (*EXACT, *PRACTICAL)
MIN_MASS = 1e-10  # smallest admissible probability of a truncated normal's domain
# Scales that keep every quantity finite in float64 (the domain resolvable at its offset, no
# density above ~1e109, F and the variances far from overflow).
WIDTH_RANGE = (1e-100, 1e100)  # domain width b - a
MIN_RELATIVE_WIDTH = 1e-9  # std or uniform width, relative to the domain width
MAX_SCALE = 1e100  # bound on (sum_g |w_g| / std_g + |c|) * (b - a), i.e. on |F|
MAX_COUNT = 10**6  # samples per technique and iteration
MAX_DEPTH = 16  # nesting of mixtures
# Compile time and memory grow fast with the techniques (the heuristics and the alpha system
# are N x N per sample): 3 compiled in 22 s, 10 in 71 s (2 shared cores), 100 for minutes
# growing to 9 GB (issue 24). The renderer's cap on technique slots (MAX_ALL_SLOTS) is 16 too.
MAX_TECHNIQUES = 16
MEMORY_FRACTION = 0.5  # of physical memory that the empirical study's arrays may take
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


class ProblemError(ValueError):
    """An invalid problem description; the message starts with the offending field."""


class Problem(eqx.Module):
    r"""A 1D multi-sample MIS problem (build it with `parse_problem` or `load_problem`).

    Technique $i$'s density is $\sum_k g_{ik}\,\mathcal N_{[a,b]}(\mu_{ik}, \sigma_{ik}) +
    \sum_k u_{ik}\,\mathcal U(l_{ik}, h_{ik})$; unused components have weight 0.
    """

    domain: Float[Array, "2"]
    f_mean: Float[Array, " terms"]
    f_std: Float[Array, " terms"]
    f_weight: Float[Array, " terms"]
    f_constant: Float[Array, ""]
    g_mean: Float[Array, "techniques gaussians"]
    g_std: Float[Array, "techniques gaussians"]
    g_weight: Float[Array, "techniques gaussians"]
    u_low: Float[Array, "techniques uniforms"]
    u_high: Float[Array, "techniques uniforms"]
    u_weight: Float[Array, "techniques uniforms"]
    counts: tuple[int, ...] = eqx.field(static=True)
    names: tuple[str, ...] = eqx.field(static=True)

    def __check_init__(self):
        n = len(self.counts)
        if len(self.names) != n or self.g_mean.shape[0] != n or self.u_low.shape[0] != n:
            raise ValueError("names, counts and component arrays disagree on the technique count")

    @property
    def technique(self) -> np.ndarray:
        """The sample layout of one iteration (`jaxmis.estimators.technique_index`)."""
        return _est.technique_index(self.counts)

    def f(self, x: Float[ArrayLike, "..."]) -> Float[Array, "..."]:
        """The integrand."""
        x = jnp.asarray(x)[..., None]
        z = (x - self.f_mean) / self.f_std
        pdf = jnp.exp(-0.5 * z**2 - _LOG_SQRT_2PI) / self.f_std
        return jnp.sum(self.f_weight * pdf, axis=-1) + self.f_constant

    def pdfs(self, x: Float[ArrayLike, "..."]) -> Float[Array, "... techniques"]:
        """Every technique's density at `x` (zero outside the domain)."""
        x = jnp.asarray(x)[..., None, None]
        a, b = self.domain[0], self.domain[1]
        z = (x - self.g_mean) / self.g_std
        log_pdf = -0.5 * z**2 - _LOG_SQRT_2PI - jnp.log(self.g_std * _truncated_mass(self))
        gauss = jnp.sum(self.g_weight * jnp.exp(log_pdf), axis=-1)
        inside = (x >= self.u_low) & (x <= self.u_high)
        uniform = jnp.sum(jnp.where(inside, self.u_weight / (self.u_high - self.u_low), 0.0), -1)
        in_domain = (x[..., 0] >= a) & (x[..., 0] <= b)
        return jnp.where(in_domain, gauss + uniform, 0.0)

    def transform(
        self, u: Float[ArrayLike, "... samples 2"], technique: Int[ArrayLike, " samples"]
    ) -> Float[Array, "... samples"]:
        """Inverse-CDF sampling: sample `s` from technique `technique[s]`.

        `u[..., 0]` picks the mixture component (piecewise constant), `u[..., 1]` is mapped
        through its inverse CDF, which is differentiable in the parameters.
        """
        u = jnp.asarray(u)
        technique = jnp.asarray(technique)
        a, b = self.domain[0], self.domain[1]
        weights = jnp.concatenate([self.g_weight, self.u_weight], axis=-1)[technique]
        n_gauss = self.g_weight.shape[-1]
        k_max = weights.shape[-1] - 1
        last = k_max - jnp.argmax((weights > 0)[..., ::-1], axis=-1)  # last used component
        cdf = jnp.cumsum(weights, axis=-1)[..., :-1]
        k = jnp.minimum(jnp.sum(cdf <= u[..., 0:1], axis=-1), last)

        def pick(values, index):  # values[technique[s], index[..., s]]
            rows = jnp.broadcast_to(values[technique], index.shape + values.shape[-1:])
            index = jnp.clip(index, 0, values.shape[-1] - 1)[..., None]
            return jnp.take_along_axis(rows, index, axis=-1)[..., 0]

        x = jnp.zeros_like(u[..., 1])
        if n_gauss:
            mean, std = pick(self.g_mean, k), pick(self.g_std, k)
            lo, hi, flip = _standard_bounds(a, b, mean, std)
            z = jnp.clip(ndtri(ndtr(lo) + u[..., 1] * (ndtr(hi) - ndtr(lo))), lo, hi)
            x = mean + std * jnp.where(flip, -z, z)
        if self.u_low.shape[-1]:
            low, high = pick(self.u_low, k - n_gauss), pick(self.u_high, k - n_gauss)
            x = jnp.where(k < n_gauss, x, low + u[..., 1] * (high - low))
        return x

    def sample(
        self, key: PRNGKeyArray, iterations: int, batch: tuple[int, ...] = ()
    ) -> Float[Array, "*batch iterations samples"]:
        """`iterations` sample sets laid out as `self.technique` (`counts[i]` from technique i)."""
        shape = (*batch, iterations, len(self.technique), 2)
        return self.transform(jax.random.uniform(key, shape, self.domain.dtype), self.technique)


def _standard_bounds(a, b, mean, std):
    """Standardized truncation bounds, reflected into the lower tail where `ndtr` is accurate."""
    alpha, beta = (a - mean) / std, (b - mean) / std
    flip = alpha + beta > 0
    return jnp.where(flip, -beta, alpha), jnp.where(flip, -alpha, beta), flip


def _truncated_mass(problem: Problem) -> Float[Array, "techniques gaussians"]:
    lo, hi, _ = _standard_bounds(
        problem.domain[0], problem.domain[1], problem.g_mean, problem.g_std
    )
    return ndtr(hi) - ndtr(lo)


@eqx.filter_jit
def integral(problem: Problem) -> Float[Array, ""]:
    r"""$F = \int_a^b f$ in closed form."""
    a, b = problem.domain[0], problem.domain[1]
    lo, hi, _ = _standard_bounds(a, b, problem.f_mean, problem.f_std)
    return jnp.sum(problem.f_weight * (ndtr(hi) - ndtr(lo))) + problem.f_constant * (b - a)


# --------------------------------------------------------------------------- parsing


def _number(value, where, *, positive=False):
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ProblemError(f"{where}: expected a number, got {value!r}")
    try:
        value = float(value)
    except OverflowError:  # an integer beyond float64
        value = math.inf
    if not math.isfinite(value):
        raise ProblemError(f"{where}: must be finite, got {value!r}")
    if positive and value <= 0:
        raise ProblemError(f"{where}: must be positive, got {value!r}")
    return value


def _resolved(width, where, domain_width):
    """Refuse a scale (std, uniform width) too small for the domain's quadrature."""
    if width < MIN_RELATIVE_WIDTH * domain_width:
        raise ProblemError(f"{where}: must be at least {MIN_RELATIVE_WIDTH:g} times the domain "
                           f"width {domain_width:g}, got {width:g}")


def _fields(obj, where, required, optional=()):
    """Check `obj` is an object with the `required` keys and no keys beyond `optional`."""
    if not isinstance(obj, Mapping):
        raise ProblemError(f"{where or 'problem'}: expected an object, got {obj!r}")
    prefix = f"{where}." if where else ""
    for name in required:
        if name not in obj:
            raise ProblemError(f"{prefix}{name}: missing")
    for name in obj:
        if name not in required and name not in optional:
            raise ProblemError(f"{prefix}{name}: unknown field")
    return obj


def _list(value, where):
    if not isinstance(value, list) or not value:
        raise ProblemError(f"{where}: expected a non-empty list, got {value!r}")
    return value


def _kind(obj, where, kinds):
    if not isinstance(obj, Mapping):
        raise ProblemError(f"{where}: expected an object, got {obj!r}")
    if "kind" not in obj:
        raise ProblemError(f"{where}.kind: missing")
    if obj["kind"] not in kinds:
        expected = ", ".join(kinds)
        raise ProblemError(f"{where}.kind: unknown kind {obj['kind']!r} (expected {expected})")
    return obj["kind"]


def _density(obj, where, domain, depth=0) -> list[tuple[str, float, float, float]]:
    """Flatten a density into weighted components `(kind, p1, p2, weight)`."""
    a, b = domain
    if depth > MAX_DEPTH:
        raise ProblemError(f"{where}: mixtures nested deeper than {MAX_DEPTH} levels")
    kind = _kind(obj, where, ("gaussian", "uniform", "mixture"))
    if kind == "gaussian":
        _fields(obj, where, ("kind", "mean", "std"))
        mean = _number(obj["mean"], f"{where}.mean")
        std = _number(obj["std"], f"{where}.std", positive=True)
        _resolved(std, f"{where}.std", b - a)
        lo, hi = (a - mean) / std, (b - mean) / std
        if lo + hi > 0:  # reflect into the lower tail, as `_standard_bounds`
            lo, hi = -hi, -lo
        mass = 0.5 * (math.erfc(-hi / math.sqrt(2.0)) - math.erfc(-lo / math.sqrt(2.0)))
        if mass < MIN_MASS:
            raise ProblemError(f"{where}: only {mass:.3g} of its mass lies in the domain")
        return [("gaussian", mean, std, 1.0)]
    if kind == "uniform":
        _fields(obj, where, ("kind",), ("low", "high"))
        low = _number(obj.get("low", a), f"{where}.low")
        high = _number(obj.get("high", b), f"{where}.high")
        if not a <= low < high <= b:
            raise ProblemError(f"{where}: need a <= low < high <= b, got [{low}, {high}]")
        _resolved(high - low, f"{where}: high - low", b - a)
        return [("uniform", low, high, 1.0)]
    _fields(obj, where, ("kind", "components", "weights"))
    components = _list(obj["components"], f"{where}.components")
    weights = _list(obj["weights"], f"{where}.weights")
    if len(weights) != len(components):
        raise ProblemError(
            f"{where}.weights: {len(weights)} weights for {len(components)} components"
        )
    weights = [_number(w, f"{where}.weights[{k}]") for k, w in enumerate(weights)]
    if any(w < 0 for w in weights) or abs(sum(weights) - 1.0) > 1e-9:
        total = sum(weights)
        raise ProblemError(f"{where}.weights: must be >= 0 and sum to 1, got {weights} ({total:g})")
    flat = []
    for k, (component, weight) in enumerate(zip(components, weights)):
        for kind, p1, p2, w in _density(component, f"{where}.components[{k}]", domain,
                                        depth + 1):
            flat.append((kind, p1, p2, w * weight))
    return flat


def parse_problem(data: Mapping[str, Any]) -> Problem:
    """Validate a problem description and build the `Problem` (float64 if x64 is enabled).

    ```json
    {"domain": [0, 10],
     "integrand": {"terms": [{"kind": "gaussian", "mean": 3, "std": 0.8, "weight": 1},
                             {"kind": "constant", "value": 0.05}]},
     "techniques": [{"name": "p1", "density": {"kind": "gaussian", "mean": 2, "std": 1}},
                    {"name": "p2", "density": {"kind": "uniform"}},
                    {"name": "p3", "density": {"kind": "mixture", "weights": [0.5, 0.5],
                      "components": [{"kind": "gaussian", "mean": 3, "std": 1},
                                     {"kind": "uniform", "low": 5, "high": 9}]}}],
     "counts": [1, 1, 1]}
    ```

    `uniform` defaults to the whole domain; mixtures may nest. Optional top-level `name` and
    `description` are ignored. Scales are bounded so that F, the densities and the quadrature
    cannot overflow float64: `WIDTH_RANGE`, `MIN_RELATIVE_WIDTH`, `MAX_SCALE`, `MAX_COUNT`; at
    most `MAX_TECHNIQUES` techniques.

    **Arguments:**
    - `data`: the decoded JSON object.

    **Returns:** the `Problem`. Raises `ProblemError` naming the first invalid field, e.g.
    `techniques[2].density.std: missing`.
    """
    _fields(data, "", ("domain", "integrand", "techniques", "counts"), ("name", "description"))
    domain = _list(data["domain"], "domain")
    if len(domain) != 2:
        raise ProblemError(f"domain: expected [a, b], got {domain!r}")
    a, b = (_number(v, f"domain[{k}]") for k, v in enumerate(domain))
    if not a < b:
        raise ProblemError(f"domain: need a < b, got [{a}, {b}]")
    if not WIDTH_RANGE[0] <= b - a <= WIDTH_RANGE[1]:
        raise ProblemError(f"domain: the width b - a must lie in [{WIDTH_RANGE[0]:g}, "
                           f"{WIDTH_RANGE[1]:g}], got {b - a:g}")
    if b - a < MIN_RELATIVE_WIDTH * max(abs(a), abs(b)):
        raise ProblemError(f"domain: too narrow for its offset (width {b - a:g} at "
                           f"{max(abs(a), abs(b)):g}); shift it towards 0")

    integrand = _fields(data["integrand"], "integrand", ("terms",))
    gaussians, constant = [], 0.0
    for k, term in enumerate(_list(integrand["terms"], "integrand.terms")):
        where = f"integrand.terms[{k}]"
        if _kind(term, where, ("gaussian", "constant")) == "gaussian":
            _fields(term, where, ("kind", "mean", "std", "weight"))
            gaussians.append(
                (
                    _number(term["mean"], f"{where}.mean"),
                    _number(term["std"], f"{where}.std", positive=True),
                    _number(term["weight"], f"{where}.weight"),
                )
            )
            _resolved(gaussians[-1][1], f"{where}.std", b - a)
        else:
            _fields(term, where, ("kind", "value"))
            constant += _number(term["value"], f"{where}.value")

    peak = sum(abs(w) / (std * math.sqrt(2 * math.pi)) for _, std, w in gaussians)
    if (peak + abs(constant)) * (b - a) > MAX_SCALE:
        raise ProblemError(f"integrand: too large (max |f| times the domain width exceeds "
                           f"{MAX_SCALE:g}); rescale it")
    techniques = _list(data["techniques"], "techniques")
    if not 1 <= len(techniques) <= MAX_TECHNIQUES:
        raise ProblemError(f"techniques: expected 1 to {MAX_TECHNIQUES} techniques, got "
                           f"{len(techniques)} (compile time and memory grow with their square)")
    names, densities = [], []
    for k, technique in enumerate(techniques):
        where = f"techniques[{k}]"
        _fields(technique, where, ("name", "density"))
        if not isinstance(technique["name"], str) or technique["name"] in names:
            name = technique["name"]
            raise ProblemError(f"{where}.name: expected a unique string, got {name!r}")
        names.append(technique["name"])
        densities.append(_density(technique["density"], f"{where}.density", (a, b)))

    counts = _list(data["counts"], "counts")
    if len(counts) != len(names):
        raise ProblemError(
            f"counts: expected {len(names)} entries (one per technique), got {len(counts)}"
        )
    for k, n in enumerate(counts):
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_COUNT:
            raise ProblemError(f"counts[{k}]: expected a positive integer up to {MAX_COUNT}, "
                               f"got {n!r}")

    def table(kind, pad):
        rows = [[c[1:] for c in d if c[0] == kind] for d in densities]
        width = max(len(r) for r in rows)
        return np.array([r + [pad] * (width - len(r)) for r in rows]).reshape(len(rows), width, 3)

    g = table("gaussian", ((a + b) / 2, b - a, 0.0))
    u = table("uniform", (a, b, 0.0))
    fg = np.array(gaussians).reshape(-1, 3)
    arr = functools.partial(jnp.asarray, dtype=float)
    return Problem(
        domain=arr([a, b]),
        f_mean=arr(fg[:, 0]),
        f_std=arr(fg[:, 1]),
        f_weight=arr(fg[:, 2]),
        f_constant=arr(constant),
        g_mean=arr(g[..., 0]),
        g_std=arr(g[..., 1]),
        g_weight=arr(g[..., 2]),
        u_low=arr(u[..., 0]),
        u_high=arr(u[..., 1]),
        u_weight=arr(u[..., 2]),
        counts=tuple(int(n) for n in counts),
        names=tuple(names),
    )


def load_problem(path: str | os.PathLike) -> Problem:
    """`parse_problem` of a JSON file."""
    with open(path) as file:
        return parse_problem(json.load(file))


# --------------------------------------------------------------------------- exact quantities

SPREADS = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 13.0, 16.0, 20.0)


class Rule(NamedTuple):
    """A quadrature rule on the domain: $\\int g \\approx \\sum_q$ `weights[q] g(nodes[q])`."""

    nodes: Float[Array, " nodes"]
    weights: Float[Array, " nodes"]


@eqx.filter_jit
def quadrature_rule(
    problem: Problem,
    *,
    order: int = 20,
    pieces: int = 16,
    spreads: tuple[float, ...] = SPREADS,
    cutoff: float | None = None,
) -> Rule:
    r"""Composite Gauss–Legendre rule of `order` nodes per interval.

    Breakpoints: `pieces` equal parts of the domain, every Gaussian's (integrand and
    techniques) $\mu \pm s\sigma$ for $s$ in `spreads`, and the uniforms' ends (where the
    densities jump), clipped to the domain. Their number is fixed by the problem's shape, so
    the rule is jittable and differentiable in the parameters.

    With `cutoff` = $c$, the rule is also refined where the weights of the cutoff (threshold
    $c$) and maximum heuristics jump: where $q_i - c\,q_{\max}$ or $q_i - q_k$ changes sign
    within an interval, the root is bisected and added as a breakpoint (without derivatives).
    """
    a, b = problem.domain[0], problem.domain[1]
    dtype = problem.domain.dtype
    s = jnp.asarray([-x for x in spreads if x] + list(spreads), dtype=dtype)
    means = jnp.concatenate([problem.f_mean, problem.g_mean.ravel()])
    stds = jnp.concatenate([problem.f_std, problem.g_std.ravel()])
    points = jnp.concatenate(
        [
            a + (b - a) * jnp.linspace(0.0, 1.0, pieces + 1, dtype=dtype),
            (means[:, None] + stds[:, None] * s).ravel(),
            problem.u_low.ravel(),
            problem.u_high.ravel(),
        ]
    )
    points = jnp.sort(jnp.clip(points, a, b))
    if cutoff is not None:
        switches = functools.partial(_switches, problem, cutoff)
        points = jnp.sort(jnp.concatenate([points, _switch_points(points, switches)]))
    t, w = np.polynomial.legendre.leggauss(order)
    lo, hi = points[:-1, None], points[1:, None]
    nodes = 0.5 * (lo + hi) + 0.5 * (hi - lo) * t
    return Rule(nodes.ravel(), (0.5 * (hi - lo) * w).ravel())


def _switches(problem, c, x):
    """Functions whose sign changes are the jumps of the cutoff and maximum weights."""
    q = jnp.asarray(problem.counts, dtype=problem.domain.dtype) * problem.pdfs(x)
    i, k = np.triu_indices(len(problem.counts), 1)
    return jnp.concatenate([q - c * jnp.max(q, axis=-1, keepdims=True), q[..., i] - q[..., k]], -1)


def _switch_points(points, switches, steps=60):
    """Per interval and switch: the bisected root where the ends differ in sign, else the
    interval's midpoint."""
    points = jax.lax.stop_gradient(points)
    at_points = switches(points)
    s_lo = at_points[:-1]
    cross = s_lo * at_points[1:] < 0
    lo = jnp.broadcast_to(points[:-1, None], cross.shape)
    hi = jnp.broadcast_to(points[1:, None], cross.shape)
    own = jnp.eye(cross.shape[-1], dtype=bool)

    def bisect(_, bounds):
        lo, hi = bounds
        mid = 0.5 * (lo + hi)
        s_mid = jnp.sum(jnp.where(own, switches(mid), 0.0), axis=-1)  # switch k at mid[:, k]
        left = s_mid * s_lo < 0
        return jnp.where(left, lo, mid), jnp.where(left, mid, hi)

    lo, hi = jax.lax.fori_loop(0, steps, bisect, (lo, hi))
    return jnp.where(cross, 0.5 * (lo + hi), 0.5 * (lo + hi)[:, :1]).ravel()


def _ratio(num, den):
    """`num / den`, 0 where `num == 0`, inf where only `den == 0` (double-where safe)."""
    ok = den > 0
    value = jnp.where(ok, num / jnp.where(ok, den, 1.0), jnp.inf)
    return jnp.where(num == 0, 0.0, value)


class _Values(NamedTuple):
    """Everything at the nodes of a rule."""

    weights: Array  # [Q]
    f: Array  # [Q]
    p: Array  # [Q, N]
    d: Array  # [Q], sum_i n_i p_i
    counts: Array  # [N]

    def integrate(self, values):
        """$\\sum_q w_q$ `values[q, ...]`; empty intervals add 0 even where values are inf.

        Only non-finite values are masked: the weights of empty intervals between tied
        breakpoints still carry derivatives."""
        w = self.weights.reshape(self.weights.shape + (1,) * (values.ndim - 1))
        return jnp.sum(w * jnp.where((w == 0) & ~jnp.isfinite(values), 0.0, values), axis=0)


def _values(problem, rule):
    rule = quadrature_rule(problem) if rule is None else rule
    counts = jnp.asarray(problem.counts, dtype=rule.nodes.dtype)
    p = problem.pdfs(rule.nodes)
    return _Values(rule.weights, problem.f(rule.nodes), p, p @ counts, counts)


def _system(v):
    g = v.weights * _weights._safe_divide(1.0, v.d)
    return jnp.einsum("q,qi,qk->ik", g, v.p, v.p), jnp.einsum("q,q,qi->i", g, v.f, v.p)


def _cv_variance(v, alpha):
    return v.integrate(_ratio((v.f - v.p @ alpha) ** 2, v.d))


def _mis_variance(v, w):
    wf = w * v.f[:, None]
    second, first = v.integrate(_ratio(wf**2, v.p)), v.integrate(wf)
    scale = jnp.abs(v.f) + jnp.sum(jnp.abs(wf), axis=-1)  # rounding of sum_i w_i f
    unbiased = jnp.all(jnp.abs(jnp.sum(wf, axis=-1) - v.f) <= 1e-9 * scale)
    return jnp.where(unbiased, jnp.sum((second - first**2) / v.counts), jnp.inf)


def _technique_variances(v):
    return (v.integrate(_ratio(v.f[:, None] ** 2, v.p)) - v.integrate(v.f) ** 2) / v.counts


@eqx.filter_jit
def exact_system(
    problem: Problem, rule: Rule | None = None
) -> tuple[Float[Array, "techniques techniques"], Float[Array, " techniques"]]:
    r"""$A_{ik} = \int p_i p_k / \sum_j n_j p_j$ and $b_i = \int f p_i / \sum_j n_j p_j$
    (`rule`: `quadrature_rule(problem)` if None, also below)."""
    return _system(_values(problem, rule))


@eqx.filter_jit
def cv_variance(
    problem: Problem, alpha: Float[ArrayLike, " techniques"], rule: Rule | None = None
) -> Float[Array, ""]:
    r"""Variance of `estimators.optimal_cv` (one iteration) for a fixed $\alpha$:
    $\int (f - \sum_k \alpha_k p_k)^2 / \sum_j n_j p_j$ (inf where no technique covers $f$).

    Minimal, and equal to the optimal-weights variance, at $A\alpha = b$.
    """
    v = _values(problem, rule)
    return _cv_variance(v, jnp.asarray(alpha, dtype=v.p.dtype))


WeightRule = Callable[[Array, Array], Array]  # (pdfs [..., N], f [...]) -> weights [..., N]


@eqx.filter_jit
def mis_variance(
    problem: Problem, weight_fn: WeightRule, rule: Rule | None = None
) -> Float[Array, ""]:
    r"""Variance of the multi-sample MIS estimator (one iteration) with any weights:
    $\sum_i \frac{1}{n_i}\left[\int w_i^2 f^2 / p_i - (\int w_i f)^2\right]$.

    inf if the estimator is biased, i.e. $\sum_i w_i \ne 1$ at a node where $f \ne 0$, or
    $w_i f \ne 0$ where $p_i = 0$. Discontinuous weights need a rule refined at their jumps
    (`quadrature_rule(..., cutoff=c)` for cutoff and maximum).

    **Arguments:**
    - `weight_fn(pdfs, f)`: the weights of all techniques, e.g.
      `lambda p, f: jaxmis.weights.balance(p, problem.counts)` (a static argument: a new
      function object recompiles).
    """
    v = _values(problem, rule)
    return _mis_variance(v, weight_fn(v.p, v.f))


@eqx.filter_jit
def technique_variances(problem: Problem, rule: Rule | None = None) -> Float[Array, " techniques"]:
    r"""Each technique alone with its $n_i$ samples: $\frac{1}{n_i}(\int f^2/p_i - F^2)$; inf
    where its support misses part of $f$."""
    return _technique_variances(_values(problem, rule))


class Exact(NamedTuple):
    """Exact (quadrature) results for one problem; variances are for one iteration."""

    integral: Float[Array, ""]  # closed form
    alpha: _solve.AlphaSolution  # of the exact system
    variance: dict[str, Float[Array, ""]]  # keys `EXACT`
    technique_variance: Float[Array, " techniques"]  # `technique_variances`


def heuristic_weights(*, beta: float = 2.0, c: float = 0.1) -> dict[str, _est.WeightFn]:
    """`weight_fn(pdfs, counts)` of Veach's heuristics: balance, power, cutoff, maximum."""
    return {
        "balance": _weights.balance,
        "power": functools.partial(_weights.power, beta=beta),
        "cutoff": functools.partial(_weights.cutoff, c=c),
        "maximum": _weights.maximum,
    }


@eqx.filter_jit
def exact_variances(
    problem: Problem, *, beta: float = 2.0, c: float = 0.1, order: int = 20
) -> Exact:
    r"""$F$, the exact $\alpha$ and the variance of every weighting in `EXACT`.

    One rule, `quadrature_rule(problem, order=order, cutoff=c)`, serves every quantity. The
    best technique is the one with the lowest `technique_variances`; its variance is that
    minimum. Jittable and differentiable (not with respect to `beta`, `c`).

    **Arguments:**
    - `problem`: the problem.
    - `beta`: power-heuristic exponent; `c`: cutoff threshold.
    - `order`: Gauss–Legendre nodes per interval.

    **Returns:** `Exact(integral, alpha, variance, technique_variance)`.
    """
    v = _values(problem, quadrature_rule(problem, order=order, cutoff=c))
    alpha = _solve.solve_alpha(*_system(v))
    alone = _technique_variances(v)
    variance = {
        name: _mis_variance(v, fn(v.p, v.counts))
        for name, fn in heuristic_weights(beta=beta, c=c).items()
    }
    variance["best_technique"] = jnp.min(alone)
    variance["optimal"] = _cv_variance(v, alpha.alpha)
    return Exact(integral(problem), alpha, variance, alone)


# --------------------------------------------------------------------------- empirical study


def estimates(
    problem: Problem,
    x: Float[Array, "*batch iterations samples"],
    *,
    alpha: Float[ArrayLike, " techniques"],
    best: int,
    beta: float = 2.0,
    c: float = 0.1,
    pilot: int = 1,
    update: int = 1,
    ridge: float = 1.0,
) -> dict[str, Float[Array, "*batch"]]:
    r"""Every estimator in `METHODS` on the same samples `x` (laid out as `problem.technique`).

    `optimal` is `optimal_cv` with the given (exact) `alpha`; `power_ab` is `direct` with
    power-heuristic $\hat A, \hat b$; `trained` solves $\hat\alpha$ from the first `pilot`
    iterations and estimates from the rest; `fan` uses one batch per iteration; `owen_zhou`
    regresses on all samples at once.
    """
    counts = problem.counts
    technique = problem.technique
    p, f = problem.pdfs(x), problem.f(x)
    out = {
        name: _est.heuristic(p, f, technique, counts, fn)
        for name, fn in heuristic_weights(beta=beta, c=c).items()
    }
    out["best_technique"] = _est.heuristic(
        p, f, technique, counts, lambda p, n: _weights.best_technique(p, best)
    )
    out["optimal"] = _est.optimal_cv(p, f, technique, counts, alpha)
    out["direct"] = _est.direct(p, f, technique, counts)[0]
    out["power_ab"] = _est.direct(p, f, technique, counts, heuristic="power", beta=beta)[0]
    out["independent"] = _est.independent(p, f, technique, counts)
    out["trained"] = _est.trained(p, f, technique, counts, train=pilot)
    out["progressive"] = _est.progressive(p, f, technique, counts, update=update)
    out["fan"] = _est.fan(p, f, technique, counts, ridge=ridge)
    flat = x.shape[:-2] + (x.shape[-2] * x.shape[-1],)
    out["owen_zhou"] = _solve.owen_zhou(p.reshape(*flat, -1), f.reshape(flat), counts)
    return out


def repetition_bytes(counts, iterations: int) -> int:
    """Estimated memory of one repetition in `empirical_study`: per sample, the N pdfs and
    the N x N products of the estimators in float64 (measured: 300 bytes a sample with
    N = 3, counts of 1000 each, 32 iterations; this gives 328)."""
    n = len(counts)
    return iterations * sum(counts) * 8 * (8 + 8 * n + n * n)


def memory_budget() -> int:
    """`MEMORY_FRACTION` of this machine's physical memory, in bytes."""
    return int(MEMORY_FRACTION * os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


def check_memory(problem: Problem, iterations: int) -> None:
    """Raise `ProblemError` (naming `counts`) unless one repetition of `iterations`
    iterations fits in `memory_budget()` (the study then runs as many at once as fit)."""
    need, budget = repetition_bytes(problem.counts, iterations), memory_budget()
    if need > budget:
        raise ProblemError(
            f"counts: {sum(problem.counts)} samples per iteration ({iterations} iterations, "
            f"{len(problem.counts)} techniques) would need about {need / 2**30:.1f} GiB per "
            f"repetition, more than {MEMORY_FRACTION:.0%} of this machine's memory "
            f"({budget / MEMORY_FRACTION / 2**30:.1f} GiB); use fewer samples or iterations")


@eqx.filter_jit
def _study_chunk(problem, keys, alpha, iterations, settings):
    x = jax.vmap(lambda key: problem.sample(key, iterations))(keys)
    return estimates(problem, x, alpha=alpha, **settings)


def _moments(values, iterations, truth):
    """Mean, variance (scaled to one iteration) and their standard errors."""
    values = np.asarray(values, dtype=np.float64)
    r = values.size
    centred = values - values.mean()
    var = centred.var(ddof=1)
    m4 = np.mean(centred**4)
    var_se = math.sqrt(max(m4 - var**2 * (r - 3) / (r - 1), 0.0) / r)
    return {
        "mean": float(values.mean()),
        "mean_stderr": float(math.sqrt(var / r)),
        "bias": float(values.mean() - truth),
        "variance": float(iterations * var),
        "variance_stderr": float(iterations * var_se),
        "mse": float(iterations * np.mean((values - truth) ** 2)),
    }


def empirical_study(
    problem: Problem,
    key: PRNGKeyArray,
    repetitions: int,
    *,
    iterations: int = 32,
    beta: float = 2.0,
    c: float = 0.1,
    pilot: int | None = None,
    update: int = 1,
    ridge: float = 1.0,
    exact: Exact | None = None,
    chunk: int = 2000,
    progress: bool = True,
) -> dict[str, dict[str, float]]:
    r"""Run every estimator in `METHODS` on `repetitions` independent sets of `iterations`
    iterations each and summarize their distributions.

    Repetition $r$ uses `jax.random.split(key, repetitions)[r]`, so results do not depend on
    `chunk` (the most repetitions per jitted call; fewer where they would not fit in
    `memory_budget()`, see `check_memory`). Variances are scaled by `iterations`
    (per iteration, i.e. per $\sum n_i$ samples) to compare with `exact_variances`.

    **Arguments:**
    - `pilot`: training iterations of `trained` (default `iterations // 4`).
    - `exact`: `exact_variances(problem, beta=beta, c=c)` if None; gives $F$, $\alpha$ for
      `optimal` and the best technique.
    - `progress`: show a tqdm bar. Other arguments: see `estimates`.

    **Returns:** `{method: {"mean", "mean_stderr", "bias", "variance", "variance_stderr", "mse"}}`.
    """
    if iterations < 2:
        raise ValueError("the study needs iterations >= 2 (independent A/b, trained)")
    check_memory(problem, iterations)
    exact = exact_variances(problem, beta=beta, c=c) if exact is None else exact
    pilot = max(iterations // 4, 1) if pilot is None else pilot
    settings = dict(best=int(jnp.argmin(exact.technique_variance)), beta=beta, c=c)
    settings.update(pilot=pilot, update=update, ridge=ridge)

    alpha = exact.alpha.alpha
    chunk = max(min(chunk, repetitions,
                    memory_budget() // repetition_bytes(problem.counts, iterations)), 1)
    keys = jax.random.split(key, repetitions)
    keys = jnp.concatenate([keys, keys[: -repetitions % chunk]])  # pad to whole chunks
    parts = []
    with tqdm(total=repetitions, desc="repetitions", disable=not progress, leave=False) as bar:
        for start in range(0, repetitions, chunk):
            interrupt.check()  # SIGINT, SIGTERM (jaxmis.interrupt): stop between chunks
            part = _study_chunk(problem, keys[start : start + chunk], alpha, iterations, settings)
            parts.append(jax.tree.map(np.asarray, part))
            bar.update(min(chunk, repetitions - start))
    truth = float(exact.integral)
    return {
        name: _moments(np.concatenate([p[name] for p in parts])[:repetitions], iterations, truth)
        for name in METHODS
    }


def report(
    data: Mapping[str, Any],
    *,
    seed: int = 0,
    repetitions: int = 10000,
    iterations: int = 32,
    beta: float = 2.0,
    c: float = 0.1,
    update: int = 1,
    ridge: float = 1.0,
    progress: bool = True,
) -> dict[str, Any]:
    """The `jaxmis toy` result for a problem description (needs x64 enabled).

    **Arguments:**
    - `data`: the problem's JSON object (`parse_problem`).
    - `seed`: seed of `jax.random.key` for `empirical_study`. Others: see `empirical_study`.

    **Returns:** a JSON-ready dict: `problem` (= `data`), `integral`, `alpha`, `alpha_status`,
    `best_technique` (its name), `variance` (exact, keys `EXACT`), `technique_variance`,
    `quadrature_change` (largest relative change of a variance when the Gauss–Legendre order
    doubles) and `empirical` (keys `METHODS`).
    """
    problem = parse_problem(data)
    exact = exact_variances(problem, beta=beta, c=c)
    finer = exact_variances(problem, beta=beta, c=c, order=40)
    changes = [
        abs(float(finer.variance[k]) / float(v) - 1.0)
        for k, v in exact.variance.items()
        if np.isfinite(float(v)) and float(v) > 0
    ]
    empirical = empirical_study(
        problem,
        jax.random.key(seed),
        repetitions,
        iterations=iterations,
        beta=beta,
        c=c,
        update=update,
        ridge=ridge,
        exact=exact,
        progress=progress,
    )
    return {
        "problem": dict(data),
        "integral": float(exact.integral),
        "alpha": np.asarray(exact.alpha.alpha).tolist(),
        "alpha_status": _solve.SolveStatus(int(exact.alpha.status)).name,
        "best_technique": problem.names[int(jnp.argmin(exact.technique_variance))],
        "variance": {k: float(v) for k, v in exact.variance.items()},
        "technique_variance": dict(zip(problem.names, map(float, exact.technique_variance))),
        "quadrature_change": max(changes, default=0.0),
        "empirical": empirical,
    }

"""Fits by variance minimization (`jaxmis.fit`): closed-form agreement, bounds, gradients,
bad input. Float64 (conftest); tolerances are stated at each check."""

import copy
import json
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from jaxmis import estimators, fit, solve, toy, weights

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"

ALPHA_RTOL = 1e-6  # fitted alpha vs A alpha = b, relative to max |alpha|
VARIANCE_RTOL = 1e-9  # fitted variance vs the closed-form optimum


def _json(name):
    return json.loads((EXPERIMENTS / f"{name}.json").read_text())


def _gauss(mean, std):
    return {"kind": "gaussian", "mean": mean, "std": std}


MIXED = {  # unequal counts
    "domain": [0, 10],
    "integrand": {"terms": [{"kind": "gaussian", "mean": 4.0, "std": 1.0, "weight": 2.0},
                            {"kind": "constant", "value": 0.05}]},
    "techniques": [{"name": "g", "density": _gauss(3.5, 1.5)},
                   {"name": "wide", "density": _gauss(5.0, 4.0)},
                   {"name": "h", "density": _gauss(8.0, 1.0)}],
    "counts": [2, 1, 3],
}
ZERO_VARIANCE = {  # f = 3 p1 (the truncation mass differs from 1 by ~1e-23)
    "domain": [0, 10],
    "integrand": {"terms": [{"kind": "gaussian", "mean": 5.0, "std": 0.5, "weight": 3.0}]},
    "techniques": [{"name": "p1", "density": _gauss(5.0, 0.5)},
                   {"name": "p2", "density": _gauss(3.0, 3.0)},
                   {"name": "p3", "density": _gauss(7.0, 3.0)}],
    "counts": [1, 1, 1],
}
SINGULAR = {  # two identical techniques: A is singular
    "domain": [0, 10],
    "integrand": _json("toy_far")["integrand"],
    "techniques": [{"name": "p1", "density": _gauss(3.0, 1.5)},
                   {"name": "p2", "density": _gauss(3.0, 1.5)},
                   {"name": "p3", "density": _gauss(7.0, 1.0)}],
    "counts": [1, 1, 1],
}

PROBLEMS = {"toy_close": _json("toy_close"), "toy_far": _json("toy_far"), "mixed": MIXED}


def _rule(problem):
    """A rule with the same number of nodes for every problem here (64 pieces of 20
    Gauss-Legendre nodes on [0, 10]), so that every fit compiles once."""
    return toy.quadrature_rule(problem, pieces=64, spreads=())


def _nodes(problem):
    return fit.quadrature_nodes(problem, _rule(problem))


@eqx.filter_jit
def _oracles(problem):
    rule = _rule(problem)
    alpha = solve.solve_alpha(*toy.exact_system(problem, rule))
    return (rule, fit.quadrature_nodes(problem, rule), alpha,
            toy.cv_variance(problem, alpha.alpha, rule))


class Exact:
    """Oracles from `jaxmis.toy` on the same rule: alpha and the optimal variance."""

    def __init__(self, data):
        self.problem = toy.parse_problem(data)
        self.rule, self.nodes, self.alpha, optimal = _oracles(self.problem)
        self.optimal = float(optimal)

    def variance(self, weight_fn):
        return float(toy.mis_variance(self.problem, lambda p, f: weight_fn(p), self.rule))


@pytest.fixture(scope="module")
def exact():
    return {name: Exact(data) for name, data in PROBLEMS.items()}


# --------------------------------------------------------------------------- alpha


@pytest.mark.parametrize("name", sorted(PROBLEMS))
@pytest.mark.parametrize("method", fit.ALPHA_METHODS)
def test_alpha_fit_matches_closed_form(exact, name, method):
    ex = exact[name]
    result = fit.fit_alpha(ex.nodes, method=method)
    assert int(result.status) == fit.FitStatus.OK, result.message
    alpha = np.asarray(ex.alpha.alpha)
    err = np.max(np.abs(np.asarray(result.value) - alpha)) / np.max(np.abs(alpha))
    assert err <= ALPHA_RTOL, f"{method}: fitted {result.value} vs closed form {alpha}"
    assert float(result.objective) == pytest.approx(ex.optimal, rel=VARIANCE_RTOL)
    # the objective is the toy's exact variance of the control-variate estimator
    assert float(fit.cv_objective(result.value, ex.nodes)) == pytest.approx(
        float(toy.cv_variance(ex.problem, result.value, ex.rule)), rel=1e-12)
    assert 0 < int(result.steps) < 256


def _pixels(key, problem, pixels=4, iterations=8):
    """Per-'pixel' samples with an RGB integrand."""
    x = problem.sample(key, iterations, batch=(pixels,))
    p, f = problem.pdfs(x), problem.f(x)
    return p, jnp.stack([f, 2.0 * f + 0.1, jnp.sqrt(f)], axis=-1)


def test_sample_fit_is_the_direct_estimators_alpha(key):
    """On samples the objective is the empirical second moment; its minimiser solves
    A_hat alpha = b_hat (the direct estimator's alpha), batched over 'pixels' with RGB."""
    problem = toy.parse_problem(PROBLEMS["toy_far"])
    p, rgb = _pixels(key, problem)
    nodes = fit.sample_nodes(p, rgb, problem.counts)
    assert nodes.batch_shape == (4,) and nodes.channels
    result = fit.fit_alpha(nodes)
    assert result.value.shape == (4, 3, 3) and result.status.shape == (4,)
    assert np.all(np.asarray(result.status) == fit.FitStatus.OK), result.message
    A, b = solve.accumulate_system(p, rgb, problem.technique, problem.counts)
    closed = solve.solve_alpha(A.sum(-3), b.sum(-3)).alpha
    scale = np.max(np.abs(np.asarray(closed)), axis=(-2, -1), keepdims=True)
    np.testing.assert_array_less(np.abs(np.asarray(result.value - closed)) / scale, ALPHA_RTOL)
    direct, _ = jax.jit(estimators.direct, static_argnums=(2, 3))(
        p, rgb[..., 0], tuple(problem.technique), problem.counts)
    np.testing.assert_allclose(result.value[..., 0].sum(-1), direct, rtol=1e-6)


# --------------------------------------------------------------------------- heuristics


@pytest.mark.parametrize("name", sorted(PROBLEMS))
def test_heuristic_fits_never_beat_optimal(exact, name):
    ex = exact[name]
    optimum = ex.optimal * (1 - 1e-9)
    counts = ex.problem.counts

    power = fit.fit_power(ex.nodes)
    assert int(power.status) == fit.FitStatus.OK, power.message
    beta = float(power.value)
    toy_power = ex.variance(lambda p: weights.power(p, counts, beta))
    assert toy_power == pytest.approx(float(power.objective), rel=1e-9)
    assert toy_power >= optimum
    for beta_ref in (1.0, 2.0):  # balance and the default power heuristic
        reference = ex.variance(lambda p, b=beta_ref: weights.power(p, counts, b))
        assert float(power.objective) <= reference * (1 + 1e-9)

    cutoff = fit.fit_cutoff(ex.nodes)
    assert int(cutoff.status) == fit.FitStatus.OK, cutoff.message
    c = float(cutoff.value)
    assert 1e-4 <= c <= 1
    assert float(cutoff.objective) >= optimum
    assert float(cutoff.objective) <= ex.variance(lambda p: weights.cutoff(p, counts, 0.1))

    learned = fit.fit_learned(ex.nodes)
    assert int(learned.status) == fit.FitStatus.OK, learned.message
    w = fit.learned_weights(ex.nodes.pdfs, counts, learned.value)
    assert np.all(np.asarray(w) >= 0)
    np.testing.assert_allclose(np.sum(w, -1), 1.0, atol=1e-12)
    toy_learned = ex.variance(lambda p: fit.learned_weights(p, counts, learned.value))
    assert toy_learned == pytest.approx(float(learned.objective), rel=1e-9)
    assert optimum <= toy_learned <= float(power.objective) * (1 + 1e-6)


def test_learned_family_contains_power():
    pdfs = jax.random.uniform(jax.random.key(1), (50, 3))
    pdfs = pdfs.at[::7, 1].set(0.0)
    counts = (1, 2, 1)
    for beta in (1.0, 2.5):
        params = fit.LearnedParams(jnp.zeros(3), beta * jnp.eye(3))
        np.testing.assert_allclose(jax.jit(fit.learned_weights, static_argnums=1)(
            pdfs, counts, params), weights.power(pdfs, counts, beta), atol=1e-12)


# --------------------------------------------------------------------------- allocation


@pytest.mark.parametrize("weighting", fit.WEIGHTINGS)
def test_allocation(exact, weighting):
    ex = exact["toy_far"]
    nodes = ex.nodes
    cost = jnp.asarray([1.0, 2.0, 4.0])
    # the objective is the exact variance x cost, e.g. at counts (1, 2, 3)
    data = copy.deepcopy(PROBLEMS["toy_far"])
    data["counts"] = [1, 2, 3]
    other = toy.parse_problem(data)
    if weighting == "balance":
        variance = toy.mis_variance(other, lambda p, f: weights.balance(p, other.counts), ex.rule)
    else:
        alpha = solve.solve_alpha(*toy.exact_system(other, ex.rule)).alpha
        variance = toy.cv_variance(other, alpha, ex.rule)
    value = fit.allocation_objective(nodes, jnp.asarray([1.0, 2.0, 3.0]), cost, weighting)
    assert float(value) == pytest.approx(float(variance) * (1 + 4 + 12), rel=1e-9)

    result = fit.fit_allocation(nodes, cost, weighting=weighting)
    assert int(result.status) == fit.FitStatus.OK, result.message
    assert float(jnp.sum(result.value)) == pytest.approx(3.0)
    equal = float(fit.allocation_objective(nodes, jnp.ones(3), cost, weighting))
    assert float(result.objective) < equal
    # a local minimum: no move on the simplex improves it
    moved = []
    for i in range(3):
        for step in (-0.05, 0.05):
            n = np.array(result.value)
            n[i] = max(n[i] + step, 0.0)
            moved.append(n * 3 / n.sum())
    values = jax.jit(jax.vmap(lambda n: fit.allocation_objective(nodes, n, cost, weighting)))(
        jnp.asarray(moved))
    assert np.all(np.asarray(values) >= float(result.objective) * (1 - 1e-9))


# --------------------------------------------------------------------------- gradients


def test_objective_gradients(exact):
    nodes, alpha = exact["toy_close"].nodes, exact["toy_close"].alpha.alpha
    counts = nodes.counts
    cost = jnp.asarray([1.0, 2.0, 4.0])
    check_grads(jax.jit(lambda a: fit.cv_objective(a, nodes)), (alpha + 0.1,), order=1,
                modes=("rev",))
    check_grads(jax.jit(lambda b: fit.weights_variance(weights.power(nodes.pdfs, counts, b),
                                                       nodes)), (1.7,), order=1, modes=("rev",))
    params = fit.LearnedParams(jnp.asarray([0.1, -0.2, 0.3]),
                               jnp.eye(3) + 0.1 * jnp.ones((3, 3)))
    check_grads(jax.jit(lambda p: fit.weights_variance(
        fit.learned_weights(nodes.pdfs, counts, p), nodes)), (params,), order=1, modes=("rev",))
    for weighting in fit.WEIGHTINGS:
        check_grads(jax.jit(lambda n, w=weighting: fit.allocation_objective(nodes, n, cost, w)),
                    (jnp.asarray([0.8, 1.1, 1.3]),), order=1, modes=("rev",))


def test_alpha_fit_implicit_gradient(exact):
    """d (c . alpha_fit) / d (a technique's mean) through optimistix's implicit adjoint,
    against central finite differences and the closed form's derivative."""
    ex = exact["toy_far"]
    weights_c = jnp.asarray([1.0, -0.5, 2.0])

    def nodes_at(theta):
        problem = eqx.tree_at(lambda p: p.g_mean, ex.problem,
                              ex.problem.g_mean + jnp.asarray([[0.0], [theta], [0.0]]))
        return fit.quadrature_nodes(problem, _rule(problem))

    @jax.jit
    def fitted(theta):
        result = fit.fit_alpha(nodes_at(theta))
        return jnp.sum(result.value * weights_c), result.objective

    def closed(theta):
        return jnp.sum(fit.closed_form_alpha(nodes_at(theta)).alpha * weights_c)

    theta, h = 0.3, 1e-4
    grad, grad_obj = jax.jit(jax.jacrev(fitted))(theta)
    plus, minus = fitted(theta + h), fitted(theta - h)
    fd, fd_obj = ((a - b) / (2 * h) for a, b in zip(plus, minus))
    assert float(grad) == pytest.approx(float(fd), rel=1e-5, abs=1e-8)
    assert float(grad) == pytest.approx(float(jax.jit(jax.grad(closed))(theta)), rel=1e-6)
    assert float(grad_obj) == pytest.approx(float(fd_obj), rel=1e-5, abs=1e-9)


# --------------------------------------------------------------------------- bad input


def _all_finite(result):
    return all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(result))


def test_zero_variance_problem():
    nodes = _nodes(toy.parse_problem(ZERO_VARIANCE))
    result = fit.fit_alpha(nodes)
    assert _all_finite(result)
    assert int(result.status) == fit.FitStatus.ZERO_VARIANCE, result.message
    assert "zero variance" in result.message
    np.testing.assert_allclose(result.value, [3.0, 0.0, 0.0], atol=1e-6)
    for other in (fit.fit_power(nodes), fit.fit_learned(nodes),
                  fit.fit_allocation(nodes, jnp.ones(3), weighting="optimal")):
        assert _all_finite(other), other
        assert int(other.status) in (fit.FitStatus.OK, fit.FitStatus.ZERO_VARIANCE), other.message
    # f = 0: nothing to fit
    data = copy.deepcopy(ZERO_VARIANCE)
    data["integrand"] = {"terms": [{"kind": "constant", "value": 0.0}]}
    zero = _nodes(toy.parse_problem(data))
    for result in (fit.fit_alpha(zero), fit.fit_power(zero), fit.fit_cutoff(zero),
                   fit.fit_learned(zero), fit.fit_allocation(zero, jnp.ones(3))):
        assert _all_finite(result)
        assert int(result.status) == fit.FitStatus.ZERO_VARIANCE, result.message


def test_singular_system():
    ex = Exact(SINGULAR)
    assert int(ex.alpha.status) == solve.SolveStatus.RANK_DEFICIENT
    for method in ("bfgs", "levenberg_marquardt"):
        result = fit.fit_alpha(ex.nodes, method=method)
        assert _all_finite(result)
        assert int(result.status) == fit.FitStatus.NOT_UNIQUE, result.message
        assert "not unique" in result.message
        # any minimiser: the same sum(alpha) and variance as the closed form's
        assert float(jnp.sum(result.value)) == pytest.approx(float(jnp.sum(ex.alpha.alpha)),
                                                             rel=1e-6)
        assert float(result.objective) == pytest.approx(ex.optimal, rel=1e-8)
    for other in (fit.fit_power(ex.nodes), fit.fit_learned(ex.nodes),
                  fit.fit_allocation(ex.nodes, jnp.ones(3), weighting="optimal")):
        assert _all_finite(other) and int(other.status) == fit.FitStatus.OK, other.message


def test_bad_pixels_in_a_batch(key):
    """A batch with an empty pixel (no density anywhere, f = 0) and one with a NaN sample."""
    problem = toy.parse_problem(PROBLEMS["toy_far"])
    p, f = _pixels(key, problem)
    p = p.at[0].set(0.0)
    f = f.at[0].set(0.0).at[2, 1, 0, 1].set(jnp.nan)
    nodes = fit.sample_nodes(p, f, problem.counts)
    # (cutoff and the learned family on bad input: see test_zero_variance_problem)
    for result in (fit.fit_alpha(nodes), fit.fit_power(nodes)):
        assert _all_finite(result), result
        status = np.asarray(result.status)
        expected = [fit.FitStatus.ZERO_VARIANCE, fit.FitStatus.OK,
                    fit.FitStatus.NONFINITE_INPUT, fit.FitStatus.OK]
        assert list(status) == expected, fit.describe(status)
    assert list(fit.describe(np.asarray([0, 4]))) == ["OK", "NONFINITE_INPUT"]


def test_max_steps_is_reported(exact):
    result = fit.fit_alpha(exact["toy_far"].nodes, max_steps=2)
    assert int(result.status) == fit.FitStatus.MAX_STEPS, result.message
    assert _all_finite(result) and int(result.steps) == 2

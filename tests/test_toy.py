"""1D problems: parsing, sampling, quadrature, exact variances, estimators, gradients, edge cases."""

import copy
import json
import math
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.stats
from jax.test_util import check_grads

from jaxmis import estimators, solve, toy, weights
from jaxmis.cli import main

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"
K = 4.0  # statistical bound: |empirical - exact| <= K standard errors


def load(name):
    return json.loads((EXPERIMENTS / f"toy_{name}.json").read_text())


def gaussian(mean, std, weight=None):
    term = {"kind": "gaussian", "mean": mean, "std": std}
    return term if weight is None else {**term, "weight": weight}


def problem_data(techniques, counts, terms=None, domain=(0.0, 10.0)):
    terms = terms or load("far")["integrand"]["terms"]
    return {
        "domain": list(domain),
        "integrand": {"terms": terms},
        "techniques": [{"name": f"t{i}", "density": d} for i, d in enumerate(techniques)],
        "counts": counts,
    }


def relative(a, b):
    return abs(float(a) / float(b) - 1.0)


# --------------------------------------------------------------------------- parsing


def _set(path, value):
    def edit(data):
        *parents, last = path
        target = data
        for key in parents:
            target = target[key]
        if value is KeyError:
            del target[last]
        else:
            target[last] = value

    return edit


@pytest.mark.parametrize(
    "edit, message",
    [
        (_set(("techniques", 2, "density", "std"), KeyError), "techniques[2].density.std: missing"),
        (_set(("techniques", 0, "density", "kind"), "gauss"), "techniques[0].density.kind: unknown kind"),
        (_set(("techniques", 1, "density", "std"), 0.0), "techniques[1].density.std: must be positive"),
        (_set(("techniques", 1, "density", "stdd"), 1.0), "techniques[1].density.stdd: unknown field"),
        (_set(("domain",), [3.0, 3.0]), "domain: need a < b"),
        (_set(("domain",), [0.0]), "domain: expected [a, b]"),
        (_set(("integrand", "terms", 0, "mean"), math.nan), "integrand.terms[0].mean: must be finite"),
        (_set(("integrand", "terms", 1, "weight"), "1"), "integrand.terms[1].weight: expected a number"),
        (_set(("integrand", "terms", 2, "kind"), "linear"), "integrand.terms[2].kind: unknown kind"),
        (_set(("counts",), [1, 1]), "counts: expected 3 entries"),
        (_set(("counts", 1), 0), "counts[1]: expected a positive integer"),
        (_set(("techniques", 1, "name"), "p1"), "techniques[1].name: expected a unique string"),
        (_set(("techniques", 2, "density"), {"kind": "uniform", "low": -1.0}), "techniques[2].density:"),
        (_set(("techniques", 2, "density", "mean"), 60.0), "techniques[2].density: only"),
        (_set(("integrand",), {}), "integrand.terms: missing"),
    ],
)
def test_parse_errors(edit, message):
    data = copy.deepcopy(load("far"))
    edit(data)
    with pytest.raises(toy.ProblemError) as error:
        toy.parse_problem(data)
    assert str(error.value).startswith(message), f"expected {message!r}, got {error.value!r}"


@pytest.mark.parametrize("weights_", [[0.4, 0.5], [1.2, -0.2], [1.0]])
def test_parse_mixture_weights(weights_):
    data = copy.deepcopy(load("close"))
    data["techniques"][2]["density"]["weights"] = weights_
    with pytest.raises(toy.ProblemError, match=r"^techniques\[2\]\.density\.weights: "):
        toy.parse_problem(data)


# --------------------------------------------------------------------------- densities, sampling


def _scipy_truncnorm(mean, std, a=0.0, b=10.0):
    return scipy.stats.truncnorm((a - mean) / std, (b - mean) / std, loc=mean, scale=std)


def test_densities_and_sampler(key):
    data = problem_data(
        [
            gaussian(2.0, 1.0),
            {
                "kind": "mixture",
                "weights": [0.3, 0.7],
                "components": [gaussian(9.5, 0.4), {"kind": "uniform", "low": 1.0, "high": 4.0}],
            },
            gaussian(-1.0, 0.5),  # mostly outside the domain: reflected into the lower tail
        ],
        [1, 1, 1],
    )
    problem = toy.parse_problem(data)
    rule = toy.quadrature_rule(problem)
    mass = rule.weights @ problem.pdfs(rule.nodes)
    np.testing.assert_allclose(mass, 1.0, rtol=1e-12, err_msg="densities must integrate to 1")
    mix = _scipy_truncnorm(9.5, 0.4)
    uni = scipy.stats.uniform(1.0, 3.0)
    cdfs = [
        _scipy_truncnorm(2.0, 1.0).cdf,
        lambda x: 0.3 * mix.cdf(x) + 0.7 * uni.cdf(x),
        _scipy_truncnorm(-1.0, 0.5).cdf,
    ]
    grid = np.linspace(0.0, 10.0, 101)
    np.testing.assert_allclose(problem.pdfs(grid)[:, 0], _scipy_truncnorm(2.0, 1.0).pdf(grid), rtol=1e-12)
    x = np.asarray(problem.sample(key, 20000))
    assert np.all((x >= 0.0) & (x <= 10.0))
    for i, cdf in enumerate(cdfs):
        p_value = scipy.stats.kstest(x[:, i], cdf).pvalue
        assert p_value > 1e-3, f"technique {i}: KS p-value {p_value:.2g} <= 1e-3"


# --------------------------------------------------------------------------- exact quantities


@pytest.mark.parametrize("name", ["close", "far"])
def test_quadrature_against_scipy(name):
    problem = toy.parse_problem(load(name))
    rule = toy.quadrature_rule(problem)
    A, b = toy.exact_system(problem, rule)
    counts = jnp.asarray(problem.counts, float)

    @jax.jit
    def integrands(x):  # F, int f^2/d, b_0, A_12, int f^2/p_2
        f, p = problem.f(x), problem.pdfs(x)
        d = counts @ p
        return jnp.stack([f, f**2 / d, f * p[0] / d, p[1] * p[2] / d, f**2 / p[2]])

    points = np.clip(np.r_[problem.f_mean, problem.g_mean.ravel()], 0, 10)
    pieces = np.unique(np.r_[0.0, points, 10.0])
    ref = sum(
        scipy.integrate.quad_vec(lambda x: np.asarray(integrands(x)), lo, hi, epsabs=0, epsrel=1e-12)[0]
        for lo, hi in zip(pieces[:-1], pieces[1:])
    )
    ours = {
        "F": toy.integral(problem),
        "int f^2/d": rule.weights @ jax.vmap(integrands)(rule.nodes)[:, 1],
        "b_0": b[0],
        "A_12": A[1, 2],
        "int f^2/p_2": toy.technique_variances(problem, rule)[2] + toy.integral(problem) ** 2,
    }
    for (what, value), expected in zip(ours.items(), ref):
        assert relative(value, expected) <= 1e-9, f"{what}: {float(value)!r} vs scipy {expected!r}"


@pytest.mark.parametrize("name", ["close", "far"])
def test_closed_forms(name):
    problem = toy.parse_problem(load(name))
    exact = toy.exact_variances(problem)
    rule = toy.quadrature_rule(problem)
    A, b = toy.exact_system(problem, rule)
    alpha = exact.alpha.alpha
    counts = jnp.asarray(problem.counts, float)
    ff = rule.weights @ (problem.f(rule.nodes) ** 2 / (problem.pdfs(rule.nodes) @ counts))
    F = exact.integral
    optimal = lambda p, f: weights.optimal(p, f, alpha, problem.counts)  # noqa: E731
    best = int(jnp.argmin(exact.technique_variance))
    checks = {
        "sum alpha = F": (jnp.sum(alpha), F),
        "sum_i n_i A_ik = 1": (counts @ A, jnp.ones(3)),
        "Var_opt = int f^2/d - alpha.b": (exact.variance["optimal"], ff - alpha @ b),
        "Var_bal = int f^2/d - sum n b^2": (exact.variance["balance"], ff - counts @ b**2),
        "general formula, optimal weights": (toy.mis_variance(problem, optimal), exact.variance["optimal"]),
        "general formula, best technique": (
            toy.mis_variance(problem, lambda p, f: weights.best_technique(p, best)),
            exact.variance["best_technique"],
        ),
    }
    for what, (ours, ref) in checks.items():
        np.testing.assert_allclose(ours, ref, rtol=1e-10, err_msg=what)
    assert exact.alpha.status == solve.SolveStatus.OK


def _random_problem(rng):
    length = rng.uniform(4.0, 12.0)
    low = rng.uniform(0.0, length / 2)
    terms = [gaussian(rng.uniform(0, length), rng.uniform(0.3, 2.0), rng.uniform(0.2, 2.0)) for _ in "ab"]
    terms.append({"kind": "constant", "value": rng.uniform(0.0, 0.1)})
    w = rng.uniform(0.1, 0.9)
    techniques = [
        gaussian(rng.uniform(0, length), rng.uniform(0.5, 3.0)),
        {
            "kind": "mixture",
            "weights": [w, 1.0 - w],
            "components": [
                gaussian(rng.uniform(0, length), rng.uniform(0.3, 2.0)),
                {"kind": "uniform", "low": low, "high": rng.uniform(low + 0.5, length)},
            ],
        },
        {"kind": "uniform"},
    ]
    return toy.parse_problem(problem_data(techniques, [1, 2, 1], terms, (0.0, length)))


def test_optimal_is_best_on_random_problems():
    rng = np.random.default_rng(7)
    problems = [_random_problem(rng) for _ in range(20)]
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *problems)
    exact = jax.vmap(toy.exact_variances)(stacked)
    optimal = exact.variance["optimal"]
    assert jnp.all(optimal > 0)
    for name in toy.HEURISTICS:
        worse = optimal > exact.variance[name] * (1 + 1e-10)
        assert not jnp.any(worse), f"optimal {optimal[worse]} > {name} {exact.variance[name][worse]}"
    np.testing.assert_allclose(jnp.sum(exact.alpha.alpha, -1), exact.integral, rtol=1e-10)


def test_optimal_is_zero_in_span():
    """f = 0.7 p_0 + 1.1 p_1 + 0.4 p_2 (p_2 uniform): alpha recovers the coefficients."""
    means, stds, coefficients = [3.0, 7.0], [1.0, 0.5], [0.7, 1.1, 0.4]
    mass = [scipy.stats.norm(m, s).cdf(10.0) - scipy.stats.norm(m, s).cdf(0.0) for m, s in zip(means, stds)]
    terms = [gaussian(m, s, c / z) for m, s, c, z in zip(means, stds, coefficients, mass)]
    terms.append({"kind": "constant", "value": coefficients[2] / 10.0})
    techniques = [gaussian(3.0, 1.0), gaussian(7.0, 0.5), {"kind": "uniform"}]
    exact = toy.exact_variances(toy.parse_problem(problem_data(techniques, [1, 2, 1], terms)))
    np.testing.assert_allclose(exact.alpha.alpha, coefficients, rtol=1e-10)
    assert exact.variance["optimal"] <= 1e-12 * exact.variance["balance"], exact.variance
    assert exact.variance["balance"] > 1e-3


def test_quadrature_refines_switches():
    """Cutoff/maximum weights jump; their rules are refined there and converge with the order."""
    problem = toy.parse_problem(load("far"))
    low, high = (toy.exact_variances(problem, order=n).variance for n in (12, 40))
    for name in ("cutoff", "maximum"):
        assert relative(low[name], high[name]) < 1e-9, f"{name}: {low[name]} vs {high[name]}"
    base = toy.quadrature_rule(problem, order=40)
    unrefined = toy.mis_variance(problem, lambda p, f: weights.maximum(p, problem.counts), base)
    assert relative(unrefined, high["maximum"]) > 1e-6, "the refinement must matter here"


# --------------------------------------------------------------------------- empirical


@pytest.fixture(scope="module")
def far_study():
    problem = toy.parse_problem(load("far"))
    exact = toy.exact_variances(problem)
    study = toy.empirical_study(problem, jax.random.key(3), 4000, iterations=4, exact=exact, progress=False)
    return exact, study


def test_empirical_matches_exact(far_study):
    exact, study = far_study
    for name in toy.EXACT:
        var, se = study[name]["variance"], study[name]["variance_stderr"]
        truth = float(exact.variance[name])
        assert abs(var - truth) <= K * se, f"{name}: empirical {var:.5g} ± {se:.2g}, exact {truth:.5g}"


def test_unbiased(far_study):
    exact, study = far_study
    for name in (*toy.EXACT, "trained", "progressive"):
        bias, se = study[name]["bias"], study[name]["mean_stderr"]
        assert abs(bias) <= K * se, f"{name}: mean - F = {bias:.3g}, bound {K} * {se:.2g}"


def test_direct_bias_shrinks(key):
    problem = toy.parse_problem(load("close"))
    F = float(toy.integral(problem))
    stats = {}
    for t in (2, 16):
        x = problem.sample(jax.random.fold_in(key, t), t, (20000,))
        e = np.asarray(estimators.direct(problem.pdfs(x), problem.f(x), problem.technique, problem.counts)[0])
        stats[t] = (e.mean() - F, e.std() / math.sqrt(e.size))
    (b2, s2), (b16, s16) = stats[2], stats[16]
    assert b2 > K * s2, f"2 iterations: bias {b2:.3g} should exceed {K} * {s2:.2g}"
    assert b2 - abs(b16) > K * math.hypot(s2, s16), f"bias at 2 vs 16 iterations: {stats}"


def test_owen_zhou_and_fan_equal_direct(key):
    problem = toy.parse_problem(load("far"))
    x = problem.sample(key, 5, (8,))
    p, f = problem.pdfs(x), problem.f(x)
    direct = estimators.direct(p, f, problem.technique, problem.counts)[0]
    flat_p, flat_f = p.reshape(8, -1, 3), f.reshape(8, -1)
    np.testing.assert_allclose(solve.owen_zhou(flat_p, flat_f, problem.counts), direct, rtol=1e-9)
    errors = [
        jnp.max(jnp.abs(solve.fan_ridge(flat_p[:, None], flat_f[:, None], problem.counts, ridge=r) - direct))
        for r in (1e-1, 1e-4, 1e-7)
    ]
    assert errors[0] > errors[1] > errors[2] and errors[2] < 1e-6, f"Fan error vs lambda: {errors}"


# --------------------------------------------------------------------------- gradients


def test_gradients_of_estimators(key):
    problem = toy.parse_problem(load("close"))
    technique, counts = problem.technique, problem.counts
    u = jax.random.uniform(key, (4, 3, 2))
    alpha = toy.exact_variances(problem).alpha.alpha

    def run(means, stds, f_weight, alpha):
        pr = eqx.tree_at(lambda q: (q.g_mean, q.g_std, q.f_weight), problem, (means, stds, f_weight))
        x = pr.transform(u, technique)
        p, f = pr.pdfs(x), pr.f(x)
        return jnp.stack(
            [
                estimators.heuristic(p, f, technique, counts),
                estimators.heuristic(p, f, technique, counts, weights.power),
                estimators.optimal_cv(p, f, technique, counts, alpha),
                estimators.direct(p, f, technique, counts)[0],
            ]
        )

    args = (problem.g_mean, problem.g_std, problem.f_weight, alpha)
    for i in range(4):
        check_grads(lambda *a, i=i: run(*a)[i], args, order=1, modes=("fwd", "rev"))


def test_gradient_of_exact_variances():
    problem = toy.parse_problem(load("far"))

    def variances(stds, f_mean):
        pr = eqx.tree_at(lambda q: (q.g_std, q.f_mean), problem, (stds, f_mean))
        v = toy.exact_variances(pr).variance
        return jnp.stack([v["optimal"], v["balance"], v["power"]])

    check_grads(variances, (problem.g_std, problem.f_mean), order=1, modes=("fwd", "rev"))


def test_variance_gradient_vanishes_at_alpha():
    problem = toy.parse_problem(load("far"))
    alpha = toy.exact_variances(problem).alpha.alpha
    grad = jax.grad(lambda a: toy.cv_variance(problem, a))
    scale = jnp.max(jnp.abs(toy.exact_system(problem)[1]))
    at_optimum = jnp.max(jnp.abs(grad(alpha)))
    assert at_optimum <= 1e-10 * scale, f"|grad Var| = {at_optimum:.3g} at the solved alpha"
    assert jnp.max(jnp.abs(grad(alpha * 1.01))) > 1e-4 * scale


# --------------------------------------------------------------------------- edge cases


def test_singular_system():
    """Two identical techniques: A is singular; the result equals the merged technique's."""
    far = load("far")["techniques"]
    duplicated = problem_data([far[0]["density"], far[0]["density"], far[1]["density"]], [1, 1, 1])
    merged = problem_data([far[0]["density"], far[1]["density"]], [2, 1])
    dup, one = (toy.exact_variances(toy.parse_problem(d)) for d in (duplicated, merged))
    assert dup.alpha.status == solve.SolveStatus.RANK_DEFICIENT and dup.alpha.rank == 2
    np.testing.assert_allclose(jnp.sum(dup.alpha.alpha), dup.integral, rtol=1e-10)
    for name in toy.EXACT[:-2]:  # best technique: the duplicates count as separate techniques
        np.testing.assert_allclose(dup.variance[name], one.variance[name], rtol=1e-9, err_msg=name)
    np.testing.assert_allclose(dup.variance["optimal"], one.variance["optimal"], rtol=1e-8)
    problem = toy.parse_problem(duplicated)
    lstsq = solve.solve_alpha_lstsq(*toy.exact_system(problem))
    np.testing.assert_allclose(toy.cv_variance(problem, lstsq), dup.variance["optimal"], rtol=1e-8)


def test_technique_missing_part_of_f(key):
    half = {"kind": "uniform", "low": 0.0, "high": 5.0}
    problem = toy.parse_problem(problem_data([half, gaussian(6.5, 1.5)], [1, 1]))
    exact = toy.exact_variances(problem)
    assert jnp.isinf(exact.technique_variance[0]) and jnp.isfinite(exact.technique_variance[1])
    assert jnp.isinf(toy.mis_variance(problem, lambda p, f: weights.best_technique(p, 0)))
    for name in toy.EXACT:
        assert jnp.isfinite(exact.variance[name]) and exact.variance[name] > 0, name
    assert exact.variance["optimal"] < exact.variance["balance"]
    x = problem.sample(key, 2, (4000,))
    e = estimators.heuristic(problem.pdfs(x), problem.f(x), problem.technique, problem.counts)
    se = jnp.std(e) / math.sqrt(e.size)
    assert abs(jnp.mean(e) - exact.integral) <= K * se, f"{jnp.mean(e)} vs F = {exact.integral}"

    uncovered = toy.parse_problem(problem_data([half, half], [1, 1]))
    assert all(jnp.isinf(v) for v in toy.exact_variances(uncovered).variance.values())


def test_nan_inputs(key):
    data = load("far")
    data["techniques"][0]["density"]["std"] = math.nan
    with pytest.raises(toy.ProblemError, match=r"techniques\[0\]\.density\.std: must be finite"):
        toy.parse_problem(data)
    problem = toy.parse_problem(load("far"))
    x = problem.sample(key, 4)
    f = problem.f(x).at[1, 2].set(jnp.nan)
    estimate, solution = estimators.direct(problem.pdfs(x), f, problem.technique, problem.counts)
    assert solution.status == solve.SolveStatus.FAILED and jnp.isnan(estimate)
    assert jnp.all(problem.pdfs(jnp.nan) == 0) and jnp.isnan(problem.f(jnp.nan))


# --------------------------------------------------------------------------- command line


def test_cli(tmp_path, capsys):
    out = tmp_path / "far.json"
    argv = ["toy", str(EXPERIMENTS / "toy_far.json"), "--repetitions", "50", "--iterations", "2"]
    argv += ["--seed", "5", "--no-progress", "--json", str(out)]
    assert main(argv) == 0
    first = json.loads(out.read_text())
    assert "optimal" in capsys.readouterr().out
    assert set(first["variance"]) == set(toy.EXACT) and set(first["empirical"]) == set(toy.METHODS)
    assert first["meta"]["seed"] == 5 and first["meta"]["config"]["iterations"] == 2
    assert first["quadrature_change"] < 1e-9
    assert main(argv) == 0
    assert json.loads(out.read_text())["empirical"] == first["empirical"], "not reproducible"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(problem_data([{"kind": "gaussian", "mean": 1.0}], [1])))
    assert main(["toy", str(bad)]) == 2
    assert "techniques[0].density.std: missing" in capsys.readouterr().err

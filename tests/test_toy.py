"""1D problems: parsing, sampling, quadrature, exact variances, estimators, gradients, edges."""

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
        (
            _set(("techniques", 0, "density", "kind"), "gauss"),
            "techniques[0].density.kind: unknown kind",
        ),
        (
            _set(("techniques", 1, "density", "std"), 0.0),
            "techniques[1].density.std: must be positive",
        ),
        (
            _set(("techniques", 1, "density", "stdd"), 1.0),
            "techniques[1].density.stdd: unknown field",
        ),
        (_set(("domain",), [3.0, 3.0]), "domain: need a < b"),
        (_set(("domain",), [0.0]), "domain: expected [a, b]"),
        (
            _set(("integrand", "terms", 0, "mean"), math.nan),
            "integrand.terms[0].mean: must be finite",
        ),
        (
            _set(("integrand", "terms", 1, "weight"), "1"),
            "integrand.terms[1].weight: expected a number",
        ),
        (
            _set(("integrand", "terms", 2, "kind"), "linear"),
            "integrand.terms[2].kind: unknown kind",
        ),
        (_set(("counts",), [1, 1]), "counts: expected 3 entries"),
        (_set(("counts", 1), 0), "counts[1]: expected a positive integer"),
        (_set(("techniques", 1, "name"), "p1"), "techniques[1].name: expected a unique string"),
        (
            _set(("techniques", 2, "density"), {"kind": "uniform", "low": -1.0}),
            "techniques[2].density:",
        ),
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
    grid = np.linspace(0.0, 10.0, 101)

    @jax.jit
    def run(key):
        rule = toy.quadrature_rule(problem)
        return (
            rule.weights @ problem.pdfs(rule.nodes),
            problem.pdfs(grid),
            problem.sample(key, 20000),
        )

    mass, on_grid, x = map(np.asarray, run(key))
    np.testing.assert_allclose(mass, 1.0, rtol=1e-12, err_msg="densities must integrate to 1")
    mix = _scipy_truncnorm(9.5, 0.4)
    uni = scipy.stats.uniform(1.0, 3.0)
    cdfs = [
        _scipy_truncnorm(2.0, 1.0).cdf,
        lambda x: 0.3 * mix.cdf(x) + 0.7 * uni.cdf(x),
        _scipy_truncnorm(-1.0, 0.5).cdf,
    ]
    np.testing.assert_allclose(on_grid[:, 0], _scipy_truncnorm(2.0, 1.0).pdf(grid), rtol=1e-12)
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
        scipy.integrate.quad_vec(
            lambda x: np.asarray(integrands(x)), lo, hi, epsabs=0, epsrel=1e-12
        )[0]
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


@eqx.filter_jit
def _closed_forms(problem, best):
    """(ours, reference) pairs; one compiled function per problem keeps the test fast."""
    exact = toy.exact_variances(problem)
    rule = toy.quadrature_rule(problem, cutoff=0.1)  # the rule exact_variances uses
    A, b = toy.exact_system(problem, rule)
    alpha = exact.alpha.alpha
    counts = jnp.asarray(problem.counts, float)
    ff = rule.weights @ (problem.f(rule.nodes) ** 2 / (problem.pdfs(rule.nodes) @ counts))
    optimal = toy.mis_variance(problem, lambda p, f: weights.optimal(p, f, alpha, counts), rule)
    return exact.alpha.status, {
        "sum alpha = F": (jnp.sum(alpha), exact.integral),
        "sum_i n_i A_ik = 1": (counts @ A, jnp.ones(3)),
        "Var_opt = int f^2/d - alpha.b": (exact.variance["optimal"], ff - alpha @ b),
        "Var_bal = int f^2/d - sum n b^2": (exact.variance["balance"], ff - counts @ b**2),
        "general formula, optimal weights": (optimal, exact.variance["optimal"]),
        "general formula, best technique": (
            toy.mis_variance(problem, lambda p, f: weights.best_technique(p, best), rule),
            exact.variance["best_technique"],
        ),
    }


@pytest.mark.parametrize("name", ["close", "far"])
def test_closed_forms(name):
    problem = toy.parse_problem(load(name))
    best = {"close": 2, "far": 1}[name]  # p3 is f's shape; p1 misses the bump at 6.5
    assert jnp.argmin(toy.technique_variances(problem)) == best
    status, checks = _closed_forms(problem, best)
    for what, (ours, ref) in checks.items():
        np.testing.assert_allclose(ours, ref, rtol=1e-10, err_msg=what)
    assert status == solve.SolveStatus.OK


def _random_problem(rng):
    length = rng.uniform(4.0, 12.0)
    low = rng.uniform(0.0, length / 2)
    terms = [
        gaussian(rng.uniform(0, length), rng.uniform(0.3, 2.0), rng.uniform(0.2, 2.0)) for _ in "ab"
    ]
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
        assert not jnp.any(worse), (
            f"optimal {optimal[worse]} > {name} {exact.variance[name][worse]}"
        )
    np.testing.assert_allclose(jnp.sum(exact.alpha.alpha, -1), exact.integral, rtol=1e-10)


def test_optimal_is_zero_in_span():
    """f = 0.7 p_0 + 1.1 p_1 + 0.4 p_2 (p_2 uniform): alpha recovers the coefficients."""
    means, stds, coefficients = [3.0, 7.0], [1.0, 0.5], [0.7, 1.1, 0.4]
    mass = [
        scipy.stats.norm(m, s).cdf(10.0) - scipy.stats.norm(m, s).cdf(0.0)
        for m, s in zip(means, stds)
    ]
    terms = [gaussian(m, s, c / z) for m, s, c, z in zip(means, stds, coefficients, mass)]
    terms.append({"kind": "constant", "value": coefficients[2] / 10.0})
    techniques = [gaussian(3.0, 1.0), gaussian(7.0, 0.5), {"kind": "uniform"}]
    exact = toy.exact_variances(toy.parse_problem(problem_data(techniques, [1, 2, 1], terms)))
    np.testing.assert_allclose(exact.alpha.alpha, coefficients, rtol=1e-10)
    assert exact.variance["optimal"] <= 1e-12 * exact.variance["balance"], exact.variance
    assert exact.variance["balance"] > 1e-3


def test_quadrature_refines_switches():
    """Maximum weights jump; the refined rule converges with the order, the plain one does not."""
    problem = toy.parse_problem(load("far"))

    @jax.jit
    def maximum_variances(problem):
        weight_fn = lambda p, f: weights.maximum(p, problem.counts)  # noqa: E731
        rules = [toy.quadrature_rule(problem, order=n, cutoff=0.1) for n in (12, 40)]
        rules.append(toy.quadrature_rule(problem, order=40))
        return [toy.mis_variance(problem, weight_fn, rule) for rule in rules]

    low, high, unrefined = maximum_variances(problem)
    assert relative(low, high) < 1e-9, f"refined rule, order 12 vs 40: {low} vs {high}"
    assert relative(unrefined, high) > 1e-6, f"the refinement must matter: {unrefined} vs {high}"


def test_direct_bias_shrinks(key):
    problem = toy.parse_problem(load("close"))
    F = float(toy.integral(problem))

    @jax.jit
    def direct(key):  # 2 iterations for the first half of the runs, 16 for the other
        x = problem.sample(key, 16, (40000,))
        p, f = problem.pdfs(x), problem.f(x)
        short = estimators.direct(p[:20000, :2], f[:20000, :2], problem.technique, problem.counts)
        long = estimators.direct(p[20000:], f[20000:], problem.technique, problem.counts)
        return short[0], long[0]

    stats = [(e.mean() - F, e.std() / math.sqrt(e.size)) for e in map(np.asarray, direct(key))]
    (b2, s2), (b16, s16) = stats
    assert b2 > K * s2, f"2 iterations: bias {b2:.3g} should exceed {K} * {s2:.2g}"
    assert b2 - abs(b16) > K * math.hypot(s2, s16), f"(bias, stderr) at 2, 16 iterations: {stats}"


def test_owen_zhou_and_fan_equal_direct(key):
    """Supplement Sec. 3: same samples, same estimate; Fan's ridge one tends to it as λ → 0."""
    problem = toy.parse_problem(load("far"))
    counts = problem.counts

    @jax.jit
    def run(key):
        x = problem.sample(key, 5, (8,))
        p, f = problem.pdfs(x), problem.f(x)
        direct = estimators.direct(p, f, problem.technique, counts)[0]
        p, f = p.reshape(8, 1, -1, 3), f.reshape(8, 1, -1)  # all samples in one batch
        fan = [solve.fan_ridge(p, f, counts, ridge=r) for r in (1e-1, 1e-4, 1e-7)]
        return direct, solve.owen_zhou(p[:, 0], f[:, 0], counts), jnp.stack(fan)

    direct, owen_zhou, fan = run(key)
    np.testing.assert_allclose(owen_zhou, direct, rtol=1e-9)
    errors = jnp.max(jnp.abs(fan - direct), axis=-1)
    assert errors[0] > errors[1] > errors[2] and errors[2] < 1e-6, f"Fan error vs lambda: {errors}"


# --------------------------------------------------------------------------- gradients


def test_gradients_of_estimators(key):
    problem = toy.parse_problem(load("close"))
    technique, counts = problem.technique, problem.counts
    u = jax.random.uniform(key, (4, 3, 2))
    alpha = jnp.array([0.2, 0.3, 2.1])

    def run(means, stds, f_weight, alpha):
        pr = eqx.tree_at(
            lambda q: (q.g_mean, q.g_std, q.f_weight), problem, (means, stds, f_weight)
        )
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
    check_grads(jax.jit(run), args, order=1, modes=("rev",))


def test_gradient_of_exact_variance():
    """Var° through the quadrature rule (moving breakpoints) and the solve of A alpha = b."""
    problem = toy.parse_problem(load("far"))

    def variance(stds, f_mean):
        pr = eqx.tree_at(lambda q: (q.g_std, q.f_mean), problem, (stds, f_mean))
        rule = toy.quadrature_rule(pr)
        alpha = solve.solve_alpha(*toy.exact_system(pr, rule)).alpha
        return toy.cv_variance(pr, alpha, rule)

    check_grads(jax.jit(variance), (problem.g_std, problem.f_mean), order=1, modes=("rev",))


def test_variance_gradient_vanishes_at_alpha():
    problem = toy.parse_problem(load("far"))
    A, b = toy.exact_system(problem)
    alpha = solve.solve_alpha(A, b).alpha
    grad = jax.jit(jax.grad(lambda a: toy.cv_variance(problem, a)))
    scale = jnp.max(jnp.abs(b))
    at_optimum = jnp.max(jnp.abs(grad(alpha)))
    assert at_optimum <= 1e-10 * scale, f"|grad Var| = {at_optimum:.3g} at the solved alpha"
    assert jnp.max(jnp.abs(grad(alpha * 1.01))) > 1e-4 * scale


# --------------------------------------------------------------------------- edge cases


@eqx.filter_jit
def _balance_and_optimal(problem):
    rule = toy.quadrature_rule(problem)
    A, b = toy.exact_system(problem, rule)
    solution = solve.solve_alpha(A, b)
    lstsq = solve.solve_alpha_lstsq(A, b)
    balance = toy.mis_variance(problem, lambda p, f: weights.balance(p, problem.counts), rule)
    variances = (balance, toy.cv_variance(problem, solution.alpha, rule))
    return solution, variances, toy.cv_variance(problem, lstsq, rule)


def test_singular_system():
    """Two identical techniques: A is singular; balance and optimal variances equal those of
    the merged technique (splitting a technique changes power, cutoff, maximum)."""
    far = load("far")["techniques"]
    duplicated = problem_data([far[0]["density"], far[0]["density"], far[1]["density"]], [1, 1, 1])
    merged = problem_data([far[0]["density"], far[1]["density"]], [2, 1])
    solution, dup, lstsq = _balance_and_optimal(toy.parse_problem(duplicated))
    _, one, _ = _balance_and_optimal(toy.parse_problem(merged))
    assert solution.status == solve.SolveStatus.RANK_DEFICIENT and solution.rank == 2
    F = toy.integral(toy.parse_problem(merged))
    np.testing.assert_allclose(jnp.sum(solution.alpha), F, rtol=1e-10, err_msg="sum alpha = F")
    np.testing.assert_allclose(dup, one, rtol=1e-9, err_msg="(balance, optimal)")
    np.testing.assert_allclose(lstsq, dup[1], rtol=1e-9, err_msg="least-squares alpha")


def test_technique_missing_part_of_f(key):
    """A technique whose support misses part of f: inf alone, finite within MIS."""
    half = {"kind": "uniform", "low": 0.0, "high": 5.0}
    problem = toy.parse_problem(problem_data([half, gaussian(6.5, 1.5)], [1, 1]))

    @jax.jit
    def run(problem, key):
        exact = toy.exact_variances(problem)
        half_alone = toy.mis_variance(problem, lambda p, f: weights.best_technique(p, 0))
        x = problem.sample(key, 2, (4000,))
        e = estimators.heuristic(problem.pdfs(x), problem.f(x), problem.technique, problem.counts)
        return exact, half_alone, e

    exact, half_alone, e = run(problem, key)
    assert jnp.isinf(exact.technique_variance[0]) and jnp.isfinite(exact.technique_variance[1])
    assert jnp.isinf(half_alone)
    for name in toy.EXACT:
        assert jnp.isfinite(exact.variance[name]) and exact.variance[name] > 0, name
    assert exact.variance["optimal"] < exact.variance["balance"]
    se = jnp.std(e) / math.sqrt(e.size)
    assert abs(jnp.mean(e) - exact.integral) <= K * se, f"{jnp.mean(e)} vs F = {exact.integral}"

    uncovered = toy.parse_problem(problem_data([half, half], [1, 1]))  # nothing samples (5, 10]
    assert jnp.isinf(toy.cv_variance(uncovered, jnp.zeros(2)))
    assert jnp.all(jnp.isinf(toy.technique_variances(uncovered)))


def test_nan_inputs(key):
    data = load("far")
    data["techniques"][0]["density"]["std"] = math.nan
    with pytest.raises(toy.ProblemError, match=r"techniques\[0\]\.density\.std: must be finite"):
        toy.parse_problem(data)
    problem = toy.parse_problem(load("far"))

    @jax.jit
    def run(x):
        f = problem.f(x).at[1, 2].set(jnp.nan)  # one NaN integrand value
        direct = estimators.direct(problem.pdfs(x), f, problem.technique, problem.counts)
        return direct, problem.pdfs(jnp.nan), problem.f(jnp.nan)

    (estimate, status), pdfs_nan, f_nan = run(jnp.linspace(1.0, 9.0, 12).reshape(4, 3))
    assert status == solve.SolveStatus.FAILED and jnp.isnan(estimate)
    assert jnp.all(pdfs_nan == 0) and jnp.isnan(f_nan), "NaN x: zero densities, NaN integrand"


# --------------------------------------------------------------------------- command line


def documented(heading: str) -> set[str]:
    """The backquoted first-column names of the table after the line of docs/toy.md that
    starts with `heading` (after any '#')."""
    lines = (EXPERIMENTS.parent / "docs" / "toy.md").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.lstrip("# ").startswith(heading))
    names, in_table = set(), False
    for line in lines[start + 1:]:
        if line.startswith("|"):
            in_table = True
            name = line.split("|")[1].strip()
            if name.startswith("`"):
                names.add(name.strip("`"))
        elif in_table:
            break
    return names


def test_cli_study(tmp_path, capsys):
    """`jaxmis toy`: the JSON result, its reproducibility, and its statistics: empirical
    variances match the exact ones and the unbiased estimators' means match F."""
    out = tmp_path / "far.json"
    argv = ["toy", str(EXPERIMENTS / "toy_far.json"), "--repetitions", "4000", "--iterations", "4"]
    argv += ["--seed", "3", "--no-progress", "--json", str(out)]
    assert main(argv) == 0
    result = json.loads(out.read_text())
    assert "optimal" in capsys.readouterr().out
    assert set(result["variance"]) == set(toy.EXACT) and set(result["empirical"]) == set(
        toy.METHODS
    )
    assert result["meta"]["seed"] == 3 and result["meta"]["config"]["iterations"] == 4
    assert result["quadrature_change"] < 1e-9
    study = result["empirical"]
    for name in toy.EXACT:
        var, se, truth = (
            study[name]["variance"],
            study[name]["variance_stderr"],
            result["variance"][name],
        )
        assert abs(var - truth) <= K * se, (
            f"{name}: empirical {var:.5g} ± {se:.2g}, exact {truth:.5g}"
        )
    for name in (*toy.EXACT, "trained", "progressive"):
        bias, se = study[name]["bias"], study[name]["mean_stderr"]
        assert abs(bias) <= K * se, f"{name}: mean - F = {bias:.3g}, bound {K} * {se:.2g}"
    np.testing.assert_allclose(study["owen_zhou"]["mean"], study["direct"]["mean"], rtol=1e-9)

    assert main(argv) == 0
    assert json.loads(out.read_text())["empirical"] == study, "not reproducible"
    # docs/toy.md documents every key and method
    assert documented("JSON") == set(result), documented("JSON") ^ set(result)
    assert documented("`empirical[method]`") == set(study["balance"])
    assert documented("`meta`") == set(result["meta"])
    assert documented("Methods") == set(toy.METHODS)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(problem_data([{"kind": "gaussian", "mean": 1.0}], [1])))
    assert main(["toy", str(bad)]) == 2
    assert "techniques[0].density.std: missing" in capsys.readouterr().err


def test_io_atomic(tmp_path):
    from jaxmis import io

    path = io.write_json(tmp_path / "a" / "r.json", {"x": np.arange(3.0), "y": jnp.float64(2.5)})
    assert json.loads(path.read_text()) == {"x": [0.0, 1.0, 2.0], "y": 2.5}
    with pytest.raises(RuntimeError), io.atomic_path(path) as tmp:
        tmp.write_text("partial")
        raise RuntimeError
    assert json.loads(path.read_text())["y"] == 2.5, "a failed write must keep the old file"
    assert [p.name for p in path.parent.iterdir()] == ["r.json"], "temporary file left behind"
    meta = io.run_metadata(command=["x"], seed=1, config={"a": 1})
    assert meta["versions"]["jax"] == jax.__version__ and meta["seed"] == 1

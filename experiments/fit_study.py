"""1D fit study: heuristics, fitted heuristics, fitted and closed-form alpha, allocation, and the
practical estimators as functions of the sample budget. Writes raw results only
(`results/fit/study_1d.json`); `experiments/fit_report.py` makes the tables and plots.

    python experiments/fit_study.py [--repetitions 400] [--random 4] [--seed 0]

Problems: the two shipped ones (`experiments/toy_*.json`) and `--random` random problems
(three techniques, mixtures of up to two truncated normals; the integrand two normals plus a
constant). All are padded to the same array shapes so that every kernel compiles once.
"""

import argparse
import json
import math
import sys
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from jaxmis import estimators, fit, io, solve, toy, weights  # noqa: E402

HERE = Path(__file__).resolve().parent
BUDGETS = (2, 4, 8, 16, 32, 64, 128, 256)
COST = (1.0, 2.0, 4.0)  # per-sample cost of each technique (allocation)


def random_problem(rng: np.random.Generator, index: int) -> dict:
    def gauss(mean, std):
        return {"kind": "gaussian", "mean": float(mean), "std": float(std)}

    terms = [{"kind": "gaussian", "mean": float(rng.uniform(1.5, 8.5)),
              "std": float(rng.uniform(0.5, 1.5)), "weight": float(rng.uniform(0.5, 2.0))}
             for _ in range(2)]
    terms.append({"kind": "constant", "value": 0.02})
    techniques = []
    for i in range(3):
        if rng.uniform() < 0.5:
            density = gauss(rng.uniform(1, 9), rng.uniform(0.6, 2.5))
        else:
            w = float(rng.uniform(0.2, 0.8))
            density = {"kind": "mixture", "weights": [w, 1 - w],
                       "components": [gauss(rng.uniform(1, 9), rng.uniform(0.6, 2.0))
                                      for _ in range(2)]}
        techniques.append({"name": f"p{i + 1}", "density": density})
    return {"name": f"random{index}", "domain": [0, 10], "integrand": {"terms": terms},
            "techniques": techniques, "counts": [1, 1, 1]}


def padded(problem: toy.Problem, gaussians: int = 2) -> toy.Problem:
    """Pad the techniques' normal components to `gaussians` (zero weight, as parse_problem
    pads), so that problems share array shapes."""
    extra = gaussians - problem.g_mean.shape[1]
    if extra <= 0:
        return problem
    a, b = problem.domain
    n = problem.g_mean.shape[0]
    pad = lambda x, v: jnp.concatenate([x, jnp.full((n, extra), v, x.dtype)], axis=1)  # noqa: E731
    return eqx.tree_at(lambda p: (p.g_mean, p.g_std, p.g_weight), problem,
                       (pad(problem.g_mean, (a + b) / 2), pad(problem.g_std, b - a),
                        pad(problem.g_weight, 0.0)))


@eqx.filter_jit
def exact_at(problem, beta, c):
    """toy.exact_variances at array-valued beta, c (one compile for all problems)."""
    ex = toy.exact_variances(problem, beta=beta, c=c)
    return ex.variance, ex.alpha.alpha, ex.integral, ex.technique_variance


def fit_rule(problem):
    return toy.quadrature_rule(problem, pieces=64, spreads=())


def record(result, seconds):
    value = result.value
    if isinstance(value, fit.LearnedParams):
        value = {"a": value.a, "B": value.B}
    return {"value": jax.tree.map(np.asarray, value),
            "status": fit.FitStatus(int(result.status)).name, "steps": int(result.steps),
            "objective": float(result.objective), "seconds": seconds}


def timed(fn, *args, **kwargs):
    out = fn(*args, **kwargs)  # compile
    jax.block_until_ready(out)
    start = time.perf_counter()
    out = fn(*args, **kwargs)
    jax.block_until_ready(out)
    return out, time.perf_counter() - start


def fits_of(problem: toy.Problem) -> dict:
    nodes = fit.quadrature_nodes(problem, fit_rule(problem))
    out = {}
    for method in fit.ALPHA_METHODS:
        result, seconds = timed(fit.fit_alpha, nodes, method=method)
        out[f"alpha_{method}"] = record(result, seconds)
    closed, seconds = timed(fit.closed_form_alpha, nodes)
    out["alpha_closed_form"] = {"value": np.asarray(closed.alpha), "seconds": seconds,
                                "status": solve.SolveStatus(int(closed.status)).name,
                                "objective": float(fit.cv_objective(closed.alpha, nodes))}
    for name, fn in (("power", fit.fit_power), ("cutoff", fit.fit_cutoff),
                     ("learned", fit.fit_learned)):
        result, seconds = timed(fn, nodes)
        out[name] = record(result, seconds)
        if name == "learned":
            learned = result.value
    cost = jnp.asarray(COST)
    for weighting in fit.WEIGHTINGS:
        result, seconds = timed(fit.fit_allocation, nodes, cost, weighting=weighting)
        rec = record(result, seconds)
        rec["equal"] = float(fit.allocation_objective(nodes, jnp.ones(3), cost, weighting))
        rec["gain"] = rec["equal"] / rec["objective"]
        out[f"allocation_{weighting}"] = rec
    # exact variance of the learned weights on the problem's own (default) rule
    out["learned"]["variance"] = float(toy.mis_variance(
        problem, lambda p, f: fit.learned_weights(p, problem.counts, learned)))
    return out


def moments(values, truth):
    values = np.asarray(values, np.float64)
    r = values.size
    centred = values - values.mean()
    var = centred.var(ddof=1)
    m4 = np.mean(centred**4)
    var_se = math.sqrt(max(m4 - var**2 * (r - 3) / (r - 1), 0.0) / r)
    mse = np.mean((values - truth) ** 2)
    mse_se = np.std((values - truth) ** 2, ddof=1) / math.sqrt(r)
    return {"variance": float(var), "variance_stderr": float(var_se), "mse": float(mse),
            "mse_stderr": float(mse_se), "bias": float(values.mean() - truth),
            "bias_stderr": float(math.sqrt(var / r))}


def make_run(iterations: int):
    @eqx.filter_jit
    def run(problem, keys, alpha, beta):
        x = jax.vmap(lambda k: problem.sample(k, iterations))(keys)
        p, f = problem.pdfs(x), problem.f(x)
        t, n = problem.technique, problem.counts
        out = {
            "balance": estimators.heuristic(p, f, t, n),
            "power_fit": estimators.heuristic(
                p, f, t, n, lambda q, m: weights.power(q, m, beta)),
            "optimal": estimators.optimal_cv(p, f, t, n, alpha),
            "direct": estimators.direct(p, f, t, n)[0],
            "progressive": estimators.progressive(p, f, t, n),
            "fan": solve.fan_ridge(p, f, n),
        }
        flat = x.shape[:-2] + (-1,)
        out["owen_zhou"] = solve.owen_zhou(p.reshape(*flat, 3), f.reshape(flat), n)
        return out

    return run


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repetitions", type=int, default=400)
    parser.add_argument("--random", type=int, default=4, help="number of random problems")
    parser.add_argument("--budgets", type=int, nargs="+", default=list(BUDGETS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results/fit/study_1d.json"))
    args = parser.parse_args(argv)
    start = time.perf_counter()

    rng = np.random.default_rng(args.seed)
    datas = [json.loads((HERE / f"{n}.json").read_text()) for n in ("toy_close", "toy_far")]
    datas += [random_problem(rng, i) for i in range(args.random)]
    runs = {b: make_run(b) for b in args.budgets}
    key = jax.random.key(args.seed)
    problems = {}
    for index, data in enumerate(datas):
        name = data.get("name", f"problem{index}")
        problem = padded(toy.parse_problem(data))
        fits = fits_of(problem)
        beta, c = fits["power"]["value"], fits["cutoff"]["value"]
        default_var, alpha, integral, alone = exact_at(problem, jnp.asarray(2.0), jnp.asarray(0.1))
        fitted_var, _, _, _ = exact_at(problem, jnp.asarray(beta), jnp.asarray(c))
        exact = {k: float(v) for k, v in default_var.items()}
        exact["power_fit"] = float(fitted_var["power"])
        exact["cutoff_fit"] = float(fitted_var["cutoff"])  # switch-refined rule
        exact["learned_fit"] = fits["learned"]["variance"]
        exact["alpha_fit"] = float(toy.cv_variance(problem, fits["alpha_bfgs"]["value"]))
        empirical = {}
        for budget in args.budgets:
            keys = jax.random.split(jax.random.fold_in(key, index * 1000 + budget),
                                    args.repetitions)
            values = runs[budget](problem, keys, alpha, jnp.asarray(beta))
            empirical[str(budget)] = {m: moments(v, float(integral)) for m, v in values.items()}
        problems[name] = {"definition": data, "integral": float(integral),
                          "alpha": np.asarray(alpha), "technique_variance": np.asarray(alone),
                          "exact": exact, "fits": fits, "empirical": empirical}
        print(f"{name}: optimal {exact['optimal']:.4g}, balance {exact['balance']:.4g}, "
              f"power(beta={beta:.3g}) {exact['power_fit']:.4g}, "
              f"learned {exact['learned_fit']:.4g} ({time.perf_counter() - start:.0f} s)",
              flush=True)

    config = {"repetitions": args.repetitions, "random": args.random, "budgets": args.budgets,
              "cost": COST, "fit_rule": "quadrature_rule(pieces=64, spreads=())",
              "variance": "of one estimate at the budget (budget samples per technique)"}
    meta = io.run_metadata(seed=args.seed, config=config, packages=io.DEFAULT_PACKAGES
                           + ("optimistix", "lineax"))
    meta["wall_seconds"] = time.perf_counter() - start
    io.write_json(args.out, {"metadata": meta, "problems": problems})
    print(f"wrote {args.out} in {meta['wall_seconds']:.0f} s")


if __name__ == "__main__":
    sys.exit(main())

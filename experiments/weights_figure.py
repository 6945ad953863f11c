"""The extended Fig. 2 of the paper (supplement Fig. 1) for the shipped 1D problems.

Per problem (row): (a) f and the densities p_i, then the weights of the balance, power,
cutoff, maximum and best-technique heuristics and the optimal weights. Reads
`results/toy/<problem>.json` only (problem, α, best technique, β, c); writes
`results/toy/weights_figure.png`.
"""

import json
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from jaxmis import io, toy, weights  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results" / "toy"
ROWS = {"toy_close": "$p_3$ close to $f$", "toy_far": "$p_3$ far from $f$"}
COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")


def panels(result: dict, x: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray, dict]:
    """f and the densities on `x`, and each panel's weights `[x, techniques]`."""
    problem = toy.parse_problem(result["problem"])
    config = result["meta"]["config"]
    p, f = problem.pdfs(x), problem.f(x)
    counts = problem.counts
    best = problem.names.index(result["best_technique"])
    heuristics = toy.heuristic_weights(beta=config["beta"], c=config["c"])
    alpha = jnp.asarray(result["alpha"])
    return (
        f,
        p,
        {
            "(b) balance": heuristics["balance"](p, counts),
            f"(c) power, $\\beta = {config['beta']:g}$": heuristics["power"](p, counts),
            f"(d) cutoff, $c = {config['c']:g}$": heuristics["cutoff"](p, counts),
            "(e) maximum": heuristics["maximum"](p, counts),
            f"(f) best technique ($p_{best + 1}$)": weights.best_technique(p, best),
            "(g) optimal": weights.optimal(p, f, alpha, counts),
        },
    )


def figure(results: dict[str, dict]) -> plt.Figure:
    fig, axes = plt.subplots(
        len(results),
        7,
        figsize=(21, 3.4 * len(results)),
        sharex=True,
        squeeze=False,
        layout="constrained",
    )
    for row, (name, result) in zip(axes, results.items()):
        a, b = result["problem"]["domain"]
        x = jnp.linspace(a, b, 1201)
        f, p, weight_panels = panels(result, x)
        ax = row[0]
        ax.plot(x, f, color="black", lw=2.2, label="$f$")
        for i in range(p.shape[-1]):
            ax.plot(x, p[:, i], color=COLORS[i], lw=1.6, label=f"$p_{i + 1}$")
        ax.set_title("(a) $f$ and $p_i$", fontsize=12)
        ax.set_ylabel(ROWS.get(name, name), fontsize=13)
        ax.set_ylim(0.0, 1.4 * float(jnp.maximum(jnp.max(f), jnp.max(p))))
        ax.legend(fontsize=10, frameon=False, ncol=4, loc="upper center", handlelength=1.2)
        for ax, (title, w) in zip(row[1:], weight_panels.items()):
            for i in range(w.shape[-1]):
                ax.plot(x, w[:, i], color=COLORS[i], lw=1.8)
            ax.axhline(0.0, color="0.6", lw=0.8, zorder=0)
            ax.axhline(1.0, color="0.6", lw=0.8, ls=":", zorder=0)
            ax.set_title(title, fontsize=12)
            low, high = float(jnp.min(w)), float(jnp.max(w))
            ax.set_ylim(min(-0.05, low - 0.05), max(1.05, high + 0.05))
        for ax in row:
            ax.set_xlim(a, b)
            ax.tick_params(labelsize=9)
            ax.grid(alpha=0.2)
    for ax in axes[-1]:
        ax.set_xlabel("$x$", fontsize=11)
    fig.suptitle(
        "MIS weights $w_i(x)$, drawn in the colour of $p_i$, for two 1D problems with one "
        "sample per technique (paper Fig. 2, extended)",
        fontsize=13,
    )
    return fig


def run() -> int:
    paths = {name: RESULTS / f"{name}.json" for name in ROWS}
    missing = [str(p) for p in paths.values() if not p.exists()]
    if missing:
        print(f"missing {', '.join(missing)}: run experiments/toy_study.py first", file=sys.stderr)
        return 1
    fig = figure({name: json.loads(p.read_text()) for name, p in paths.items()})
    out = RESULTS / "weights_figure.png"
    with io.atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=110)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(run())

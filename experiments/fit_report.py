"""Tables (Markdown) and log-log plots (PNG) from the raw fit results only.

    python experiments/fit_report.py [--results results/fit]

Reads `study_1d.json` (from `fit_study.py`) and, if present, `render.json` (from
`fit_render.py`); writes `report.md` and `variance_<problem>.png` next to them.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from jaxmis import io

EXACT_ROWS = (  # (key in "exact", label)
    ("balance", "balance"), ("power", "power (β=2)"), ("power_fit", "power, fitted β"),
    ("cutoff", "cutoff (c=0.1)"), ("cutoff_fit", "cutoff, fitted c"), ("maximum", "maximum"),
    ("best_technique", "best technique"), ("learned_fit", "learned family, fitted"),
    ("alpha_fit", "optimal, fitted α (BFGS)"), ("optimal", "optimal, closed-form α"),
)
EMPIRICAL_ROWS = (("direct", "direct Σα̂"), ("progressive", "progressive (U=1)"),
                  ("fan", "Fan et al. ridge"), ("owen_zhou", "Owen–Zhou"),
                  ("optimal", "optimal α (check)"), ("balance", "balance (check)"))


def fmt(x, se=None):
    if se is None:
        return f"{x:.4g}"
    return f"{x:.3g} ± {se:.2g}"


def study_tables(study: dict) -> list[str]:
    lines = []
    meta = study["metadata"]
    config = meta["config"]
    budgets = [str(b) for b in config["budgets"]]
    lines += ["## 1D: variance × budget (one iteration = one sample per technique)", "",
              f"Repetitions per cell: {config['repetitions']}; seed {meta['seed']}. Exact rows "
              "are quadrature values (Var₁, the variance per iteration; the variance at budget B "
              "is Var₁ / B). Practical rows are B · (empirical variance) ± standard error and, "
              "in brackets, B · MSE (they are biased).", ""]
    for name, prob in study["problems"].items():
        exact = prob["exact"]
        fits = prob["fits"]
        lines += [f"### {name}", "",
                  f"F = {prob['integral']:.6g}; fitted β = {fits['power']['value']:.3g}, "
                  f"c = {fits['cutoff']['value']:.3g}.", ""]
        lines += ["| weighting | Var₁ (exact) | / optimal | share of the optimal gain |",
                  "|---|---|---|---|"]
        opt, bal = exact["optimal"], exact["balance"]
        for key, label in EXACT_ROWS:
            v = exact[key]
            gain = (bal - v) / (bal - opt) if bal > opt else float("nan")
            lines.append(f"| {label} | {fmt(v)} | {v / opt:.3g} | {gain:.0%} |")
        lines += ["", "| estimator | " + " | ".join(f"B={b}" for b in budgets) + " |",
                  "|---|" + "---|" * len(budgets)]
        for key, label in EMPIRICAL_ROWS:
            cells = []
            for b in budgets:
                m = prob["empirical"][b][key]
                cells.append(f"{fmt(int(b) * m['variance'], int(b) * m['variance_stderr'])} "
                             f"[{int(b) * m['mse']:.3g}]")
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def fit_tables(study: dict) -> list[str]:
    lines = ["## 1D: fits against the closed form", "",
             "α error: max |α_fit − α_closed| / max |α_closed|; variance: relative difference of "
             "the fitted objective from the closed-form optimum; time per fit after compilation.",
             "", "| problem | method | status | steps | α error | variance rel. diff | time (ms) |",
             "|---|---|---|---|---|---|---|"]
    for name, prob in study["problems"].items():
        closed = np.asarray(prob["fits"]["alpha_closed_form"]["value"])
        opt = prob["fits"]["alpha_closed_form"]["objective"]
        for method in ("bfgs", "levenberg_marquardt", "gauss_newton"):
            r = prob["fits"][f"alpha_{method}"]
            err = np.max(np.abs(np.asarray(r["value"]) - closed)) / np.max(np.abs(closed))
            lines.append(f"| {name} | {method} | {r['status']} | {r['steps']} | {err:.1e} | "
                         f"{(r['objective'] - opt) / opt:.1e} | {1e3 * r['seconds']:.2f} |")
        c = prob["fits"]["alpha_closed_form"]
        lines.append(f"| {name} | closed form (solve_alpha) | {c['status']} | – | 0 | 0 | "
                     f"{1e3 * c['seconds']:.2f} |")
    lines += ["", "## 1D: sample allocation (variance × cost, cost per sample "
              f"{study['metadata']['config']['cost']})", "",
              "| problem | weighting | fitted n (sum 3) | equal counts | fitted | gain | status |",
              "|---|---|---|---|---|---|---|"]
    for name, prob in study["problems"].items():
        for weighting in ("balance", "optimal"):
            r = prob["fits"][f"allocation_{weighting}"]
            n = ", ".join(f"{x:.3g}" for x in r["value"])
            lines.append(f"| {name} | {weighting} | ({n}) | {r['equal']:.4g} | "
                         f"{r['objective']:.4g} | {r['gain']:.2f}× | {r['status']} |")
    lines.append("")
    return lines


def render_tables(render: dict) -> list[str]:
    cfg = render["metadata"]["config"]
    lines = ["## Rendering: per-pixel fits", "",
             f"Crop {cfg['crop']} of each scene at {cfg['resolution']}, {cfg['passes']} passes "
             f"(one sample per technique each), {cfg['repetitions']} independent runs; reference "
             f"{cfg['reference_passes']} passes of the balance heuristic. relMSE = mean over "
             "pixels and channels of (I − ref)² / (ref² + 0.01), averaged over runs. Time: the "
             "combination/fit step for the whole crop, after compilation.", ""]
    for scene, res in render["scenes"].items():
        lines += [f"### {scene} ({', '.join(res['techniques'])})", "",
                  "| method | relMSE | ± se | fit time (ms) | status counts |",
                  "|---|---|---|---|---|"]
        for method, m in res["methods"].items():
            status = ", ".join(f"{k}: {v}" for k, v in m.get("status", {}).items()) or "–"
            lines.append(f"| {method} | {m['relmse']:.4g} | {m['relmse_stderr']:.2g} | "
                         f"{1e3 * m['seconds']:.1f} | {status} |")
        if "alpha_agreement" in res:
            lines += ["", f"Per-pixel fitted vs closed-form Σα: max relative difference "
                      f"{res['alpha_agreement']:.2e}."]
        lines.append("")
    return lines


def plot_study(study: dict, folder: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    budgets = np.asarray(study["metadata"]["config"]["budgets"], float)
    for name, prob in study["problems"].items():
        fig, ax = plt.subplots(figsize=(6.4, 4.6))
        exact = prob["exact"]
        for key, style in (("balance", "k-"), ("power", "k--"), ("power_fit", "b-"),
                           ("cutoff_fit", "c-"), ("learned_fit", "g-"), ("optimal", "r-")):
            ax.plot(budgets, exact[key] / budgets, style, lw=1.2, label=f"{key} (exact)")
        for key, marker in (("direct", "o"), ("progressive", "s"), ("fan", "^"),
                            ("owen_zhou", "x")):
            v = np.asarray([prob["empirical"][str(int(b))][key]["variance"] for b in budgets])
            se = np.asarray([prob["empirical"][str(int(b))][key]["variance_stderr"]
                             for b in budgets])
            ax.errorbar(budgets, v, yerr=se, fmt=marker, ms=4, capsize=2, label=key)
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel("samples per technique")
        ax.set_ylabel("variance of the estimate")
        ax.set_title(name)
        ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        path = folder / f"variance_{name}.png"
        with io.atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path("results/fit"))
    args = parser.parse_args(argv)
    lines = ["# Fit study", ""]
    study_path = args.results / "study_1d.json"
    if study_path.exists():
        study = json.loads(study_path.read_text())
        lines += study_tables(study) + fit_tables(study)
        for path in plot_study(study, args.results):
            lines.append(f"![{path.stem}]({path.name})")
        lines.append("")
    render_path = args.results / "render.json"
    if render_path.exists():
        lines += render_tables(json.loads(render_path.read_text()))
    if len(lines) == 2:
        print(f"no results in {args.results}", file=sys.stderr)
        return 1
    out = io.write_text(args.results / "report.md", "\n".join(lines) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

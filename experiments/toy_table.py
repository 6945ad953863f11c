"""Markdown variance table of the 1D study, from `results/toy/<problem>.json` only.

Writes `results/toy/variance_table.md`.
"""

import json
import sys
from pathlib import Path

from jaxmis import io
from jaxmis.toy import EXACT, METHODS

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results" / "toy"
PROBLEMS = ("toy_close", "toy_far")
LABELS = {
    "balance": "balance heuristic",
    "power": "power heuristic (β = {beta:g})",
    "cutoff": "cutoff heuristic (c = {c:g})",
    "maximum": "maximum heuristic",
    "best_technique": "best technique ({best})",
    "optimal": "optimal weights (exact α)",
    "direct": "direct: Σα̂, balance Â, b̂",
    "power_ab": "direct, power-heuristic Â, b̂",
    "independent": "direct, independent Â and b̂",
    "trained": "training pass + optimal weights",
    "progressive": "progressive (U = {update})",
    "fan": "Fan et al. (λ = {ridge:g})",
    "owen_zhou": "Owen & Zhou",
}


def _value(value: float, stderr: float | None = None) -> str:
    text = f"{value:.4g}" if abs(value) < float("inf") else "∞"
    return text if stderr is None else f"{text} ± {stderr:.2g}"


def table(result: dict) -> str:
    """One problem's section: header, then one row per method."""
    config = result["meta"]["config"]
    names = ", ".join(t["name"] for t in result["problem"]["techniques"])
    alpha = ", ".join(f"{a:.4g}" for a in result["alpha"])
    lines = [
        f"## {result['problem'].get('name', config['problem'])}",
        "",
        result["problem"].get("description", ""),
        "",
        f"F = {result['integral']:.6g}; α = ({alpha}) for techniques ({names}); "
        f"{config['repetitions']} runs of {config['iterations']} iterations, "
        f"seed {result['meta']['seed']}.",
        "",
        "| method | exact variance | empirical variance | bias | MSE | MSE / exact optimal |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    optimal = result["variance"]["optimal"]
    fields = {**config, "best": result["best_technique"]}
    for name in METHODS:
        stats = result["empirical"][name]
        exact = _value(result["variance"][name]) if name in EXACT else ""
        lines.append(
            f"| {LABELS[name].format(**fields)} | {exact} "
            f"| {_value(stats['variance'], stats['variance_stderr'])} "
            f"| {_value(stats['bias'], stats['mean_stderr'])} | {_value(stats['mse'])} "
            f"| {stats['mse'] / optimal:.3g} |"
        )
    return "\n".join(lines)


def run() -> int:
    paths = [RESULTS / f"{name}.json" for name in PROBLEMS]
    missing = [str(p) for p in paths if not p.exists()]
    if missing:
        print(f"missing {', '.join(missing)}: run experiments/toy_study.py first", file=sys.stderr)
        return 1
    sections = [table(json.loads(p.read_text())) for p in paths]
    note = (
        "# Variances of MIS estimators on the 1D problems (per iteration: one sample per "
        "technique)\n\nExact values by quadrature; empirical ones are the variance over "
        "independent runs times the iterations per run, ± one standard error. Bias is the "
        "mean minus F. The direct, independent and Fan estimators are biased; the trained "
        "estimator spends a quarter of each run on its training pass.\n"
    )
    out = io.write_text(RESULTS / "variance_table.md", note + "\n" + "\n\n".join(sections) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(run())

"""The table of `selection_study.py`'s raw results (reads results only).

Writes `results/selection/report.md`: per budget (equal spp, equal time) and method, the
relMSE against the reference, mean ± standard error over the seeds, with the mean spp and
wall time (training included), and `results/selection/errors.json` (every run's relMSE).

Usage: python experiments/selection_report.py [--results results/selection]
"""

import argparse
import json
from pathlib import Path

import numpy as np

from jaxmis import io
from jaxmis.render.output import read_exr

BUDGETS = ("equal-spp", "equal-time")
RELMSE_EPS = 1e-2  # relMSE = mean((x - ref)^2 / (ref^2 + eps)), as render_report.py


def relmse(image: np.ndarray, reference: np.ndarray) -> float:
    return float(np.mean((image - reference) ** 2 / (reference**2 + RELMSE_EPS)))


def runs(results: Path) -> list[dict]:
    reference = read_exr(results / "reference.exr")["RGB"].astype(np.float64)
    rows = []
    for budget in BUDGETS:
        for path in sorted((results / budget).glob("*/seed*.exr")):
            stats = json.loads(path.with_name(path.name + ".json").read_text())
            training = stats.get("selection_training", {})
            rows.append({"budget": budget, "method": path.parent.name, "seed": stats["seed"],
                         "strategy": stats["strategy"], "selection": stats["light_selection"],
                         "spp": stats["spp"], "seconds": stats["wall_seconds"],
                         "training_seconds": training.get("seconds", 0.0),
                         "training": {k: training[k] for k in ("passes", "tile", "floor")
                                      if k in training},
                         "relmse": relmse(read_exr(path)["RGB"], reference)})
    return rows


def markdown(rows: list[dict], reference: dict) -> str:
    training = next((r["training"] for r in rows if r["training"]), None)
    trained = ("" if training is None else
               f"Trained selection: {training['passes']} discarded training passes (uniform "
               f"selection), pmf per {training['tile']} × {training['tile']} pixel tile, floor "
               f"{training['floor']:g}; its seconds include the training (in parentheses). ")
    out = ["# Light selection on many-lights", "",
           f"relMSE = mean((x − ref)² / (ref² + {RELMSE_EPS})) against a "
           f"{reference['spp']}-spp reference ({reference['strategy']} strategy, "
           f"{reference['light_selection']} selection); mean ± standard error over the seeds. "
           f"Techniques bsdf + spherical. {trained}'vs uniform': the same strategy's "
           "uniform-selection relMSE over the method's.", ""]
    for budget in BUDGETS:
        sel = [r for r in rows if r["budget"] == budget]
        if not sel:
            continue
        out += [f"## {budget}", "", "| method | strategy | selection | seeds | spp | s "
                "(training) | relMSE | vs uniform |", "|" + "---|" * 8]
        means = {}
        for method in dict.fromkeys(r["method"] for r in sel):
            group = [r for r in sel if r["method"] == method]
            errs = np.array([r["relmse"] for r in group])
            se = errs.std(ddof=1) / np.sqrt(len(errs)) if len(errs) > 1 else float("nan")
            means[method] = (group[0], errs.mean(), se, group)
        for method, (first, mean, se, group) in sorted(means.items(), key=lambda m: m[1][1]):
            base = next(m for m, (f, *_) in means.items()
                        if f["strategy"] == first["strategy"] and f["selection"] == "uniform")
            out.append(f"| {method} | {first['strategy']} | {first['selection']} | "
                       f"{len(group)} | {np.mean([r['spp'] for r in group]):.0f} | "
                       f"{np.mean([r['seconds'] for r in group]):.2f} "
                       f"({np.mean([r['training_seconds'] for r in group]):.2f}) | "
                       f"{mean:.4f} ± {se:.4f} | {means[base][1] / mean:.1f}× |")
        out.append("")
    return "\n".join(out)


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--results", type=Path, default=Path("results/selection"))
    args = parser.parse_args()
    if not (args.results / "reference.exr").exists():
        raise SystemExit(f"no results under {args.results}: run experiments/selection_study.py")
    rows = runs(args.results)
    reference = json.loads((args.results / "reference.exr.json").read_text())
    text = markdown(rows, reference)
    io.write_text(args.results / "report.md", text)
    io.write_json(args.results / "errors.json", rows)
    print(text)


if __name__ == "__main__":
    main()

"""Tables and an HTML page from the raw results of `render_study.py` (reads results only).

Writes `results/render/report.md` (MSE and relMSE against each scene's reference, at equal
samples and equal time, with the speed-up over the power heuristic), one flip-book per scene
and budget (`results/render/<scene>-<budget>.html`, as `paper_report.py`'s: flip methods with
1-9, error maps and alpha/weight layers with `e`, exposure, synchronized zoom, crops;
`flipbook.py`) and `results/render/index.html`, which links them.

Usage: python experiments/render_report.py [--results results/render]
"""

import argparse
import html
import json
from pathlib import Path

import numpy as np
from flipbook import write_flipbook
from paper_report import technique_layers

from jaxmis import io
from jaxmis.render.output import read_exr

BUDGETS = ("equal-spp", "equal-time")
RELMSE_EPS = 1e-2  # relMSE = mean((x - ref)^2 / (ref^2 + eps))


def errors(image: np.ndarray, reference: np.ndarray) -> dict:
    diff2 = (image - reference) ** 2
    return {"mse": float(diff2.mean()),
            "relmse": float((diff2 / (reference**2 + RELMSE_EPS)).mean()),
            "mean_difference": float(image.mean() - reference.mean())}


def scene_rows(folder: Path) -> tuple[list[dict], dict]:
    """The scene's rows (one per budget and method) and `{budget: flip-book views}`."""
    reference = read_exr(folder / "reference.exr")["RGB"]
    rows, views = [], {}
    for budget in BUDGETS:
        for path in sorted((folder / budget).glob("*.exr")):
            stats = json.loads(path.with_name(path.name + ".json").read_text())
            channels = read_exr(path)
            image = channels["RGB"]
            row = {"scene": folder.name, "budget": budget, "method": path.stem,
                   "strategy": stats["strategy"], "techniques": stats["techniques"],
                   "light_selection": stats["light_selection"], "spp": stats["spp"],
                   "seconds": stats["wall_seconds"], "nonfinite": stats["nonfinite_samples"],
                   **errors(image, reference)}
            rows.append(row)
            views.setdefault(budget, []).append((row["relmse"], path.stem, {
                "image": image, "layers": technique_layers(channels),
                "caption": f"{budget}: {','.join(row['techniques'])}, {row['spp']} spp, "
                           f"relMSE {row['relmse']:.3g}"}))
    return rows, {"reference": reference, "spp": json.loads(
        (folder / "reference.exr.json").read_text())["spp"], "views": views}


def flipbooks(results: Path, scene: str, data: dict) -> list[Path]:
    """One flip-book per budget: the methods from the lowest relMSE up."""
    reference = data["reference"]
    h, w = reference.shape[:2]
    c = max(8, min(h, w) // 4)
    crops = [(w // 2 - c // 2, h // 2 - c // 2, c, c), (w // 8, h // 8, c, c)]
    pages = []
    for budget, views in data["views"].items():
        path = results / f"{scene}-{budget}.html"
        write_flipbook(path, f"{scene}: {budget}", reference,
                       {name: view for _, name, view in sorted(views, key=lambda v: v[0])},
                       crops=crops, notes_html=f"<p>{html.escape(scene)} at {budget}, "
                       f"against the reference ({data['spp']} spp).</p>")
        pages.append(path)
    return pages


def markdown(rows: list[dict]) -> str:
    out = ["# Render study: error against the reference", "",
           f"relMSE = mean((x − ref)² / (ref² + {RELMSE_EPS})). 'vs power' = the baseline's "
           "relMSE divided by the method's (above 1: better than the power heuristic).", ""]
    for scene in dict.fromkeys(r["scene"] for r in rows):
        for budget in BUDGETS:
            sel = [r for r in rows if r["scene"] == scene and r["budget"] == budget]
            if not sel:
                continue
            base = next((r for r in sel if r["method"] in ("power", "power-uniform")), sel[0])
            out += [f"## {scene}, {budget}", "",
                    "| method | strategy | techniques | selection | spp | s | MSE | relMSE "
                    "| vs power | mean diff |", "|" + "---|" * 10]
            for r in sorted(sel, key=lambda r: r["relmse"]):
                out.append(f"| {r['method']} | {r['strategy']} | {','.join(r['techniques'])} | "
                           f"{r['light_selection']} | {r['spp']} | {r['seconds']:.1f} | "
                           f"{r['mse']:.3g} | {r['relmse']:.3g} | "
                           f"{base['relmse'] / r['relmse']:.2f}× | {r['mean_difference']:+.2e} |")
            out.append("")
    return "\n".join(out)


def index(pages: list[Path]) -> str:
    links = "".join(f"<li><a href='{html.escape(p.name)}'>{html.escape(p.stem)}</a></li>"
                    for p in pages)
    return ("<!doctype html><meta charset=utf-8><title>jaxmis render study</title>"
            "<h1>jaxmis render study</h1><p>One flip-book per scene and budget; the tables: "
            f"<a href='report.md'>report.md</a>.</p><ul>{links}</ul>")


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--results", type=Path, default=Path("results/render"))
    args = parser.parse_args()
    rows, pages = [], []
    for folder in sorted(p for p in args.results.iterdir() if (p / "reference.exr").exists()):
        scene_table, data = scene_rows(folder)
        rows += scene_table
        pages += flipbooks(args.results, folder.name, data)
    if not rows:
        raise SystemExit(f"no results under {args.results}: run experiments/render_study.py")
    io.write_text(args.results / "report.md", markdown(rows))
    io.write_text(args.results / "index.html", index(pages))
    io.write_json(args.results / "errors.json", rows)
    print(markdown(rows))


if __name__ == "__main__":
    main()

"""Tables and an HTML page from the raw results of `render_study.py` (reads results only).

Writes `results/render/report.md` (MSE and relMSE against each scene's reference, at equal
samples and equal time, with the speed-up over the power heuristic) and
`results/render/index.html` (each method's image and its relative-error map beside the
reference).

Usage: python experiments/render_report.py [--results results/render]
"""

import argparse
import html
import json
from pathlib import Path

import imageio.v3 as iio
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from jaxmis import io  # noqa: E402
from jaxmis.render.output import read_exr, tonemap_srgb  # noqa: E402

BUDGETS = ("equal-spp", "equal-time")
RELMSE_EPS = 1e-2  # relMSE = mean((x - ref)^2 / (ref^2 + eps))


def errors(image: np.ndarray, reference: np.ndarray) -> dict:
    diff2 = (image - reference) ** 2
    return {"mse": float(diff2.mean()),
            "relmse": float((diff2 / (reference**2 + RELMSE_EPS)).mean()),
            "mean_difference": float(image.mean() - reference.mean())}


def _png(path: Path, pixels: np.ndarray) -> str:
    with io.atomic_path(path) as tmp:
        iio.imwrite(tmp, pixels, extension=".png")
    return path.name


def _error_png(path: Path, image, reference) -> str:
    rel = np.mean(np.abs(image - reference), -1) / (np.mean(reference, -1) + 1e-2)
    rgba = plt.get_cmap("inferno")(np.clip(rel, 0, 1))
    return _png(path, np.round(rgba[..., :3] * 255).astype(np.uint8))


def scene_rows(folder: Path, images: Path) -> tuple[list[dict], str]:
    reference = read_exr(folder / "reference.exr")["RGB"]
    ref_stats = json.loads((folder / "reference.exr.json").read_text())
    rows = []
    for budget in BUDGETS:
        for path in sorted((folder / budget).glob("*.exr")):
            stats = json.loads(path.with_name(path.name + ".json").read_text())
            image = read_exr(path)["RGB"]
            tag = f"{folder.name}-{budget}-{path.stem}"
            rows.append({"scene": folder.name, "budget": budget, "method": path.stem,
                         "strategy": stats["strategy"], "techniques": stats["techniques"],
                         "light_selection": stats["light_selection"], "spp": stats["spp"],
                         "seconds": stats["wall_seconds"],
                         "nonfinite": stats["nonfinite_samples"],
                         **errors(image, reference),
                         "png": _png(images / f"{tag}.png", tonemap_srgb(image)),
                         "err_png": _error_png(images / f"{tag}-err.png", image, reference)})
    ref_png = _png(images / f"{folder.name}-reference.png", tonemap_srgb(reference))
    return rows, ref_png + f"|{ref_stats['spp']}"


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


def page(rows: list[dict], references: dict) -> str:
    parts = ["<!doctype html><meta charset=utf-8><title>jaxmis render study</title>",
             "<style>body{font-family:sans-serif} figure{display:inline-block;margin:4px;"
             "text-align:center;font-size:12px} img{width:192px;image-rendering:pixelated}"
             "</style><h1>jaxmis render study</h1>"
             "<p>Each method: the image, then |x − ref| / (ref + 0.01) (black 0, yellow ≥ 1).</p>"]
    for scene, ref in references.items():
        png, spp = ref.split("|")
        for budget in BUDGETS:
            sel = [r for r in rows if r["scene"] == scene and r["budget"] == budget]
            parts.append(f"<h2>{html.escape(scene)} — {budget}</h2>")
            parts.append(f"<figure><img src='images/{png}'><figcaption>reference "
                         f"({spp} spp)</figcaption></figure>")
            for r in sorted(sel, key=lambda r: r["relmse"]):
                cap = html.escape(f"{r['method']}: relMSE {r['relmse']:.3g}, {r['spp']} spp")
                parts.append(f"<figure><img src='images/{r['png']}'><img "
                             f"src='images/{r['err_png']}'><figcaption>{cap}</figcaption>"
                             "</figure>")
    return "\n".join(parts)


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--results", type=Path, default=Path("results/render"))
    args = parser.parse_args()
    rows, references = [], {}
    for folder in sorted(p for p in args.results.iterdir() if (p / "reference.exr").exists()):
        scene_table, references[folder.name] = scene_rows(folder, args.results / "images")
        rows += scene_table
    if not rows:
        raise SystemExit(f"no results under {args.results}: run experiments/render_study.py")
    io.write_text(args.results / "report.md", markdown(rows))
    io.write_text(args.results / "index.html", page(rows, references))
    io.write_json(args.results / "errors.json", rows)
    print(markdown(rows))


if __name__ == "__main__":
    main()

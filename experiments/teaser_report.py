"""The tables and flip-book of `teaser_study.py`'s raw results (reads results only).

Writes `<results>/report.md`: relMSE against the reference (its own error, from the spread
of its chunks, subtracted; as `paper_report.py`), mean ± standard error over the seeds, at
equal samples and at equal time, the ratios of the done-criteria (delta-method standard
errors), and the share of pixels whose optimal α of a technique is negative; and
`<results>/teaser.html`, a flip-book (`flipbook.py`) of the seed-0 images with their error
maps and α / weight layers.

Usage: python experiments/teaser_report.py [--results results/teaser]
"""

import argparse
import html
import json
import math
from pathlib import Path

import numpy as np
from flipbook import write_flipbook
from paper_report import Reference, fmt, image_of, mean_se, ratio, technique_layers

from jaxmis import io as jio

FLIPBOOK = ("power AU", "optimal AU", "balance AU", "progressive AU", "optimal BAU",
            "single area@trained floor 0.1", "single area@uniform", "power BA uniform")


def summarize(folder: Path, ref: Reference) -> dict:
    files = sorted(p for p in folder.glob("seed*") if p.suffix in (".exr", ".npy"))
    errs, walls, spps = [], [], []
    for f in files:
        errs.append(ref.errors(image_of(f)[0])["relmse"])
        meta = json.loads(f.with_name(f.name + ".json").read_text())
        walls.append(meta["wall_seconds"])
        spps.append(meta["spp"])
    return {"relmse": mean_se(errs), "seconds": float(np.mean(walls)),
            "spp": float(np.mean(spps)), "seeds": len(files), "first": files[0],
            "all": errs}


def collect(results: Path) -> dict:
    ref = Reference(results / "reference")
    out = {"study": json.loads((results / "study.json").read_text()), "reference": ref}
    for budget in ("equal-spp", "equal-time"):
        folder = results / budget
        out[budget] = {p.name: summarize(p, ref) for p in sorted(folder.iterdir())
                       if p.is_dir()} if folder.is_dir() else {}
    if out["equal-time"]:
        out["equal-time"].setdefault("optimal AU", out["equal-spp"]["optimal AU"])
    return out


def paired(base: dict, method: dict) -> tuple[float, float]:
    """Mean ± standard error over the seeds of base's relMSE / method's, seed by seed
    (same seed: same trained pmf and camera samples, so the seeds' common error cancels)."""
    return mean_se([b / m for b, m in zip(base["all"], method["all"])])


def optimum_lines(results: Path) -> list[str]:
    """The exact per-point variances of `teaser_optimum.py`, if it ran."""
    path = results / "optimum.json"
    if not path.exists():
        return []
    d = json.loads(path.read_text())
    r = d["power_over_optimal"]
    alpha_u = [row["alpha_over_F"][1] for row in d["rows"]]
    return [f"- exact per-point variances for the seed-0 trained pmf (`teaser_optimum.py`, "
            f"{d['pixels']} random lit pixels' centres, quadrature over the lights): power / "
            f"optimal variance {r['pooled']:.2f} pooled over the points (median "
            f"{r['median']:.2f}, range {r['min']:.2f}-{r['max']:.2f}); the exact α of "
            f"area@uniform is {min(alpha_u):+.3f} to {max(alpha_u):+.3f} of the pixel value "
            f"({sum(a < 0 for a in alpha_u)} of {len(alpha_u)} negative)."]


def negative_alpha(first: Path) -> dict:
    """Per technique: the share of lit pixels whose α (channel mean) is below 0."""
    _, channels = image_of(first)
    lit = channels["RGB"].mean(-1) > 0
    return {k.removeprefix("alpha."): float(np.mean(v.mean(-1)[lit] < 0))
            for k, v in channels.items() if k.startswith("alpha.")}


def table(rows: dict, base: str) -> list[str]:
    lines = ["| method | seeds | spp | s | relMSE | relMSE of " + base + " / method |",
             "|---|---|---|---|---|---|"]
    for name, r in sorted(rows.items(), key=lambda kv: kv[1]["relmse"][0]):
        gain = ratio(rows[base]["relmse"], r["relmse"])
        lines.append(f"| {name} | {r['seeds']} | {r['spp']:.0f} | {r['seconds']:.2f} | "
                     f"{fmt(r['relmse'])} | {fmt(gain, 3)} |")
    return lines


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", type=Path,
                        default=Path(__file__).resolve().parents[1] / "results" / "teaser")
    args = parser.parse_args()
    data = collect(args.results)
    spp, time = data["equal-spp"], data["equal-time"]
    settings = data["study"]["settings"]
    gain = ratio(spp["power AU"]["relmse"], spp["optimal AU"]["relmse"])
    singles = {k: v for k, v in spp.items() if k.startswith("single")}
    best_single = min(singles, key=lambda k: singles[k]["relmse"][0])
    best = min(spp, key=lambda k: spp[k]["relmse"][0])
    over_single = ratio(singles[best_single]["relmse"], spp[best]["relmse"])
    fixed = args.results.with_name(args.results.name + "-fixed-camera")
    fixed_lines = []
    if (fixed / "study.json").exists():
        f = collect(fixed)["equal-spp"]
        fixed_lines = [f"- fixed camera sample per pixel (`--fixed-camera`, own reference: no "
                       f"footprint variance): power AU {fmt(f['power AU']['relmse'])}, "
                       f"optimal AU {fmt(f['optimal AU']['relmse'])}, ratio per seed "
                       f"{fmt(paired(f['power AU'], f['optimal AU']), 3)}."]
    lines = [
        "# The teaser: trained + uniform light selection, optimal MIS against power", "",
        f"Scene `{data['study']['scene']}` (experiments/teaser_scene.py), "
        f"{settings['resolution']}, {settings['spp']} spp (one sample of each technique per "
        f"pixel per pass), {settings['seeds']} seeds. Trained selection: "
        f"{settings['training']} discarded training passes, {settings['tile']}-pixel tiles, "
        "floor 0 unless the method says otherwise (AU = area@trained + area@uniform, SU = "
        "spherical@trained + spherical@uniform, B = bsdf). relMSE = mean over pixels of "
        "(x − ref)² / (ref² + 0.01) against a "
        f"{data['reference'].chunks}-chunk reference ({settings['ref_spp']} spp; its own "
        f"relMSE {data['reference'].own_relmse:.2g} subtracted); mean ± standard error over "
        "the seeds; ratios with delta-method standard errors. Walls include the training "
        "passes and the final solve; shared 2-core machine.", "",
        "## Done criteria", "",
        f"- optimal AU vs power AU at {settings['spp']} spp: relMSE ratio **{fmt(gain, 3)}** "
        f"(power {fmt(spp['power AU']['relmse'])}, optimal {fmt(spp['optimal AU']['relmse'])}; "
        "the paper's teaser: 9.6×); per seed: "
        + ", ".join(f"{p / o:.2f}" for p, o in zip(spp["power AU"]["all"],
                                                   spp["optimal AU"]["all"]))
        + f" (mean ± se of the per-seed ratios {fmt(paired(spp['power AU'], spp['optimal AU']), 3)}"
        "; the seeds' common error, e.g. of their trained pmfs, cancels in these).",
        *optimum_lines(args.results), *fixed_lines,
        f"- best configuration `{best}` against the best single technique `{best_single}`: "
        f"{fmt(over_single, 3)}× lower relMSE.",
    ]
    if "mitsuba" in time and "power AU" in time:
        lines.append(
            f"- equal time ({data['study']['time_budget']['seconds']:.2f} s, the wall of "
            f"optimal AU at {settings['spp']} spp): optimal AU vs power AU "
            f"{fmt(ratio(time['power AU']['relmse'], time['optimal AU']['relmse']), 3)}, vs "
            f"Mitsuba 3 direct ({time['mitsuba']['spp']:.0f} spp) "
            f"{fmt(ratio(time['mitsuba']['relmse'], time['optimal AU']['relmse']), 3)}.")
    negative = negative_alpha(spp["optimal AU"]["first"])
    lines += ["- negative α (optimal AU, seed 0): share of lit pixels with α < 0: "
              + ", ".join(f"{k} {v:.1%}" for k, v in negative.items()) + ".", "",
              f"## Equal samples ({settings['spp']} spp)", "", *table(spp, "power AU"), "",
              *(["## Equal time", "", *table(time, "power AU"), ""] if time else [])]
    jio.write_text(args.results / "report.md", "\n".join(lines))
    views = {}
    for name in FLIPBOOK + ("mitsuba",):
        r = (time if name == "mitsuba" else spp).get(name)
        if r is None:
            continue
        image, channels = image_of(r["first"])
        views[name] = {"image": image, "layers": technique_layers(channels),
                       "caption": f"relMSE {fmt(r['relmse'])} over {r['seeds']} seeds"
                       + (" (equal time)" if name == "mitsuba" else f", {r['spp']:.0f} spp")}
    ref = data["reference"].image
    h, w = ref.shape[:2]
    c = max(8, min(h, w) // 4)
    write_flipbook(args.results / "teaser.html", "teaser: trained + uniform light selection",
                   ref, views, crops=[(w // 2 - c // 2, h // 2, c, c), (w // 8, h // 2, c, c)],
                   notes_html=f"<p>{html.escape(data['study']['scene'])}: seed-0 images at "
                   f"{settings['spp']} spp (Mitsuba: equal time); α layers of the optimal "
                   "strategies per technique (negative where blue).</p>")
    print(args.results / "report.md")
    if not math.isfinite(gain[0]):
        raise SystemExit("no finite ratio: check the results")


if __name__ == "__main__":
    main()

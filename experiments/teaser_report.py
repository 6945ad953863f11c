"""The tables and flip-book of `teaser_study.py`'s raw results (reads results only).

Writes `<results>/report.md`: relMSE and MSE against the reference (its own error, from the
spread of its chunks, subtracted; as `paper_report.py`), mean ± standard error over the
seeds, at equal samples and (if `teaser_study.py --step equal-time` ran) at equal time, the
ratios of the done-criteria (per-seed ratios and delta-method standard errors), the share of
pixels whose optimal α of a technique is negative, and the exact optima of
`teaser_optimum.py` (`optimum.json`, `optimum-grid.json`; `--film`'s `optimum-film-*.json`
and `optimum-jittered-*.json` here and in the `<results>-fixed-camera` sibling, each with
its renders) if present; and
`<results>/teaser.html`, a flip-book (`flipbook.py`) of the seed-0 images with their error
maps and α / weight layers.

With `teaser_footprint.py`'s results (`--footprint`, default `results/teaser-footprint`), the
report adds their table; a `--results` folder with an equal-time run alone gets the
equal-time lines and table.

Usage: python experiments/teaser_report.py [--results results/teaser] [--footprint DIR]
"""

import argparse
import html
import json
import math
from pathlib import Path

import numpy as np
from scipy.ndimage import binary_dilation
from flipbook import write_flipbook
from paper_report import EPS, Reference, fmt, image_of, mean_se, ratio, technique_layers
from teaser_scene import emitter_pixels, teaser_hall

from jaxmis import io as jio

FLIPBOOK = ("power AU", "optimal AU", "balance AU", "progressive AU", "fan AU", "optimal BAU",
            "power SU", "optimal SU", "optimal AU training 128 floor 0.1",
            "power AU training 128 floor 0.1", "single area@trained floor 0.1",
            "single area@uniform", "power BA uniform")
#: (label, power method, optimal method) of the per-seed ratio lines
PAIRS = (("area pair (AU)", "power AU", "optimal AU"),
         ("spherical pair (SU)", "power SU", "optimal SU"),
         ("AU, tiles of 8", "power AU tile 8", "optimal AU tile 8"),
         ("AU, floor 0.1", "power AU floor 0.1", "optimal AU floor 0.1"),
         ("AU, 128 training passes", "power AU training 128", "optimal AU training 128"),
         ("AU, 128 training passes, floor 0.1", "power AU training 128 floor 0.1",
          "optimal AU training 128 floor 0.1"),
         ("AU, 512 training passes, floor 0.1", "power AU training 512 floor 0.1",
          "optimal AU training 512 floor 0.1"))


#: `relmse_shaded` also leaves out the pixels this close (in pixels) to one that sees a light:
#: a jittered camera ray still hits the light there now and then (the 4 x 4 grid of
#: `emitter_pixels` misses it), an error common to every light technique (seeds 0-3 of
#: 128 passes, floor 0.1, true densities: relMSE 0.22 in that ring for power and optimal
#: alike, 344 of 65196 pixels, which pulls the image's power / optimal from 4.0 to 2.7)
LIGHT_RING = 1


class TeaserReference(Reference):
    """`Reference` with, over the pixels that see no emitter directly
    (`teaser_scene.emitter_pixels`), the MSE (the paper's error measure) and `relmse_shaded`
    (the relMSE without those pixels and their `LIGHT_RING`) beside the image's relMSE."""

    def __init__(self, folder: Path, scene: str):
        super().__init__(folder)
        if scene != "teaser-hall":
            raise SystemExit(f"{folder}: scene {scene!r}, expected 'teaser-hall'")
        h, w = self.image.shape[:2]
        lights = emitter_pixels(teaser_hall(w, h))
        self.shaded = ~lights
        self.away = ~binary_dilation(lights, iterations=LIGHT_RING)
        chunks = np.stack([np.load(p) for p in sorted(folder.glob("chunk*.npy"))])
        var = chunks.var(0, ddof=1) / len(chunks)
        self.own_mse = float(np.mean(var[self.shaded]))
        self.own_relmse_away = float(np.mean((var / (self.image**2 + EPS))[self.away]))

    def errors(self, image: np.ndarray) -> dict:
        d2 = (image - self.image) ** 2
        return super().errors(image) | {
            "mse": float(np.mean(d2[self.shaded])) - self.own_mse,
            "relmse_shaded": float(np.mean((d2 / (self.image**2 + EPS))[self.away]))
            - self.own_relmse_away}


def summarize(folder: Path, ref: Reference) -> dict:
    files = sorted(p for p in folder.glob("seed*") if p.suffix in (".exr", ".npy"))
    errs, walls, spps = [], [], []
    for f in files:
        errs.append(ref.errors(image_of(f)[0]))
        meta = json.loads(f.with_name(f.name + ".json").read_text())
        walls.append(meta["wall_seconds"])
        spps.append(meta["spp"])
    return {"relmse": mean_se([e["relmse"] for e in errs]),
            "mse": mean_se([e["mse"] for e in errs]), "seconds": float(np.mean(walls)),
            "spp": float(np.mean(spps)), "seeds": len(files), "first": files[0],
            "all": [e["relmse"] for e in errs], "all_mse": [e["mse"] for e in errs],
            "relmse_shaded": mean_se([e["relmse_shaded"] for e in errs]),
            "all_shaded": [e["relmse_shaded"] for e in errs]}


def collect(results: Path) -> dict:
    timed = results / "equal-time.json"
    timed = json.loads(timed.read_text()) if timed.exists() else None
    if (results / "study.json").exists():
        study = json.loads((results / "study.json").read_text())
    elif timed:  # an equal-time run alone (`teaser_study.py --step equal-time`)
        study = timed
    else:
        raise SystemExit(f"{results}: neither study.json nor equal-time.json (run "
                         "experiments/teaser_study.py)")
    ref = TeaserReference(results / "reference", study["scene"])
    out = {"study": study, "reference": ref, "equal-time.json": timed}
    for budget in ("equal-spp", "equal-time"):
        folder = results / budget
        out[budget] = {p.name: summarize(p, ref) for p in sorted(folder.iterdir())
                       if p.is_dir()} if folder.is_dir() and (
            budget == "equal-spp" or out["equal-time.json"]) else {}
    return out


def paired(base: dict, method: dict, key="all") -> tuple[float, float]:
    """Mean ± standard error over the seeds of base's error / method's, seed by seed
    (same seed: same trained pmf and camera samples, so the seeds' common error cancels)."""
    return mean_se([b / m for b, m in zip(base[key], method[key])])


def pair_lines(rows: dict, budget: str) -> list[str]:
    """Power / optimal for every pair of `PAIRS` that ran: relMSE and MSE, per seed."""
    lines = []
    for label, power, optimal in PAIRS:
        if power in rows and optimal in rows:
            p, o = rows[power], rows[optimal]
            lines.append(
                f"- {label}, {budget}: power / optimal relMSE "
                f"{fmt(ratio(p['relmse'], o['relmse']), 3)} (per seed {fmt(paired(p, o), 3)}: "
                + ", ".join(f"{a / b:.2f}" for a, b in zip(p["all"], o["all"]))
                + f"); MSE {fmt(ratio(p['mse'], o['mse']), 3)} (per seed "
                f"{fmt(paired(p, o, 'all_mse'), 3)}); relMSE away from the lights "
                f"(`LIGHT_RING`) {fmt(ratio(p['relmse_shaded'], o['relmse_shaded']), 3)} "
                f"(per seed {fmt(paired(p, o, 'all_shaded'), 3)}: "
                + ", ".join(f"{a / b:.2f}" for a, b in zip(p["all_shaded"], o["all_shaded"]))
                + ").")
    return lines


def optimum_lines(results: Path) -> list[str]:
    """The exact per-point variances of `teaser_optimum.py`, if it ran."""
    path = results / "optimum.json"
    if not path.exists():
        return []
    d = json.loads(path.read_text())
    r = d["power_over_optimal"]
    alpha_u = [row["alpha_over_F"][1] for row in d["rows"]]
    lines = [f"- exact per-point variances for the seed-0 trained pmf (`teaser_optimum.py`, "
             f"{d['pixels']} random lit pixels' centres, quadrature over the lights): power / "
             f"optimal variance {r['pooled']:.2f} pooled over the points (median "
             f"{r['median']:.2f}, range {r['min']:.2f}-{r['max']:.2f}); the exact α of "
             f"area@uniform is {min(alpha_u):+.3f} to {max(alpha_u):+.3f} of the pixel value "
             f"({sum(a < 0 for a in alpha_u)} of {len(alpha_u)} negative)."]
    grid = results / "optimum-grid.json"
    if grid.exists():
        g = json.loads(grid.read_text())
        lines += ["", f"### Exact optimum by trained pmf ({g['pixels']} lit pixel centres, "
                  "seed-0 pmfs; `teaser_optimum.py --grid`; simulated: the direct "
                  f"estimator at {g['settings']['spp']} passes, "
                  f"{g['settings']['simulate']} simulated renders per point)", "",
                  "| pmf | floor | power / optimal pooled | as relMSE | median | range | "
                  "balance / optimal | trained alone / optimal | α(uniform) < 0 | power / "
                  "direct, simulated, split densities | true densities |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for row in g["grid"]:
            r = row["power_over_optimal"]
            alone = row["trained_alone_over_optimal_pooled"]
            sim = row.get("power_over_simulated_direct_pooled_relmse")
            lines.append(f"| {row['pmf']} | {row['floor']:g} | {r['pooled']:.2f} | "
                         f"{r['pooled_relmse']:.2f} | "
                         f"{r['median']:.2f} | {r['min']:.2f}-{r['max']:.1f} | "
                         f"{row['balance_over_optimal_pooled']:.2f} | "
                         + (f"{alone:.2f}" if alone is not None else "biased (pmf 0)")
                         + f" | {row['negative_alpha_uniform']} of {g['pixels']} | "
                         + " | ".join(f"{sim[mode]:.2f}" if sim else "" for mode in
                                      ("split", "true")) + " |")
    return lines


def film_lines(folder: Path) -> list[str]:
    """The exact optima of `teaser_optimum.py --film` in `folder` (`optimum-film-*.json`:
    every pixel, fixed camera; `optimum-jittered-*.json`: a stratified sample of pixels,
    jittered camera), each against the renders it was compared with."""
    lines = []
    for path in sorted(folder.glob("optimum-film-*.json")) + sorted(
            folder.glob("optimum-jittered-*.json")):
        d = json.loads(path.read_text())
        s, exact = d["settings"], d["exact"]
        seeds = len(exact["shaded"])
        where = (f"one random pixel of every {d['block']}x{d['block']} block ({d['pixels']} "
                 f"that see no light; equal weights), its footprint by {d['sub_rays']} "
                 "jittered-camera rays (the pmf is constant on a pixel: the same formulas "
                 "with F and R averaged over them)" if "block" in d else
                 f"every pixel's fixed camera ray (the fixed-camera renders'; {d['pixels']} "
                 "pixels)")
        lines += ["", f"### Exact optimum, {'jittered sample' if 'block' in d else 'film'}: "
                  f"{s['pair']}, {s['training']} training passes, tile {s['tile']}, floor "
                  f"{s['floor']:g} (`teaser_optimum.py --film`, {path.name})", "",
                  f"At {where}, quadrature over the lights, the trained pmfs of seeds "
                  f"0-{seeds - 1}; per-pixel variance at {s['spp']} spp over (value² + "
                  "0.01), pooled as the relMSE; mean ± se over the pmfs. Shaded: the pixels "
                  "that see no light (`emitter_pixels`). Renders: their errors ("
                  + ("against the study's reference, its own error subtracted"
                     if "block" in d else "against the exact values") + ") at those pixels, "
                  "per seed." + ("" if "render" in d else " No renders compared."), "",
                  "| pixels | count | exact power / optimal | balance / optimal | trained "
                  "alone / optimal | uniform alone / optimal | render power / optimal | "
                  "optimal render / exact | power render / exact | share of optimal's "
                  "render error |", "|---|---|---|---|---|---|---|---|---|---|"]
        for region, rows in exact.items():
            cells = [fmt(mean_se([r[k] for r in rows]), 3)
                     if all(math.isfinite(r[k]) for r in rows) else "biased (pmf 0)"
                     for k in ("power_over_optimal", "balance_over_optimal",
                               "alone 0_over_optimal", "alone 1_over_optimal")]
            render = d.get("render", {}).get(region)
            cells += [fmt(mean_se(render[k]), 3) if render else "" for k in (
                "power_over_optimal", "optimal_render_over_exact", "power_render_over_exact")]
            cells.append(f"{render['optimal_relmse_share']:.0%}"
                         if render and "optimal_relmse_share" in render else "")
            count = d["set_sizes"].get(region, int(0.01 * d["set_sizes"]["shaded"]))
            lines.append(f"| {region} | {count} | " + " | ".join(cells) + " |")
        for name, c in d.get("check", {}).items():
            if isinstance(c, dict):  # (the others: the sample's size and seed)
                lines.append(f"- check, {name}: render error / exact variance "
                             f"{c['ratio']:.3f} over {c['terms']} pixel-seeds, z = "
                             f"{c['z']:+.2f}" + (" (|z| < 3 expected)." if name.startswith(
                                 "power") else " (optimal's estimator: its excess)."))
    return lines


def negative_alpha(first: Path) -> dict:
    """Per technique: the share of lit pixels whose α (channel mean) is below 0."""
    _, channels = image_of(first)
    lit = channels["RGB"].mean(-1) > 0
    return {k.removeprefix("alpha."): float(np.mean(v.mean(-1)[lit] < 0))
            for k, v in channels.items() if k.startswith("alpha.")}


def table(rows: dict, base: str) -> list[str]:
    lines = ["| method | seeds | spp | s | relMSE | relMSE of " + base + " / method | MSE | "
             "MSE of " + base + " / method |", "|---|---|---|---|---|---|---|---|"]
    for name, r in sorted(rows.items(), key=lambda kv: kv[1]["relmse"][0]):
        gain = ratio(rows[base]["relmse"], r["relmse"])
        gain_mse = ratio(rows[base]["mse"], r["mse"])
        lines.append(f"| {name} | {r['seeds']} | {r['spp']:.0f} | {r['seconds']:.2f} | "
                     f"{fmt(r['relmse'])} | {fmt(gain, 3)} | {fmt(r['mse'])} | "
                     f"{fmt(gain_mse, 3)} |")
    return lines


def equal_time_lines(data: dict) -> list[str]:
    timed, rows = data["equal-time.json"], data["equal-time"]
    if not timed:
        return ["- equal time: not run (`teaser_study.py --step equal-time`, on a quiet "
                "machine)."]
    lines = []
    for pair, budget in timed["time_budgets"].items():
        optimal = rows[budget["of"]]
        def gain(name):
            away = ratio(rows[name]["relmse_shaded"], optimal["relmse_shaded"])
            return (f"{fmt(ratio(rows[name]['relmse'], optimal['relmse']), 3)} (away from the "
                    f"lights {fmt(away, 3)})")

        parts = [f"{name.split()[0]} {gain(name)}"
                 for name in rows if name.endswith(f" {pair}") and name != budget["of"]]
        if pair == "AU" and "mitsuba" in rows:
            parts.append(f"Mitsuba 3 direct ({rows['mitsuba']['spp']:.0f} spp, uniform "
                         f"selection) {gain('mitsuba')}")
        lines.append(f"- equal time, {pair} ({budget['seconds']:.2f} s, the mean wall of "
                     f"{budget['of']} at {budget['at_spp']} spp, training included): relMSE "
                     f"of method / {budget['of']}: " + ", ".join(parts) + ".")
    return lines


def footprint_lines(path: Path) -> list[str]:
    """The table of `teaser_footprint.py`'s `footprint.json`, if it ran."""
    if not path.exists():
        return []
    d = json.loads(path.read_text())
    s = d["settings"]
    lines = ["", "## The pixel footprint's share (`teaser_footprint.py`)", "",
             f"The centred {s['window']:g} of the image (its own film: the field of view "
             f"narrowed around it, the same rays per pixel), {s['spp']} spp, {s['seeds']} seeds, "
             f"AU with trained floor {s['floor']:g}, {s['densities']} densities; tiles and "
             "training passes scaled to the same screen area and training samples per tile; "
             f"own reference per row ({s['ref_spp']} spp). Power / optimal relMSE, the ratio of "
             "the seeds' means and the mean ± se of the per-seed ratios:", "",
             "| resolution | pixel area (256² = 1) | camera | tile | training | pixels | "
             "power relMSE | optimal relMSE | ratio of means | per seed |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for row in d["rows"]:
        p, o = (mean_se(row["relmse"][k]) for k in ("power", "optimal"))
        lines.append(f"| {row['resolution']}² | {(256 / row['resolution']) ** 2:.4g} | "
                     f"{row['camera']} | {row['selection_tile']} | "
                     f"{row['selection_training']} | {row['pixels']} | {fmt(p)} | {fmt(o)} | "
                     f"{row['ratio_of_means']:.2f} | {fmt(tuple(row['ratio_per_seed']), 3)} |")
    return lines


def equal_time_report(results: Path, data: dict, footprint: Path) -> None:
    """`report.md` of an equal-time run alone (no equal-spp results under `results`)."""
    settings, time = data["study"]["settings"], data["equal-time"]
    lines = ["# The teaser at equal time", "",
             f"Scene `{data['study']['scene']}`, {settings['resolution']}, optimal at "
             f"{settings['spp']} spp sets each pair's budget; {settings['seeds']} seeds; "
             f"trained selection {settings['training']} passes, tiles of {settings['tile']}, "
             f"floor 0, {settings.get('densities', 'split')} densities. relMSE over all pixels "
             "(and away from the lights: see `LIGHT_RING`), against the "
             f"{data['reference'].chunks}-chunk "
             "reference (its own error subtracted).", "", *equal_time_lines(data), "",
             *table(time, "power AU"), *footprint_lines(footprint)]
    jio.write_text(results / "report.md", "\n".join(lines))
    print(results / "report.md")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    root = Path(__file__).resolve().parents[1]
    parser.add_argument("--results", type=Path, default=root / "results" / "teaser")
    parser.add_argument("--footprint", type=Path, default=root / "results" / "teaser-footprint",
                        help="teaser_footprint.py's results (its table is added if present)")
    args = parser.parse_args()
    data = collect(args.results)
    spp, time = data["equal-spp"], data["equal-time"]
    settings = data["study"]["settings"]
    footprint = args.footprint / "footprint.json"
    if not spp:
        return equal_time_report(args.results, data, footprint)
    if ("power AU" not in spp or "optimal AU" not in spp  # a run of some methods (`--only`)
            or not any(k.startswith("single") for k in spp)):
        base = next(k for k in spp if k.startswith("power"))
        lines = [f"# The teaser: {', '.join(spp)}", "",
                 f"Scene `{data['study']['scene']}`, {settings['resolution']}, "
                 f"{settings['spp']} spp, trained selection {settings['training']} passes, "
                 f"tiles of {settings['tile']}, {settings.get('densities', 'split')} "
                 f"densities{', fixed camera' if settings.get('fixed_camera') else ''}.", "",
                 *pair_lines(spp, f"{settings['spp']} spp"), "", *table(spp, base),
                 *film_lines(args.results)]
        jio.write_text(args.results / "report.md", "\n".join(lines))
        return print(args.results / "report.md")
    gain = ratio(spp["power AU"]["relmse"], spp["optimal AU"]["relmse"])
    singles = {k: v for k, v in spp.items() if k.startswith("single")}
    best_single = min(singles, key=lambda k: singles[k]["relmse"][0])
    best = min(spp, key=lambda k: spp[k]["relmse"][0])
    over_single = ratio(singles[best_single]["relmse"], spp[best]["relmse"])
    fixed = args.results.with_name(args.results.name + "-fixed-camera")
    fixed_lines = []
    if (fixed / "study.json").exists():
        fixed_lines = pair_lines(collect(fixed)["equal-spp"],
                                 "fixed camera sample per pixel (`--fixed-camera`, own "
                                 "reference: no footprint variance)")
    lines = [
        "# The teaser: trained + uniform light selection, optimal MIS against power", "",
        f"Scene `{data['study']['scene']}` (experiments/teaser_scene.py), "
        f"{settings['resolution']}, {settings['spp']} spp (one sample of each technique per "
        f"pixel per pass), {settings['seeds']} seeds. Trained selection: "
        f"{settings['training']} discarded training passes, {settings['tile']}-pixel tiles, "
        "floor 0 unless the method says otherwise (AU = area@trained + area@uniform, SU = "
        "spherical@trained + spherical@uniform, B = bsdf). relMSE = mean over all pixels of "
        "(x − ref)² / (ref² + 0.01), MSE = mean of (x − ref)² (the paper's measure) "
        "over the pixels that see no light directly, relMSE away from the lights = the "
        f"relMSE over those pixels less a {LIGHT_RING}-pixel ring around them (where a "
        "jittered camera ray still hits a light now and then: an error common to all), "
        f"against a {data['reference'].chunks}-chunk reference ({settings['ref_spp']} spp; its own "
        f"relMSE {data['reference'].own_relmse:.2g} subtracted); mean ± standard error over "
        "the seeds; ratios with delta-method standard errors. Walls include the training "
        "passes and the final solve; shared 2-core machine unless said otherwise.", "",
        "## Done criteria", "",
        f"- optimal AU vs power AU at {settings['spp']} spp: relMSE ratio **{fmt(gain, 3)}** "
        f"(power {fmt(spp['power AU']['relmse'])}, optimal {fmt(spp['optimal AU']['relmse'])}; "
        "the paper's teaser: 9.6×); per-seed ratios below (the seeds' common error, e.g. of "
        "their trained pmfs, cancels in these).",
        *pair_lines(spp, f"{settings['spp']} spp"),
        *optimum_lines(args.results), *fixed_lines,
        f"- best configuration `{best}` against the best single technique `{best_single}`: "
        f"{fmt(over_single, 3)}× lower relMSE.",
        *equal_time_lines(data),
    ]
    negative = negative_alpha(spp["optimal AU"]["first"])
    lines += ["- negative α (optimal AU, seed 0): share of lit pixels with α < 0: "
              + ", ".join(f"{k} {v:.1%}" for k, v in negative.items()) + ".", "",
              f"## Equal samples ({settings['spp']} spp)", "", *table(spp, "power AU"), "",
              *(["## Equal time", "", *table(time, "power AU"), ""]
                if "power AU" in time else []), *footprint_lines(footprint),
              *film_lines(args.results), *(film_lines(fixed) if fixed.is_dir() else [])]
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

"""Tables, the claim-by-claim report and flip-books from `paper_study.py`'s raw results.

Errors against each variant's reference (the mean of its chunks), per render:
- relMSE = mean over pixels and channels of (x - ref)² / (ref² + 1e-2), minus the reference's
  own contribution mean(var_ref / (ref² + 1e-2)) (var_ref from the spread of its chunks);
- median pixel error = median over the lit pixels (reference > 0) of the channel mean of
  |x - ref| / sqrt(ref² + 1e-2).
Over seeds: mean ± standard error. Ratios of means carry delta-method standard errors.

The decomposition (`fixed-camera`, `unoccluded` variants) splits a method's relMSE into the
pixel footprint (full − fixed-camera: the variance of the pixel's integrand over the camera
jitter, the same for every unbiased weighting, so no MIS weight removes it), visibility
(fixed-camera − unoccluded) and the unoccluded directional integrand (unoccluded).

Writes `<results>/report.md`, `<results>/index.html` and `<results>/<scene>.html` (flip-books,
checked with `experiments/check_html.py`).

Usage: python experiments/paper_report.py [--results results/paper]
"""

import argparse
import html
import json
import math
from pathlib import Path

import numpy as np
from flipbook import write_flipbook

from jaxmis import io as jio
from jaxmis.render.output import read_exr

EPS = 1e-2
SP, US, BSP = "spherical,parallel", "area,spherical", "bsdf,spherical,parallel"
SHORT = {SP: "S+P", US: "U+S", BSP: "B+S+P", "bsdf,spherical": "B+S",
         "bsdf,area,spherical": "B+U+S"}


class Reference:
    def __init__(self, folder: Path):
        chunks = np.stack([np.load(p) for p in sorted(folder.glob("chunk*.npy"))])
        self.image = chunks.mean(0)
        self.chunks = len(chunks)
        var = chunks.var(0, ddof=1) / len(chunks)
        self.own_relmse = float(np.mean(var / (self.image**2 + EPS)))

    def errors(self, image: np.ndarray) -> dict:
        d = image - self.image
        rel = np.abs(d) / np.sqrt(self.image**2 + EPS)
        lit = np.any(self.image > 0, -1)  # the background would make every median 0
        return {"relmse": float(np.mean(d**2 / (self.image**2 + EPS))) - self.own_relmse,
                "median": float(np.median(rel.mean(-1)[lit]))}


def image_of(path: Path) -> tuple[np.ndarray, dict]:
    if path.suffix == ".npy":
        return np.load(path), {}
    channels = read_exr(path)
    return channels["RGB"], channels


def mean_se(values) -> tuple[float, float]:
    v = np.asarray(values, float)
    return float(v.mean()), float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else math.nan


def ratio(a, b) -> tuple[float, float]:
    """(mean_a / mean_b, its delta-method standard error) from (mean, se) pairs."""
    r = a[0] / b[0]
    return r, abs(r) * math.hypot(a[1] / a[0], b[1] / b[0])


def collect(results: Path) -> dict:
    """scene -> variant -> budget -> techniques -> method -> summary over seeds."""
    out = {}
    for study_file in sorted(results.glob("*/study.json")):
        scene_dir = study_file.parent
        study = json.loads(study_file.read_text())
        scene = out.setdefault(scene_dir.name, {"study": study})
        for variant in study["variants"]:
            ref = Reference(scene_dir / variant / "reference")
            scene.setdefault("references", {})[variant] = ref
            for budget_dir in sorted(p for p in (scene_dir / variant).iterdir()
                                     if p.name.startswith("equal-")):
                for runs in sorted({p.parent for p in budget_dir.rglob("seed*.*")
                                    if p.suffix in (".exr", ".npy")}):
                    rel = runs.relative_to(budget_dir).parts
                    techniques, method = (rel if len(rel) == 2 else ("mitsuba", rel[0]))
                    files = sorted(p for p in runs.glob("seed*") if p.suffix in (".exr", ".npy"))
                    errs, walls, spps = [], [], []
                    for f in files:
                        errs.append(ref.errors(image_of(f)[0]))
                        meta = json.loads(f.with_name(f.name + ".json").read_text())
                        walls.append(meta["wall_seconds"])
                        spps.append(meta["spp"])
                    scene.setdefault(variant, {}).setdefault(budget_dir.name, {}).setdefault(
                        techniques, {})[method] = {
                        "relmse": mean_se([e["relmse"] for e in errs]),
                        "median": mean_se([e["median"] for e in errs]),
                        "seconds": float(np.mean(walls)), "spp": float(np.mean(spps)),
                        "seeds": len(files), "first": files[0]}
    return out


def fmt(ms, digits=3) -> str:
    m, s = ms
    return f"{m:.{digits}g} ± {s:.1g}" if math.isfinite(s) else f"{m:.{digits}g}"


def budget_table(scene: dict, budget: str) -> list[str]:
    rows = scene["full"].get(budget, {})
    lines = ["| techniques | method | spp | s | relMSE | × vs power (same set) | median err |",
             "|---|---|---|---|---|---|---|"]
    for techniques, by_method in rows.items():
        base = by_method.get("power") or rows.get(scene["study"]["technique_sets"][0],
                                                  {}).get("power")
        for method, r in by_method.items():
            gain = ratio(base["relmse"], r["relmse"]) if base else (math.nan, math.nan)
            lines.append(f"| {SHORT.get(techniques, techniques)} | {method} | {r['spp']:.0f} | "
                         f"{r['seconds']:.2f} | {fmt(r['relmse'])} | {fmt(gain, 2)} | "
                         f"{fmt(r['median'])} |")
    return lines


def decomposition(scene: dict) -> dict:
    """techniques -> method -> {footprint, visibility, directional, full} relMSE means."""
    out = {}
    for techniques in scene.get("unoccluded", {}).get("equal-spp", {}):
        for method in scene["unoccluded"]["equal-spp"][techniques]:
            (full, _), fixed, unocc = (scene[v]["equal-spp"][techniques][method]["relmse"]
                                       for v in ("full", "fixed-camera", "unoccluded"))
            out.setdefault(techniques, {})[method] = {
                "full": full, "footprint": full - fixed[0], "visibility": fixed[0] - unocc[0],
                "directional": unocc[0], "fixed": fixed[0], "fixed_se": fixed[1],
                "directional_se": unocc[1]}
    return out


def decomposition_table(dec: dict) -> list[str]:
    lines = ["| techniques | method | full | footprint | visibility | directional | "
             "footprint share |", "|---|---|---|---|---|---|---|"]
    for techniques, by_method in dec.items():
        for method, d in by_method.items():
            lines.append(f"| {SHORT.get(techniques, techniques)} | {method} | {d['full']:.3g} | "
                         f"{d['footprint']:.3g} | {d['visibility']:.3g} | "
                         f"{d['directional']:.3g} | {d['footprint'] / d['full']:.0%} |")
    return lines


def gain(scene, budget, techniques, method, base="power", variant="full"):
    rows = scene.get(variant, {}).get(budget, {}).get(techniques, {})
    if method not in rows or base not in rows:
        return None
    return ratio(rows[base]["relmse"], rows[method]["relmse"])


def best_single(scene, budget, techniques):
    rows = scene["full"].get(budget, {}).get(techniques, {})
    singles = {m: r for m, r in rows.items() if m.startswith("single-")}
    if not singles:
        return None, None
    name = min(singles, key=lambda m: singles[m]["relmse"][0])
    return name, ratio(singles[name]["relmse"], rows["optimal"]["relmse"])


def lower_bound(base: float, value: float, se: float) -> str:
    """`base / value`, or a lower bound where `value` is within two standard errors of 0
    (the reference's own error subtracted, a near-exact estimator's relMSE is noise)."""
    if value > 2 * se:
        return f"{base / value:.3g}×"
    return f"≥ {base / (max(value, 0.0) + 2 * se):.3g}× (its relMSE is within 2 se of 0)"


def selection_gains(results: Path) -> dict | None:
    """Equal-time relMSE means of `selection_study.py`'s methods (its errors.json), if run."""
    path = results.parent / "selection" / "errors.json"
    if not path.exists():
        return None
    rows = [r for r in json.loads(path.read_text()) if r["budget"] == "equal-time"]
    return {m: mean_se([r["relmse"] for r in rows if r["method"] == m])
            for m in dict.fromkeys(r["method"] for r in rows)}


def horizon_rows(results: Path) -> list[dict]:
    path = results.parent / "horizon" / "horizon.json"
    return json.loads(path.read_text())["rows"] if path.exists() else []


def claims(data: dict, results: Path) -> list[str]:
    """The paper's claims, each with our number and the measured reason for a difference."""
    g = lambda x: "n/a" if x is None else f"{x[0]:.2f}× ± {x[1]:.2f}"  # noqa: E731
    lines = ["| claim (paper) | scene | ours | why it differs (measured) |", "|---|---|---|---|"]
    for name, scene in data.items():
        if SP not in scene["full"].get("equal-time", {}):
            continue
        dec = decomposition(scene).get(SP, {})
        why = ""
        if "power" in dec and "optimal" in dec:
            p, o = dec["power"], dec["optimal"]
            why = (f"pixel footprint {p['footprint'] / p['full']:.0%} of power's relMSE (no "
                   f"weighting removes it); with a fixed camera sample optimal gains "
                   f"{lower_bound(p['fixed'], o['fixed'], o['fixed_se'])}, with visibility off "
                   f"too {lower_bound(p['directional'], o['directional'], o['directional_se'])}")
        single, single_gain = best_single(scene, "equal-time", SP)
        lines += [
            f"| optimal S+P vs power: 10× (dining room) at equal time | {name} | "
            f"{g(gain(scene, 'equal-time', SP, 'optimal'))} (equal spp "
            f"{g(gain(scene, 'equal-spp', SP, 'optimal'))}) | {why} |",
            f"| optimal S+P vs best single technique: 3.4× | {name} | {g(single_gain)} "
            f"(best single: {single}) | |",
            f"| progressive S+P vs power: 3–5.5× | {name} | "
            f"{g(gain(scene, 'equal-time', SP, 'progressive'))} | |",
            f"| S+P spans the diffuse integrand on any orientation, U+S only near parallel | "
            f"{name} | optimal vs power, equal spp: U+S "
            f"{g(gain(scene, 'equal-spp', US, 'optimal'))}, S+P "
            f"{g(gain(scene, 'equal-spp', SP, 'optimal'))} | |"]
    cut = [r for r in horizon_rows(results) if r["cut"]]
    above = [r for r in horizon_rows(results) if not r["cut"]]
    if cut and above:
        span = lambda rs: (f"{min(r['power'] / r['optimal'] for r in rs):.3g}–"  # noqa: E731
                           f"{max(r['power'] / r['optimal'] for r in rs):.3g}×")
        lines.append(
            "| (supplement) the S+P combination approximates the unoccluded integrand | one "
            f"point, quadrature | power / optimal variance {span(above)} with the light above "
            f"the tangent plane, {span(cut)} where the plane cuts it | parallel's projection "
            "diverges at the horizon and f has a kink there: `horizon_study.py` |")
    sel = selection_gains(results)
    sel_text = ("" if not sel else "; ".join(f"{m} {fmt(v)}" for m, v in sel.items()))
    lines.append(
        "| staircase: optimal with trained + uniform light selection as two techniques, 8.9× "
        "vs power | many-lights | not run as such: jaxmis selects lights with one pmf per "
        "render (trained selection is a mode, not a technique). Equal-time relMSE by "
        f"selection: {sel_text or 'run selection_study.py'} | the gain comes from the trained "
        "pmf, not from the weights |")
    return lines


def mitsuba_table(data: dict) -> list[str]:
    lines = ["| scene | budget s | Mitsuba spp | Mitsuba relMSE | best jaxmis (set, method) | "
             "its relMSE | Mitsuba / jaxmis |", "|---|---|---|---|---|---|---|"]
    for name, scene in data.items():
        rows = scene["full"].get("equal-time", {})
        mi = rows.get("mitsuba", {}).get("mitsuba")
        ours = {(t, m): r for t, by in rows.items() if t != "mitsuba" for m, r in by.items()
                if m.startswith("optimal") or m in ("progressive", "trained")}
        if not mi or not ours:
            continue
        best = min(ours, key=lambda k: ours[k]["relmse"][0])
        r = ratio(mi["relmse"], ours[best]["relmse"])
        lines.append(f"| {name} | {scene['study']['time_budget']['seconds']:.2f} | "
                     f"{mi['spp']:.0f} | {fmt(mi['relmse'])} | {SHORT.get(best[0], best[0])} "
                     f"{best[1]} | {fmt(ours[best]['relmse'])} | {fmt(r, 2)} |")
    return lines


def technique_layers(channels: dict) -> dict:
    """The per-technique layers of an EXR (`alpha.<technique>` of the optimal strategies,
    `weight.<technique>` of the heuristics), channel-averaged."""
    return {k.replace(".", " "): v.mean(-1) if v.ndim == 3 else v
            for k, v in sorted(channels.items()) if k.startswith(("alpha.", "weight."))}


def flipbook(results: Path, name: str, scene: dict, variant="full", budget="equal-time") -> Path:
    """A flip-book of one variant and budget: the first technique set's methods, the other
    sets' optimal, Mitsuba; seed-0 images, error maps, alpha/weight layers."""
    rows = scene[variant][budget]
    sets = scene["study"]["technique_sets"]
    views = {}
    picks = [(sets[0], m) for m in rows.get(sets[0], {})] + [(t, "optimal") for t in sets[1:]]
    for techniques, method in picks + [("mitsuba", "mitsuba")]:
        r = rows.get(techniques, {}).get(method)
        if r is None:
            continue
        image, channels = image_of(r["first"])
        views[f"{SHORT.get(techniques, techniques)} {method}"] = {
            "image": image, "layers": technique_layers(channels),
            "caption": f"{budget}, relMSE {fmt(r['relmse'])} over {r['seeds']} seeds"}
    ref = scene["references"][variant].image
    h, w = ref.shape[:2]
    c = max(8, min(h, w) // 4)
    crops = [(w // 2 - c // 2, h // 2 - c // 2, c, c), (w // 8, h // 8, c, c)]
    suffix = "" if variant == "full" else f"-{variant}"
    path = results / f"{name}{suffix}.html"
    write_flipbook(path, f"{name} ({variant}): {budget}", ref, views, crops=crops,
                   notes_html=f"<p>{html.escape(name)}, variant {variant}: seed-0 images at "
                   f"{budget}, against this variant's reference.</p>")
    return path


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", type=Path,
                        default=Path(__file__).resolve().parents[1] / "results" / "paper")
    args = parser.parse_args()
    data = collect(args.results)
    lines = ["# The paper's experiment, measured", "",
             "relMSE against each variant's own reference (its own error subtracted), mean ± "
             "standard error over the seeds; ratios > 1: the method beats the baseline. The "
             "decomposition splits a method's relMSE at equal samples into the pixel footprint "
             "(full − fixed-camera: the variance of the pixel's integral over the camera "
             "jitter, the same for every unbiased weighting), visibility (fixed-camera − "
             "unoccluded) and the unoccluded directional part, which is what MIS weights of "
             "these techniques can act on.", "", "## Claims", ""] + claims(data, args.results)
    lines += ["", "## Mitsuba 3 `direct` at equal time", ""] + mitsuba_table(data)
    for name, scene in data.items():
        s = scene["study"]
        lines += ["", f"## {name}", "",
                  f"Resolution {s['settings']['resolution']}, {s['settings']['seeds']} seeds; "
                  f"equal time = {s['time_budget']['seconds']:.2f} s ({s['time_budget']['of']} "
                  f"at {s['time_budget']['at_spp']} spp).", "", "### Equal samples", ""]
        lines += budget_table(scene, "equal-spp")
        lines += ["", "### Equal time", ""] + budget_table(scene, "equal-time")
        dec = decomposition(scene)
        if dec:
            lines += ["", "### Variance decomposition (relMSE at equal samples)", ""]
            lines += decomposition_table(dec)
        pages = [flipbook(args.results, name, scene)]
        if "fixed-camera" in scene:
            pages.append(flipbook(args.results, name, scene, "fixed-camera", "equal-spp"))
        lines += ["", "Flip-books: " + ", ".join(f"[{p.name}]({p.name})" for p in pages)]
    text = "\n".join(lines) + "\n"
    jio.write_text(args.results / "report.md", text)
    links = "".join(f'<li><a href="{html.escape(p.name)}">{html.escape(p.stem)}</a></li>'
                    for p in sorted(args.results.glob("*.html")) if p.name != "index.html")
    jio.write_text(args.results / "index.html",
                   f"<!doctype html><meta charset=utf-8><title>paper study</title>"
                   f"<h1>The paper's experiment</h1><ul>{links}</ul>"
                   f"<pre>{html.escape(text)}</pre>")
    print(text)


if __name__ == "__main__":
    main()

"""Tables of the split-vs-true density study from its raw results (reads only).

Reads `<results>/<scene>/<techniques>/<variant>/<method>/seed<k>.npy` and their sidecars,
as `experiments/density_study.py` writes them. Per pixel, the relative variance over the
seeds, var_seeds(x) / (mean_seeds(x)² + 0.01), mean over channels; a cell is its mean over
the pixels ± its standard error (pixels draw independent random numbers, so their values are
independent), and a ratio to power's is the ratio of the means with its standard error by
the delta method over the pixels (paired: every method renders the same seeds). Time per
pass: wall seconds / spp from the sidecars (compile excluded), the median over seeds of the
paired ratio to power's; equal time = relVar × that ratio (variance ∝ 1 / samples: the
inverse efficiency relative to power's). With `--timings` (the `densities_study.json` of
`benchmarks/bench_densities.py --techniques study`, run on a quiet machine at a larger
film) the time ratios come from there for every scene and technique set it timed; the
table says which source each row uses.
Decomposition (where the variants exist): visibility = fixed-camera − unoccluded,
directional = unoccluded.

Writes `<results>/table.md` and prints it.
Usage: python experiments/density_report.py [--results results/densities]
       [--timings results/bench/densities_study.json]
"""

import argparse
import json
from pathlib import Path

import numpy as np

from jaxmis.io import write_text

EPS = 1e-2
ROOT = Path(__file__).resolve().parents[1]
BASE = "power"


def pixel_relvar(images) -> np.ndarray:
    """Per pixel `[H * W]`: the seeds' variance relative to their mean squared (+ EPS),
    mean over channels."""
    images = np.asarray(images, np.float64)
    rel = images.var(0, ddof=1) / (images.mean(0) ** 2 + EPS)
    return rel.reshape(rel.shape[0] * rel.shape[1], -1).mean(-1)


def ratio_se(a, b) -> tuple[float, float]:
    """mean(a) / mean(b) and its standard error (delta method over paired pixels)."""
    ma, mb = a.mean(), b.mean()
    r = ma / mb
    cov = np.cov(a, b)
    var = (cov[0, 0] / ma**2 + cov[1, 1] / mb**2 - 2 * cov[0, 1] / (ma * mb)) * r**2
    return float(r), float(np.sqrt(max(var, 0.0) / a.size))


def load_cell(folder: Path) -> dict:
    """`{method: (per-pixel relVar, seconds per pass per seed, seeds)}` of one variant."""
    out = {}
    for method_dir in sorted(p for p in folder.iterdir() if p.is_dir()):
        files = sorted(method_dir.glob("seed*.npy"), key=lambda p: int(p.stem[4:]))
        if len(files) < 2:
            continue
        images = [np.load(f) for f in files]
        times = []
        for f in files:
            stats = json.loads(Path(str(f) + ".json").read_text())
            times.append(stats["wall_seconds"] / stats["spp"])
        out[method_dir.name] = (pixel_relvar(images), np.asarray(times), len(files))
    return out


def collect(results: Path) -> dict:
    """`{scene: {techniques: {variant: cell}}}` of every variant folder found."""
    found = {}
    for variant_dir in sorted(results.glob("*/*/*")):
        if variant_dir.is_dir():
            scene, techniques, variant = variant_dir.relative_to(results).parts
            cell = load_cell(variant_dir)
            if BASE in cell:
                found.setdefault(scene, {}).setdefault(techniques, {})[variant] = cell
    return found


def _methods(cell):
    return [BASE] + sorted(m for m in cell if m != BASE)


def _bench_costs(timings: dict | None, scene: str, techniques: str) -> dict | None:
    """The benchmark's median paired time-per-pass ratios to power's for this scene and
    technique set, if it timed them."""
    bench = (timings or {}).get("scenes", {}).get(scene)
    if bench is None or ",".join(bench["techniques"]) != techniques:
        return None
    return bench["median_ratio"]


def _timing_note(timings: dict | None) -> str:
    if not timings:
        return ("time per pass from the study's own renders (tiny films, per-render "
                "overheads included, machine shared)")
    run = timings["run"]["config"]
    loads = [v for r in timings["scenes"].values() for v in r["load"]]
    return (f"time per pass from benchmarks/bench_densities.py (`bench`: {run['resolution']}, "
            f"{run['spp']} spp, {run['rounds']} alternating rounds, median paired ratio; "
            f"1-minute load {min(loads):.2f}-{max(loads):.2f}) where it timed the scene's "
            "set, else from the study's renders (`study`)")


def table(found: dict, results: Path, timings: dict | None = None) -> str:
    meta = {}
    study = results / "study.json"
    if study.exists():
        meta = json.loads(study.read_text())
    load = meta.get("load_average")
    seeds = sorted({c[2] for s in found.values() for t in s.values() for v in t.values()
                    for c in v.values()})
    lines = [f"Split vs true densities: {', '.join(map(str, seeds))} seeds; relVar = per-pixel "
             "variance over the seeds relative to the mean squared (+0.01), mean over pixels ± "
             "its standard error over pixels; ratios to power's with their delta-method "
             "standard error (paired pixels)"
             + (f"; settings {meta['settings']}" if "settings" in meta else "")
             + (f"; load average at start {', '.join(f'{a:.1f}' for a in load)} (2 shared "
                "cores)" if load else "") + ".", ""]
    decomposition = [(s, t, c) for s, sets in found.items() for t, c in sets.items()
                     if "fixed-camera" in c and "unoccluded" in c]
    if decomposition:
        lines += ["### Variance decomposition (visibility = fixed-camera − unoccluded)", "",
                  "| scene | techniques | method | fixed-camera | directional (unoccluded) | "
                  "visibility | visibility / power's |", "|---|---|---|---|---|---|---|"]
        for scene, techniques, c in decomposition:
            fixed, unocc = c["fixed-camera"], c["unoccluded"]
            vis = {m: fixed[m][0] - unocc[m][0] for m in fixed if m in unocc}
            for m in _methods(vis):
                if not np.any(vis[BASE]):  # identical images: nothing but emitters occludes
                    ratio = "— (no occluder: fixed-camera image = unoccluded)"
                else:
                    ratio = "{:.3f} ± {:.3f}".format(*ratio_se(vis[m], vis[BASE]))
                lines.append(f"| {scene} | {techniques} | {m} | {fixed[m][0].mean():.3g} ± "
                             f"{fixed[m][0].std() / np.sqrt(fixed[m][0].size):.2g} | "
                             f"{unocc[m][0].mean():.3g} | {vis[m].mean():.3g} | {ratio} |")
        lines.append("")
    lines += ["### Equal spp and equal time (the `full` variant where rendered, else "
              "`fixed-camera`)", "",
              f"Equal time = relVar ratio × time-per-pass ratio (lower is better); "
              f"{_timing_note(timings)}.", "",
              "| scene | techniques | method | relVar equal spp | ratio to power | "
              "time/pass ratio to power | ratio to power at equal time |",
              "|---|---|---|---|---|---|---|"]
    for scene, sets in found.items():
        for techniques, c in sets.items():
            variant = "full" if "full" in c else "fixed-camera"
            if variant not in c:
                continue
            cell = c[variant]
            base_rel, base_time, _ = cell[BASE]
            bench = _bench_costs(timings, scene, techniques)
            for m in _methods(cell):
                rel, times, _ = cell[m]
                r, se = ratio_se(rel, base_rel)
                if bench is not None and m in bench:
                    cost, source = bench[m], "bench"
                else:
                    cost, source = float(np.median(times / base_time)), "study"
                lines.append(f"| {scene} | {techniques} | {m} | {rel.mean():.3g} ± "
                             f"{rel.std() / np.sqrt(rel.size):.2g} | {r:.3f} ± {se:.3f} | "
                             f"{cost:.2f} ({source}) | {r * cost:.3f} |")
    return "\n".join(lines) + "\n"


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", type=Path, default=ROOT / "results" / "densities")
    parser.add_argument("--timings", type=Path, help="benchmarks/bench_densities.py "
                        "--techniques study's densities_study.json (quiet machine)")
    args = parser.parse_args()
    timings = json.loads(args.timings.read_text()) if args.timings else None
    text = table(collect(args.results), args.results, timings)
    write_text(args.results / "table.md", text)
    print(text)


if __name__ == "__main__":
    main()

"""Time per pass of true densities (`RenderConfig.densities='true'`) against split, for the
power heuristic and the optimal estimator, in one run: the cost of the light samples'
closest hits and of every light's crossing densities at every sample (issue 21's
done-criterion: true at most 1.25x power's time per pass on the validation scenes).

Per scene and round, `power` and `optimal` with split and true densities each render
`--spp` passes (warm: round 0 compiles and is discarded; compile time is never in the wall
time), in an order that reverses every round, so that load drifts hit every method alike.
The table gives power's median time per pass and, per method, the median over rounds of
the paired ratio to power's time in the same round (and its range); `true / split` is
`power-true / power` (the extra intersections alone) and `optimal-true / optimal`; each row
names the 1-minute load average before and after the scene.

Scenes: the validation scenes (`tests/scenes/*_v05.xml`, `box_area_v3.xml`; bsdf + the light
technique Mitsuba uses, at `--resolution`), the built-in `room` (Embree path), `tilted` and
`boards-horizon` (bsdf, spherical, parallel, at `--resolution`), and the hard test scenes
(32x32, in-kernel). `--techniques study` takes instead the first technique set of
`experiments/density_study.py` per scene and renders every scene at `--resolution`, so
that `experiments/density_report.py --timings` can turn that study's equal-spp variances
into equal time (relVar × time per pass, both relative to power's). Run it on a quiet
machine (load < 0.5): the table says the load.

`--rounds 0` only compiles every kernel (JAX's persistent cache keeps them), so that a timed
run on a quiet machine later spends no time compiling.

Writes `results/bench/densities.{json,md}` (`densities_study.*` with `--techniques study`;
atomically).
Usage: python benchmarks/bench_densities.py [--rounds 6] [--resolution 256x256] [--spp 16]
       [--scenes box_area_v3 room ...] [--techniques mitsuba|study]
"""

import argparse
import dataclasses
import os
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the hard scenes
sys.path.insert(0, str(ROOT / "experiments"))

import density_study  # noqa: E402
import hard_scenes as HS  # noqa: E402
from validate_mitsuba import light_technique  # noqa: E402

from jaxmis.io import run_metadata, write_json, write_text  # noqa: E402
from jaxmis.mitsuba import load_scene  # noqa: E402
from jaxmis.render.builtin import builtin_scene  # noqa: E402
from jaxmis.render.render import RenderConfig, render  # noqa: E402

METHODS = {"power": ("power", "split"), "optimal": ("optimal", "split"),
           "power-true": ("power", "true"), "optimal-true": ("optimal", "true")}
VALIDATION = ("box_area_v3", "meshlight_v05", "spheres_v05", "veach_v05")
BUILTIN = ("room", "tilted", "boards-horizon")
SCENES = VALIDATION + BUILTIN + tuple(HS.SCENES)
LIMIT = 1.25  # the done-criterion on the validation scenes


def _resized(scene, width: int, height: int):
    return dataclasses.replace(scene, sensor=dataclasses.replace(scene.sensor, width=width,
                                                                 height=height))


def scene_and_techniques(name: str, width: int, height: int, sets: str = "mitsuba"):
    if sets == "study":
        techniques = density_study.SETS.get(name, density_study.SETS["polygon"])[0]
        return (_resized(density_study.load(name, width, height), width, height),
                tuple(techniques.split(",")))
    if name in VALIDATION:
        scene = _resized(load_scene(ROOT / "tests" / "scenes" / f"{name}.xml"), width, height)
        return scene, ("bsdf", light_technique(scene, "auto")[0])
    if name in BUILTIN:
        return builtin_scene(name, width=width, height=height), ("bsdf", "spherical", "parallel")
    return HS.SCENES[name](), HS.TECHNIQUES[name][:3]


def pass_times(scene, techniques, rounds: int, spp: int, bar, **config):
    """Seconds per pass of every method in METHODS, `rounds` alternating rounds after one
    warm-up round (compiles), and the last render's stats; None for rounds 0 (compile only)."""
    times = {m: [] for m in METHODS}
    for r in range(rounds + 1):
        for method in (list(METHODS) if r % 2 else list(METHODS)[::-1]):
            strategy, densities = METHODS[method]
            cfg = RenderConfig(strategy=strategy, techniques=techniques, spp=spp, seed=r,
                               densities=densities, **config)
            stats = render(scene, cfg, progress=False).stats
            if r:
                times[method].append(stats["wall_seconds"] / stats["spp"])
            bar.update(1)
    return (times, stats) if rounds else None


def bench(scene, techniques, rounds: int, spp: int, bar) -> dict:
    timed = pass_times(scene, techniques, rounds, spp, bar)
    if timed is None:
        return None
    times, stats = timed
    t = {m: np.asarray(v) for m, v in times.items()}
    ratios = {m: t[m] / t["power"] for m in METHODS}
    ratios["true / split (power)"] = t["power-true"] / t["power"]
    ratios["true / split (optimal)"] = t["optimal-true"] / t["optimal"]
    return {"techniques": techniques, "seconds_per_pass": times,
            "paired_ratios": {k: v.tolist() for k, v in ratios.items()},
            "median_ratio": {k: float(np.median(v)) for k, v in ratios.items()},
            "intersection": stats["intersection"], "pixels": stats["resolution"]}


def table(record) -> str:
    a = record["run"]["config"]
    columns = ("optimal", "power-true", "optimal-true", "true / split (optimal)")
    lines = [f"Time per pass, {a['spp']} spp per render, {a['rounds']} alternating rounds "
             "(compile excluded): power's median ms/pass, and per method the median over "
             "rounds of the paired ratio to power's time in the same round [min-max]. "
             f"Done-criterion: optimal-true <= {LIMIT}x power on the validation scenes.", "",
             "| scene | path | pixels | techniques | power ms/pass | "
             + " | ".join(columns) + " | optimal-true <= 1.25x | load before → after |",
             "|---|---|---|---|---|" + "---|" * len(columns) + "---|---|"]
    for name, r in record["scenes"].items():
        cells = [f"{r['median_ratio'][c]:.2f} [{min(r['paired_ratios'][c]):.2f}-"
                 f"{max(r['paired_ratios'][c]):.2f}]" for c in columns]
        ok = r["median_ratio"]["optimal-true"] <= LIMIT
        verdict = ("yes" if ok else "**no**") if name in VALIDATION else ("(yes)" if ok
                                                                          else "(no)")
        lines.append(f"| {name} | {r['intersection']} | {r['pixels'][0]}x{r['pixels'][1]} | "
                     f"{','.join(r['techniques'])} | "
                     f"{1e3 * np.median(r['seconds_per_pass']['power']):.1f} | "
                     + " | ".join(cells) + f" | {verdict} | {r['load'][0]:.1f} → "
                     f"{r['load'][1]:.1f} |")
    return "\n".join(lines) + "\n"


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--resolution", default="256x256")
    parser.add_argument("--spp", type=int, default=16)
    parser.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    parser.add_argument("--techniques", choices=("mitsuba", "study"), default="mitsuba",
                        help="bsdf + Mitsuba's light technique (validation scenes; the "
                        "done-criterion) or density_study.py's first set per scene, every "
                        "scene at --resolution (for density_report.py --timings)")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "bench")
    args = parser.parse_args()
    width, height = (int(v) for v in args.resolution.split("x"))
    stem = "densities" if args.techniques == "mitsuba" else "densities_study"
    record = {"run": run_metadata(seed=0, config=vars(args) | {"out": str(args.out)}),
              "scenes": {}}
    with tqdm(total=len(args.scenes) * (args.rounds + 1) * len(METHODS), unit="render") as bar:
        for name in args.scenes:
            bar.set_description(name)
            scene, techniques = scene_and_techniques(name, width, height, args.techniques)
            before = os.getloadavg()[0]
            result = bench(scene, techniques, args.rounds, args.spp, bar)
            if not args.rounds:
                continue
            record["scenes"][name] = result | {"load": (before, os.getloadavg()[0])}
            write_json(args.out / f"{stem}.json", record)
    if not args.rounds:
        print("--rounds 0: the kernels are compiled (and in the persistent cache); no timings")
        return
    write_text(args.out / f"{stem}.md", table(record))
    print(table(record))


if __name__ == "__main__":
    main()

"""Time per pass of true densities (`RenderConfig.densities='true'`) against split, power and
optimal, in one run: the cost of the light samples' closest hits and of every light's
crossing densities at every sample.

Per scene and round, `power` and `optimal` with split and true densities render `--spp`
passes (warm: compile excluded), in an order that alternates between rounds; the table gives
each method's fastest time per pass over the rounds and its ratio to power's (split) fastest
(on a shared machine the minimum is what load least disturbs), and the median over rounds of
the paired ratios. Scenes: `room` (Embree path), `tilted`, `boards-horizon` and the hard test scenes
(in-kernel).

Writes `results/bench/densities.{json,md}` (atomically).
Usage: python benchmarks/bench_densities.py [--rounds 4] [--resolution 128x96] [--spp 16]
"""

import argparse
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the hard scenes

import hard_scenes as HS  # noqa: E402

from jaxmis.io import run_metadata, write_json, write_text  # noqa: E402
from jaxmis.render.builtin import builtin_scene  # noqa: E402
from jaxmis.render.render import RenderConfig, render  # noqa: E402

METHODS = {"power": ("power", "split"), "optimal": ("optimal", "split"),
           "power-true": ("power", "true"), "optimal-true": ("optimal", "true")}
SCENES = ("room", "tilted", "boards-horizon", "occluded", "stacked", "glossy",
          "sphere_horizon")
TECHNIQUES = {"sphere_horizon": ("bsdf", "area", "spherical")}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--resolution", default="128x96")
    parser.add_argument("--spp", type=int, default=16)
    parser.add_argument("--scenes", nargs="+", default=list(SCENES))
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "bench")
    args = parser.parse_args()
    width, height = (int(v) for v in args.resolution.split("x"))
    record = {"run": run_metadata(seed=0, config=vars(args) | {"out": str(args.out)}),
              "load_average_start": os.getloadavg(), "scenes": {}}
    for name in args.scenes:
        scene = (HS.SCENES[name]() if name in HS.SCENES
                 else builtin_scene(name, width=width, height=height))
        techniques = TECHNIQUES.get(name, ("bsdf", "spherical", "parallel"))
        times = {m: [] for m in METHODS}
        for r in range(args.rounds + 1):  # round 0 warms up (compiles)
            for method in (list(METHODS) if r % 2 else list(METHODS)[::-1]):
                strategy, densities = METHODS[method]
                cfg = RenderConfig(strategy=strategy, techniques=techniques, spp=args.spp,
                                   seed=r, densities=densities)
                stats = render(scene, cfg, progress=False).stats
                if r:
                    times[method].append(stats["wall_seconds"] / stats["spp"])
        ratios = {m: float(np.median(np.asarray(t) / np.asarray(times["power"])))
                  for m, t in times.items()}
        fastest = {m: float(np.min(t) / np.min(times["power"])) for m, t in times.items()}
        record["scenes"][name] = {"techniques": techniques, "seconds_per_pass": times,
                                  "median_ratio_to_power": ratios,
                                  "fastest_ratio_to_power": fastest,
                                  "intersection": stats["intersection"],
                                  "pixels": stats["resolution"]}
        print(name, {m: f"{fastest[m]:.3f} ({v:.3f})" for m, v in ratios.items()}, flush=True)
    record["load_average_end"] = os.getloadavg()
    lines = [f"Time per pass, {args.spp} spp, fastest of {args.rounds} alternating rounds (its "
             "ratio to power's fastest; in brackets the median of the paired ratios); load "
             f"average {record['load_average_start'][0]:.1f} at start, "
             f"{record['load_average_end'][0]:.1f} at the end (2 shared cores).", "",
             "| scene | path | pixels | " + " | ".join(f"{m} ms/pass" for m in METHODS)
             + " |", "|---|---|---|" + "---|" * len(METHODS)]
    for name, r in record["scenes"].items():
        cells = [f"{1e3 * np.min(r['seconds_per_pass'][m]):.1f}: "
                 f"{r['fastest_ratio_to_power'][m]:.2f} ({r['median_ratio_to_power'][m]:.2f})"
                 for m in METHODS]
        lines.append(f"| {name} | {r['intersection']} | {r['pixels'][0]}x{r['pixels'][1]} | "
                     + " | ".join(cells) + " |")
    write_json(args.out / "densities.json", record)
    write_text(args.out / "densities.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

"""Time per pass of true densities against split as the lights grow: the cost of every
light's crossing densities at every sample (`integrator.light_crossings`, linear in the
lights), which sets `integrator.TRUE_DENSITIES_MAX_LIGHTS`.

Scenes: the teaser hall (`experiments/teaser_scene.py`, 20 lights) and variants with its
lights replaced by 32 and 64 (`--lights`) ceiling lights of the same size on a grid of the
four bays and the front hall, radiances spread over 3.5 orders of magnitude as in the hall.
Techniques `area@uniform,area@power` (the teaser's pair without the training passes),
strategies power and optimal, both intersection paths (`--paths`; beyond
`TRUE_DENSITIES_MAX_LIGHTS` the Embree path only, where Embree enumerates each ray's
crossed lights: `prepare.CROSSINGS_MAX_HITS`). Per scene, path and
round, the four methods (power/optimal x split/true) render `--spp` passes in an order that
reverses every round (round 0 compiles and is discarded); the table gives split's median
ms/pass and the median over rounds of the paired ratio true / split, with its range, and
the 1-minute load average before and after.

`--rounds 0` only compiles (JAX's persistent cache keeps the kernels for a timed run).

Writes `results/bench/true_lights.{json,md}` (atomically).
Usage: python benchmarks/bench_true_lights.py [--lights 20 32 64] [--rounds 4]
       [--resolution 64x64] [--spp 8] [--paths kernel embree]
"""

import argparse
import dataclasses
import os
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "experiments")]  # this checkout's jaxmis

import teaser_scene as TS  # noqa: E402
from bench_densities import METHODS, pass_times  # noqa: E402

from jaxmis.geometry.mesh import rectangle  # noqa: E402
from jaxmis.geometry.transform import compose, rotate, scale, translate  # noqa: E402
from jaxmis.io import run_metadata, write_json, write_text  # noqa: E402
from jaxmis.render.bsdf import diffuse  # noqa: E402
from jaxmis.render.integrator import TRUE_DENSITIES_MAX_LIGHTS  # noqa: E402
from jaxmis.render.scene import AreaEmitter, Shape  # noqa: E402

TECHNIQUES = ("area@uniform", "area@power")
LIMIT = 1.25  # true may cost at most this much more per pass than split
LIGHT_ROWS_Z = (-3.4, -2.0, 0.0, 1.5)  # two rows per bay, two over the front hall


def hall(num_lights: int, width: int, height: int):
    """The teaser hall, with `num_lights` lights (20: the hall itself; else a multiple of
    16: per bay `num_lights / 16` columns of lights over `LIGHT_ROWS_Z`)."""
    scene = TS.teaser_hall(width, height)
    if num_lights == TS.NUM_LIGHTS:
        return scene
    if num_lights % 16:
        raise SystemExit(f"--lights {num_lights}: expected 20 (the hall) or a multiple of 16")
    columns = num_lights // 16
    offsets = np.linspace(-1.1, 1.1, columns) if columns > 1 else np.zeros(1)
    centers = [(x + dx, TS.HEIGHT - TS.LIGHT_DROP, z) for x in TS.BAYS_X for dx in offsets
               for z in LIGHT_ROWS_Z]
    order = np.random.default_rng(num_lights).permutation(num_lights)
    radiances = 0.5 * 10.0 ** (3.5 * order / (num_lights - 1))
    lights = tuple(
        Shape(material=diffuse(0.0), name=f"light{k}", rectangle=True,
              mesh=rectangle(compose(scale(TS.LIGHT_HALF), rotate(TS.X, 90.0), translate(c))),
              emitter=AreaEmitter(float(r)))
        for k, (c, r) in enumerate(zip(centers, radiances)))
    rest = tuple(s for s in scene.shapes if s.emitter is None)
    return dataclasses.replace(scene, name=f"teaser-hall-{num_lights}", shapes=rest + lights)


def bench(scene, path: str, rounds: int, spp: int, bar) -> dict:
    timed = pass_times(scene, TECHNIQUES, rounds, spp, bar, intersect=path)
    if timed is None:
        return None
    times, stats = timed
    t = {m: np.asarray(v) for m, v in times.items()}
    ratios = {"power": t["power-true"] / t["power"], "optimal": t["optimal-true"] / t["optimal"]}
    return {"seconds_per_pass": times, "paired_ratios": {k: v.tolist() for k, v in ratios.items()},
            "median_ratio": {k: float(np.median(v)) for k, v in ratios.items()},
            "intersection": stats["intersection"]}


def table(record) -> str:
    a = record["run"]["config"]
    lines = [f"True / split time per pass, {a['resolution']}, {a['spp']} spp per render, "
             f"{a['rounds']} alternating rounds (compile excluded), techniques "
             f"{','.join(TECHNIQUES)}: split's median ms/pass and the median paired ratio "
             f"true / split [min-max]; limit {LIMIT}x.", "",
             "| lights | path | power ms/pass | power true/split | optimal ms/pass | "
             "optimal true/split | <= 1.25x | load before → after |",
             "|---|---|---|---|---|---|---|---|"]
    for r in record["scenes"]:
        cells = []
        for m in ("power", "optimal"):
            p = r["paired_ratios"][m]
            cells += [f"{1e3 * np.median(r['seconds_per_pass'][m]):.1f}",
                      f"{r['median_ratio'][m]:.2f} [{min(p):.2f}-{max(p):.2f}]"]
        ok = max(r["median_ratio"].values()) <= LIMIT
        lines.append(f"| {r['lights']} | {r['intersection']} | " + " | ".join(cells)
                     + f" | {'yes' if ok else '**no**'} | {r['load'][0]:.1f} → "
                     f"{r['load'][1]:.1f} |")
    return "\n".join(lines) + "\n"


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--lights", type=int, nargs="+", default=[20, 32, 64])
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--resolution", default="64x64")
    parser.add_argument("--spp", type=int, default=8)
    parser.add_argument("--paths", nargs="+", default=["kernel", "embree"],
                        choices=["kernel", "embree"])
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "bench")
    args = parser.parse_args()
    width, height = (int(v) for v in args.resolution.split("x"))
    record = {"run": run_metadata(seed=0, config=vars(args) | {"out": str(args.out)}),
              "scenes": []}
    runs = [(n, path) for n in args.lights for path in args.paths
            if path == "embree" or n <= TRUE_DENSITIES_MAX_LIGHTS]
    with tqdm(total=len(runs) * (args.rounds + 1) * len(METHODS), unit="render") as bar:
        for n in args.lights:
            scene = hall(n, width, height)
            for path in (path for m, path in runs if m == n):
                bar.set_description(f"{n} lights, {path}")
                before = os.getloadavg()[0]
                result = bench(scene, path, args.rounds, args.spp, bar)
                if result is None:
                    continue
                record["scenes"].append(result | {"lights": n,
                                                  "load": (before, os.getloadavg()[0])})
                write_json(args.out / "true_lights.json", record)
    if not args.rounds:
        print("--rounds 0: compiled (and in the persistent cache); no timings")
        return
    write_text(args.out / "true_lights.md", table(record))
    print(table(record))


if __name__ == "__main__":
    main()

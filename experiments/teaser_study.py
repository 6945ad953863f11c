"""The paper's teaser: light techniques that differ only in their light selection (trained
and uniform), combined by optimal MIS against the power heuristic. Raw results only;
`experiments/teaser_report.py` makes the tables and the flip-book.

Scene: `teaser_scene.teaser_hall` (twenty small lights of very different power in four
partitioned bays). Trained selection (`RenderConfig.selection_*`): `--training` discarded
passes, tiles of `--tile` pixels, floor 0 (the trained pmf alone: allowed next to the
uniform partner) unless a method says otherwise.

1. **Reference**: power with bsdf + spherical@trained (floor 0.1) + spherical@uniform at
   `--ref-spp`, in `REFERENCE_CHUNKS` chunks of distinct seeds (their spread estimates the
   reference's own error, which the report subtracts).
2. **Equal samples** (`--spp`, `--seeds` seeds): every method of `METHODS`; seed 0 with
   layers (alpha of the optimal strategies, weights of the heuristics).
3. **Equal time**: `power` with area@trained,area@uniform for the mean wall time of
   `optimal` with the same techniques at `--spp` (training and final solve included), and
   Mitsuba 3 `direct` (power heuristic, one emitter + one BSDF sample, uniform selection) at
   the spp that fits that time (measured on the warm Mitsuba).

Files under `--out` (default `results/teaser`), each with a JSON sidecar (config, seed):
`reference/chunk<k>.npy`, `equal-spp/<method>/seed<k>.exr`, `equal-time/<method>/seed<k>.exr`,
`equal-time/mitsuba/seed<k>.npy`, `study.json`.

With `--fixed-camera` (one camera sample per pixel, reference included) the footprint's
variance, which no weighting removes, is left out (`--out results/teaser-fixed-camera
--no-equal-time --only 'power AU' 'optimal AU'`).

Usage: python experiments/teaser_study.py [--spp 20] [--seeds 4] [--resolution 256x256]
       [--ref-spp 512] [--tile 4] [--training 8] [--mitsuba auto|off] [--only M ...]
       [--fixed-camera] [--no-equal-time] [--out DIR]
"""

import argparse
from pathlib import Path

import numpy as np
from paper_study import Mitsuba
from teaser_scene import teaser_hall
from tqdm import tqdm
from validate_mitsuba import pick_variant

from jaxmis import io as jio
from jaxmis.estimators import Balance, Optimal, OptimalProgressive, Power, Single
from jaxmis.render.output import write_render
from jaxmis.render.render import RenderConfig, render

ROOT = Path(__file__).resolve().parents[1]
REFERENCE_CHUNKS = 2
AU, SU = ("area@trained", "area@uniform"), ("spherical@trained", "spherical@uniform")
BAU = ("bsdf",) + AU
REFERENCE = (Power(), ("bsdf", "spherical@trained", "spherical@uniform"),
             {"selection_floor": 0.1})
#: name -> (strategy, techniques, trained-selection options beyond the study's)
METHODS = {
    "power AU": (Power(), AU, {}),
    "balance AU": (Balance(), AU, {}),
    "optimal AU": (Optimal(), AU, {}),
    "progressive AU": (OptimalProgressive(), AU, {}),
    "power SU": (Power(), SU, {}),
    "optimal SU": (Optimal(), SU, {}),
    "power BAU": (Power(), BAU, {}),
    "optimal BAU": (Optimal(), BAU, {}),
    "single area@uniform": (Single(), ("area@uniform",), {}),
    # alone, a trained pmf needs a floor (no partner samples the lights it leaves out)
    "single area@trained floor 0.1": (Single(), ("area@trained",), {"selection_floor": 0.1}),
    "power BA uniform": (Power(), ("bsdf", "area@uniform"), {}),
    "power AU floor 0.1": (Power(), AU, {"selection_floor": 0.1}),
    "optimal AU floor 0.1": (Optimal(), AU, {"selection_floor": 0.1}),
    "power AU tile 1": (Power(), AU, {"selection_tile": 1}),
    "optimal AU tile 1": (Optimal(), AU, {"selection_tile": 1}),
    "power AU tile 8": (Power(), AU, {"selection_tile": 8}),
    "optimal AU tile 8": (Optimal(), AU, {"selection_tile": 8}),
}
EQUAL_TIME = {"power AU": METHODS["power AU"], "optimal AU": METHODS["optimal AU"]}


class Study:
    def __init__(self, args):
        self.args, self.out = args, args.out
        self.settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
        width, height = (int(v) for v in args.resolution.split("x"))
        self.scene = teaser_hall(width, height, args.spp)

    def run(self, method, budget: dict, seed: int, path: Path, layers=False) -> dict:
        strategy, techniques, options = method
        trained = {"selection_training": self.args.training, "selection_tile": self.args.tile,
                   "selection_floor": 0.0} | options
        config = RenderConfig(strategy=strategy, techniques=techniques, seed=seed,
                              layers=layers, light_selection="uniform", **budget,
                              camera_jitter=not self.args.fixed_camera,
                              **(trained if any(t.endswith("@trained") for t in techniques)
                                 else {}))
        result = render(self.scene, config, progress=False)
        meta = jio.run_metadata(seed=seed, config=self.settings | {"scene": self.scene.name,
                                                                   **budget})
        write_render(result, path, {"run": meta})
        return result.stats


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--spp", type=int, default=20)
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--resolution", default="256x256")
    parser.add_argument("--ref-spp", type=int, default=512)
    parser.add_argument("--tile", type=int, default=4)
    parser.add_argument("--training", type=int, default=8)
    parser.add_argument("--mitsuba", default="auto",
                        help="Mitsuba variant, 'auto' (llvm_ad_rgb if it runs) or 'off'")
    parser.add_argument("--only", nargs="+", default=None, help="methods to run (default all)")
    parser.add_argument("--fixed-camera", action="store_true",
                        help="one fixed camera sample per pixel (RenderConfig.camera_jitter off, "
                        "the reference too): no footprint variance")
    parser.add_argument("--no-equal-time", dest="equal_time", action="store_false",
                        help="equal samples only (no equal-time power, no Mitsuba)")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "teaser")
    args = parser.parse_args()
    methods = {k: v for k, v in METHODS.items() if args.only is None or k in args.only}
    study = Study(args)
    steps = REFERENCE_CHUNKS + args.seeds * (len(methods) + args.equal_time)
    walls = {}
    with tqdm(total=steps, desc="teaser", unit="render") as bar:
        ref_spp = -(-args.ref_spp // REFERENCE_CHUNKS)
        for k in range(REFERENCE_CHUNKS):
            study.run(REFERENCE, {"spp": ref_spp}, 10_000 + k,
                      args.out / "reference" / f"chunk{k}.npy")
            bar.update(1)
        for name, method in methods.items():
            for seed in range(args.seeds):
                stats = study.run(method, {"spp": args.spp}, seed,
                                  args.out / "equal-spp" / name / f"seed{seed}.exr",
                                  layers=seed == 0)
                walls.setdefault(name, []).append(stats["wall_seconds"])
                bar.update(1)
        seconds = float(np.mean(walls["optimal AU"]))
        for seed in range(args.seeds if args.equal_time else 0):
            study.run(EQUAL_TIME["power AU"], {"time_budget": seconds}, seed,
                      args.out / "equal-time" / "power AU" / f"seed{seed}.exr", layers=seed == 0)
            bar.update(1)
    record = {"scene": study.scene.name, "settings": study.settings,
              "time_budget": {"seconds": seconds, "of": "optimal AU", "at_spp": args.spp},
              "walls_equal_spp": walls}
    if args.mitsuba != "off" and args.equal_time:
        try:
            mitsuba = Mitsuba(pick_variant(args.mitsuba)[0])
        except ImportError:
            mitsuba = None
            print("mitsuba is not installed: no Mitsuba renders")
        if mitsuba is not None:
            record["mitsuba"] = mitsuba.equal_time(study.scene, seconds, args.seeds,
                                                   args.out / "equal-time" / "mitsuba",
                                                   study.settings)
    jio.write_json(args.out / "study.json", record)


if __name__ == "__main__":
    main()

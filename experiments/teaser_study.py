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
2. **Equal samples** (`--step equal-spp`, the default; `--spp`, `--seeds` seeds): every
   method of `METHODS`; seed 0 with layers (alpha of the optimal strategies, weights of the
   heuristics). Writes `study.json`.
3. **Equal time** (`--step equal-time`, a separate run meant for a quiet machine: its walls
   are the result; on the reference of step 1, rendered first if `--out` has none): per
   technique pair of `EQUAL_TIME`, optimal at `--spp` (training and final solve in its
   wall), then the pair's other methods for the mean wall of optimal; Mitsuba 3 `direct` (power heuristic, one emitter + one BSDF sample,
   uniform selection) at the spp that fits optimal AU's time (measured on the warm Mitsuba).
   Writes `equal-time.json`.

Files under `--out` (default `results/teaser`), each with a JSON sidecar (config, seed):
`reference/chunk<k>.npy`, `equal-spp/<method>/seed<k>.exr`, `equal-time/<method>/seed<k>.exr`,
`equal-time/mitsuba/seed<k>.npy`, `study.json`, `equal-time.json`.

With `--fixed-camera` (one camera sample per pixel, reference included) the footprint's
variance, which no weighting removes, is left out (`--out results/teaser-fixed-camera
--only 'power AU' 'optimal AU'`).

Usage: python experiments/teaser_study.py [--step equal-spp|equal-time] [--spp 20] [--seeds 4]
       [--first-seed 0]
       [--resolution 256x256] [--ref-spp 512] [--tile 4] [--training 8] [--densities split]
       [--mitsuba auto|off] [--only M ...] [--fixed-camera] [--out DIR]
"""

import argparse
from pathlib import Path

import numpy as np
from paper_study import Mitsuba
from teaser_scene import teaser_hall
from tqdm import tqdm
from validate_mitsuba import pick_variant

from jaxmis import io as jio
from jaxmis.estimators import Balance, Fan, Optimal, OptimalProgressive, Power, Single
from jaxmis.render.integrator import DENSITY_OPTIONS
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
    # the supplement's Fan et al.: batches of n = 4 samples per technique, ridge 1
    "fan AU": (Fan(batch=4, ridge=1.0), AU, {}),
    "power SU": (Power(), SU, {}),
    "balance SU": (Balance(), SU, {}),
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
    # more training than the grid's best (its exact optimum still rose from 32 to 128)
    "power AU training 512 floor 0.1": (Power(), AU, {"selection_training": 512,
                                                      "selection_floor": 0.1}),
    "optimal AU training 512 floor 0.1": (Optimal(), AU, {"selection_training": 512,
                                                          "selection_floor": 0.1}),
    # the training budget of the best exact optimum (teaser_optimum.py --grid)
    "power AU training 128": (Power(), AU, {"selection_training": 128}),
    "optimal AU training 128": (Optimal(), AU, {"selection_training": 128}),
    "power AU training 128 floor 0.1": (Power(), AU, {"selection_training": 128,
                                                      "selection_floor": 0.1}),
    "optimal AU training 128 floor 0.1": (Optimal(), AU, {"selection_training": 128,
                                                          "selection_floor": 0.1}),
}
#: equal time: per pair, optimal (its wall sets the budget) and the methods at that budget
EQUAL_TIME = {pair: [f"optimal {pair}", f"power {pair}", f"balance {pair}"]
              for pair in ("AU", "SU")}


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
        # the reference stays split: true densities of `spherical` are under repair
        densities = "split" if method is REFERENCE else self.args.densities
        config = RenderConfig(strategy=strategy, techniques=techniques, seed=seed,
                              layers=layers, light_selection="uniform", **budget,
                              densities=densities,
                              camera_jitter=not self.args.fixed_camera,
                              **(trained if any(t.endswith("@trained") for t in techniques)
                                 else {}))
        result = render(self.scene, config, progress=False)
        meta = jio.run_metadata(seed=seed, config=self.settings | {"scene": self.scene.name,
                                                                   **budget})
        write_render(result, path, {"run": meta})
        return result.stats


def reference(study: Study, bar) -> None:
    """`REFERENCE` at `--ref-spp` in `REFERENCE_CHUNKS` chunks of distinct seeds (a chunk
    already under `--out` is kept)."""
    ref_spp = -(-study.args.ref_spp // REFERENCE_CHUNKS)
    for k in range(REFERENCE_CHUNKS):
        if (study.out / "reference" / f"chunk{k}.npy").exists():
            bar.update(1)
            continue
        study.run(REFERENCE, {"spp": ref_spp}, 10_000 + k,
                  study.out / "reference" / f"chunk{k}.npy")
        bar.update(1)


def equal_spp(study: Study, methods: dict) -> None:
    args = study.args
    walls = {}
    with tqdm(total=REFERENCE_CHUNKS + args.seeds * len(methods), desc="teaser equal spp",
              unit="render") as bar:
        reference(study, bar)
        for name, method in methods.items():
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                stats = study.run(method, {"spp": args.spp}, seed,
                                  args.out / "equal-spp" / name / f"seed{seed}.exr",
                                  layers=seed == args.first_seed)
                walls.setdefault(name, []).append(stats["wall_seconds"])
                bar.update(1)
    jio.write_json(args.out / "study.json", {"scene": study.scene.name,
                                             "settings": study.settings,
                                             "walls_equal_spp": walls})


def equal_time(study: Study) -> None:
    args = study.args
    missing = not (args.out / "reference").is_dir()
    budgets = {}
    folder = args.out / "equal-time"
    with tqdm(total=args.seeds * sum(map(len, EQUAL_TIME.values()))
              + missing * REFERENCE_CHUNKS, desc="teaser equal time", unit="render") as bar:
        if missing:  # the equal-spp step's, when it has not run under --out
            reference(study, bar)
        for pair, names in EQUAL_TIME.items():
            walls = []
            for seed in range(args.seeds):
                stats = study.run(METHODS[names[0]], {"spp": args.spp}, seed,
                                  folder / names[0] / f"seed{seed}.exr", layers=seed == 0)
                walls.append(stats["wall_seconds"])
                bar.update(1)
            budgets[pair] = {"seconds": float(np.mean(walls)), "of": names[0],
                             "at_spp": args.spp, "walls": walls}
            for name in names[1:]:
                for seed in range(args.seeds):
                    study.run(METHODS[name], {"time_budget": budgets[pair]["seconds"]}, seed,
                              folder / name / f"seed{seed}.exr", layers=seed == 0)
                    bar.update(1)
    record = {"scene": study.scene.name, "settings": study.settings, "time_budgets": budgets}
    if args.mitsuba != "off":
        try:
            mitsuba = Mitsuba(pick_variant(args.mitsuba)[0])
        except ImportError:
            mitsuba = None
            print("mitsuba is not installed: no Mitsuba renders")
        if mitsuba is not None:
            record["mitsuba"] = mitsuba.equal_time(study.scene, budgets["AU"]["seconds"],
                                                   args.seeds, folder / "mitsuba",
                                                   study.settings)
    jio.write_json(args.out / "equal-time.json", record)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--step", choices=("equal-spp", "equal-time"), default="equal-spp")
    parser.add_argument("--spp", type=int, default=20)
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--first-seed", type=int, default=0,
                        help="equal-spp seeds --first-seed .. + --seeds - 1 (to confirm a "
                        "configuration picked on seeds 0-3 on fresh seeds)")
    parser.add_argument("--resolution", default="256x256")
    parser.add_argument("--ref-spp", type=int, default=512)
    parser.add_argument("--tile", type=int, default=4)
    parser.add_argument("--training", type=int, default=8)
    parser.add_argument("--densities", choices=DENSITY_OPTIONS, default="split",
                        help="RenderConfig.densities of the methods (the reference: split); "
                        "default split, as the first figures")
    parser.add_argument("--mitsuba", default="auto",
                        help="Mitsuba variant, 'auto' (llvm_ad_rgb if it runs) or 'off'")
    parser.add_argument("--only", nargs="+", default=None, choices=list(METHODS),
                        metavar="METHOD", help="methods of the equal-spp step (default all)")
    parser.add_argument("--fixed-camera", action="store_true",
                        help="one fixed camera sample per pixel (RenderConfig.camera_jitter off, "
                        "the reference too): no footprint variance")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "teaser")
    args = parser.parse_args()
    study = Study(args)
    if args.step == "equal-time":
        equal_time(study)
    else:
        equal_spp(study, {k: v for k, v in METHODS.items()
                          if args.only is None or k in args.only})


if __name__ == "__main__":
    main()

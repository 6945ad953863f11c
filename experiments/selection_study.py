"""Light selection on `many-lights`: uniform, power and trained, at equal spp and equal time.

Methods: the power heuristic and the optimal (direct) strategy, techniques bsdf + spherical,
each with uniform, power-proportional and trained light selection (`RenderConfig`'s
defaults: 8 discarded training passes, 8 x 8 pixel tiles, floor 0.1). Equal spp: `--spp`
main passes (a trained render also spends its training passes). Equal time: every method
gets the mean wall time of power-uniform at `--spp` (training included). Every method runs
with `--seeds` seeds. Reference: power heuristic with trained selection (the lowest-variance
unbiased method here, so the reference's own error stays far below the methods'),
`--ref-spp` passes, another seed.

Raw results only: `results/selection/reference.exr` and
`results/selection/<budget>/<method>/seed<k>.exr`, each with a `.json` sidecar (config,
seed, timings). `experiments/selection_report.py` makes the table from them.

Usage: python experiments/selection_study.py [--spp 64] [--ref-spp 4096] [--seeds 6]
       [--resolution 128x128] [--out results/selection]
"""

import argparse
import statistics
from pathlib import Path

from tqdm import tqdm

from jaxmis import io
from jaxmis.render.builtin import builtin_scene
from jaxmis.render.output import write_render
from jaxmis.render.render import RenderConfig, render

STRATEGIES = ("power", "optimal")
SELECTIONS = ("uniform", "power", "trained")
METHODS = {f"{strategy}-{selection}": {"strategy": strategy, "light_selection": selection}
           for strategy in STRATEGIES for selection in SELECTIONS}
TECHNIQUES = ("bsdf", "spherical")
REFERENCE = {"strategy": "power", "light_selection": "trained"}
TIME_BASELINE = "power-uniform"
REFERENCE_SEED = 1000


def run(scene, method: dict, budget: dict, seed: int, path: Path, settings: dict) -> dict:
    config = RenderConfig(techniques=TECHNIQUES, seed=seed, **method, **budget)
    result = render(scene, config, progress=False)
    meta = io.run_metadata(seed=seed, config={"scene": scene.name, **settings,
                                              **result.stats["config"]})
    write_render(result, path, {"run": meta})
    return result.stats


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--spp", type=int, default=64)
    parser.add_argument("--ref-spp", type=int, default=4096)
    parser.add_argument("--seeds", type=int, default=6)
    parser.add_argument("--resolution", default="128x128")
    parser.add_argument("--out", type=Path, default=Path("results/selection"))
    args = parser.parse_args()
    width, height = (int(v) for v in args.resolution.split("x"))
    scene = builtin_scene("many-lights", width=width, height=height)
    settings = vars(args) | {"out": str(args.out)}
    seeds = range(1, args.seeds + 1)
    with tqdm(total=1 + 2 * len(METHODS) * len(seeds), unit="render") as bar:
        bar.set_description("reference")
        run(scene, REFERENCE, {"spp": args.ref_spp}, REFERENCE_SEED,
            args.out / "reference.exr", settings)
        bar.update()
        # methods interleaved per seed, so that a burst of load elsewhere on the machine
        # does not fall on one method's runs only
        walls = []
        for seed in seeds:
            for method, spec in METHODS.items():
                bar.set_description(f"equal-spp seed {seed} {method}")
                stats = run(scene, spec, {"spp": args.spp}, seed,
                            args.out / "equal-spp" / method / f"seed{seed}.exr", settings)
                if method == TIME_BASELINE:
                    walls.append(stats["wall_seconds"])
                bar.update()
        budget = statistics.mean(walls)
        for seed in seeds:
            for method, spec in METHODS.items():
                bar.set_description(f"equal-time seed {seed} {method}")
                run(scene, spec, {"time_budget": budget}, seed,
                    args.out / "equal-time" / method / f"seed{seed}.exr", settings)
                bar.update()


if __name__ == "__main__":
    main()

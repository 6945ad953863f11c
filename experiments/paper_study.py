"""The paper's experiment: strategies x technique sets at equal samples and equal time, with a
variance decomposition and Mitsuba 3 `direct` at equal time. Raw results only;
`experiments/paper_report.py` makes the tables, the claim-by-claim report and the flip-books.

For each scene (built-in, or a file of `tests/scenes`):

1. **References**, one per variant: `power` with every applicable technique at `--ref-spp`,
   rendered in `REFERENCE_CHUNKS` chunks of distinct seeds (their spread estimates the
   reference's own error, which the report subtracts). Variants (the decomposition, on the
   scenes of `DECOMPOSED`): `full`; `fixed-camera` (`camera_jitter=False`: one camera sample
   per pixel, so the pixel footprint adds no variance); `unoccluded` (also `visibility=False`:
   the unoccluded integrand). Each variant has its own expectation, hence its own reference.
2. **Equal samples**: every method of `methods(scene)` at `--spp`, `--seeds` seeds.
3. **Equal time**: every method for the time `power` with the scene's first technique set took
   at `--spp` (mean over the seeds; warm, compile excluded, the final solve included), and
   Mitsuba 3 `direct` (power heuristic, one emitter + one BSDF sample) at the spp that fits that
   time (measured on the warm Mitsuba, then timed), when Mitsuba is installed.

The renders are tasks of a `jaxmis.sweep.Sweep` (docs/cluster.md): `--workers N` renders on a
local cluster of N processes, `--cluster ADDRESS` on a running Dask scheduler. The power renders
that set the time budget and the equal-time renders run alone on their machine (Mitsuba's, in
this process, after them); a rerun skips every render whose result exists, so a killed study
resumes where it stopped.

Methods: per technique set, `power`, `balance`, `optimal` (the paper's direct estimator),
`progressive`, `trained`, `fan` (batches of 4 iterations, lambda = 1: the supplement's n = 4
per technique per batch) and `fan-N2` (two batches, lambda = 1: the supplement's N = 2), and
each technique alone (`single`). The decomposition variants run `DECOMPOSITION_METHODS`.

Files under `--out` (default `results/paper`), each with a JSON sidecar holding its
configuration and seed: `<scene>/<variant>/reference/chunk<k>.npy`,
`<scene>/<variant>/<budget>/<techniques>/<method>/seed<k>.exr` (layers, e.g. alpha, in the
seed-0 files), `<scene>/full/equal-time/mitsuba/seed<k>.npy`, `<scene>/study.json`,
`sweep.json` (every render's outcome and where it ran).

Usage: python experiments/paper_study.py [--scenes boards room tilted veach ...] [--spp 64]
       [--seeds 4] [--resolution 128x96] [--ref-spp 4096] [--mitsuba auto|off] [--out DIR]
       [--workers N] [--cluster ADDRESS]
"""

import argparse
import sys
from pathlib import Path

import numpy as np
from validate_mitsuba import MitsubaDirect, pick_variant

from jaxmis import io as jio
from jaxmis import sweep
from jaxmis.estimators import (
    Balance,
    Fan,
    Optimal,
    OptimalProgressive,
    OptimalTrained,
    Power,
    Single,
)
from jaxmis.render.builtin import BUILTIN_SCENES
from jaxmis.sweep import Sweep, Task

ROOT = Path(__file__).resolve().parents[1]
SCENE_FILES = ROOT / "tests" / "scenes"
REFERENCE_CHUNKS = 4
VARIANTS = {"full": {}, "fixed-camera": {"camera_jitter": False},
            "unoccluded": {"camera_jitter": False, "visibility": False}}
DECOMPOSED = ("boards", "boards-horizon", "room", "tilted")
DECOMPOSITION_SETS = ("spherical,parallel", "area,spherical")
DECOMPOSITION_METHODS = ("power", "balance", "optimal", "single")
POLYGON_SETS = ("spherical,parallel", "area,spherical", "bsdf,spherical,parallel")
SPHERE_SETS = ("bsdf,spherical", "bsdf,area,spherical")


def scene_source(name: str) -> str:
    """A built-in scene's name, or the `tests/scenes` file of that stem."""
    return name if name in BUILTIN_SCENES else str(SCENE_FILES / f"{name}.xml")


def technique_sets(scene) -> tuple[str, ...]:
    """The paper's sets for polygonal lights; bsdf + spherical (+ area) where a light is a
    sphere ('parallel' projects polygons only)."""
    spheres = any(s.sphere is not None for s in scene.emitters)
    return SPHERE_SETS if spheres else POLYGON_SETS


def methods(techniques: str, spp: int, only=None) -> dict:
    """Method name -> (strategy, technique tuple) for one technique set; `only`: the method
    names to keep (`single` keeps every single technique)."""
    names = tuple(techniques.split(","))
    out = {"power": Power(), "balance": Balance(), "optimal": Optimal(),
           "progressive": OptimalProgressive(), "trained": OptimalTrained(),
           "fan": Fan(batch=4, ridge=1.0), "fan-N2": Fan(batch=max(spp // 2, 1), ridge=1.0)}
    out = {name: (strategy, names) for name, strategy in out.items()} | {
        f"single-{t}": (Single(), (t,)) for t in names}
    return {k: v for k, v in out.items()
            if only is None or k in only or k.startswith("single-") and "single" in only}


def reference_techniques(scene) -> tuple[str, ...]:
    sets = technique_sets(scene)
    return tuple(dict.fromkeys(t for s in sets for t in s.split(",")))


class Study:
    """The study's renders as sweep tasks, by scene."""

    def __init__(self, args):
        self.args = args
        self.settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
        self.resolution = tuple(int(v) for v in args.resolution.split("x"))

    def task(self, name, variant: str, budget: dict, strategy, techniques, seed: int,
             path: str, layers=False, exclusive=False) -> Task:
        config = {"strategy": strategy, "techniques": techniques, "seed": seed,
                  "layers": layers, **VARIANTS[variant], **budget}
        return Task(path, scene_source(name), config, self.resolution, exclusive=exclusive)

    def references(self, name: str, variant: str, techniques) -> list[Task]:
        spp = -(-self.args.ref_spp // REFERENCE_CHUNKS)
        return [self.task(name, variant, {"spp": spp}, Power(), techniques, 10_000 + k,
                          f"{name}/{variant}/reference/chunk{k}.npy")
                for k in range(REFERENCE_CHUNKS)]

    def renders(self, name: str, variant: str, budget_name: str, budget: dict, sets, only,
                timed=None) -> list[Task]:
        """Every method of `sets` x seeds; `timed`: the (techniques, method) whose renders run
        alone (the budget's), or every render (None with an equal-time budget)."""
        out = []
        for techniques in sets:
            for method, (strategy, names) in methods(techniques, self.args.spp, only).items():
                alone = "time_budget" in budget or (techniques, method) == timed
                out += [self.task(name, variant, budget, strategy, names, seed,
                                  f"{name}/{variant}/{budget_name}/{techniques}/{method}/"
                                  f"seed{seed}.exr", layers=seed == 0, exclusive=alone)
                        for seed in range(self.args.seeds)]
        return out


class Mitsuba(MitsubaDirect):
    """Mitsuba 3 `direct` at equal time."""

    def equal_time(self, scene, seconds: float, seeds: int, folder: Path, settings) -> dict:
        """Renders at the spp whose measured time is closest to `seconds`."""
        mscene = self.load(scene)
        self.render(mscene, 4, 999)  # compile
        _, t = self.render(mscene, 64, 998)
        spp = max(1, round(64 * seconds / t))
        walls = []
        for seed in range(seeds):
            image, wall = self.render(mscene, spp, seed)
            meta = {"renderer": "mitsuba", "variant": self.variant, "spp": spp, "seed": seed,
                    "wall_seconds": wall, "time_budget": seconds,
                    "run": jio.run_metadata(seed=seed, config=settings,
                                            packages=("mitsuba", "drjit"))}
            with jio.atomic_path(folder / f"seed{seed}.npy") as tmp, open(tmp, "wb") as f:
                np.save(f, image)
            jio.write_json(folder / f"seed{seed}.npy.json", meta)
            walls.append(wall)
        return {"spp": spp, "walls": walls}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", nargs="+",
                        default=["boards", "boards-horizon", "room", "tilted", "veach",
                                 "box_area_v3", "meshlight_v05", "spheres_v05", "veach_v05"])
    parser.add_argument("--spp", type=int, default=64)
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--resolution", default="128x96")
    parser.add_argument("--ref-spp", type=int, default=4096)
    parser.add_argument("--mitsuba", default="auto",
                        help="Mitsuba variant, 'auto' (llvm_ad_rgb if it runs) or 'off'")
    parser.add_argument("--methods", nargs="+", default=None,
                        help="methods to run (default all; 'single' = each technique alone)")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "paper")
    sweep.add_arguments(parser)
    args = parser.parse_args()
    if args.methods is not None and "power" not in args.methods:
        parser.error("--methods must include 'power' (the equal-time budget is its time)")
    mitsuba = None
    if args.mitsuba != "off":
        try:
            mitsuba = Mitsuba(pick_variant(args.mitsuba)[0])
        except ImportError:
            print("mitsuba is not installed: no Mitsuba renders")
    study = Study(args)
    decomposition_only = set(DECOMPOSITION_METHODS) & set(args.methods or DECOMPOSITION_METHODS)
    equal_spp = {"spp": args.spp}
    plans, first = {}, []
    for name in args.scenes:
        scene, _ = sweep.load_task_scene(Task("", scene_source(name), {}, study.resolution))
        sets = technique_sets(scene)
        variants = list(VARIANTS) if name in DECOMPOSED else ["full"]
        plans[name] = {"scene": scene, "sets": sets, "variants": variants}
        for variant in variants:
            first += study.references(name, variant, reference_techniques(scene))
        first += study.renders(name, "full", "equal-spp", equal_spp, sets, args.methods,
                               timed=(sets[0], "power"))
        for variant in variants[1:]:
            first += study.renders(name, variant, "equal-spp", equal_spp, DECOMPOSITION_SETS,
                                   decomposition_only)
    failed = False
    with Sweep(args.out, workers=args.workers, cluster=args.cluster) as engine:
        done = engine.run(first)
        timed = []
        for name, plan in plans.items():
            sets = plan["sets"]
            walls = {}
            for task in first:
                parts = Path(task.path).parts
                if parts[0] == name and parts[1:3] == ("full", "equal-spp"):
                    result = done[task.path]
                    walls.setdefault((parts[3], parts[4]), []).append(
                        result.stats["wall_seconds"] if result.status != "failed" else None)
            baseline = walls[(sets[0], "power")]
            if None in baseline:
                print(f"{name}: no equal-time renders (a power render of the budget failed)",
                      file=sys.stderr)
                failed = True
                continue
            plan["seconds"] = float(np.mean(baseline))
            plan["walls"] = walls
            timed += study.renders(name, "full", "equal-time", {"time_budget": plan["seconds"]},
                                   sets, args.methods)
        failed |= any(r.status == "failed" for r in done.values())
        failed |= any(r.status == "failed" for r in engine.run(timed).values())
    for name, plan in plans.items():
        if "seconds" not in plan:
            continue
        record = {"scene": name, "technique_sets": plan["sets"], "variants": plan["variants"],
                  "settings": study.settings,
                  "time_budget": {"seconds": plan["seconds"], "of": f"power {plan['sets'][0]}",
                                  "at_spp": args.spp}}
        if mitsuba is not None:
            record["mitsuba"] = mitsuba.equal_time(
                plan["scene"], plan["seconds"], args.seeds,
                args.out / name / "full" / "equal-time" / "mitsuba", study.settings)
        record["walls_equal_spp"] = {f"{t}/{m}": w for (t, m), w in plan["walls"].items()}
        jio.write_json(args.out / name / "study.json", record)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

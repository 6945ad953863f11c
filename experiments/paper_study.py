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

Methods: per technique set, `power`, `balance`, `optimal` (the paper's direct estimator),
`progressive`, `trained`, `fan` (batches of 4 iterations, lambda = 1: the supplement's n = 4
per technique per batch) and `fan-N2` (two batches, lambda = 1: the supplement's N = 2), and
each technique alone (`single`). The decomposition variants run `DECOMPOSITION_METHODS`.

Files under `--out` (default `results/paper`), each with a JSON sidecar holding its
configuration and seed: `<scene>/<variant>/reference/chunk<k>.npy`,
`<scene>/<variant>/<budget>/<techniques>/<method>/seed<k>.exr` (layers, e.g. alpha, in the
seed-0 files), `<scene>/full/equal-time/mitsuba/seed<k>.npy`, `<scene>/study.json`.

Usage: python experiments/paper_study.py [--scenes boards room tilted veach ...] [--spp 64]
       [--seeds 4] [--resolution 128x96] [--ref-spp 4096] [--mitsuba auto|off] [--out DIR]
"""

import argparse
import dataclasses
import warnings
from pathlib import Path

import numpy as np
from tqdm import tqdm
from validate_mitsuba import MitsubaDirect, pick_variant

from jaxmis import io as jio
from jaxmis.estimators import (
    Balance,
    Fan,
    Optimal,
    OptimalProgressive,
    OptimalTrained,
    Power,
    Single,
)
from jaxmis.mitsuba import load_scene
from jaxmis.render.builtin import BUILTIN_SCENES, builtin_scene
from jaxmis.render.output import write_render
from jaxmis.render.render import RenderConfig, render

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


def load(name: str, width: int, height: int):
    """A built-in scene by name or a `tests/scenes` file by stem, at `width` x `height`."""
    if name in BUILTIN_SCENES:
        return builtin_scene(name, width=width, height=height)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = load_scene(SCENE_FILES / f"{name}.xml")
    return dataclasses.replace(scene, sensor=dataclasses.replace(scene.sensor, width=width,
                                                                  height=height))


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
    def __init__(self, args):
        self.args, self.out = args, args.out
        self.settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}

    def run(self, scene, variant: str, budget: dict, strategy, techniques, seed: int,
            path: Path, layers=False) -> dict:
        config = RenderConfig(strategy=strategy, techniques=techniques, seed=seed,
                              layers=layers, **VARIANTS[variant], **budget)
        result = render(scene, config, progress=False)
        meta = jio.run_metadata(seed=seed, config=self.settings | {
            "scene": scene.name, "variant": variant, **budget})
        write_render(result, path, {"run": meta})
        return result.stats

    def reference(self, scene, name: str, variant: str, bar) -> None:
        folder = self.out / name / variant / "reference"
        spp = -(-self.args.ref_spp // REFERENCE_CHUNKS)
        for k in range(REFERENCE_CHUNKS):
            self.run(scene, variant, {"spp": spp}, Power(), reference_techniques(scene),
                     10_000 + k, folder / f"chunk{k}.npy")
            bar.update(1)

    def equal_spp(self, scene, name: str, variant: str, sets, only, bar) -> dict:
        walls = {}
        for techniques in sets:
            for method, (strategy, names) in methods(techniques, self.args.spp, only).items():
                folder = self.out / name / variant / "equal-spp" / techniques / method
                for seed in range(self.args.seeds):
                    stats = self.run(scene, variant, {"spp": self.args.spp}, strategy, names,
                                     seed, folder / f"seed{seed}.exr", layers=seed == 0)
                    walls.setdefault((techniques, method), []).append(stats["wall_seconds"])
                    bar.update(1)
        return walls

    def equal_time(self, scene, name: str, sets, seconds: float, bar) -> None:
        for techniques in sets:
            for method, (strategy, names) in methods(techniques, self.args.spp,
                                                     self.args.methods).items():
                folder = self.out / name / "full" / "equal-time" / techniques / method
                for seed in range(self.args.seeds):
                    self.run(scene, "full", {"time_budget": seconds}, strategy, names, seed,
                             folder / f"seed{seed}.exr", layers=seed == 0)
                    bar.update(1)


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
    args = parser.parse_args()
    if args.methods is not None and "power" not in args.methods:
        parser.error("--methods must include 'power' (the equal-time budget is its time)")
    width, height = (int(v) for v in args.resolution.split("x"))
    mitsuba = None
    if args.mitsuba != "off":
        try:
            mitsuba = Mitsuba(pick_variant(args.mitsuba)[0])
        except ImportError:
            print("mitsuba is not installed: no Mitsuba renders")
    study = Study(args)
    for name in args.scenes:
        scene = load(name, width, height)
        sets = technique_sets(scene)
        variants = list(VARIANTS) if name in DECOMPOSED else ["full"]
        decomposed = [m for s in DECOMPOSITION_SETS for m in methods(
            s, args.spp, set(DECOMPOSITION_METHODS) & set(args.methods or DECOMPOSITION_METHODS))]
        steps = (len(variants) * REFERENCE_CHUNKS
                 + args.seeds * sum(len(methods(s, args.spp, args.methods)) for s in sets) * 2
                 + args.seeds * (len(variants) - 1) * len(decomposed))
        record = {"scene": name, "technique_sets": sets, "variants": variants,
                  "settings": study.settings}
        with tqdm(total=steps, desc=name, unit="render") as bar:
            for variant in variants:
                study.reference(scene, name, variant, bar)
            walls = study.equal_spp(scene, name, "full", sets, args.methods, bar)
            for variant in variants[1:]:
                study.equal_spp(scene, name, variant, DECOMPOSITION_SETS, set(
                    DECOMPOSITION_METHODS) & set(args.methods or DECOMPOSITION_METHODS), bar)
            seconds = float(np.mean(walls[(sets[0], "power")]))
            record["time_budget"] = {"seconds": seconds, "of": f"power {sets[0]}",
                                     "at_spp": args.spp}
            study.equal_time(scene, name, sets, seconds, bar)
        if mitsuba is not None:
            record["mitsuba"] = mitsuba.equal_time(
                scene, seconds, args.seeds, args.out / name / "full" / "equal-time" / "mitsuba",
                study.settings)
        record["walls_equal_spp"] = {f"{t}/{m}": w for (t, m), w in walls.items()}
        jio.write_json(args.out / name / "study.json", record)


if __name__ == "__main__":
    main()

"""Split vs true densities (`RenderConfig.densities`, issue 21): the variance decomposition,
equal samples, equal time and the cost per pass. Raw results and a table.

Per scene (built-in `room`, `tilted`, `boards-horizon`; the test scenes of
`tests/hard_scenes.py`: `occluded`, `stacked`, `sphere_horizon`, `glossy`) and technique set:

1. References, one per variant: `full`; `fixed-camera` (`camera_jitter=False`); `unoccluded`
   (also `visibility=False`): `power` with the set's techniques at `--ref-spp`, split
   densities (both modes have the same expectation), in `REFERENCE_CHUNKS` chunks of distinct
   seeds, whose spread estimates the reference's own error (subtracted, as `paper_report`).
2. Methods `power` (split), `optimal` (split) and `optimal-true` (the direct optimal
   estimator with true densities), plus `power-true`, at `--spp`, `--seeds` seeds, in every
   variant; seeds alternate between methods, so the wall times per pass are paired.

relMSE = mean over pixels and channels of (x - ref)² / (ref² + 1e-2) minus the reference's
own share. Decomposition: footprint = full − fixed-camera, visibility = fixed-camera −
unoccluded, directional = unoccluded. Equal time: relMSE × (time per pass / power's time per
pass), i.e. the relMSE at power's time (variance ∝ 1 / samples; measured wall time per pass
of the equal-spp renders, compile excluded, the final solve included).

Writes `<out>/<scene>/<set>/<variant>/<method>/seed<k>.npy` (+ sidecars), the references,
and `<out>/study.json` (every relMSE and time) and `<out>/table.md`.

Usage: python experiments/density_study.py [--scenes room occluded ...] [--spp 64]
       [--seeds 4] [--resolution 64x48] [--ref-spp 1024] [--out results/densities]
"""

import argparse
import os
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the hard scenes (tests/hard_scenes.py)

import hard_scenes as HS  # noqa: E402

from jaxmis import io as jio  # noqa: E402
from jaxmis.estimators import Optimal, Power  # noqa: E402
from jaxmis.render.builtin import builtin_scene  # noqa: E402
from jaxmis.render.output import write_render  # noqa: E402
from jaxmis.render.render import RenderConfig, render  # noqa: E402

REFERENCE_CHUNKS = 4
EPS = 1e-2
VARIANTS = {"full": {}, "fixed-camera": {"camera_jitter": False},
            "unoccluded": {"camera_jitter": False, "visibility": False}}
METHODS = {"power": (Power(), "split"), "optimal": (Optimal(), "split"),
           "optimal-true": (Optimal(), "true"), "power-true": (Power(), "true")}
BUILTIN = ("room", "tilted", "boards-horizon")
SETS = {"polygon": ("spherical,parallel", "bsdf,spherical,parallel"),
        "sphere_horizon": ("bsdf,spherical", "bsdf,area,spherical")}


def load(name: str, width: int, height: int):
    if name in BUILTIN:
        return builtin_scene(name, width=width, height=height)
    return HS.SCENES[name]()  # 32 x 32, a replicated integral per pixel


def run(scene, variant, techniques, strategy, densities, spp, seed, path, settings):
    config = RenderConfig(strategy=strategy, techniques=techniques, spp=spp, seed=seed,
                          densities=densities, **VARIANTS[variant])
    result = render(scene, config, progress=False)
    meta = jio.run_metadata(seed=seed, config=settings | {"scene": scene.name,
                                                         "variant": variant})
    write_render(result, path, {"run": meta})
    stats = result.stats
    return result.image.astype(np.float64), stats["wall_seconds"] / stats["spp"]


def rel_mse(image, reference, ref_var):
    scale = reference**2 + EPS
    return float(np.mean((image - reference) ** 2 / scale) - np.mean(ref_var / scale))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", nargs="+", default=list(BUILTIN) + list(HS.SCENES))
    parser.add_argument("--spp", type=int, default=64)
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--resolution", default="64x48")
    parser.add_argument("--ref-spp", type=int, default=1024)
    parser.add_argument("--sets", type=int, default=2, help="technique sets per scene (1-2)")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "densities")
    args = parser.parse_args()
    width, height = (int(v) for v in args.resolution.split("x"))
    settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    record = {"settings": settings, "load_average": os.getloadavg(), "scenes": {}}
    for name in args.scenes:
        scene = load(name, width, height)
        sets = SETS.get(name, SETS["polygon"])[:args.sets]
        steps = len(sets) * len(VARIANTS) * (REFERENCE_CHUNKS + args.seeds * len(METHODS))
        out = record["scenes"][name] = {}
        with tqdm(total=steps, desc=name, unit="render") as bar:
            for techniques in sets:
                names = tuple(techniques.split(","))
                out[techniques] = cell = {}
                for variant in VARIANTS:
                    folder = args.out / name / techniques / variant
                    chunks = []
                    for k in range(REFERENCE_CHUNKS):
                        chunks.append(run(scene, variant, names, Power(), "split",
                                          args.ref_spp // REFERENCE_CHUNKS, 10_000 + k,
                                          folder / "reference" / f"chunk{k}.npy", settings)[0])
                        bar.update(1)
                    reference = np.mean(chunks, 0)
                    ref_var = np.var(chunks, 0, ddof=1) / REFERENCE_CHUNKS
                    errors = {m: [] for m in METHODS}
                    times = {m: [] for m in METHODS}
                    for seed in range(args.seeds):
                        order = list(METHODS) if seed % 2 == 0 else list(METHODS)[::-1]
                        for method in order:
                            strategy, densities = METHODS[method]
                            image, per_pass = run(scene, variant, names, strategy, densities,
                                                  args.spp, seed,
                                                  folder / method / f"seed{seed}.npy",
                                                  settings)
                            errors[method].append(rel_mse(image, reference, ref_var))
                            times[method].append(per_pass)
                            bar.update(1)
                    cell[variant] = {"relmse": errors, "seconds_per_pass": times}
        jio.write_json(args.out / "study.json", record)
    jio.write_json(args.out / "study.json", record)
    (args.out / "table.md").write_text(table(record), encoding="utf-8")
    print(table(record))


def _mean_se(values):
    v = np.asarray(values, float)
    return v.mean(), (v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else 0.0)


def table(record) -> str:
    """Markdown tables from a study record."""
    s = record["settings"]
    lines = [f"Split vs true densities: {s['spp']} spp, {s['seeds']} seeds, {s['resolution']} "
             f"(hard scenes 32x32), references {s['ref_spp']} spp; load average at start "
             f"{', '.join(f'{a:.1f}' for a in record['load_average'])} (shared machine).", "",
             "### Variance decomposition (relMSE at equal spp, mean over seeds)", "",
             "| scene | techniques | method | full | footprint | visibility | directional |",
             "|---|---|---|---|---|---|---|"]
    for scene, sets in record["scenes"].items():
        for techniques, cell in sets.items():
            for method in METHODS:
                full, fixed, unocc = (np.mean(cell[v]["relmse"][method]) for v in VARIANTS)
                lines.append(f"| {scene} | {techniques} | {method} | {full:.3g} | "
                             f"{full - fixed:.3g} | {fixed - unocc:.3g} | {unocc:.3g} |")
    lines += ["", "### Equal spp and equal time (full variant; relMSE mean ± s.e. over seeds; "
              "equal time = relMSE × time per pass / power's)", "",
              "| scene | techniques | method | relMSE equal spp | ratio to power | "
              "time/pass ratio to power | relMSE equal time | ratio to power |",
              "|---|---|---|---|---|---|---|---|"]
    for scene, sets in record["scenes"].items():
        for techniques, cell in sets.items():
            full = cell["full"]
            base, _ = _mean_se(full["relmse"]["power"])
            for method in METHODS:
                m, se = _mean_se(full["relmse"][method])
                # paired time ratios, median over seeds
                cost = float(np.median(np.asarray(full["seconds_per_pass"][method])
                                       / np.asarray(full["seconds_per_pass"]["power"])))
                lines.append(f"| {scene} | {techniques} | {method} | {m:.3g} ± {se:.2g} | "
                             f"{m / base:.3f} | {cost:.3f} | {m * cost:.3g} | "
                             f"{m * cost / base:.3f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()

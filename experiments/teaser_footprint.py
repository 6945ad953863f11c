"""The pixel footprint's share of the teaser's gap: power / optimal relMSE against the pixel's
size, at equal samples per pixel, on a fixed window of the study's image.

The film has no crop window, so the window is rendered by narrowing the camera's field of
view around the image centre: at resolution R, the centred `--window` fraction of the film
is a film of R·window pixels whose half-angle tangent is that fraction of the study's, i.e.
exactly the same camera rays per pixel as the full film's centre pixels (checked on the
camera's rays before rendering). At 256² the window's pixels are the study's; at 512² and
1024² each pixel covers a quarter and a sixteenth of that area. Trained selection keeps the
same screen area and training samples per tile: tiles of `--tile`·R/256 pixels and
`--training`·(256/R)² passes (at least 1).

Per resolution and camera mode (jittered: the study's; fixed: one camera sample per pixel,
`RenderConfig.camera_jitter` off, no footprint variance), `teaser_study.REFERENCE` at
`--ref-spp` in two chunks of distinct seeds (their spread is subtracted as the study's), then
power and optimal with `area@trained,area@uniform`, trained floor `--floor`, `--densities`,
at `--spp` for seeds 0..`--seeds`-1. Errors over the window's pixels that see no emitter
directly (`teaser_scene.emitter_pixels`), as `teaser_report.py`'s.

Writes under `--out` (default `results/teaser-footprint`), each render with its sidecar
(config, seed): `<R>/<mode>/reference/chunk<k>.npy`, `<R>/<mode>/<method>/seed<k>.npy`, and
`footprint.json` (per resolution and mode: relMSE per seed and method, power / optimal
ratios, mean ± se). `teaser_report.py --footprint DIR` prints its table.

Usage: python experiments/teaser_footprint.py [--resolutions 256 512 1024] [--window 0.25]
       [--seeds 4] [--spp 20] [--ref-spp 256] [--training 128] [--tile 4] [--floor 0.1]
       [--densities true] [--out DIR]
"""

import argparse
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
from paper_report import mean_se
from teaser_scene import emitter_pixels, teaser_hall
from teaser_study import AU, REFERENCE
from tqdm import tqdm

from jaxmis import io as jio
from jaxmis.estimators import Optimal, Power
from jaxmis.render.integrator import DENSITY_OPTIONS
from jaxmis.render.output import write_render
from jaxmis.render.render import RenderConfig, prepare, render
from jaxmis.render.scene import Scene

ROOT = Path(__file__).resolve().parents[1]
EPS = 1e-2  # the relMSE's (teaser_report.py, paper_report.py)
BASE = 256  # the study's resolution: tiles and training passes scale from it
METHODS = {"power": Power(), "optimal": Optimal()}


def window_scene(resolution: int, window: float, spp: int) -> Scene:
    """The centred `window` fraction of `teaser_hall(resolution, resolution)` as a film of its
    own (narrowed field of view, the same rays per pixel)."""
    side = round(resolution * window)
    if side < 1 or (resolution - side) % 2:
        raise SystemExit(f"--window {window}: {resolution}·window must be a positive integer "
                         f"of the resolution's parity, got {resolution * window:g}")
    scene = teaser_hall(resolution, resolution, spp)
    fov = math.degrees(2 * math.atan(math.tan(math.radians(scene.sensor.fov) / 2)
                                     * side / resolution))
    return replace(scene, name=f"teaser-hall-window-{resolution}",
                   sensor=replace(scene.sensor, fov=fov, width=side, height=side))


def check_same_rays(resolution: int, window: float) -> None:
    """The window film's camera rays equal the full film's rays of the same pixels."""
    side = round(resolution * window)
    cams = [prepare(s, RenderConfig(techniques=("area",))).camera
            for s in (teaser_hall(resolution, resolution), window_scene(resolution, window, 1))]
    i, j = np.meshgrid(np.arange(side), np.arange(side), indexing="ij")  # row, column
    off = (resolution - side) // 2
    jitter = np.random.default_rng(0).random((side * side, 2))
    full = cams[0].generate_rays(((i + off) * resolution + (j + off)).ravel(), jitter)
    crop = cams[1].generate_rays((i * side + j).ravel(), jitter)
    for a, b in zip(full, crop):
        if not np.allclose(np.asarray(a), np.asarray(b), atol=1e-5):
            raise SystemExit(f"window at {resolution}: rays differ from the full film's")


def relmse(image, reference, own, shaded) -> float:
    return float(np.mean((((image - reference) ** 2) / (reference**2 + EPS))[shaded])) - own


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--resolutions", type=int, nargs="+", default=[256, 512, 1024])
    parser.add_argument("--window", type=float, default=0.25)
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--spp", type=int, default=20)
    parser.add_argument("--ref-spp", type=int, default=256)
    parser.add_argument("--training", type=int, default=128)
    parser.add_argument("--tile", type=int, default=4)
    parser.add_argument("--floor", type=float, default=0.1)
    parser.add_argument("--densities", choices=DENSITY_OPTIONS, default="true")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "teaser-footprint")
    args = parser.parse_args()
    settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    for r in args.resolutions:
        check_same_rays(r, args.window)
    table = []
    total = len(args.resolutions) * 2 * (2 + len(METHODS) * args.seeds)
    with tqdm(total=total, desc="teaser footprint", unit="render") as bar:
        for r in args.resolutions:
            scene = window_scene(r, args.window, args.spp)
            scale = r / BASE
            trained = {"selection_tile": max(1, round(args.tile * scale)),
                       "selection_training": max(1, round(args.training / scale**2)),
                       "selection_floor": args.floor}
            shaded = ~emitter_pixels(scene)
            for mode in ("jittered", "fixed"):
                folder = args.out / str(r) / mode

                def run(strategy, techniques, options, spp, seed, path, densities):
                    config = RenderConfig(strategy=strategy, techniques=techniques, seed=seed,
                                          spp=spp, light_selection="uniform",
                                          densities=densities,
                                          camera_jitter=mode == "jittered", **options)
                    result = render(scene, config, progress=False)
                    meta = jio.run_metadata(seed=seed, config=settings | {
                        "scene": scene.name, "fov": scene.sensor.fov, "resolution": r,
                        "camera": mode, "spp": spp, **options})
                    write_render(result, path, {"run": meta})
                    bar.update(1)
                    return result.image

                strategy, techniques, options = REFERENCE
                chunks = np.stack([run(strategy, techniques, options, -(-args.ref_spp // 2),
                                       10_000 + k, folder / "reference" / f"chunk{k}.npy",
                                       "split") for k in range(2)])
                reference = chunks.mean(0)
                own = float(np.mean((chunks.var(0, ddof=1) / 2
                                     / (reference**2 + EPS))[shaded]))
                errors = {name: [relmse(run(strategy, AU, trained, args.spp, seed,
                                            folder / name / f"seed{seed}.npy",
                                            args.densities), reference, own, shaded)
                                 for seed in range(args.seeds)]
                          for name, strategy in METHODS.items()}
                per_seed = [p / o for p, o in zip(errors["power"], errors["optimal"])]
                power, optimal = mean_se(errors["power"]), mean_se(errors["optimal"])
                table.append({"resolution": r, "camera": mode, "pixels": int(shaded.sum()),
                              "fov": scene.sensor.fov, **trained, "relmse": errors,
                              "reference_own_relmse": own,
                              "ratio_of_means": power[0] / optimal[0],
                              "ratio_per_seed": mean_se(per_seed)})
                jio.write_json(args.out / "footprint.json",
                               {"settings": settings, "rows": table})
    for row in table:
        m, se = row["ratio_per_seed"]
        print(f"{row['resolution']:5d} {row['camera']:8s} power/optimal relMSE "
              f"{row['ratio_of_means']:.2f} (per seed {m:.2f} ± {se:.2f})")


if __name__ == "__main__":
    main()

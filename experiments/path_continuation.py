"""The path tracer's two continuations ('fresh', 'bsdf') against independent references, and
their speed.

    python experiments/path_continuation.py [--spp 256] [--seeds 4] [--strategies power,optimal]
        [--timing-rounds 3] [--cases furnace,box,timing] [--out results/path/continuation.json]

1. Closed form: the furnace of `tests/path_scenes.py` (albedo 0.5, max_depth 4: vertex v
   gathers 0.5^(v+1), the image 1.875) at 24x24; per continuation and strategy, every
   depth's and the image's mean over seeds against the closed form, in standard errors (the
   spread of the seeds' means).
2. Mitsuba 3 `path`: `tests/scenes/box_area_v3.xml` at max_depth 4 against the cached
   reference (`tests/data/path_box_area_v3_md4.npz`, 4 x 4096 spp): the image mean's
   relative difference and its z (`test_mitsuba_render.mean_sigma`), the 8x8 blocks beyond
   4 sigma, relMSE per seed.
3. Speed: samples/s of both continuations on the box, alternating fresh and bsdf over
   `--timing-rounds` rounds (compile excluded), the median of the paired ratios.

Writes one JSON (atomically) with the run's configuration and seeds.
"""

import argparse
import dataclasses
import pathlib
import sys

import numpy as np

from jaxmis import io
from jaxmis.mitsuba import load_scene
from jaxmis.render.render import RenderConfig, render

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
from path_scenes import furnace  # noqa: E402
from test_mitsuba_render import block_stats, mean_sigma  # noqa: E402

CONTINUATIONS = ("fresh", "bsdf")
RHO, MAX_DEPTH = 0.5, 4


def furnace_case(args) -> dict:
    scene = furnace(RHO, 1.0, width=24, height=24)
    expected = [RHO ** (v + 1) for v in range(MAX_DEPTH - 1)]
    out = {}
    for continuation in CONTINUATIONS:
        for strategy in args.strategies:
            config = RenderConfig(strategy=strategy, techniques=("bsdf", "area"), spp=args.spp,
                                  integrator="path", max_depth=MAX_DEPTH, layers=True,
                                  continuation=continuation)
            runs = [render(scene, dataclasses.replace(config, seed=s), progress=False)
                    for s in range(args.seeds)]
            entry = {}
            for name, closed in [*((f"depth{v}", e) for v, e in enumerate(expected)),
                                 ("image", sum(expected) + 1.0)]:
                means = np.array([(r.image if name == "image" else r.layers[name]).mean()
                                  for r in runs], np.float64)
                se = means.std(ddof=1) / np.sqrt(len(means))
                entry[name] = {"mean": float(means.mean()), "closed_form": closed,
                               "rel_diff": float(means.mean() / closed - 1),
                               "z": float((means.mean() - closed) / se)}
            out[f"{continuation}/{strategy}"] = entry
    return out


def mitsuba_case(args) -> dict:
    source = ROOT / "tests" / "scenes" / "box_area_v3.xml"
    cached = np.load(ROOT / "tests" / "data" / "path_box_area_v3_md4.npz")
    ref = cached["batches"].astype(np.float64)
    ref_mean = ref.mean(0)
    scene = load_scene(source)
    out = {"reference_spp": int(cached["spp"]) * len(ref)}
    for continuation in CONTINUATIONS:
        for strategy in args.strategies:
            config = RenderConfig(strategy=strategy, techniques=("bsdf", "area"), spp=args.spp,
                                  integrator="path", max_depth=MAX_DEPTH,
                                  continuation=continuation)
            jx = np.stack([np.asarray(render(scene, dataclasses.replace(config, seed=s),
                                             progress=False).image, np.float64)
                           for s in range(args.seeds)])
            diff = jx.mean() - ref.mean()
            mj, vj = block_stats(jx)
            mr, vr = block_stats(ref)
            z = np.abs(mj - mr) / np.sqrt(vj + vr)
            relmse = [float(np.mean((im - ref_mean) ** 2 / (ref_mean**2 + 1e-4))) for im in jx]
            out[f"{continuation}/{strategy}"] = {
                "rel_diff": float(diff / ref.mean()), "z": float(diff / mean_sigma(jx, ref)),
                "blocks_beyond_4_sigma": int(np.sum(z > 4)), "blocks": int(z.size),
                "relmse_mean": float(np.mean(relmse)),
                "relmse_se": float(np.std(relmse, ddof=1) / np.sqrt(len(relmse)))}
    return out


def timing_case(args) -> dict:
    scene = load_scene(ROOT / "tests" / "scenes" / "box_area_v3.xml")
    config = RenderConfig(strategy="power", techniques=("bsdf", "area"), spp=args.spp,
                          integrator="path", max_depth=MAX_DEPTH)
    rates = {c: [] for c in CONTINUATIONS}
    for _ in range(args.timing_rounds):
        for c in CONTINUATIONS:
            r = render(scene, dataclasses.replace(config, continuation=c), progress=False)
            rates[c].append(r.stats["samples_per_second"])
    ratios = np.array(rates["bsdf"]) / np.array(rates["fresh"])
    return {"samples_per_second": rates, "bsdf_over_fresh_median": float(np.median(ratios)),
            "ratios": ratios.tolist()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spp", type=int, default=256)
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--strategies", type=lambda s: s.split(","),
                        default=["power", "optimal"])
    parser.add_argument("--timing-rounds", type=int, default=3)
    parser.add_argument("--cases", type=lambda s: s.split(","),
                        default=["furnace", "box", "timing"])
    parser.add_argument("--out", type=pathlib.Path,
                        default=ROOT / "results" / "path" / "continuation.json")
    args = parser.parse_args()
    if args.seeds < 2:
        parser.error("--seeds must be >= 2 (standard errors from their spread)")
    cases = {"furnace": furnace_case, "box": mitsuba_case, "timing": timing_case}
    unknown = set(args.cases) - cases.keys()
    if unknown:
        parser.error(f"--cases: unknown {sorted(unknown)}; expected some of {sorted(cases)}")
    result = {name: cases[name](args) for name in args.cases} | {
              "run": io.run_metadata(seed=0, config={k: str(v) if isinstance(v, pathlib.Path)
                                                     else v for k, v in vars(args).items()})}
    io.write_json(args.out, result)
    print(args.out)
    print(io.json_text({k: v for k, v in result.items() if k != "run"}))


if __name__ == "__main__":
    main()

"""The path integrator against Mitsuba 3 `path`: power vs optimal per depth and for the image,
at equal spp and at equal time.

    python experiments/path_study.py [SCENE.xml ...] [--max-depth 4] [--spp 64] [--seeds 4]
        [--ref-spp 4096] [--ref-chunks 4] [--depth-ref-chunks 1] [--strategies power,optimal]
        [--resolution WxH]
        [--continuation fresh|bsdf] [--variant llvm_ad_rgb] [--timing-rounds 3]
        [--out results/path]

Per scene (default: `tests/scenes/box_area_v3.xml` (rough plastic and conductor walls),
`tests/scenes/spheres_v05.xml`, `tests/scenes/veach_v05.xml` (the glossy scene: rough
conductors of four roughnesses) and `experiments/scenes/room.xml`), the film resized to
`--resolution`
(both renderers: the file's film width and height are rewritten):

1. References: Mitsuba 3 `path` (`--variant`; scalar_rgb where llvm_ad_rgb cannot run) at
   `--ref-spp` in `--ref-chunks` seeds for max_depth D, and in `--depth-ref-chunks` seeds for
   every smaller depth down to 1,
   so that depth v's reference (the light gathered at vertex v) is `ref(v + 2) - ref(v + 1)`;
   kept in `<out>/references/`, keyed by the resized file's SHA-256, variant, depth and spp.
2. jaxmis `path` with each strategy at `--spp`, `--seeds` seeds, techniques bsdf + the
   light technique Mitsuba uses (spherical for sphere lights, else area).
3. Report (`<out>/<scene>/result.json`, atomically): per strategy the image mean's relative
   difference to Mitsuba (mean over seeds, its standard error from the spread of the seeds
   and the reference chunks), the 8x8 blocks beyond 4 sigma, relMSE of each seed's image
   (mean ± standard error over seeds) and per depth the MSE of the depth's layer against
   the depth reference (mean ± se over seeds), optimal / power ratios at equal spp; the
   seconds per sample (the median over `--timing-rounds` rounds that alternate the
   strategies, compile excluded) and the equal-time ratio (relMSE x seconds per sample:
   inverse efficiency, optimal / power); samples/s of jaxmis and of Mitsuba `path` at the
   same spp in the same run.
4. Mitsuba 3 `path` as a method: `--seeds` renders at `--spp` (seeds 2000 + s, independent
   of the reference's), timed in the same alternating rounds as jaxmis's strategies (its
   first, compiling call excluded); its relMSE and seconds per sample give the equal-time
   ratios of every strategy against it (`over_mitsuba`).

The block test needs a few seeds (its variance is estimated from their spread: with 2 seeds
blocks beyond 4 sigma are expected). Small settings check that it runs; the issue's figures
(the 256x256 benchmark) need, on a quiet machine,
`python experiments/path_study.py --resolution 256x256 --spp 64 --seeds 4 --ref-spp 2048
--ref-chunks 4 --strategies power,optimal,optimal-indep,optimal-progressive,optimal-trained`.
"""

import argparse
import json
import pathlib
import re
import sys
import time

import mitsuba as mi
import numpy as np
from tqdm import tqdm

from jaxmis import io
from jaxmis.mitsuba import load_scene
from jaxmis.render.render import RenderConfig, render

ROOT = pathlib.Path(__file__).resolve().parent.parent
MAX_SAMPLES_PER_CALL = 1 << 24  # Mitsuba's wavefront per call (LLVM variant memory)
sys.path.insert(0, str(ROOT / "tests"))
from test_mitsuba_render import block_stats  # noqa: E402


def resized(path: pathlib.Path, resolution) -> pathlib.Path:
    """`path`, or a copy beside it (for its relative includes) whose film is `resolution`."""
    if resolution is None:
        return path
    text = path.read_text(encoding="utf-8")
    film = re.search(r"<film\b.*?</film>", text, re.S)
    if film is None:
        raise ValueError(f"{path}: no <film> to resize")
    block = film.group(0)
    for name, value in zip(("width", "height"), resolution):
        block, n = re.subn(rf'(<integer name="{name}" value=")[^"]*(")', rf"\g<1>{value}\2",
                           block)
        if n != 1:
            raise ValueError(f"{path}: the film's {name} not found")
    copy = path.with_name(f".{path.stem}_{resolution[0]}x{resolution[1]}.xml")
    copy.write_text(text[:film.start()] + block + text[film.end():], encoding="utf-8")
    return copy


def mitsuba_chunks(scene, max_depth: int, spp: int, chunks: int, seed: int = 1000,
                   cache: pathlib.Path | None = None) -> np.ndarray:
    """Mitsuba `path` renders `[chunks, H, W, 3]` (chunk c: seed `seed + c`), each in calls of
    at most MAX_SAMPLES_PER_CALL samples (its wavefront's memory); kept in `cache` (a file
    named by the caller's key) when given."""
    if cache is not None and cache.exists():
        with np.load(cache) as data:
            return data["chunks"]
    integrator = mi.load_dict({"type": "path", "max_depth": max_depth})
    w, h = (int(x) for x in scene.sensors()[0].film().size())
    per_call = max(1, MAX_SAMPLES_PER_CALL // (w * h))
    parts = []
    for c in range(chunks):
        acc, done = np.zeros((h, w, 3)), 0
        while done < spp:
            n = min(per_call, spp - done)
            img = mi.render(scene, integrator=integrator, spp=n, seed=seed + c + 7919 * done)
            acc += np.array(img, np.float64)[..., :3] * n
            done += n
        parts.append(acc / spp)
    stack = np.stack(parts)
    if cache is not None:
        with io.atomic_path(cache) as tmp:
            np.savez_compressed(tmp, chunks=stack, spp=spp, max_depth=max_depth,
                                variant=mi.variant())
    return stack


def against_reference(images: np.ndarray, ref: np.ndarray) -> dict:
    """Image mean, 8x8 blocks and relMSE of `images` [seeds, H, W, 3] against the reference
    chunks `ref` [chunks, H, W, 3]."""
    ref_mean = ref.mean(0)
    rel = (images.mean((1, 2, 3)) - ref_mean.mean()) / ref_mean.mean()
    sigma = np.sqrt(images.mean((1, 2, 3)).var(ddof=1) / len(images)
                    + ref.mean((1, 2, 3)).var(ddof=1) / len(ref)) / ref_mean.mean()
    (mj, vj), (mr, vr) = block_stats(images), block_stats(ref)
    # beyond float32 rounding (1e-4 of the block) only: a block of directly seen emitters has
    # no variance on either side
    d = np.where(np.abs(mj - mr) > 1e-4 * np.abs(mr), mj - mr, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.nan_to_num(d / np.sqrt(vj + vr), posinf=np.inf, neginf=-np.inf)
    worst = np.argsort(-np.abs(z), axis=None)[:3]
    relmse = [float(np.mean((im - ref_mean) ** 2 / (ref_mean**2 + 1e-4))) for im in images]
    return {"image_mean_rel_diff": float(rel.mean()), "image_mean_rel_se": float(sigma),
            "blocks_beyond_4_sigma": int(np.sum(np.abs(z) > 4)), "blocks": int(z.size),
            "max_block_z": float(np.abs(z).max()),
            "worst_blocks": [{"block_row_col_channel": [int(i) for i in
                                                        np.unravel_index(k, z.shape)],
                              "z": float(z.flat[k])} for k in worst],
            "relmse": mean_se(relmse)}


def reference_file(args, stem: str, digest: str, depth: int, chunks: int) -> pathlib.Path:
    return (args.out / "references"
            / f"{stem}-{digest}-{mi.variant()}-depth{depth}-{chunks}x{args.ref_spp}.npz")


def mean_se(values) -> dict:
    v = np.asarray(values, float)
    return {"mean": float(v.mean()),
            "se": float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else None}


def rescore(path: pathlib.Path, args) -> dict:
    """The saved result of `path` with its mean and block tests recomputed from the saved
    images and the cached reference (the timings and per-depth errors are kept)."""
    result = json.loads((args.out / path.stem / "result.json").read_text(encoding="utf-8"))
    source = resized(path, args.resolution)
    try:
        digest = io.file_sha256(source)[:12]
    finally:
        if source != path:
            source.unlink()
    with np.load(reference_file(args, path.stem, digest, args.max_depth,
                                args.ref_chunks)) as data:
        ref = data["chunks"]
    with np.load(args.out / path.stem / "images.npz") as images:
        result["mitsuba"] |= against_reference(images["mitsuba"].astype(np.float64), ref)
        for strategy, entry in result["strategies"].items():
            entry |= against_reference(images[strategy].astype(np.float64), ref)
    return result


def study(path: pathlib.Path, args) -> dict:
    source = resized(path, args.resolution)
    try:
        mi_scene = mi.load_file(str(source))
        scene = load_scene(source)
        digest = io.file_sha256(source)[:12]
    finally:
        if source != path:
            source.unlink()
    lights = [s for s in scene.shapes if s.emitter is not None]
    technique = "spherical" if all(s.sphere is not None for s in lights) else "area"
    refs = {}
    for d in tqdm(range(1, args.max_depth + 1), desc=f"{path.stem} Mitsuba references"):
        chunks = args.ref_chunks if d == args.max_depth else args.depth_ref_chunks
        refs[d] = mitsuba_chunks(mi_scene, d, args.ref_spp, chunks,
                                 cache=reference_file(args, path.stem, digest, d, chunks))
    ref = refs[args.max_depth]
    depth_refs = [refs[v + 2].mean(0) - refs[v + 1].mean(0) for v in range(args.max_depth - 1)]
    pixels = ref[0].shape[0] * ref[0].shape[1]
    mitsuba_chunks(mi_scene, args.max_depth, args.spp, 1)  # compiles (llvm) the kernels

    def mitsuba_seconds() -> float:
        start = time.perf_counter()
        mitsuba_chunks(mi_scene, args.max_depth, args.spp, 1)
        return (time.perf_counter() - start) / (args.spp * pixels)

    ref_mean = ref.mean(0)

    def config(strategy, **fields):
        return RenderConfig(strategy=strategy, techniques=("bsdf", technique), spp=args.spp,
                            integrator="path", max_depth=args.max_depth,
                            continuation=args.continuation, **fields)

    seconds = {strategy: [] for strategy in args.strategies}
    mitsuba_timings = []
    for _ in range(args.timing_rounds):  # alternating, so that load changes hit all alike
        for strategy in args.strategies:
            st = render(scene, config(strategy), progress=False).stats
            seconds[strategy].append(st["wall_seconds"] / (st["spp"] * pixels))
        mitsuba_timings.append(mitsuba_seconds())
    mitsuba_images = mitsuba_chunks(mi_scene, args.max_depth, args.spp, args.seeds, seed=2000)
    # Mitsuba's own seeds through the same test: the block statistic's false alarms
    mitsuba = {"variant": mi.variant(), **against_reference(mitsuba_images, ref),
               "seconds_per_sample": (float(np.median(mitsuba_timings)) if mitsuba_timings
                                      else None)}
    if mitsuba["seconds_per_sample"] is not None:
        mitsuba["samples_per_second"] = 1 / mitsuba["seconds_per_sample"]
        mitsuba["inverse_efficiency"] = mitsuba["relmse"]["mean"] * mitsuba["seconds_per_sample"]
    out = {"scene": str(path), "technique": technique, "max_depth": args.max_depth,
           "resolution": list(ref.shape[2:0:-1]), "spp": args.spp, "seeds": args.seeds,
           "ref_spp": args.ref_spp * args.ref_chunks, "mitsuba": mitsuba, "strategies": {}}
    saved = {"reference": ref_mean.astype(np.float32), "mitsuba": mitsuba_images.astype(np.float32)}
    for strategy in args.strategies:
        images, depth_mse, rates = [], [], []
        for seed in range(args.seeds):
            r = render(scene, config(strategy, seed=seed, layers=True), progress=False)
            images.append(np.asarray(r.image, np.float64))
            depth_mse.append([float(np.mean((r.layers[f"depth{v}"] - depth_refs[v]) ** 2))
                              for v in range(len(depth_refs))])
            rates.append(r.stats["samples_per_second"])
        jx = np.stack(images)
        saved[strategy] = jx.astype(np.float32)
        depth_mse = np.asarray(depth_mse)
        out["strategies"][strategy] = {
            **against_reference(jx, ref),
            "depth_mse": [mean_se(depth_mse[:, v]) for v in range(depth_mse.shape[1])],
            "samples_per_second": mean_se(rates),
            "seconds_per_sample": float(np.median(seconds[strategy])) if seconds[strategy]
            else None}
        entry = out["strategies"][strategy]
        if entry["seconds_per_sample"] is not None:  # relMSE at equal time, up to a constant
            entry["inverse_efficiency"] = entry["relmse"]["mean"] * entry["seconds_per_sample"]
    if "power" in args.strategies:
        p = out["strategies"]["power"]
        out["over_power"] = {}
        for strategy in args.strategies:
            o = out["strategies"][strategy]
            out["over_power"][strategy] = {
                "relmse_equal_spp": o["relmse"]["mean"] / p["relmse"]["mean"],
                "relmse_equal_time": (o["inverse_efficiency"] / p["inverse_efficiency"]
                                      if "inverse_efficiency" in o else None),
                "depth_mse_equal_spp": [od["mean"] / pd["mean"] if pd["mean"] else None
                                        for od, pd in zip(o["depth_mse"], p["depth_mse"])]}
    out["over_mitsuba"] = {
        strategy: {"relmse_equal_spp": o["relmse"]["mean"] / mitsuba["relmse"]["mean"],
                   "relmse_equal_time": (o["inverse_efficiency"] / mitsuba["inverse_efficiency"]
                                         if "inverse_efficiency" in o
                                         and "inverse_efficiency" in mitsuba else None),
                   "samples_per_second": (mitsuba["seconds_per_sample"] / o["seconds_per_sample"]
                                          if o["seconds_per_sample"] and
                                          mitsuba["seconds_per_sample"] else None)}
        for strategy, o in out["strategies"].items()}
    with io.atomic_path(args.out / path.stem / "images.npz") as tmp:
        np.savez_compressed(tmp, **saved)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenes", nargs="*", type=pathlib.Path,
                        default=[ROOT / "tests/scenes/box_area_v3.xml",
                                 ROOT / "tests/scenes/spheres_v05.xml",
                                 ROOT / "tests/scenes/veach_v05.xml",
                                 ROOT / "experiments/scenes/room.xml"])
    parser.add_argument("--resolution", type=lambda s: tuple(map(int, s.split("x"))),
                        help="WxH: both renderers' film (default: the file's)")
    parser.add_argument("--continuation", choices=("fresh", "bsdf"))
    parser.add_argument("--variant", default="llvm_ad_rgb",
                        help="Mitsuba's variant (default llvm_ad_rgb; scalar_rgb where it "
                        "cannot run)")
    parser.add_argument("--timing-rounds", type=int, default=3)
    parser.add_argument("--max-depth", type=int, default=4)
    parser.add_argument("--spp", type=int, default=64)
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--ref-spp", type=int, default=4096)
    parser.add_argument("--ref-chunks", type=int, default=4)
    parser.add_argument("--depth-ref-chunks", type=int, default=1,
                        help="chunks of the shallower max_depth references, which give only "
                        "the per-depth references (default 1: their noise adds spp/ref_spp "
                        "to each depth's MSE, alike for every strategy)")
    parser.add_argument("--strategies", type=lambda s: s.split(","),
                        default=["power", "optimal"])
    parser.add_argument("--out", type=pathlib.Path, default=ROOT / "results" / "path")
    parser.add_argument("--rescore", action="store_true",
                        help="no rendering: the mean and block tests again, from the saved "
                        "images and cached references (the same options as the run)")
    args = parser.parse_args()
    if args.max_depth < 2 or args.seeds < 2:
        parser.error("--max-depth must be >= 2 and --seeds >= 2")
    try:
        mi.set_variant(args.variant)
        mi.render(mi.load_dict(mi.cornell_box()), spp=1)
    except Exception as error:  # noqa: BLE001 (no libLLVM: any error of the backend)
        print(f"Mitsuba variant {args.variant} cannot run ({error}); using scalar_rgb")
        mi.set_variant("scalar_rgb")
    for path in args.scenes:
        config = {k: [str(p) for p in v] if k == "scenes" else v for k, v in vars(args).items()}
        if args.rescore:
            result = rescore(path, args)
            result["rescored"] = io.run_metadata(seed=0, config=config)
        else:
            result = study(path, args) | {"run": io.run_metadata(seed=0, config=config)}
        target = args.out / path.stem / "result.json"
        io.write_json(target, result)
        print(target)
        print(io.json_text({k: v for k, v in result.items() if k != "run"}))


if __name__ == "__main__":
    main()

"""Published scene files, unchanged, rendered by jaxmis and by Mitsuba 3 with the file's own
integrator: the issue-23 table.

    python experiments/published_scenes.py [FILE ...] [--data /tmp/mitsuba-data] [--spp 64]
        [--rounds 4] [--ref-spp 1024] [--ref-chunks 4] [--variant auto|llvm_ad_rgb|scalar_rgb]
        [--strategy power] [--out results/published] [--seed 0] [--rescore]

FILE: Mitsuba `.xml` or pbrt-v3 `.pbrt` files; default the four published Mitsuba scenes
under `--data` (a checkout of mitsuba-renderer/mitsuba-data, outside git):
`scenes/cbox/cbox-rgb.xml`, `scenes/cbox/mts1-cbox-rgb.xml`, `scenes/cbox/cbox.xml` and
`docs/scenes/integrator_direct_both.xml`.

Per file:
1. jaxmis loads it (`load_scene`, or `load_pbrt` with the integrator options it maps) and
   renders it with the file's integrator (`path` where the file says path), film and filter,
   `--rounds` times at `--spp` with seeds `seed + f + r`, f the file's own offset
   (`file_seed`: files of one geometry are independent checks; techniques: bsdf + the light
   technique Mitsuba uses, unless a pbrt file names them).
2. Mitsuba renders the same file (a pbrt file: its `save_scene` export) with the file's own
   integrator at `--ref-spp` in `--ref-chunks` seeds (chunk c: f + 10000 + 1009 c); the chunks
   are cached in `<out>/references/` keyed by the file's SHA-256, variant, spp and f.
3. The image mean's relative difference (standard error from the spread of jaxmis's rounds
   and the reference's chunks), and the 8x8-block test: |jaxmis - reference| <= 4 sigma per
   block and channel, beyond 1e-4 of the block's value (float32 rounding). A *silent*
   block (at most one of jaxmis's rounds non-zero, or all rounds equal: hardly any sample
   reached a light, as in a gaussian filter's tail beside a bright light, so the rounds'
   spread says little) takes at least the largest variance of rare hits: per pixel
   mu B / N, mu the reference's value, B the largest value of one sample (the brightest
   emitter's radiance), N jaxmis's samples; the table counts such blocks, and how many of
   the blocks beyond 4 sigma they are. (A silent block is thereby flagged only where the
   reference's block value exceeds about 16 B / (64 N).)

Writes `<out>/result.json` (configuration, seeds, versions, per-file numbers and the worst
blocks), `<out>/table.md` and `<out>/<file>-jaxmis.npz` (the rounds), atomically; prints the
table. `--rescore` recomputes the table from the saved rounds and cached references.
"""

from __future__ import annotations

import argparse
import contextlib
import io as stdio
import sys
import tempfile
import time
import warnings
import zlib
from pathlib import Path

import numpy as np
from tqdm import tqdm

from jaxmis import io
from jaxmis.mitsuba import load_scene, save_scene
from jaxmis.render.render import RenderConfig, render

sys.path.insert(0, str(Path(__file__).resolve().parent))
from validate_mitsuba import light_technique, pick_variant  # noqa: E402

DEFAULT_SCENES = ("scenes/cbox/cbox-rgb.xml", "scenes/cbox/mts1-cbox-rgb.xml",
                  "scenes/cbox/cbox.xml", "docs/scenes/integrator_direct_both.xml")
BLOCK, K_SIGMA = 8, 4.0
# float32 films: a block both renderers see without noise (inside a light seen directly)
# still differs by rounding, ~1e-5 relative in Mitsuba's weighted splats over 1e3-1e4 samples
ROUNDING = 1e-4
MAX_SAMPLES_PER_CALL = 1 << 24  # Mitsuba's wavefront per call (LLVM variant memory)


def load_jaxmis(path: Path) -> tuple[object, dict, list[str]]:
    """The jaxmis scene, the render options the file maps to, and the loader's warnings."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if path.suffix == ".pbrt":
            from jaxmis.scenefile.pbrt import load_pbrt

            loaded = load_pbrt(path)
            scene, options = loaded.scene, dict(loaded.options)
        else:
            scene, options = load_scene(path), {}
    options.pop("spp", None)
    return scene, options, [f"{w.category.__name__}: {w.message}" for w in caught]


def file_seed(path: Path) -> int:
    """A seed offset of its own for each file (by name), so that files of the same geometry
    (cbox-rgb.xml and cbox.xml) are independent checks, not the same random numbers twice."""
    return zlib.crc32(path.name.encode()) % 9973 * 1000


def mitsuba_chunks(mi, path: Path, jx_scene, spp: int, chunks: int, cache: Path) -> tuple:
    """Mitsuba's renders `[chunks, H, W, 3]` of the file with its own integrator, cached."""
    key = (f"{path.stem}-{io.file_sha256(path)[:12]}-{mi.variant()}-{chunks}x{spp}"
           f"-seed{file_seed(path)}.npz")
    target = cache / key
    if target.exists():
        with np.load(target) as data:
            return data["chunks"], float(data["seconds"]), str(target)
    with tempfile.TemporaryDirectory() as tmp:
        source = path
        if path.suffix == ".pbrt":  # Mitsuba reads the export
            source = Path(tmp) / "scene.xml"
            save_scene(jx_scene, source)
        with contextlib.redirect_stdout(stdio.StringIO()):
            scene = mi.load_file(str(source))
        w, h = (int(x) for x in scene.sensors()[0].film().size())
        per_call = max(1, MAX_SAMPLES_PER_CALL // (w * h))
        parts, start = [], time.perf_counter()
        for c in tqdm(range(chunks), desc=f"{path.stem} Mitsuba", unit="chunk"):
            acc, done = np.zeros((h, w, 3)), 0
            while done < spp:
                n = min(per_call, spp - done)
                seed = file_seed(path) + 10_000 + c * 1009 + done
                img = mi.render(scene, spp=n, seed=seed)
                acc += np.array(img, np.float64)[..., :3] * n
                done += n
            parts.append(acc / spp)
        seconds = time.perf_counter() - start
    stack = np.stack(parts)
    with io.atomic_path(target) as tmp_file:
        np.savez_compressed(tmp_file, chunks=stack, seconds=seconds, spp=spp,
                            variant=mi.variant(), source=str(path))
    return stack, seconds, str(target)


def blocks(img: np.ndarray, block: int = BLOCK) -> np.ndarray:
    h, w, c = img.shape
    return img[:h // block * block, :w // block * block].reshape(
        h // block, block, w // block, block, c)


def compare(jx: np.ndarray, ref: np.ndarray, jx_samples: int, sample_bound) -> dict:
    """Image mean and block test of jaxmis rounds `jx` `[R, H, W, 3]` (`jx_samples` samples
    per pixel in all) against reference chunks `ref` `[C, H, W, 3]`; `sample_bound` `[3]`:
    the largest value one sample can take (see `sample_bound`)."""
    jx_mean, ref_mean = jx.mean(0), ref.mean(0)
    jx_var = jx.var(0, ddof=1) / len(jx)  # of each pixel's mean
    ref_var = ref.var(0, ddof=1) / len(ref)
    m_jx, m_ref = float(jx_mean.mean()), float(ref_mean.mean())
    se = np.hypot(jx.mean((1, 2, 3)).std(ddof=1) / np.sqrt(len(jx)),
                  ref.mean((1, 2, 3)).std(ddof=1) / np.sqrt(len(ref)))
    bj, br = blocks(jx_mean).mean((1, 3)), blocks(ref_mean).mean((1, 3))
    vj = blocks(jx_var).sum((1, 3)) / BLOCK**4
    vr = blocks(ref_var).sum((1, 3)) / BLOCK**4
    # Sparse blocks (at most one round non-zero, or every round the same: hardly any jaxmis
    # sample reached a light, as in a gaussian filter's tail beside a bright light) say
    # little of jaxmis's variance. A pixel of mean mu whose samples are 0 or at most B has a
    # per-sample variance of at most mu B.
    nonzero_rounds = sum((blocks(r).mean((1, 3)) != 0).astype(int) for r in jx)
    silent = (vj == 0) | (nonzero_rounds < 2)
    rare = blocks(ref_mean.clip(0) * np.asarray(sample_bound) / jx_samples).sum((1, 3))
    vj = np.where(silent, np.maximum(vj, rare / BLOCK**4), vj)
    sigma = np.sqrt(vj + vr)
    excess = np.maximum(np.abs(bj - br) - ROUNDING * np.abs(br), 0)
    z = np.where(sigma > 0, excess / np.where(sigma > 0, sigma, 1), np.where(excess > 0, np.inf, 0))
    beyond = z > K_SIGMA
    worst = sorted(np.argwhere(beyond).tolist(), key=lambda t: -z[tuple(t)])[:12]
    return {
        "mean": {"jaxmis": m_jx, "mitsuba": m_ref, "rel_diff": (m_jx - m_ref) / m_ref,
                 "rel_se": float(se / m_ref)},
        "blocks": {"count": int(z.size), "beyond_4_sigma": int(beyond.sum()),
                   "max_z": float(z.max()), "silent": int(silent.sum()),
                   "silent_beyond": int((beyond & silent).sum()),
                   "worst": [{"row": i, "col": j, "channel": c, "jaxmis": float(bj[i, j, c]),
                              "mitsuba": float(br[i, j, c]), "z": float(z[i, j, c]),
                              "silent": bool(silent[i, j, c])} for i, j, c in worst]},
    }


def sample_bound(scene) -> np.ndarray:
    """Per channel, the largest emitted radiance: the largest value of one direct-light
    sample of these scenes (a camera ray seeing a light; with diffuse BSDFs f cos / pdf <= 1
    for a BSDF sample, and a power-heuristic light sample is at most half its BSDF-sampled
    counterpart). A path's sample sums one such term per vertex: there it is a scale, not a
    bound."""
    return np.max([s.emitter.radiance for s in scene.emitters], axis=0)


def study(path: Path, args, mi, cache: Path) -> dict:
    scene, options, notes = load_jaxmis(path)
    technique, matches, kinds = light_technique(scene, "auto")
    options.setdefault("techniques", ("bsdf", technique))
    options.setdefault("strategy", args.strategy)
    for note in notes:
        print(f"[{path.stem}] {note}")
    ref, ref_seconds, ref_file = mitsuba_chunks(mi, path, scene, args.ref_spp,
                                                args.ref_chunks, cache)
    s = scene.sensor
    if ref.shape[1:3] != (s.height, s.width):
        raise SystemExit(f"{path}: film {ref.shape[2]}x{ref.shape[1]} in Mitsuba vs "
                         f"{s.width}x{s.height} in jaxmis")
    saved = args.out / f"{path.stem}-jaxmis.npz"
    if args.rescore:
        with np.load(saved) as data:
            jx, rates = data["rounds"].astype(np.float64), data["rates"]
            integrator = (str(data["integrator"][0]), int(data["integrator"][1]))
    else:
        images, rates = [], []
        seeds = np.arange(args.rounds) + args.seed + file_seed(path)
        for seed in tqdm(seeds, desc=f"{path.stem} jaxmis", unit="round"):
            result = render(scene, RenderConfig(spp=args.spp, seed=int(seed), **options),
                            progress=False)
            images.append(np.asarray(result.image, np.float64))
            rates.append(result.stats["samples_per_second"])
        integrator = (result.stats["integrator"], result.stats.get("max_depth") or 0)
        jx = np.stack(images)
        with io.atomic_path(saved) as tmp_file:
            np.savez_compressed(tmp_file, rounds=jx.astype(np.float32), rates=rates,
                                integrator=np.array(integrator, dtype=object).astype(str),
                                seeds=seeds)
    out = compare(jx, ref, len(jx) * args.spp, sample_bound(scene))
    out |= {"file": str(path), "sha256": io.file_sha256(path),
            "resolution": [s.width, s.height], "gaussian_stddev": s.gaussian_stddev,
            "integrator": integrator[0], "max_depth": integrator[1] or None,
            "jaxmis_options": {k: list(v) if isinstance(v, tuple) else v
                               for k, v in options.items()},
            "lights": kinds, "light_technique_matches_mitsuba": matches,
            "load_warnings": notes, "jaxmis_samples_per_second": float(np.median(rates)),
            "reference": {"file": ref_file, "seconds": ref_seconds,
                          "spp": args.ref_spp * args.ref_chunks, "chunks": args.ref_chunks}}
    m, b = out["mean"], out["blocks"]
    print(f"[{path.stem}] {out['integrator']} md {out['max_depth']}: mean "
          f"{100 * m['rel_diff']:+.3f} % ± {100 * m['rel_se']:.3f}; blocks beyond 4 sigma "
          f"{b['beyond_4_sigma']}/{b['count']} (max z {b['max_z']:.1f}; silent "
          f"{b['silent']}, of them beyond {b['silent_beyond']})")
    return out


def table(results: list[dict], args) -> str:
    rows = ["| file | film | integrator | jaxmis spp | Mitsuba spp | mean diff ± se | "
            "blocks > 4σ | max z | silent blocks (> 4σ) |", "|---" * 9 + "|"]
    for r in results:
        m, b = r["mean"], r["blocks"]
        integ = r["integrator"] + (f" {r['max_depth']}" if r["integrator"] == "path" else "")
        rows.append(f"| {Path(r['file']).name} | {r['resolution'][0]}x{r['resolution'][1]} | "
                    f"{integ} | {args.spp}x{args.rounds} | {r['reference']['spp']} | "
                    f"{100 * m['rel_diff']:+.3f}% ± {100 * m['rel_se']:.3f} | "
                    f"{b['beyond_4_sigma']}/{b['count']} | {b['max_z']:.1f} | "
                    f"{b['silent']} ({b['silent_beyond']}) |")
    return "\n".join(rows) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("files", nargs="*", type=Path)
    ap.add_argument("--data", type=Path, default=Path("/tmp/mitsuba-data"))
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--ref-spp", type=int, default=1024, help="per reference chunk")
    ap.add_argument("--ref-chunks", type=int, default=4)
    ap.add_argument("--variant", default="auto", choices=["auto", "llvm_ad_rgb", "scalar_rgb"])
    ap.add_argument("--strategy", default="power")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("results/published"))
    ap.add_argument("--rescore", action="store_true",
                    help="no rendering: the saved jaxmis rounds against the cached references")
    args = ap.parse_args(argv)
    if args.rounds < 2 or args.ref_chunks < 2:
        ap.error("--rounds and --ref-chunks must be at least 2 (variances from their spread)")
    files = args.files or [args.data / name for name in DEFAULT_SCENES]
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        ap.error(f"not found: {', '.join(missing)}")
    variant, why = pick_variant(args.variant)
    import mitsuba as mi

    mi.set_variant(variant)
    print(f"Mitsuba {mi.__version__} {variant} ({why})")
    results = [study(f, args, mi, args.out / "references") for f in files]
    text = table(results, args)
    meta = io.run_metadata(seed=args.seed, config={**{k: str(v) if isinstance(v, Path) else v
                                                      for k, v in vars(args).items()},
                                                   "files": [str(f) for f in files],
                                                   "variant": variant, "variant_why": why},
                           packages=("jaxmis", "jax", "numpy", "mitsuba", "drjit", "embreex"))
    io.write_json(args.out / "result.json", {**meta, "results": results})
    io.write_text(args.out / "table.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

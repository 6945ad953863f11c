"""Validate the jaxmis renderer against Mitsuba 3's `direct` integrator.

    python experiments/validate_mitsuba.py SCENE.xml [SCENE.xml ...] [--builtin NAME ...]
        [--spp N] [--ref-spp M] [--rounds R] [--out DIR] [--seed S]
        [--variant auto|llvm_ad_rgb|scalar_rgb] [--technique auto|area|spherical|parallel]
        [--width W --height H]   (built-in scenes only)

For each scene:

1. **Reference**: Mitsuba `direct` (`emitter_samples = bsdf_samples = 1`, power heuristic) at
   `--ref-spp`, rendered in chunks with distinct seeds (their spread gives the reference's own
   per-pixel variance).
2. **Equal spp, same run**: `--rounds` rounds, each rendering Mitsuba and then jaxmis with each
   of `--strategies` (default `power`; techniques `--techniques`, default `('bsdf', T)`) at
   `--spp`, with fresh seeds per round. Both
   are warmed up first (jaxmis compiles its kernels, Mitsuba's LLVM variant its kernels), so the
   timed rounds measure steady-state samples/s, interleaved so that load from other processes
   hits both alike. A sample = one pixel sample with one BSDF and one light sample.
3. **Report**: image means (jaxmis = average of the rounds) and their relative difference with
   its standard error, the 8x8-block test (|Δ| <= k·σ, σ from per-pixel variances across the
   rounds and the reference chunks, k = 4), relMSE of each renderer's single-round images
   against the reference (mean over pixels of (x - ref)² / (ref² + 1e-4), averaged over rounds;
   plus MSE / mean(ref)²), and Msamples/s of both.

The light technique `T` follows Mitsuba: Mitsuba samples sphere emitters by solid angle (cone),
rectangles and mesh triangles uniformly by area, so jaxmis uses 'spherical' when all lights are
spheres and 'area' when none is. jaxmis applies one technique to every light: for mixed scenes
the majority kind decides and the result says `technique_matches_mitsuba: false` (the
expectation still agrees, the noise does not). Mitsuba also treats a whole mesh as one emitter
(a triangle picked by area) where jaxmis selects each triangle as a light: same expectation.

Mitsuba variant: `auto` tries `llvm_ad_rgb` in a subprocess (it aborts the process with
Debian's LLVM 15; `apt-get install libllvm19` fixes it) and falls back to `scalar_rgb`.

Built-in scenes (`--builtin veach`, ...) are exported with `save_scene` to
`<out>/<name>/scene/scene.xml`; Mitsuba renders the export, jaxmis the in-memory scene (so the
comparison also checks the export).

Results, written atomically under `<out>/<scene>/` (default `results/validate`):
`result.json` (configuration, seeds, versions, numbers), `reference.exr`, `jaxmis.exr`
(average of the rounds), `mitsuba_<spp>spp.exr` (round 0) and `.npy` twins of each.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from tqdm import tqdm

from jaxmis.io import atomic_path, run_metadata, write_json
from jaxmis.mitsuba import load_scene, save_scene
from jaxmis.render.render import RenderConfig, render

BLOCK = 8
K_SIGMA = 4.0
REL_EPS = 1e-4
MAX_SAMPLES_PER_CALL = 1 << 24  # Mitsuba wavefront size (LLVM variant memory)

_PROBE = """
import mitsuba as mi
mi.set_variant("llvm_ad_rgb")
scene = mi.load_dict({"type": "scene", "integrator": {"type": "direct"},
                      "s": {"type": "sphere"}, "e": {"type": "constant"},
                      "sensor": {"type": "perspective",
                                 "film": {"type": "hdrfilm", "width": 4, "height": 4}}})
import numpy as np
print(float(np.array(mi.render(scene, spp=4)).mean()))
"""


def pick_variant(requested: str) -> tuple[str, str]:
    """The Mitsuba variant to use and why."""
    if requested != "auto":
        return requested, "requested"
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                              timeout=300)
    except subprocess.TimeoutExpired:
        return "scalar_rgb", "llvm_ad_rgb probe timed out"
    if proc.returncode == 0:
        return "llvm_ad_rgb", "llvm_ad_rgb probe rendered"
    last = (proc.stderr.strip().splitlines() or ["?"])[-1]
    return "scalar_rgb", f"llvm_ad_rgb failed (rc {proc.returncode}: {last[:200]})"


def light_technique(scene, requested: str) -> tuple[str, bool, dict]:
    """jaxmis light technique matching Mitsuba's, whether it matches for every light, and the
    count of each light kind."""
    kinds = {"sphere": 0, "rectangle": 0, "triangle": 0}
    for shape in scene.emitters:
        if shape.sphere is not None:
            kinds["sphere"] += 1
        elif shape.rectangle:
            kinds["rectangle"] += 1
        else:
            kinds["triangle"] += len(shape.mesh.faces)
    polygons = kinds["rectangle"] + kinds["triangle"]
    auto = "spherical" if kinds["sphere"] > polygons else "area"
    technique = auto if requested == "auto" else requested
    matches = (technique == "spherical" and polygons == 0) or (
        technique == "area" and kinds["sphere"] == 0)
    return technique, matches, kinds


def block_stats(mean: np.ndarray, var_pix: np.ndarray, block: int = BLOCK):
    """Block means and variances of the block means, from per-pixel variances of `mean`."""
    h, w, c = mean.shape
    hb, wb = h // block, w // block
    shape = (hb, block, wb, block, c)
    m = mean[:hb * block, :wb * block].reshape(shape).mean((1, 3))
    v = var_pix[:hb * block, :wb * block].reshape(shape).sum((1, 3)) / block**4
    return m, v


def rel_mse(img: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """(mean over pixels of (x - ref)² / (ref² + REL_EPS), MSE / mean(ref)²); channels
    averaged per pixel first for the reference's square."""
    err = (img - ref) ** 2
    per_pixel = float(np.mean(err / (ref**2 + REL_EPS)))
    return per_pixel, float(np.mean(err) / max(float(np.mean(ref)) ** 2, 1e-30))


def save_image(out: Path, name: str, img: np.ndarray, mi) -> list[str]:
    img = np.ascontiguousarray(img, np.float32)
    with atomic_path(out / f"{name}.npy") as tmp, open(tmp, "wb") as f:
        np.save(f, img)
    with atomic_path(out / f"{name}.exr") as tmp:
        mi.Bitmap(img).write(str(tmp))
    return [f"{name}.npy", f"{name}.exr"]


class MitsubaDirect:
    """Mitsuba 3 `direct` (power heuristic, one emitter + one BSDF sample) on jaxmis scenes,
    exported with `save_scene`."""

    def __init__(self, variant: str):
        import mitsuba as mi

        mi.set_variant(variant)
        self.mi, self.variant = mi, variant
        self.integrator = mi.load_dict({"type": "direct", "emitter_samples": 1,
                                        "bsdf_samples": 1})

    def load(self, scene):
        with tempfile.TemporaryDirectory() as tmp:
            save_scene(scene, Path(tmp) / "scene.xml")
            with contextlib.redirect_stdout(io.StringIO()):
                return self.mi.load_file(str(Path(tmp) / "scene.xml"))

    def render(self, mscene, spp: int, seed: int) -> tuple[np.ndarray, float]:
        """The image `[H, W, 3]` and the seconds it took."""
        start = time.perf_counter()
        image = np.array(self.mi.render(mscene, integrator=self.integrator, spp=spp,
                                        seed=seed), np.float32)[..., :3]
        return image, time.perf_counter() - start


class MitsubaRunner:
    def __init__(self, mi, path: Path):
        self.mi = mi
        with contextlib.redirect_stdout(io.StringIO()):
            self.scene = mi.load_file(str(path))
        self.integrator = mi.load_dict({"type": "direct", "emitter_samples": 1,
                                        "bsdf_samples": 1})
        film = self.scene.sensors()[0].film()
        self.width, self.height = (int(x) for x in film.size())

    def render(self, spp: int, seed: int) -> np.ndarray:
        """`spp` samples per pixel in one call or several (summed with weights)."""
        per_call = max(1, MAX_SAMPLES_PER_CALL // (self.width * self.height))
        acc, done, part = 0.0, 0, 0
        while done < spp:
            n = min(per_call, spp - done)
            img = self.mi.render(self.scene, integrator=self.integrator, spp=n,
                                 seed=seed * 1009 + part)
            acc = acc + np.array(img, np.float64)[..., :3] * n
            done += n
            part += 1
        return acc / spp


def _jaxmis_stats(label, name, jx_imgs, seconds, stats, ref, ref_var, pixels, spp) -> dict:
    """Mean, block test and relMSE of one strategy's rounds against the reference."""
    jx_stack = np.stack(jx_imgs)
    jx = jx_stack.mean(0)
    jx_var = jx_stack.var(0, ddof=1) / len(jx_imgs)
    m_ref, m_jx = float(ref.mean()), float(jx.mean())
    se_ref = float(np.sqrt(ref_var.sum()) / ref.size)
    se_jx = float(np.sqrt(jx_var.sum()) / jx.size)
    rel = (m_jx - m_ref) / m_ref if m_ref else float("nan")
    rel_se = np.hypot(se_jx, se_ref) / m_ref if m_ref else float("nan")
    bj, vj = block_stats(jx, jx_var)
    br, vr = block_stats(ref, ref_var)
    sigma = np.sqrt(vj + vr)
    diff = bj - br
    z = np.abs(diff) / np.maximum(sigma, 1e-30)
    bound = K_SIGMA * sigma + 1e-5 * np.maximum(np.abs(br), 1e-3)
    failing = np.argwhere(np.abs(diff) > bound)
    relmse = [rel_mse(img, ref) for img in jx_imgs]
    solve = [st.get("solve_status") for st in stats if st.get("solve_status")]
    out = {
        "mean": {"jaxmis": m_jx, "rel_diff": rel, "rel_diff_se": rel_se,
                 "rel_diff_z": rel / rel_se if rel_se else float("nan")},
        "blocks": {"k": K_SIGMA, "block": BLOCK, "count": int(z.size),
                   "failing": int(len(failing)), "max_z": float(z.max()),
                   "max_abs_rel_diff": float(np.max(np.abs(diff) / np.maximum(
                       np.abs(br), 1e-3 * max(m_ref, 1e-30)))),
                   "worst": [{"row": int(i), "col": int(j), "channel": int(c),
                              "jaxmis": float(bj[i, j, c]), "reference": float(br[i, j, c]),
                              "z": float(z[i, j, c])}
                             for i, j, c in sorted(failing.tolist(),
                                                   key=lambda t: -z[tuple(t)])[:10]]},
        "relmse": float(np.median([r[0] for r in relmse])),
        "relmse_global": float(np.median([r[1] for r in relmse])),
        "Msamples_per_s": float(np.median([pixels * spp / s / 1e6 for s in seconds])),
        "Msamples_per_s_internal": float(np.median(
            [st["samples_per_second"] for st in stats]) / 1e6),
        "nonfinite_samples": int(sum(st["nonfinite_samples"] for st in stats)),
        "solve_status": solve[-1] if solve else None,
    }
    print(f"[{label}] {name}: mean {100 * rel:+.3f} % (± {100 * rel_se:.3f} %, "
          f"z = {out['mean']['rel_diff_z']:+.1f}); blocks {len(failing)}/{z.size} beyond "
          f"{K_SIGMA:g} sigma (max z {z.max():.1f}); relMSE {out['relmse']:.4g}; "
          f"{out['Msamples_per_s']:.3g} Msamples/s")
    return out, jx


def validate(label: str, jx_scene, mi_path: Path, args, mi, variant: str, variant_why: str,
             out: Path, extra: dict) -> dict:
    technique, matches, kinds = light_technique(jx_scene, args.technique)
    techniques = tuple(args.techniques.split(",")) if args.techniques else ("bsdf", technique)
    mr = MitsubaRunner(mi, mi_path)
    if (mr.width, mr.height) != (jx_scene.sensor.width, jx_scene.sensor.height):
        raise SystemExit(f"{label}: film {mr.width}x{mr.height} in Mitsuba vs "
                         f"{jx_scene.sensor.width}x{jx_scene.sensor.height} in jaxmis")
    pixels = mr.width * mr.height
    strategies = args.strategies.split(",")

    def cfg(strategy, spp, seed):
        return RenderConfig(strategy=strategy, techniques=techniques, spp=spp, seed=seed)

    print(f"[{label}] {mr.width}x{mr.height}, lights {kinds}, jaxmis techniques {techniques}"
          f"{'' if matches else ' (light technique differs from Mitsuba for some lights)'}, "
          f"Mitsuba {variant}")

    # warm-up: compile jaxmis's kernels and Mitsuba's (LLVM) kernels, not timed
    for strategy in strategies:
        render(jx_scene, cfg(strategy, 8, args.seed + 999), progress=False)
    mr.render(args.spp, args.seed + 999)

    # reference in chunks
    chunks = max(4, -(-args.ref_spp // max(args.spp, 1024)))
    chunk_spp = -(-args.ref_spp // chunks)
    ref_parts, t0 = [], time.perf_counter()
    for c in tqdm(range(chunks), desc=f"{label} reference", unit="chunk"):
        ref_parts.append(mr.render(chunk_spp, args.seed + 10_000 + c))
    ref_seconds = time.perf_counter() - t0
    ref_parts = np.stack(ref_parts)
    ref = ref_parts.mean(0)
    ref_var = ref_parts.var(0, ddof=1) / chunks

    # equal spp, interleaved: per round Mitsuba, then every jaxmis strategy
    mi_imgs, mi_seconds = [], []
    jx_runs = {name: ([], [], []) for name in strategies}  # images, seconds, stats
    for r in tqdm(range(args.rounds), desc=f"{label} equal spp", unit="round"):
        seed = args.seed + r
        t0 = time.perf_counter()
        mi_imgs.append(mr.render(args.spp, seed))
        mi_seconds.append(time.perf_counter() - t0)
        for name in strategies:
            t0 = time.perf_counter()
            res = render(jx_scene, cfg(name, args.spp, seed), progress=False)
            imgs, seconds, stats = jx_runs[name]
            seconds.append(time.perf_counter() - t0)
            imgs.append(np.asarray(res.image, np.float64))
            stats.append(res.stats)
    jaxmis, files = {}, save_image(out, "reference", ref, mi)
    for name, (imgs, seconds, stats) in jx_runs.items():
        jaxmis[name], mean_img = _jaxmis_stats(label, name, imgs, seconds, stats, ref, ref_var,
                                               pixels, args.spp)
        files += save_image(out, f"jaxmis_{name}", mean_img, mi)
    files += save_image(out, f"mitsuba_{args.spp}spp", mi_imgs[0], mi)
    mi_relmse = [rel_mse(img, ref) for img in mi_imgs]
    summary = {
        "scene": label, "resolution": [mr.width, mr.height], "lights": kinds,
        "jaxmis_techniques": list(techniques), "technique_matches_mitsuba": matches,
        "mitsuba_variant": variant, "mitsuba_variant_reason": variant_why,
        "reference_mean": float(ref.mean()),
        "jaxmis": jaxmis,
        "mitsuba": {"mean": float(np.mean([img.mean() for img in mi_imgs])),
                    "relmse": float(np.median([r[0] for r in mi_relmse])),
                    "relmse_global": float(np.median([r[1] for r in mi_relmse])),
                    "Msamples_per_s": float(np.median([pixels * args.spp / s / 1e6
                                                       for s in mi_seconds]))},
        "spp": args.spp, "relmse_eps": REL_EPS, "statistic": "median over interleaved rounds",
        "reference": {"spp": chunks * chunk_spp, "chunks": chunks, "seconds": ref_seconds},
        "files": files,
        **extra,
    }
    meta = run_metadata(seed=args.seed, config={
        "spp": args.spp, "ref_spp": args.ref_spp, "rounds": args.rounds,
        "techniques": list(techniques), "strategies": strategies, "variant": variant,
        "scene_file": str(mi_path)},
        packages=("jaxmis", "jax", "jaxlib", "numpy", "mitsuba", "drjit", "embreex"))
    write_json(out / "result.json", {**meta, "result": summary})
    print(f"[{label}] Mitsuba relMSE {summary['mitsuba']['relmse']:.4g}, "
          f"{summary['mitsuba']['Msamples_per_s']:.3g} Msamples/s; wrote {out}/result.json")
    return summary


def export_builtin(name: str, args, out: Path):
    from jaxmis.render.builtin import builtin_scene

    scene = builtin_scene(name, width=args.width, height=args.height, spp=args.spp)
    final = out / "scene"
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out, prefix=".scene."))
    try:
        save_scene(scene, tmp / "scene.xml")
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return scene, final / "scene.xml"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenes", nargs="*", type=Path, help="Mitsuba scene files")
    ap.add_argument("--builtin", action="append", default=[],
                    help="a built-in scene (veach, tilted, many-lights); repeatable")
    ap.add_argument("--spp", type=int, default=64, help="equal-spp comparison (default 64)")
    ap.add_argument("--ref-spp", type=int, default=4096, help="reference spp (default 4096)")
    ap.add_argument("--rounds", type=int, default=3,
                    help="interleaved equal-spp rounds (default 3, at least 2)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("results/validate"))
    ap.add_argument("--variant", default="auto", choices=["auto", "llvm_ad_rgb", "scalar_rgb"])
    ap.add_argument("--technique", default="auto",
                    choices=["auto", "area", "spherical", "parallel"])
    ap.add_argument("--techniques", default=None,
                    help="jaxmis technique set, comma-separated (default: bsdf + the light "
                    "technique matching Mitsuba's)")
    ap.add_argument("--strategies", default="power",
                    help="jaxmis strategies, comma-separated (default power)")
    ap.add_argument("--width", type=int, default=None, help="built-in scenes: film width")
    ap.add_argument("--height", type=int, default=None, help="built-in scenes: film height")
    args = ap.parse_args(argv)
    if not args.scenes and not args.builtin:
        ap.error("give scene files and/or --builtin NAME")
    if args.rounds < 2:
        ap.error("--rounds must be at least 2 (the block test needs a variance estimate)")

    variant, why = pick_variant(args.variant)
    import mitsuba as mi

    mi.set_variant(variant)
    print(f"Mitsuba {mi.__version__} variant {variant} ({why})")
    summaries = []
    for path in args.scenes:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            scene = load_scene(path)
        notes = [f"{w.category.__name__}: {w.message}" for w in caught]
        for n in notes:
            print(f"[{path.stem}] {n}")
        summaries.append(validate(path.stem, scene, path, args, mi, variant, why,
                                  args.out / path.stem, {"load_warnings": notes}))
    for name in args.builtin:
        out = args.out / f"builtin-{name}"
        scene, xml = export_builtin(name, args, out)
        summaries.append(validate(f"builtin-{name}", scene, xml, args, mi, variant, why, out,
                                  {"exported_scene": str(xml)}))
    print("\n| scene | strategy | mean diff | blocks beyond 4 sigma | max block |diff| | "
          "relMSE (Mitsuba) | Msamples/s (Mitsuba) |")
    print("|---|---|---|---|---|---|---|")
    for s in summaries:
        for name, j in s["jaxmis"].items():
            m = j["mean"]
            print(f"| {s['scene']} | {name} | {100 * m['rel_diff']:+.2f}% ± "
                  f"{100 * m['rel_diff_se']:.2f} | {j['blocks']['failing']}/"
                  f"{j['blocks']['count']} | {100 * j['blocks']['max_abs_rel_diff']:.1f}% | "
                  f"{j['relmse']:.3g} ({s['mitsuba']['relmse']:.3g}) | "
                  f"{j['Msamples_per_s']:.3g} ({s['mitsuba']['Msamples_per_s']:.3g}) |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

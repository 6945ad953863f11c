"""Render throughput against its ceiling and against Mitsuba 3, all measured in one run.

1. Ceiling: embreex closest-hit and occlusion rays/s (1 thread, all threads) on each scene's
   camera rays, the in-kernel primitive loop's rays/s, and the samples/s that 3 rays per
   sample (camera, BSDF, shadow) allow.
2. Budget: where a pass spends its time, stage by stage (each stage blocked on, so the sum
   exceeds an overlapped pass), in-kernel and Embree, against the ceiling; every pixel is
   shaded (a render shades only the seen prefix, `passes.SEEN_STEPS`).
3. Samples/s of jaxmis `power` (bsdf + the light technique Mitsuba uses) and Mitsuba 3
   `direct` (emitter_samples = bsdf_samples = 1, power heuristic; `llvm_ad_rgb` when it works,
   probed in a subprocess, else `scalar_rgb`) on each validation scene (`tests/scenes`) at
   32x24, 256x256 and 1920x1080, interleaved, both warm: the best of rounds and the median
   of the rounds' paired ratios.
4. `optimal` vs `power` time per pass.

Writes `results/bench/render.{json,md}` (atomically).
Usage: python benchmarks/bench_render.py [--rounds 4] [--quick] [--out results/bench]
"""

import argparse
import dataclasses
import sys
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from jaxmis.geometry import RayTracer
from jaxmis.geometry.inkernel import closest_hits, triangle_rows
from jaxmis.io import run_metadata, write_json, write_text
from jaxmis.mitsuba import load_scene
from jaxmis.render import passes as P
from jaxmis.render.prepare import IN_KERNEL_MAX_ROWS, prepare
from jaxmis.render.render import RenderConfig, render
from jaxmis.render.rng import seed_word

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))
from validate_mitsuba import MitsubaDirect, light_technique, pick_variant  # noqa: E402

SCENES = ("box_area_v3", "meshlight_v05", "spheres_v05", "veach_v05")
FILMS = ((32, 24), (256, 256), (1920, 1080))
SAMPLES = {(32, 24): 1 << 18, (256, 256): 1 << 21, (1920, 1080): 1 << 22}  # per timed render


def _best(fn, repeats=5):
    fn()
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def _scene(name, width, height):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = load_scene(ROOT / "tests" / "scenes" / f"{name}.xml")
    return dataclasses.replace(scene, sensor=dataclasses.replace(scene.sensor, width=width,
                                                                  height=height))


def _config(scene, **kw):
    technique, _, _ = light_technique(scene, "auto")
    return RenderConfig(strategy="power", techniques=("bsdf", technique), **kw)


# -- 1. ceiling ----------------------------------------------------------------------------

def ceiling(name, width=256, height=256) -> dict:
    scene = _scene(name, width, height)
    p = prepare(scene, _config(scene, intersect="embree"))
    k = p.camera.num_pixels
    cam = p.camera.kernel_params(jnp.float32)
    st = P._static(p, 1)
    pixels = jnp.arange(k, dtype=jnp.int32)
    o, d = (np.asarray(a) for a in P._camera_rays(cam, seed_word(0), jnp.int32(0), pixels,
                                                  st=st))
    row = {"scene": name, "triangles": p.tracer.num_triangles, "spheres": p.tracer.num_spheres,
           "rays": k}
    if p.tracer.num_triangles:
        prim, t = p.tracer.triangle_hits(o, d)
        tmax = np.where(np.isfinite(t), 0.5 * t, 1e3).astype(np.float32)
        for threads in (1, p.tracer.threads):
            tracer = RayTracer(p.tracer.mesh, None, threads=threads, chunk_size=1 << 14)
            row[f"closest_{threads}t"] = k / _best(lambda: tracer.triangle_hits(o, d))
            row[f"occluded_{threads}t"] = k / _best(lambda: tracer.triangles_occluded(o, d, tmax))
    arrays = p.arrays  # the in-kernel loop's rows as an in-kernel render makes them
    rows = triangle_rows(arrays.vertices, arrays.faces,
                         prepare(scene, _config(scene, intersect="kernel")).triangles)
    oc, dc = tuple(jnp.asarray(o[:, i]) for i in range(3)), tuple(jnp.asarray(d[:, i])
                                                                   for i in range(3))
    loop = jax.jit(lambda rows, oc, dc: closest_hits(
        rows, arrays.centers, arrays.radii, [(oc, dc, jnp.full(k, jnp.inf), None)]))
    row["in_kernel"] = k / _best(lambda: jax.block_until_ready(loop(rows, oc, dc)))
    if p.tracer.num_triangles:
        threads = p.tracer.threads
        row["embree_samples_per_s"] = 1 / (2 / row[f"closest_{threads}t"]
                                           + 1 / row[f"occluded_{threads}t"])
    row["in_kernel_samples_per_s"] = row["in_kernel"] / 3
    return row


# -- 2. budget -----------------------------------------------------------------------------

def budget(name, width=256, height=256, passes=4) -> dict:
    """Seconds per pass by stage, each stage blocked on (single device, no overlap)."""
    scene = _scene(name, width, height)
    out = {}
    for mode in ("kernel", "embree"):
        cfg = _config(scene, intersect=mode)
        p = prepare(scene, cfg)
        pipe = P.Pipeline(p, 0, cfg.tile_pixels, devices=1, sync=True)
        strategy, counts = cfg.strategy, (1,) * len(p.techniques)
        st, arrays, tracer = pipe.st, pipe.arrays, p.tracer
        tech = st.techniques
        times = {}

        def stage(label, fn, *a, **kw):
            start = time.perf_counter()
            res = fn(*a, **kw)
            jax.block_until_ready(res)
            times[label] = times.get(label, 0.0) + time.perf_counter() - start
            return res

        def one_pass(pass_index, tile):
            args = (pipe.cam, pipe.seed, jnp.int32(pass_index), pipe.pixels[tile])
            if p.in_kernel:
                prim, t = stage("camera rays + hits (kernel)", P._camera_hits, arrays, *args,
                                st=st)
                sh = stage("shade", P._shade, arrays, *args, prim, t, st=st)
                hp, vis, ht = stage("technique-ray hits (kernel)", P._technique_hits, arrays,
                                    sh, st=st)
                parts = stage("evaluate", P._evaluate, arrays, sh, hp, vis, ht, st=st)
            else:
                o, d = stage("camera rays", lambda: tuple(
                    np.asarray(a) for a in P._camera_rays(*args, st=st)))
                prim, _ = stage("Embree camera rays", tracer.triangle_hits, o, d, with_t=False)
                sh, _, ro, rd, rt, first = stage("shade + spheres + ray arrays",
                                                 P._shade_rays, arrays, *args, prim, st=st)
                ro, rd, rt = stage("host copies", lambda: tuple(np.asarray(a)
                                                                for a in (ro, rd, rt)))
                hp, ht, bl = P.embree_technique_hits(p, tech.names, ro, rd, rt, first, stage)
                parts = stage("spheres + evaluate", P._evaluate_embree, arrays, sh, hp, ht, bl,
                              first, st=st)
            evs, _, _ = stage("stack (finish)", pipe._finish, parts, sh, tile)
            return jax.tree.map(lambda a: a[0], evs)

        states = [pipe.place(strategy.init(counts, (pipe.tile,), 3, jnp.float32))
                  for _ in range(pipe.n_tiles)]  # placed as render does: one compiled add
        for tile in range(pipe.n_tiles):  # compile
            ev = one_pass(0, tile)
            jax.block_until_ready(strategy.add(counts, states[tile], ev.pdfs, ev.f))
        times.clear()
        start = time.perf_counter()
        for i in range(passes):
            for tile in range(pipe.n_tiles):
                ev = one_pass(i + 1, tile)
                states[tile] = stage("strategy", strategy.add, counts, states[tile], ev.pdfs,
                                     ev.f)
        wall = time.perf_counter() - start
        times = {k: v / passes for k, v in times.items()}
        times["Python, dispatch"] = wall / passes - sum(times.values())
        out[mode] = {"seconds_per_pass": times, "pixels": p.camera.num_pixels,
                     "samples_per_s": p.camera.num_pixels * passes / wall}
    return out


# -- 3. jaxmis vs Mitsuba ------------------------------------------------------------------

def throughput(names, films, rounds, mitsuba, bar) -> list:
    rows = []
    for name in names:
        for width, height in films:
            scene = _scene(name, width, height)
            pixels = width * height
            spp = max(2, SAMPLES[(width, height)] // pixels)
            cfg = _config(scene, spp=spp)
            row = {"scene": name, "film": f"{width}x{height}", "spp": spp}
            mscene = mitsuba.load(scene) if mitsuba else None
            if mitsuba:
                mitsuba.render(mscene, spp, 99)  # compile its kernels
            ours, theirs = [], []
            for r in range(rounds):
                stats = render(scene, dataclasses.replace(cfg, seed=r), progress=False).stats
                ours.append(stats["samples_per_second"])
                row["compile_seconds"] = stats["compile_seconds"]
                row["intersection"] = stats["intersection"]
                row["passes_per_call"] = stats["passes_per_call"]
                if mitsuba:
                    theirs.append(pixels * spp / mitsuba.render(mscene, spp, r)[1])
            row["jaxmis"] = max(ours)
            if mitsuba:
                row["mitsuba"] = max(theirs)
                row["ratio"] = row["jaxmis"] / row["mitsuba"]
                # each round's renders run back to back: steadier on a machine whose speed
                # drifts than the maxima, which may come from different phases
                row["paired_ratio"] = float(np.median(np.array(ours) / np.array(theirs)))
            rows.append(row)
            bar.update(1)
    return rows


def optimal_vs_power(name="veach_v05", film=(256, 256), spp=16, rounds=5) -> dict:
    """`optimal` / `power` wall time, renders alternating: the minima's ratio and the median
    of the paired ratios (the machine's speed drifts between renders)."""
    scene = _scene(name, *film)
    walls = {"power": [], "optimal": []}
    for _ in range(rounds):
        for strategy in walls:
            cfg = dataclasses.replace(_config(scene, spp=spp), strategy=strategy)
            walls[strategy].append(render(scene, cfg, progress=False).stats["wall_seconds"])
    power, optimal = np.array(walls["power"]), np.array(walls["optimal"])
    return {"scene": name, "film": f"{film[0]}x{film[1]}", "spp": spp, "rounds": rounds,
            "seconds_per_pass": {"power": power.min() / spp, "optimal": optimal.min() / spp},
            "ratio": optimal.min() / power.min(),
            "paired_median": float(np.median(optimal / power))}


# -- report --------------------------------------------------------------------------------

def markdown(res) -> str:
    m = lambda x: f"{x / 1e6:.2f}"  # noqa: E731
    lines = ["# Render benchmark", "", f"Mitsuba: {res['mitsuba_variant']} "
             f"({res['mitsuba_variant_reason']}). Rates in Msamples/s or Mrays/s; "
             "a sample = one camera ray + one BSDF + one light sample.", "",
             "## Ceiling (camera rays at 256x256)", "",
             "| scene | tris | spheres | Embree closest 1t / all | occluded 1t / all | "
             "in-kernel loop (all cores) | Embree 3-ray samples/s | in-kernel 3-ray samples/s |",
             "|---|---|---|---|---|---|---|---|"]
    for c in res["ceiling"]:
        t = [k for k in c if k.startswith("closest_")]
        emb = (f"{m(c[t[0]])} / {m(c[t[-1]])}", f"{m(c[t[0].replace('closest', 'occluded')])}"
               f" / {m(c[t[-1].replace('closest', 'occluded')])}") if t else ("-", "-")
        lines.append(f"| {c['scene']} | {c['triangles']} | {c['spheres']} | {emb[0]} | "
                     f"{emb[1]} | {m(c['in_kernel'])} | "
                     f"{m(c['embree_samples_per_s']) if t else '-'} | "
                     f"{m(c['in_kernel_samples_per_s'])} |")
    lines += ["", f"In-kernel intersection up to {IN_KERNEL_MAX_ROWS} rows (a triangle, or "
              "two forming a parallelogram; `prepare.IN_KERNEL_MAX_ROWS`).", ""]
    for name, b in res["budget"].items():
        lines += [f"## Budget: {name} 256x256, ms per pass (stages blocked on, one device, "
                  "every pixel shaded)", "",
                  "| stage | " + " | ".join(b) + " |", "|---|" + "---|" * len(b)]
        stages = list(dict.fromkeys(k for v in b.values() for k in v["seconds_per_pass"]))
        for s in stages:
            lines.append(f"| {s} | " + " | ".join(
                f"{v['seconds_per_pass'][s] * 1e3:.2f}" if s in v["seconds_per_pass"] else ""
                for v in b.values()) + " |")
        lines.append("| **samples/s** | " + " | ".join(m(v["samples_per_s"]) for v in b.values())
                     + " |")
        lines.append("")
    lines += ["## jaxmis `power` vs Mitsuba 3 `direct`", "",
              "jaxmis and Mitsuba: the best of the rounds; ratio: of those; paired: the median "
              "of each round's ratio.", "",
              "| scene | film | spp | intersection | passes/call | jaxmis | Mitsuba | ratio | "
              "paired |", "|---|---|---|---|---|---|---|---|---|"]
    for r in res["throughput"]:
        ratio, paired = ((f"{r['ratio']:.2f}", f"{r['paired_ratio']:.2f}") if "ratio" in r
                         else ("-", "-"))
        lines.append(f"| {r['scene']} | {r['film']} | {r['spp']} | {r['intersection']} | "
                     f"{r['passes_per_call']} | {m(r['jaxmis'])} | "
                     f"{m(r['mitsuba']) if 'mitsuba' in r else '-'} | {ratio} | {paired} |")
    o = res["optimal_vs_power"]
    lines += ["", f"`optimal` / `power` time per pass ({o['scene']} {o['film']}, {o['spp']} spp, "
              f"{o['rounds']} alternating rounds): {o['ratio']:.2f} (minima), "
              f"{o['paired_median']:.2f} (median of paired ratios)", ""]
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--quick", action="store_true", help="two scenes, two films")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "bench")
    args = ap.parse_args()
    names = SCENES[2:] if args.quick else SCENES
    films = FILMS[:2] if args.quick else FILMS
    try:
        variant, why = pick_variant("auto")
        mitsuba = MitsubaDirect(variant)
    except ImportError:
        variant, why, mitsuba = None, "mitsuba not installed", None
    with tqdm(total=len(names) * (len(films) + 1) + 3, desc="bench", unit="step") as bar:
        ceil = []
        for name in names:
            ceil.append(ceiling(name))
            bar.update(1)
        bud = {}
        for name in ("veach_v05", "box_area_v3"):
            bud[name] = budget(name)
            bar.update(1)
        rows = throughput(names, films, args.rounds, mitsuba, bar)
        ovp = optimal_vs_power(rounds=max(5, args.rounds))
        bar.update(1)
    res = {"mitsuba_variant": variant, "mitsuba_variant_reason": why, "ceiling": ceil,
           "budget": bud, "throughput": rows, "optimal_vs_power": ovp}
    meta = run_metadata(config=vars(args) | {"scenes": names, "films": films},
                        packages=("jaxmis", "jax", "jaxlib", "numpy", "mitsuba", "drjit",
                                  "embreex"))
    write_json(args.out / "render.json", {**meta, "result": res})
    text = markdown(res)
    write_text(args.out / "render.md", text)
    print(text)


if __name__ == "__main__":
    main()

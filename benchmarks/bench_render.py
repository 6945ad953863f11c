"""Render throughput against its ceiling and against Mitsuba 3, all measured in one run.

1. Ceiling: Embree closest-hit and occlusion rays/s (1 thread, all threads) on each scene's
   camera rays, the in-kernel primitive loop's rays/s, and the samples/s that 3 rays per
   sample (camera, BSDF, shadow) allow.
2. Roofline: FLOPs, transcendentals and bytes per sample of every kernel of a pass (XLA's cost
   analysis), the GFLOP/s and GB/s achieved, against 2 AVX2 cores and a measured copy rate.
3. Budget: where a pass spends its time, stage by stage (each stage blocked on, so the sum
   exceeds an overlapped pass), in-kernel and Embree; every pixel is shaded (a render shades
   only the seen prefix, `passes.SEEN_STEPS`).
4. Samples/s of jaxmis `power` (bsdf + the light technique Mitsuba uses) and Mitsuba 3
   `direct` (emitter_samples = bsdf_samples = 1, power heuristic; `llvm_ad_rgb` when it works,
   probed in a subprocess, else `scalar_rgb`) on each validation scene (`tests/scenes`) at
   32x24, 256x256 and 1920x1080 (`SPP`), alternating, warm: medians, the median and range of
   the rounds' paired ratios, and each one's first render including its compile; then
   Mitsuba in a process of its own on the exported file, as a user runs it.
5. `optimal` vs `power` time per pass on every validation scene.

Every row carries the load average and the cores other processes used meanwhile (`Load`);
rows measured while the machine was busy are marked and warned of.
Writes `results/bench/render.{json,md}` (atomically).
Usage: python benchmarks/bench_render.py [--rounds 4] [--quick] [--out results/bench]
"""

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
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
from jaxmis.mitsuba import load_scene, save_scene
from jaxmis.render import passes as P
from jaxmis.render.prepare import IN_KERNEL_MAX_ROWS, prepare
from jaxmis.render.render import RenderConfig, render
from jaxmis.render.rng import seed_word

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))
from validate_mitsuba import MitsubaDirect, light_technique, pick_variant  # noqa: E402

SCENES = ("box_area_v3", "meshlight_v05", "spheres_v05", "veach_v05")
FILMS = ((32, 24), (256, 256), (1920, 1080))
# spp per timed render: what a user renders (256), or at 1080p >= 16M samples per call
SPP = {(32, 24): 256, (256, 256): 256, (1920, 1080): 8}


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

def pass_stages(p, pipe, pass_index, tile, stage):
    """`(parts, sh)` of one pass over a tile of `pipe`, stage by stage as the pipeline runs
    it (`passes._in_kernel_pass`, `passes._trace_embree`); each stage is
    `stage(label, fn, *args, **kwargs)` (a kernel where `fn` is jitted)."""
    st, arrays = pipe.st, pipe.arrays
    args = (pipe.cam, pipe.seed, np.int32(pass_index), pipe.pixels[tile])
    if p.in_kernel:
        prim, t = stage("camera rays + hits (kernel)", P._camera_hits, arrays, *args, st=st)
        sh = stage("shade", P._shade, arrays, *args, prim, t, st=st)
        hp, vis, ht = stage("technique-ray hits (kernel)", P._technique_hits, arrays, sh,
                            st=st)
        return stage("evaluate", P._evaluate, arrays, sh, hp, vis, ht, st=st), sh
    o, d = (np.asarray(a) for a in stage("camera rays", P._camera_rays, *args, st=st))
    prim, _ = stage("Embree camera rays", p.tracer.triangle_hits, o, d, with_t=False)
    sh, _, ro, rd, rt, first = stage("shade + spheres + ray arrays", P._shade_rays, arrays,
                                     *args, prim, st=st)
    ro, rd, rt = stage("host copies", lambda: tuple(np.asarray(a) for a in (ro, rd, rt)))
    hp, ht, bl = P.embree_technique_hits(p, st.techniques.names, ro, rd, rt, first, stage)
    return stage("spheres + evaluate", P._evaluate_embree, arrays, sh, hp, ht, bl, first,
                 st=st), sh


def budget(name, width=256, height=256, passes=4) -> dict:
    """Seconds per pass by stage, each stage blocked on (single device, no overlap)."""
    scene = _scene(name, width, height)
    out = {}
    for mode in ("kernel", "embree"):
        cfg = _config(scene, intersect=mode)
        p = prepare(scene, cfg)
        pipe = P.Pipeline(p, 0, cfg.tile_pixels, devices=1, sync=True)
        strategy, counts = cfg.strategy, (1,) * len(p.techniques)
        times = {}

        def stage(label, fn, *a, **kw):
            start = time.perf_counter()
            res = fn(*a, **kw)
            jax.block_until_ready(res)
            times[label] = times.get(label, 0.0) + time.perf_counter() - start
            return res

        def one_pass(pass_index, tile):
            parts, sh = pass_stages(p, pipe, pass_index, tile, stage)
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


# -- the machine ------------------------------------------------------------------------

class Load:
    """What else the machine did: the CPU (cores) that processes other than this one and its
    children used since `mark()` (from /proc/stat), and the 1-minute load average (which
    counts this bench's own threads too)."""

    BUSY = 0.15  # cores used by others above which a row is marked busy

    def __init__(self):
        self.mark()

    @staticmethod
    def _busy_seconds() -> float:
        with open("/proc/stat") as f:
            user, nice, system, _, _, irq, softirq, steal = (int(x) for x in
                                                               f.readline().split()[1:9])
        return (user + nice + system + irq + softirq + steal) / os.sysconf("SC_CLK_TCK")

    @staticmethod
    def _own_seconds() -> float:
        t = os.times()
        return t.user + t.system + t.children_user + t.children_system

    def mark(self):
        self._mark = (time.perf_counter(), self._busy_seconds(), self._own_seconds())

    def read(self) -> dict:
        wall = time.perf_counter() - self._mark[0]
        others = (self._busy_seconds() - self._mark[1]) - (self._own_seconds() - self._mark[2])
        cores = max(others, 0.0) / max(wall, 1e-9)
        return {"load1": os.getloadavg()[0], "others_cores": cores, "busy": cores > self.BUSY}


def peak_rates() -> dict:
    """What 2 AVX2 cores give (2 FMA units x 8 float32 lanes x 2 flops per cycle, at the
    clock /proc/cpuinfo reports) and the measured memory bandwidth (numpy copy of 256 MiB,
    one thread: bytes read + written per second)."""
    mhz = [float(line.split(":")[1]) for line in open("/proc/cpuinfo")
           if line.startswith("cpu MHz")]
    cores = len(os.sched_getaffinity(0))
    a, b = np.ones(1 << 26, np.float32), np.empty(1 << 26, np.float32)
    seconds = _best(lambda: np.copyto(b, a))
    return {"cores": cores, "ghz": max(mhz) / 1e3, "gflops": cores * 32 * max(mhz) / 1e3,
            "copy_gb_s": 2 * a.nbytes / seconds / 1e9}


# -- 3. roofline ---------------------------------------------------------------------------

def roofline(name, width=256, height=256, reps=7) -> list:
    """FLOPs, transcendentals and bytes per sample of each kernel of a pass (XLA's cost
    analysis of the compiled HLO) and the rates achieved, one kernel at a time."""
    scene = _scene(name, width, height)
    cfg = _config(scene)
    p = prepare(scene, cfg)
    pipe = P.Pipeline(p, 0, cfg.tile_pixels, devices=1, sync=True)
    st, arrays = pipe.st, pipe.arrays
    k = pipe.tile * st.npasses  # samples per kernel call
    rows = []

    def kernel(label, fn, *a, **kw):
        if not hasattr(fn, "lower"):  # Embree, host copies
            return fn(*a, **kw)
        cost = fn.lower(*a, **kw).compile().cost_analysis()
        cost = cost[0] if isinstance(cost, list) else cost
        out = jax.block_until_ready(fn(*a, **kw))
        seconds = _best(lambda: jax.block_until_ready(fn(*a, **kw)), reps)
        flops, nbytes = cost.get("flops", 0.0), cost.get("bytes accessed", 0.0)
        rows.append({"scene": name, "kernel": label, "ns_per_sample": seconds / k * 1e9,
                     "flops": flops / k, "transcendentals": cost.get("transcendentals", 0) / k,
                     "bytes": nbytes / k, "gflop_s": flops / seconds / 1e9,
                     "gb_s": nbytes / seconds / 1e9})
        return out

    parts, sh = pass_stages(p, pipe, 1, 0, kernel)
    evs, _, _ = kernel("stack (finish)", P._finish, parts, sh, np.int32(pipe.tile),
                       npasses=st.npasses, devices=1, num_materials=arrays.materials.kind.shape[0],
                       num_lights=arrays.lights.kind.shape[0], pixels=pipe.tile,
                       densities=st.densities)
    counts = (1,) * len(p.techniques)
    state = pipe.place(cfg.strategy.init(counts, (pipe.tile,), 3, jnp.float32))
    kernel("strategy (power)", type(cfg.strategy).add_passes, cfg.strategy, counts, state,
           evs.pdfs, evs.f, np.int32(st.npasses))  # unbound: `lower` takes `self`
    return rows


# -- 4. jaxmis vs Mitsuba ------------------------------------------------------------------

_OWN_PROCESS = r"""
import contextlib, io, json, sys, time
import mitsuba as mi
path, spp, rounds, variant = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
mi.set_variant(variant)
with contextlib.redirect_stdout(io.StringIO()):
    scene = mi.load_file(path)
integrator = mi.load_dict({"type": "direct", "emitter_samples": 1, "bsdf_samples": 1})
def timed(seed):
    start = time.perf_counter()
    mi.render(scene, integrator=integrator, spp=spp, seed=seed).numpy()
    return time.perf_counter() - start
first = timed(99)
print(json.dumps({"first": first, "warm": [timed(r) for r in range(rounds)]}))
"""


def throughput(names, films, rounds, mitsuba, bar, load) -> list:
    """jaxmis `power` and Mitsuba `direct` alternating, warm, at `SPP[film]`; also each one's
    first render of the scene in this process, compile included."""
    rows = []
    for name in names:
        for width, height in films:
            load.mark()
            scene = _scene(name, width, height)
            spp, samples = SPP[(width, height)], width * height * SPP[(width, height)]
            cfg = _config(scene, spp=spp)
            row = {"scene": name, "film": f"{width}x{height}", "spp": spp}
            start = time.perf_counter()
            stats = render(scene, dataclasses.replace(cfg, seed=99), progress=False).stats
            row["jaxmis_first"] = samples / (time.perf_counter() - start)
            row["compile_seconds"] = stats["compile_seconds"]
            row["intersection"] = stats["intersection"]
            row["passes_per_call"] = stats["passes_per_call"]
            if mitsuba:
                mscene = mitsuba.load(scene)
                row["mitsuba_first"] = samples / mitsuba.render(mscene, spp, 99)[1]
            ours, theirs = [], []
            for r in range(rounds):
                stats = render(scene, dataclasses.replace(cfg, seed=r), progress=False).stats
                ours.append(stats["samples_per_second"])
                if mitsuba:
                    theirs.append(samples / mitsuba.render(mscene, spp, r)[1])
            row["jaxmis"] = float(np.median(ours))
            if mitsuba:
                paired = np.array(ours) / np.array(theirs)
                row["mitsuba"] = float(np.median(theirs))
                row["paired_ratio"] = float(np.median(paired))
                row["paired_range"] = [float(paired.min()), float(paired.max())]
            rows.append(row | load.read())
            if rows[-1]["busy"]:
                tqdm.write(f"warning: {name} {width}x{height}: other processes used "
                           f"{rows[-1]['others_cores']:.2f} cores (row marked busy)")
            bar.update(1)
    return rows


def mitsuba_own_process(names, variant, rounds, jaxmis_rows, load, film=(256, 256)) -> list:
    """Mitsuba in a process of its own on the exported scene file, as a user runs it:
    first call (compile included) and warm calls, against this bench's jaxmis rate."""
    rows = []
    for name in names:
        load.mark()
        scene = _scene(name, *film)
        spp = SPP[film]
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / f"{name}.xml"
            save_scene(scene, path)
            out = subprocess.run([sys.executable, "-c", _OWN_PROCESS, str(path), str(spp),
                                  str(rounds), variant], capture_output=True, text=True,
                                 check=True)
        times = json.loads(out.stdout.strip().splitlines()[-1])
        samples = film[0] * film[1] * spp
        ours = next(r["jaxmis"] for r in jaxmis_rows
                    if r["scene"] == name and r["film"] == f"{film[0]}x{film[1]}")
        warm = samples / float(np.median(times["warm"]))
        rows.append({"scene": name, "film": f"{film[0]}x{film[1]}", "spp": spp,
                     "mitsuba_first": samples / times["first"], "mitsuba": warm,
                     "ratio": ours / warm} | load.read())
    return rows


def optimal_vs_power(names, film=(256, 256), spp=32, rounds=5, load=None) -> list:
    """`optimal` / `power` time per pass, renders alternating: the median of the paired
    ratios and their range."""
    rows = []
    for name in names:
        load.mark()
        scene = _scene(name, *film)
        walls = {"power": [], "optimal": []}
        for r in range(rounds + 1):  # the first round compiles
            for strategy in walls:
                cfg = dataclasses.replace(_config(scene, spp=spp, seed=r), strategy=strategy)
                wall = render(scene, cfg, progress=False).stats["wall_seconds"]
                if r:
                    walls[strategy].append(wall)
        power, optimal = np.array(walls["power"]), np.array(walls["optimal"])
        paired = optimal / power
        rows.append({"scene": name, "film": f"{film[0]}x{film[1]}", "spp": spp,
                     "rounds": rounds, "power_ms_per_pass": float(np.median(power)) / spp * 1e3,
                     "optimal_ms_per_pass": float(np.median(optimal)) / spp * 1e3,
                     "paired_median": float(np.median(paired)),
                     "paired_range": [float(paired.min()), float(paired.max())]} | load.read())
    return rows


# -- report --------------------------------------------------------------------------------

def _flag(row) -> str:
    return f"{row['load1']:.1f} / {row['others_cores']:.2f}" + (" **busy**" if row["busy"]
                                                                  else "")


def markdown(res) -> str:
    m = lambda x: f"{x / 1e6:.2f}"  # noqa: E731
    peak = res["peak"]
    lines = ["# Render benchmark", "", f"Mitsuba: {res['mitsuba_variant']} "
             f"({res['mitsuba_variant_reason']}). Rates in Msamples/s or Mrays/s; "
             "a sample = one camera ray + one BSDF + one light sample. `load` columns: the "
             "1-minute load average (this bench's threads included) / the cores other "
             f"processes used during the row (busy above {Load.BUSY}).", "",
             f"Before the bench: load {_flag(res['load_before'])}; after: "
             f"{_flag(res['load_after'])}.", "",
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
    lines += ["## Roofline (256x256, each kernel alone, per sample)", "",
              f"Peak of {peak['cores']} AVX2 cores at {peak['ghz']:.2f} GHz: "
              f"{peak['gflops']:.0f} GFLOP/s; numpy copy: {peak['copy_gb_s']:.1f} GB/s "
              "(one thread). FLOPs and bytes: XLA's cost analysis of the compiled kernel, "
              "which counts a loop body once (the in-kernel primitive loops, a call's scan "
              "over its passes): those rows understate the work; "
              "`benchmarks/profile_kernels.py` gives the time by source line.", "",
              "| scene | kernel | ns | FLOPs | transc. | bytes | GFLOP/s | GB/s |",
              "|---|---|---|---|---|---|---|---|"]
    for r in res["roofline"]:
        lines.append(f"| {r['scene']} | {r['kernel']} | {r['ns_per_sample']:.1f} | "
                     f"{r['flops']:.0f} | {r['transcendentals']:.1f} | {r['bytes']:.0f} | "
                     f"{r['gflop_s']:.1f} | {r['gb_s']:.1f} |")
    lines += ["", "## jaxmis `power` vs Mitsuba 3 `direct` (same process, alternating)", "",
              "Warm rates: the median of the rounds; paired: the median (range) of each "
              "round's ratio. First: the first render of the scene in this process, compile "
              "included (jaxmis: compiled kernels come from its persistent cache when a "
              "previous process compiled them).", "",
              "| scene | film | spp | path | jaxmis | Mitsuba | paired ratio (range) | "
              "jaxmis first (compile s) | Mitsuba first | load |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["throughput"]:
        ratio = (f"{r['paired_ratio']:.2f} ({r['paired_range'][0]:.2f}-"
                 f"{r['paired_range'][1]:.2f})" if "paired_ratio" in r else "-")
        lines.append(f"| {r['scene']} | {r['film']} | {r['spp']} | {r['intersection']} | "
                     f"{m(r['jaxmis'])} | {m(r['mitsuba']) if 'mitsuba' in r else '-'} | "
                     f"{ratio} | {m(r['jaxmis_first'])} ({r['compile_seconds']:.1f}) | "
                     f"{m(r['mitsuba_first']) if 'mitsuba_first' in r else '-'} | "
                     f"{_flag(r)} |")
    if res["own_process"]:
        lines += ["", "## Mitsuba 3 in its own process (the exported file, as a user runs "
                  "it)", "", "| scene | film | spp | Mitsuba warm | Mitsuba first | "
                  "jaxmis / Mitsuba warm | load |", "|---|---|---|---|---|---|---|"]
        for r in res["own_process"]:
            lines.append(f"| {r['scene']} | {r['film']} | {r['spp']} | {m(r['mitsuba'])} | "
                         f"{m(r['mitsuba_first'])} | {r['ratio']:.2f} | {_flag(r)} |")
    lines += ["", "## `optimal` / `power` time per pass (alternating renders)", "",
              "| scene | film | spp | power ms/pass | optimal ms/pass | paired (range) | load |",
              "|---|---|---|---|---|---|---|"]
    for o in res["optimal_vs_power"]:
        lines.append(f"| {o['scene']} | {o['film']} | {o['spp']} | "
                     f"{o['power_ms_per_pass']:.2f} | {o['optimal_ms_per_pass']:.2f} | "
                     f"{o['paired_median']:.2f} ({o['paired_range'][0]:.2f}-"
                     f"{o['paired_range'][1]:.2f}) | {_flag(o)} |")
    return "\n".join(lines) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="two scenes, two films")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "bench")
    args = ap.parse_args()
    names = SCENES[2:] if args.quick else SCENES
    films = FILMS[:2] if args.quick else FILMS
    load = Load()
    time.sleep(2.0)
    load_before = load.read()
    if load_before["busy"]:
        print(f"warning: other processes use {load_before['others_cores']:.2f} cores: the "
              "figures will be marked busy", file=sys.stderr)
    try:
        variant, why = pick_variant("auto")
        mitsuba = MitsubaDirect(variant)
    except ImportError:
        variant, why, mitsuba = None, "mitsuba not installed", None
    steps = 2 * len(names) + 2 + len(names) * len(films) + (len(names) if mitsuba else 0) + 1
    with tqdm(total=steps, desc="bench", unit="step") as bar:
        ceil, roof, bud = [], [], {}
        for name in names:
            ceil.append(ceiling(name))
            roof += roofline(name)
            bar.update(2)
        for name in ("veach_v05", "box_area_v3"):
            bud[name] = budget(name)
            bar.update(1)
        rows = throughput(names, films, args.rounds, mitsuba, bar, load)
        own = []
        if mitsuba:
            own = mitsuba_own_process(names, variant, args.rounds, rows, load)
            bar.update(len(names))
        ovp = optimal_vs_power(names, load=load)
        bar.update(1)
    load.mark()
    time.sleep(2.0)
    res = {"mitsuba_variant": variant, "mitsuba_variant_reason": why, "peak": peak_rates(),
           "load_before": load_before, "load_after": load.read(), "ceiling": ceil,
           "roofline": roof, "budget": bud, "throughput": rows, "own_process": own,
           "optimal_vs_power": ovp}
    meta = run_metadata(config=vars(args) | {"scenes": names, "films": films, "spp": {
        f"{w}x{h}": n for (w, h), n in SPP.items()}}, packages=(
        "jaxmis", "jax", "jaxlib", "numpy", "numba", "mitsuba", "drjit", "embreex"))
    write_json(args.out / "render.json", {**meta, "result": res})
    text = markdown(res)
    write_text(args.out / "render.md", text)
    print(text)


if __name__ == "__main__":
    main()

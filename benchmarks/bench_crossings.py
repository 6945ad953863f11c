"""True densities beyond the in-kernel limit: every light technique's density of a direction
summed over all the scene's lights inside the kernel (`integrator.light_crossings`, the cost
`TRUE_DENSITIES_MAX_LIGHTS` caps) against Embree enumerating the lights each ray crosses
(`geometry.CrossingTracer`, an Embree scene of the emitting triangles alone, repeated closest
hits) and the kernel summing those only (`integrator.gathered_light_crossings`, `--max-hits`
per ray), on the same rays. Issue 21: let `densities='auto'` take true beyond 20 lights if
the enumeration pays.

Scenes: the teaser hall and its 32- and 64-light variants (`bench_true_lights.hall`),
techniques `area@uniform,area@power`. Rays: `--rays` shading points drawn uniformly by area
on the non-emitting triangles, cosine-distributed directions about their normals (every
slot's true density needs one such ray per sample). Per scene, `--rounds` alternating rounds
of both routes (round 0 compiles and is discarded), medians; the densities of the two routes
are compared (max relative difference over rays that cross at most `--max-hits` lights).
`--rounds 0` only compiles (JAX's persistent cache keeps the kernels for a timed run).

Writes `results/bench/crossings.{json,md}` (atomically).
Usage: python benchmarks/bench_crossings.py [--lights 20 32 64] [--rays 65536] [--rounds 5]
       [--max-hits 4]
"""

import argparse
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks"), str(ROOT / "experiments")]

from bench_true_lights import TECHNIQUES, hall  # noqa: E402

from jaxmis.geometry import CrossingTracer  # noqa: E402
from jaxmis.io import run_metadata, write_json, write_text  # noqa: E402
from jaxmis.render import integrator as I  # noqa: E402
from jaxmis.render.prepare import prepare  # noqa: E402
from jaxmis.render.render import RenderConfig  # noqa: E402
from jaxmis.render.vec import Vec3  # noqa: E402


def shading_rays(p, count: int, seed: int = 0):
    """Points uniform by area on the non-emitting triangles, their normals, cosine-distributed
    directions about them (`[count, 3]` float32 each), origins offset by the tracer's eps."""
    rng = np.random.default_rng(seed)
    v, f = np.asarray(p.arrays.vertices, np.float64), np.asarray(p.arrays.faces)
    f = f[np.asarray(p.arrays.prim_light)[:len(f)] < 0]
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cross = np.cross(b - a, c - a)
    area = np.linalg.norm(cross, axis=1)
    k = rng.choice(len(f), count, p=area / area.sum())
    r1, r2 = np.sqrt(rng.uniform(size=count)), rng.uniform(size=count)
    x = (1 - r1)[:, None] * a[k] + (r1 * (1 - r2))[:, None] * b[k] + (r1 * r2)[:, None] * c[k]
    n = cross[k] / area[k, None]
    t = np.cross(n, np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    s = np.cross(n, t)
    z = np.sqrt(rng.uniform(size=count))
    phi = rng.uniform(0, 2 * np.pi, count)
    rho = np.sqrt(1 - z * z)
    w = (rho * np.cos(phi))[:, None] * t + (rho * np.sin(phi))[:, None] * s + z[:, None] * n
    x = x + p.tracer.epsilon * n
    return (np.ascontiguousarray(a, np.float32) for a in (x, n, w))


def _vec(a):
    return Vec3(*(jnp.asarray(c) for c in a.T))


def bench(num_lights: int, rays: int, rounds: int, max_hits: int) -> dict:
    scene = hall(num_lights, 16, 16)
    p = prepare(scene, RenderConfig(techniques=TECHNIQUES, densities="split"))
    x, n, w = shading_rays(p, rays)
    emitting = np.flatnonzero(np.asarray(p.arrays.prim_light) >= 0)
    tracer = CrossingTracer(np.asarray(p.arrays.vertices), np.asarray(p.arrays.faces)[emitting],
                            np.asarray(p.arrays.prim_light)[emitting], max_hits=max_hits)
    sh = I.Shading(*[None] * len(I.Shading._fields))._replace(x=_vec(x), n=_vec(n))
    wv = _vec(w)

    def slots(totals):
        return jnp.stack([t for t in totals if t is not None])

    every = jax.jit(lambda sh, w: slots(I.true_light_densities(p.arrays, p.techniques, sh, w)[0]))
    gathered = jax.jit(lambda sh, w, ids: slots(I.true_light_densities(
        p.arrays, p.techniques, sh, w, tuple(ids.T))[0]))
    times = {"in-kernel sum": [], "embree enumeration": [], "gathered sum": []}
    for r in range(rounds + 1):
        for route in (("all", "embree") if r % 2 else ("embree", "all")):
            if route == "all":
                t0 = time.perf_counter()
                full = every(sh, wv).block_until_ready()
                spent = {"in-kernel sum": time.perf_counter() - t0}
            else:
                t0 = time.perf_counter()
                ids, count = tracer.groups(x, w)
                t1 = time.perf_counter()
                part = gathered(sh, wv, jnp.asarray(ids)).block_until_ready()
                spent = {"embree enumeration": t1 - t0,
                         "gathered sum": time.perf_counter() - t1}
            if r:
                for key, value in spent.items():
                    times[key].append(value)
    if not rounds:
        return None
    full, part = np.asarray(full, np.float64), np.asarray(part, np.float64)
    complete = count <= max_hits
    scale = np.maximum(np.abs(full), 1e-30)
    median = {k: float(np.median(v)) for k, v in times.items()}
    embree_total = median["embree enumeration"] + median["gathered sum"]
    return {"lights": num_lights, "rays": rays, "seconds": times, "median": median,
            "ratio_enumeration_to_sum": embree_total / median["in-kernel sum"],
            "crossings_per_ray": float(np.minimum(count, max_hits).mean()),
            "overflow_share": float((~complete).mean()),
            "max_relative_difference": float((np.abs(part - full) / scale)[:, complete].max()),
            "differing_rays": int((np.abs(part - full) > 1e-5 * scale)[:, complete].any(0).sum())}


def table(record) -> str:
    a = record["run"]["config"]
    lines = [f"True densities of `{','.join(TECHNIQUES)}` for {a['rays']} rays from the hall's "
             f"surfaces: in-kernel sum over every light vs Embree enumeration of the lights "
             f"crossed (max {a['max_hits']} per ray) + the kernel's sum over those; median of "
             f"{a['rounds']} alternating rounds (compile excluded), ms.", "",
             "| lights | in-kernel sum | Embree enumeration | gathered sum | enumeration route / "
             "sum | crossings per ray | rays over max | max rel. difference | load before → "
             "after |", "|---|---|---|---|---|---|---|---|---|"]
    for r in record["scenes"]:
        m = r["median"]
        lines.append(f"| {r['lights']} | {1e3 * m['in-kernel sum']:.1f} | "
                     f"{1e3 * m['embree enumeration']:.1f} | {1e3 * m['gathered sum']:.1f} | "
                     f"{r['ratio_enumeration_to_sum']:.2f} | {r['crossings_per_ray']:.2f} | "
                     f"{r['overflow_share']:.1e} | {r['max_relative_difference']:.1e} | "
                     f"{r['load'][0]:.1f} → {r['load'][1]:.1f} |")
    return "\n".join(lines) + "\n"


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--lights", type=int, nargs="+", default=[20, 32, 64])
    parser.add_argument("--rays", type=int, default=1 << 16)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--max-hits", type=int, default=4)
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "bench")
    args = parser.parse_args()
    record = {"run": run_metadata(seed=0, config=vars(args) | {"out": str(args.out)}),
              "scenes": []}
    for n in args.lights:
        before = os.getloadavg()[0]
        result = bench(n, args.rays, args.rounds, args.max_hits)
        if result is None:
            continue
        record["scenes"].append(result | {"load": (before, os.getloadavg()[0])})
        write_json(args.out / "crossings.json", record)
        print(f"{n} lights: {record['scenes'][-1]['median']}", flush=True)
    if not args.rounds:
        print("--rounds 0: compiled (and in the persistent cache); no timings")
        return
    write_text(args.out / "crossings.md", table(record))
    print(table(record))


if __name__ == "__main__":
    main()

"""Per-pixel fits on a crop of the built-in `tilted` and `veach` scenes: fitted alpha (BFGS,
Levenberg-Marquardt) vs the closed-form alpha vs Fan et al. and the (fitted) heuristics, at
equal samples. Writes raw results to `results/fit/render.json` (tables: `fit_report.py`).

    python experiments/fit_render.py [--passes 16] [--repetitions 3] [--crop 16]

Samples are gathered with `prepare` + `trace_pass` (no new renderer API): one sample per
technique per pixel per pass; every method sees the same passes.
"""

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from jaxmis import estimators, fit, io, solve, weights  # noqa: E402
from jaxmis.render.builtin import builtin_scene  # noqa: E402
from jaxmis.render.render import RenderConfig, prepare, trace_pass  # noqa: E402

SCENES = {  # scene -> (techniques, crop centre as a fraction of (width, height))
    "tilted": (("bsdf", "spherical", "parallel"), (0.5, 0.62)),
    "veach": (("bsdf", "spherical"), (0.5, 0.55)),
}


def crop_pixels(width, height, size, centre):
    cx, cy = int(centre[0] * width), int(centre[1] * height)
    x0, y0 = max(cx - size // 2, 0), max(cy - size // 2, 0)
    xs, ys = np.arange(x0, x0 + size), np.arange(y0, y0 + size)
    return (ys[:, None] * width + xs[None, :]).ravel().astype(np.int32), [int(x0), int(y0)]


def gather(prepared, pixels, seed, passes):
    """pdfs [K, P, N, N] and f [K, P, N, 3] (float64) over `passes` passes."""
    timing = {"embree": 0.0, "jax": 0.0}
    pdfs, fs = [], []
    for t in range(passes):
        _, ev, _ = trace_pass(prepared, prepared.arrays, jnp.asarray(pixels), seed, t, timing)
        pdfs.append(np.asarray(ev.pdfs, np.float64))
        fs.append(np.asarray(ev.f, np.float64))
    p = np.nan_to_num(np.stack(pdfs, 1), nan=0.0, posinf=0.0)
    f = np.nan_to_num(np.stack(fs, 1), nan=0.0, posinf=0.0)
    return jnp.asarray(p), jnp.asarray(f)


def combined(strategy, p, f):
    """The library's `strategy` over the passes: `Estimate` with value [K, 3]."""
    return estimators.run(strategy, p, f, (1,) * p.shape[-1])


def methods(n):
    """{method: jitted fn(p, f) -> (image [K, 3], status or None)} for `n` techniques; the
    fixed and closed-form combinations are the library's strategies (`jaxmis.estimators`),
    the fitted ones weight functions of the fits (`jaxmis.fit`)."""
    ones = np.ones(n)

    def strategy(chosen, status=False):
        def run(p, f):
            est = combined(chosen, p, f)
            return est.value, (est.layers["status"] if status else None)
        return jax.jit(run)

    def fitted_alpha(method):
        def run(p, f):
            result = fit.fit_alpha(fit.sample_nodes(p, f, ones), method=method)
            return result.value.sum(1), result.status
        return jax.jit(run)

    @jax.jit
    def power_fit(p, f):
        result = fit.fit_power(fit.sample_nodes(p, f, ones))
        beta = result.value[:, None, None]  # per pixel, over one pass's [K, S, N] densities
        fitted = estimators.WeightFunction(lambda q, m: weights.power(q, m, beta))
        return combined(fitted, p, f).value, result.status

    @jax.jit
    def learned_fit(p, f):
        result = fit.fit_learned(fit.sample_nodes(p, f, ones))
        per_pixel = jax.vmap(fit.learned_weights, in_axes=(0, None, 0))
        fitted = estimators.WeightFunction(lambda q, m: per_pixel(q, m, result.value))
        return combined(fitted, p, f).value, result.status

    return {
        "balance": strategy(estimators.Balance()),
        "power (β=2)": strategy(estimators.Power(2.0)),
        "power, fitted β per pixel": power_fit,
        "learned family, fitted per pixel": learned_fit,
        "Fan et al. (batches of 4 passes)": strategy(estimators.Fan(batch=4, ridge=1.0)),
        "closed-form α (solve_alpha)": strategy(estimators.Optimal(), status=True),
        "fitted α, BFGS per pixel": fitted_alpha("bfgs"),
        "fitted α, Levenberg–Marquardt per pixel": fitted_alpha("levenberg_marquardt"),
    }


def relmse(image, reference):
    return float(np.mean((image - reference) ** 2 / (reference**2 + 1e-2)))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="+", default=list(SCENES))
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--crop", type=int, default=16)
    parser.add_argument("--passes", type=int, default=16)
    parser.add_argument("--repetitions", type=int, default=3)
    parser.add_argument("--reference-passes", type=int, default=512)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results/fit/render.json"))
    args = parser.parse_args(argv)
    if args.passes % 4:
        parser.error("--passes must be a multiple of 4 (Fan et al. batches)")
    start = time.perf_counter()
    out = {}
    for scene_name in args.scenes:
        techniques, centre = SCENES[scene_name]
        scene = builtin_scene(scene_name, width=args.resolution, height=args.resolution)
        prepared = prepare(scene, RenderConfig(techniques=techniques,
                                               resolution=(args.resolution, args.resolution)))
        pixels, origin = crop_pixels(args.resolution, args.resolution, args.crop, centre)
        reference = np.zeros((len(pixels), 3))
        chunk = 64
        for offset in range(0, args.reference_passes, chunk):
            p, f = gather(prepared, pixels, args.seed + 10_000 + offset, chunk)
            reference += np.asarray(combined(estimators.Balance(), p, f).value) * chunk
        reference /= args.reference_passes
        combine = methods(len(techniques))
        results = {name: {"relmse": [], "seconds": [], "status": {}} for name in combine}
        agreement = 0.0
        for rep in range(args.repetitions):
            p, f = gather(prepared, pixels, args.seed + rep, args.passes)
            images = {}
            for name, fn in combine.items():
                image, status = fn(p, f)  # compile (cached across repetitions by jit)
                jax.block_until_ready(image)
                t0 = time.perf_counter()
                image, status = fn(p, f)
                jax.block_until_ready(image)
                results[name]["seconds"].append(time.perf_counter() - t0)
                image = np.asarray(image)
                images[name] = image
                results[name]["relmse"].append(relmse(image, reference))
                if status is not None:
                    enum = fit.FitStatus if "fitted" in name else solve.SolveStatus
                    for code, count in zip(*np.unique(np.asarray(status), return_counts=True)):
                        key = enum(int(code)).name
                        results[name]["status"][key] = results[name]["status"].get(key, 0) + int(
                            count)
            closed = images["closed-form α (solve_alpha)"]
            bfgs = images["fitted α, BFGS per pixel"]
            agreement = max(agreement, float(np.max(np.abs(bfgs - closed) / (np.abs(closed)
                                                                              + 1e-3))))
        summary = {}
        for name, r in results.items():
            values = np.asarray(r["relmse"])
            summary[name] = {"relmse": float(values.mean()),
                             "relmse_stderr": float(values.std(ddof=1) / np.sqrt(len(values)))
                             if len(values) > 1 else float("nan"),
                             "relmse_runs": values.tolist(),
                             "seconds": float(np.median(r["seconds"])), "status": r["status"]}
        out[scene_name] = {"techniques": list(techniques), "crop_origin": origin,
                           "pixels": len(pixels), "methods": summary,
                           "alpha_agreement": agreement}
        print(f"{scene_name}: " + ", ".join(f"{k} {v['relmse']:.3g}"
                                            for k, v in summary.items()), flush=True)
    config = {"resolution": [args.resolution, args.resolution], "crop": args.crop,
              "passes": args.passes, "repetitions": args.repetitions,
              "reference_passes": args.reference_passes, "scenes": args.scenes}
    meta = io.run_metadata(seed=args.seed, config=config)
    meta["wall_seconds"] = time.perf_counter() - start
    io.write_json(args.out, {"metadata": meta, "scenes": out})
    print(f"wrote {args.out} in {meta['wall_seconds']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

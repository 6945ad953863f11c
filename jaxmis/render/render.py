"""The render driver: configuration, the pass loop feeding the strategy, outputs.

`render(scene, config)` checks everything before any work starts, then runs passes over
fixed-size pixel tiles (each kernel compiles once; memory stays bounded by the tile size),
one sample of each technique per pixel per pass, and hands the samples to the strategy. The
passes come from `passes.Pipeline` (kernels, Embree, several tiles in flight); scenes are
turned into kernel arrays and a tracer by `prepare.prepare`.
"""

import dataclasses
import os
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from .integrator import SceneArrays, evaluate, shade, stack_evaluation
from .passes import Pipeline, pass_samples, trace_pass
from .prepare import PreparedScene, prepare
from ..estimators import Power, Single, Strategy, make_strategy
from ..solve import SolveStatus
from .scene import Scene

__all__ = ["PreparedScene", "RenderConfig", "RenderResult", "fixed_intersection_estimate",
           "prepare", "render", "trace_pass"]

MEMORY_FRACTION = 0.5  # of physical memory that buffers may take


@dataclasses.dataclass(frozen=True)
class RenderConfig:
    """What to render and how. `strategy` is any `jaxmis.estimators.Strategy` (e.g.
    `Optimal()`, `OptimalProgressive(update=4)`); a strategy name stands for that strategy
    with its default parameters. `spp=None` takes the scene's default; `time_budget`
    (seconds) renders passes until the budget is spent (equal-time comparisons; the final
    solve counts inside the budget) instead."""

    strategy: Strategy | str = Power()
    techniques: tuple[str, ...] = ("bsdf", "spherical")
    light_selection: str = "uniform"
    spp: int | None = None
    time_budget: float | None = None
    seed: int = 0
    resolution: tuple[int, int] | None = None  # (width, height)
    tile_pixels: int = 1 << 16
    layers: bool = False
    threads: int | None = None
    intersect: str = "auto"  # 'kernel' (small scenes), 'embree' or 'auto' (by triangle count)

    def __post_init__(self):
        if isinstance(self.strategy, str):
            object.__setattr__(self, "strategy", make_strategy(self.strategy))


class RenderResult(NamedTuple):
    image: np.ndarray  # [H, W, 3] float32
    layers: dict  # name -> [H, W, ...] float32
    stats: dict  # JSON-ready metadata: timings, spp, samples/s, non-finite samples


def _check_memory(pixels: int, strategy: Strategy, counts, layers: bool, dtype) -> None:
    """Refuse a film whose per-pixel buffers (strategy state, image, emission and, with
    `layers`, the finalized layers) would not fit in `MEMORY_FRACTION` of the memory."""
    def size(tree):
        return sum(leaf.size * leaf.dtype.itemsize for leaf in jax.tree.leaves(tree))

    state = jax.eval_shape(lambda: strategy.init(counts, (1,), 3, dtype))
    per_pixel = size(state) + 4 * 3 + 8 * 3
    if layers:
        per_pixel += size(jax.eval_shape(lambda s: strategy.finalize(counts, s).layers, state))
    need = pixels * per_pixel
    total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if need > MEMORY_FRACTION * total:
        raise ValueError(f"resolution: the {strategy.name} strategy's per-pixel buffers would "
                         f"need {need / 2**30:.1f} GiB, more than {MEMORY_FRACTION:.0%} of this "
                         f"machine's {total / 2**30:.1f} GiB")


def check_strategy(strategy: Strategy, technique_names) -> None:
    """Raise unless `strategy` suits the technique set."""
    if not isinstance(strategy, Strategy):
        raise ValueError(f"strategy: expected a jaxmis.estimators.Strategy, got {strategy!r}")
    if isinstance(strategy, Single) and len(set(technique_names)) != 1:
        raise ValueError(f"strategy 'single' takes exactly one technique, got "
                         f"{sorted(set(technique_names))}")


def _status_counts(status: np.ndarray) -> dict:
    return {s.name: int(np.sum(status == s)) for s in SolveStatus}


def render(scene: Scene, config: RenderConfig, *, progress: bool = True) -> RenderResult:
    """Render `scene` with `config`; see `RenderConfig`.

    Strategies that solve per-pixel systems report in `stats['solve_status']` how many
    pixels' solves were OK, RANK_DEFICIENT (dependent techniques dropped: an exact
    least-squares solution) or FAILED (the pixel falls back to the strategy's documented
    fallback, and its `status` layer says so).
    """
    if config.spp is not None and config.time_budget is not None:
        raise ValueError("give spp or time_budget, not both")
    if config.time_budget is not None and not config.time_budget > 0:
        raise ValueError(f"time budget must be positive, got {config.time_budget}")
    spp = config.spp if config.spp is not None else scene.sensor.spp
    strategy = config.strategy
    check_strategy(strategy, config.techniques)
    if config.time_budget is None:
        if spp < 1:
            raise ValueError(f"spp must be positive, got {spp}")
        strategy.check(spp)
    prepared = prepare(scene, config)
    tech = prepared.techniques
    counts = (1,) * len(tech)
    cam = prepared.camera
    pixels_total = cam.num_pixels
    dtype = prepared.arrays.radii.dtype
    _check_memory(pixels_total, strategy, counts, config.layers, dtype)
    pipeline = Pipeline(prepared, config.seed, config.tile_pixels, devices=config.threads,
                        total_passes=spp if config.time_budget is None else None)
    tile, n_tiles = pipeline.tile, pipeline.n_tiles
    states = [pipeline.place(strategy.init(counts, (tile,), 3, dtype)) for _ in range(n_tiles)]
    emission = [pipeline.place(jnp.zeros((tile, 3), dtype)) for _ in range(n_tiles)]
    bad = []
    timing = {"strategy": 0.0}
    # Compile every kernel on a discarded pass first, so timings and time budgets measure
    # rendering only; time a finalize of every tile, which a time budget must leave room for.
    compile_start = time.perf_counter()
    warm = pipeline.warm_up()
    warm_state = strategy.add(counts, states[0], warm.evaluation.pdfs, warm.evaluation.f)
    jax.block_until_ready((strategy.finalize(counts, warm_state),
                           _add(emission[0], warm.emission)))
    pipeline.timing = {k: 0.0 for k in pipeline.timing}
    compile_seconds = time.perf_counter() - compile_start
    s0 = time.perf_counter()
    jax.block_until_ready(strategy.finalize(counts, warm_state))
    finalize_seconds = (time.perf_counter() - s0) * n_tiles
    least = max(strategy.min_iterations, 2)
    start = time.perf_counter()
    passes = 0
    with tqdm(total=None if config.time_budget else spp, unit="pass", disable=not progress,
              desc=f"{scene.name} {strategy.name}") as bar:
        while True:
            if config.time_budget is None:
                if passes >= spp:
                    break
                count = spp
            elif (passes >= least and passes % strategy.granule == 0
                  and time.perf_counter() - start + finalize_seconds >= config.time_budget):
                break
            else:
                count = pipeline.passes_per_call
            for res in pipeline.run(passes, count):
                t, ev = res.tile, res.evaluation
                s0 = time.perf_counter()
                states[t] = strategy.add(counts, states[t], ev.pdfs, ev.f)
                timing["strategy"] += time.perf_counter() - s0  # dispatch; the work is queued
                emission[t] = _add(emission[t], res.emission)
                bad.append(res.bad)
                if t == n_tiles - 1:
                    bar.update(1)
                    rate = (res.pass_index + 1) * pixels_total / (time.perf_counter() - start)
                    bar.set_postfix(Msamples_s=f"{rate / 1e6:.2f}")
            passes += count
    s0 = time.perf_counter()
    jax.block_until_ready(states)
    timing["strategy"] += time.perf_counter() - s0
    bad = int(sum(int(b) for b in bad))
    s0 = time.perf_counter()
    images, layer_parts = [], []
    for state in states:
        est = strategy.finalize(counts, state)
        images.append(np.asarray(est.value))
        layer_parts.append({k: np.asarray(v) for k, v in est.layers.items()})
    timing["strategy"] += time.perf_counter() - s0
    wall = time.perf_counter() - start
    emission = np.concatenate([np.asarray(e, np.float64) for e in emission])
    image = (np.concatenate(images)[:pixels_total] + emission[:pixels_total] / passes)
    image = image.reshape(cam.height, cam.width, 3).astype(np.float32)
    all_layers = {k: np.concatenate([lp[k] for lp in layer_parts])[:pixels_total]
                  for k in layer_parts[0]}
    layers = {k: v.reshape((cam.height, cam.width) + v.shape[1:]).astype(np.float32)
              for k, v in all_layers.items()} if config.layers else {}
    stats = {
        "scene": scene.name, "source": scene.source, "strategy": strategy.name,
        "techniques": list(config.techniques), "technique_slots": list(tech.labels),
        "light_selection": config.light_selection, "spp": passes, "seed": config.seed,
        "resolution": [cam.width, cam.height], "wall_seconds": wall,
        "samples_per_second": passes * pixels_total / wall,
        "phase_seconds": {**pipeline.timing, **timing}, "compile_seconds": compile_seconds,
        "intersection": "kernel" if prepared.in_kernel else "embree",
        "passes_per_call": pipeline.passes_per_call,
        "nonfinite_samples": bad,
        "config": dataclasses.asdict(config) | {"strategy": {
            "name": strategy.name, **dataclasses.asdict(strategy)}},
    }
    warnings = []
    if bad:
        warnings.append(f"{bad} samples had non-finite values and were dropped")
    if "status" in all_layers:
        stats["solve_status"] = _status_counts(all_layers["status"])
        failed = stats["solve_status"]["FAILED"]
        if failed:
            warnings.append(f"{failed} pixels' alpha solves failed (balance fallback)")
    if warnings:
        stats["warning"] = "; ".join(warnings)
    return RenderResult(image, layers, stats)


_add = jax.jit(jnp.add)


def fixed_intersection_estimate(prepared: PreparedScene, pixels, seed: int, pass_index: int = 0,
                                *, beta: float = 2.0):
    """One pass's per-pixel power-heuristic estimate as a function of the scene arrays.

    Traces pass `pass_index` of a render with seed `seed` over `pixels` once with
    `prepared.arrays` and returns `fn(arrays) -> [K, 3]`, which recomputes camera hits,
    sampled directions, light points, integrand and densities in JAX with the intersections
    (which primitive each ray hits, which light samples are occluded) held fixed:
    differentiable with respect to materials, lights and geometry. Finite differences of full
    renders with the same seed (common random numbers) converge to its derivatives.
    """
    tech, eps = prepared.techniques, prepared.tracer.epsilon
    pixels = jnp.asarray(pixels, jnp.int32)
    _, _, (prim, hit_prim, visible) = trace_pass(prepared, prepared.arrays, pixels, seed,
                                                 pass_index, {})
    strategy, counts = Power(beta), (1,) * len(tech)

    def estimate(arrays: SceneArrays):
        o, d, u = pass_samples(prepared, arrays, pixels, seed, pass_index)
        sh = shade(arrays, tech, o, d, jnp.asarray(prim), u)
        ev = stack_evaluation(evaluate(arrays, tech, sh, jnp.asarray(hit_prim),
                                       jnp.asarray(visible), eps))
        state = strategy.add(counts, strategy.init(counts, (pixels.shape[0],), 3, o.x.dtype),
                             ev.pdfs, ev.f)
        return state["sum"] + jnp.stack(sh.emission, -1)

    return estimate

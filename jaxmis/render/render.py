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
from .scene import Scene
from .strategies import Strategy

__all__ = ["PreparedScene", "RenderConfig", "RenderResult", "fixed_intersection_estimate",
           "prepare", "render", "trace_pass"]

MEMORY_FRACTION = 0.5  # of physical memory that buffers may take


@dataclasses.dataclass(frozen=True)
class RenderConfig:
    """What to render and how. `spp=None` takes the scene's default; `time_budget` (seconds)
    renders passes until the budget is spent (equal-time comparisons) instead."""

    strategy: str = "power"
    techniques: tuple[str, ...] = ("bsdf", "spherical")
    light_selection: str = "uniform"
    spp: int | None = None
    time_budget: float | None = None
    seed: int = 0
    resolution: tuple[int, int] | None = None  # (width, height)
    tile_pixels: int = 1 << 16
    beta: float = 2.0
    cutoff: float = 0.1
    ab_heuristic: str = "balance"
    update: int = 1
    train_passes: int = 4
    fan_batch: int = 4
    ridge: float = 1.0
    layers: bool = False
    threads: int | None = None
    intersect: str = "auto"  # 'kernel' (small scenes), 'embree' or 'auto' (by triangle count)


class RenderResult(NamedTuple):
    image: np.ndarray  # [H, W, 3] float32
    layers: dict  # name -> [H, W, ...] float32
    stats: dict  # JSON-ready metadata: timings, spp, samples/s, non-finite samples


def _check_memory(pixels: int, techniques: int, layers: bool) -> None:
    per_pixel = 4 * (3 + (3 + techniques * (techniques + 4) * 3 if layers else 0))
    need = pixels * per_pixel
    total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if need > MEMORY_FRACTION * total:
        raise ValueError(f"resolution: the image buffers would need {need / 2**30:.1f} GiB, "
                         f"more than {MEMORY_FRACTION:.0%} of this machine's "
                         f"{total / 2**30:.1f} GiB")


def strategy_of(config: RenderConfig, num_techniques: int, technique_names) -> Strategy:
    if config.strategy == "single" and len(set(technique_names)) != 1:
        raise ValueError(f"strategy 'single' takes exactly one technique, got "
                         f"{sorted(set(technique_names))}")
    return Strategy(config.strategy, num_techniques, beta=config.beta, cutoff=config.cutoff,
                    ab_heuristic=config.ab_heuristic, update=config.update,
                    train_passes=config.train_passes, fan_batch=config.fan_batch,
                    ridge=config.ridge)


def render(scene: Scene, config: RenderConfig, *, progress: bool = True) -> RenderResult:
    """Render `scene` with `config`; see `RenderConfig`."""
    if config.spp is not None and config.time_budget is not None:
        raise ValueError("give spp or time_budget, not both")
    if config.time_budget is not None and not config.time_budget > 0:
        raise ValueError(f"time budget must be positive, got {config.time_budget}")
    spp = config.spp if config.spp is not None else scene.sensor.spp
    prepared = prepare(scene, config)
    tech = prepared.techniques
    strategy = strategy_of(config, len(tech), config.techniques)
    if config.time_budget is None:
        strategy.check_passes(spp)
    cam = prepared.camera
    pixels_total = cam.num_pixels
    _check_memory(pixels_total, len(tech), config.layers)
    pipeline = Pipeline(prepared, config.seed, config.tile_pixels, devices=config.threads,
                        total_passes=spp if config.time_budget is None else None)
    tile, n_tiles = pipeline.tile, pipeline.n_tiles
    dtype = prepared.arrays.radii.dtype
    states = [pipeline.place(strategy.init(tile, dtype)) for _ in range(n_tiles)]
    emission = [pipeline.place(jnp.zeros((tile, 3), dtype)) for _ in range(n_tiles)]
    bad = []
    timing = {"strategy": 0.0}
    # Compile every kernel on a discarded pass first, so timings and time budgets measure
    # rendering only.
    compile_start = time.perf_counter()
    warm = pipeline.warm_up()
    warm_state = strategy.add_pass(states[0], warm.evaluation.pdfs, warm.evaluation.f, 0)
    warm_passes = 2 * strategy.fan_batch * strategy.train_passes  # valid for every strategy
    jax.block_until_ready((strategy.finalize(warm_state, warm_passes),
                           _add(emission[0], warm.emission)))
    pipeline.timing = {k: 0.0 for k in pipeline.timing}
    compile_seconds = time.perf_counter() - compile_start
    granule = strategy.fan_batch if strategy.name == "fan" else 1
    start = time.perf_counter()
    passes = 0
    bar = tqdm(total=None if config.time_budget else spp, unit="pass", disable=not progress,
               desc=f"{scene.name} {strategy.name}")
    while True:
        if config.time_budget is None:
            if passes >= spp:
                break
            count = spp
        elif (time.perf_counter() - start >= config.time_budget and passes % granule == 0
              and passes > (strategy.train_passes if strategy.name == "optimal-trained" else 1)):
            break
        else:
            count = pipeline.passes_per_call
        for res in pipeline.run(passes, count):
            t, ev = res.tile, res.evaluation
            s0 = time.perf_counter()
            states[t] = strategy.add_pass(states[t], ev.pdfs, ev.f, res.pass_index)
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
    bar.close()
    bad = int(sum(int(b) for b in bad))
    s0 = time.perf_counter()
    images, layer_parts = [], []
    for state in states:
        img, layers = strategy.finalize(state, passes)
        images.append(np.asarray(img))
        layer_parts.append({k: np.asarray(v) for k, v in layers.items()} if config.layers else {})
    timing["strategy"] += time.perf_counter() - s0
    wall = time.perf_counter() - start
    emission = np.concatenate([np.asarray(e, np.float64) for e in emission])
    image = (np.concatenate(images)[:pixels_total] + emission[:pixels_total] / passes)
    image = image.reshape(cam.height, cam.width, 3).astype(np.float32)
    layers = {k: np.concatenate([lp[k] for lp in layer_parts])[:pixels_total].reshape(
        (cam.height, cam.width) + layer_parts[0][k].shape[1:]).astype(np.float32)
        for k in (layer_parts[0] if config.layers else {})}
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
        "config": dataclasses.asdict(config),
    }
    if bad:
        stats["warning"] = f"{bad} samples had non-finite values and were dropped"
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
    strategy = Strategy("power", len(tech), beta=beta)

    def estimate(arrays: SceneArrays):
        o, d, u = pass_samples(prepared, arrays, pixels, seed, pass_index)
        sh = shade(arrays, tech, o, d, jnp.asarray(prim), u)
        ev = stack_evaluation(evaluate(arrays, tech, sh, jnp.asarray(hit_prim),
                                       jnp.asarray(visible), eps))
        state = strategy.add_pass(strategy.init(pixels.shape[0], o.x.dtype), ev.pdfs, ev.f, 0)
        return state["sum"] + jnp.stack(sh.emission, -1)

    return estimate

"""The render driver: configuration, the pass loop feeding the strategy, outputs.

`render(scene, config)` checks everything before any work starts, then runs passes over
fixed-size pixel tiles (each kernel compiles once; memory stays bounded by the tile size),
one sample of each technique per pixel per pass, and hands the samples to the strategy. The
passes come from `passes.Pipeline` (kernels, Embree, several tiles in flight); scenes are
turned into kernel arrays and a tracer by `prepare.prepare`; the accumulators and their
checkpoints live in `checkpoint`, the fixed-intersection gradient API in `gradient`.
"""

import dataclasses
import numbers
import os
import sys
import time
import types
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from .. import interrupt, io
from ..checks import MAX_BETA, MAX_SEED, Choice, Flag, Integer, Optional, Real, Resolution, field
from ..estimators import STRATEGIES, Power, Single, Strategy, make_strategy
from ..solve import SolveStatus
from .checkpoint import (
    Layout,
    checkpoint_key,
    pixel_order,
    read_checkpoint,
    write_checkpoint,
    zero_tile,
)
from .gradient import fixed_intersection_estimate
from .integrator import DENSITY_OPTIONS, LIGHT_SELECTIONS, zero_floor_problem
from .passes import Pipeline, trace_pass
from .path import CONTINUATIONS, INTEGRATORS, MaxDepth, render_path, resolve_integrator
from .prepare import INTERSECT, PreparedScene, prepare
from .scene import Scene
from .selection import check_trainable, train_selection

__all__ = ["PreparedScene", "RenderConfig", "RenderResult", "fixed_intersection_estimate",
           "prepare", "render", "trace_pass"]

MEMORY_FRACTION = 0.5  # of physical memory that buffers may take
#: What the sidecar's times count (also in `--time`'s help)
TIMING_NOTE = ("wall_seconds, samples_per_second and a time budget leave out compile_seconds: "
               "every kernel is compiled on a discarded pass before the clock starts")
MAX_SIDE = 65536  # pixels per side of the image
MAX_RIDGE = 1e30  # the renderer's float32 would overflow on larger ridge weights

#: The check of every `RenderConfig` field but `strategy` and `techniques`; the command line
#: parses its options with the same checks (`jaxmis.checks.argtype`), so both accept the same
#: values and refuse the others with the same message.
CONFIG_CHECKS = {
    "light_selection": Choice(LIGHT_SELECTIONS),
    "spp": Optional(Integer(1)),
    "time_budget": Optional(Real(0, low_open=True)),
    "seed": Integer(0, MAX_SEED),
    "resolution": Optional(Resolution(MAX_SIDE)),
    "tile_pixels": Integer(1),
    "layers": Flag(),
    "threads": Optional(Integer(1)),
    "devices": Integer(1),
    "intersect": Choice(INTERSECT),
    "max_nonfinite": Real(0, 1),
    "camera_jitter": Flag(),
    "visibility": Flag(),
    "densities": Choice(DENSITY_OPTIONS),
    "selection_training": Integer(1),
    "selection_tile": Integer(1),
    "selection_floor": Real(0, 1, low_open=True),
    "integrator": Optional(Choice(INTEGRATORS)),
    "max_depth": Optional(MaxDepth()),
    "rr_depth": Optional(Integer(1)),
    "optimal_depth": Optional(Integer(0)),
    "continuation": Optional(Choice(CONTINUATIONS)),
}
#: The renderer's limits on the built-in strategies' parameters (the command line's options).
STRATEGY_CHECKS = {
    "beta": Real(0, MAX_BETA, low_open=True),
    "cutoff": Real(0, 1, low_open=True),
    "ab": Choice(("balance", "power")),
    "update": Integer(1),
    "train": Integer(1),
    "batch": Integer(1),
    "ridge": Real(0, MAX_RIDGE),
}


@dataclasses.dataclass(frozen=True)
class RenderConfig:
    """What to render and how. `strategy` is any `jaxmis.estimators.Strategy` (e.g.
    `Optimal()`, `OptimalProgressive(update=4)`); a strategy name stands for that strategy
    with its default parameters. `spp=None` takes the scene's default; `time_budget`
    (seconds) renders passes until the budget is spent (equal-time comparisons; the final
    solve counts inside the budget) instead.

    `techniques`: 'bsdf' and light techniques, each light technique with the render's
    `light_selection` or its own after a suffix: `('bsdf', 'area@trained', 'area@uniform')`
    (`@uniform`, `@power`, `@trained`; one method may appear with several selections).
    A trained selection learns a pmf per tile of `selection_tile` × `selection_tile`
    pixels from `selection_training` discarded passes, mixed with the uniform pmf by
    `selection_floor` (0 only next to a light technique of uniform or power selection,
    which samples every light; see `jaxmis.render.selection`).

    `densities`: the technique densities MIS sees where a ray meets no light or another
    light first. 'split': first-hit densities, and where the integrand is zero only the
    drawing technique's (`weights.isolate_zero_samples`); 'true': every technique's density
    over the sphere of directions (a light technique's summed over every light its ray
    crosses) and a light sample's integrand the radiance of the first hit along it (light
    samples trace closest hits; beyond `integrator.TRUE_DENSITIES_MAX_LIGHTS` lights only
    `direct` on the Embree path, where Embree enumerates the lights each ray crosses);
    'auto': 'true' where the scene has at most that many lights, else 'split' (the
    sidecar's `densities` says which). Both are unbiased for every strategy; the default
    is 'auto' (see docs/densities.md for the measurements and why).

    Diagnostics (they change the integrand, not only its estimate; both default to on):

    - `camera_jitter=False`: one fixed camera sample per pixel, the same in every pass and
      for every seed (the sub-pixel jitter of pass 0 with seed 0, so still a random point of
      the pixel): the pixel footprint adds no variance, and the image converges to the
      integrand at that one camera ray (renders with different seeds to the same image).
    - `visibility=False`: technique rays ignore every non-emitting primitive: a light sample
      is blocked only by another emitter in front of it (with one light, never) and a BSDF
      ray reaches the first emitter along it, so each pixel integrates the unoccluded
      direct light. Camera rays still hit all geometry.
    """

    strategy: Strategy | str = Power()
    techniques: tuple[str, ...] = ("bsdf", "spherical")
    light_selection: str = "uniform"
    spp: int | None = None
    time_budget: float | None = None
    seed: int = 0
    resolution: tuple[int, int] | None = None  # (width, height)
    tile_pixels: int = 1 << 16
    layers: bool = False
    threads: int | None = None  # Embree's worker threads (default: the CPUs available)
    # CPU devices a kernel call's samples are split over. XLA already runs each kernel on
    # all cores; on 2 cores one device was 4-10% faster than two.
    devices: int = 1
    intersect: str = "auto"  # 'kernel' (small scenes), 'embree' or 'auto' (by triangle count)
    max_nonfinite: float = 1e-3  # fraction of non-finite samples above which render() raises
    camera_jitter: bool = True  # diagnostics: see above
    visibility: bool = True
    densities: str = "auto"
    selection_training: int = 8  # training passes of light selection 'trained'
    selection_tile: int = 8  # side (pixels) of the tiles sharing a trained pmf; 1: per pixel
    selection_floor: float = 0.1  # weight of the uniform pmf in a trained pmf, in (0, 1]
    # 'direct' or 'path' (`jaxmis.render.path`); None: the scene file's `<integrator
    # type="path">` where it has one, else 'direct'. `max_depth` (Mitsuba's: path segments,
    # 2 = direct light, -1 = no limit) and `rr_depth` (Russian roulette from this depth; 5)
    # apply to 'path' only; None: the file's, else -1 and 5. Also for 'path' only:
    # `optimal_depth` K, the depths (vertices) 0..K-1 combined by the strategy and the
    # deeper ones by the balance heuristic (None: every depth by the strategy; strategies
    # that weigh by alpha only), and `continuation`, how a path goes on: 'fresh' (a new
    # BSDF sample) or 'bsdf' (the BSDF technique's sample; None: `path.DEFAULT_CONTINUATION`,
    # 'bsdf', where the techniques include bsdf, else 'fresh').
    integrator: str | None = None
    max_depth: int | None = None
    rr_depth: int | None = None
    optimal_depth: int | None = None
    continuation: str | None = None

    def __post_init__(self):
        for name, value in check_config(self).items():
            object.__setattr__(self, name, value)


def check_config(config: RenderConfig) -> dict:
    """Every field of `config` checked (raises `ValueError` naming the field and what it
    expected), normalized: a strategy name becomes the strategy, a technique string is split
    on commas, numbers become Python `int`/`float`, a resolution a tuple. (Technique names are
    checked with the scene's lights, by `TechniqueSet.build`.)"""
    floor = config.selection_floor  # 0: allowed with some technique sets (below)
    zero_floor = isinstance(floor, numbers.Real) and not isinstance(floor, bool) and floor == 0
    values = {name: field(name, getattr(config, name), check)
              for name, check in CONFIG_CHECKS.items()
              if not (zero_floor and name == "selection_floor")}
    strategy = config.strategy
    if isinstance(strategy, str):
        strategy = make_strategy(strategy)
    if not isinstance(strategy, Strategy):
        raise ValueError(f"strategy: expected a jaxmis.estimators.Strategy or one of "
                         f"{', '.join(STRATEGIES)}, got {strategy!r}")
    if type(strategy) in STRATEGIES.values():
        for name in dataclasses.asdict(strategy).keys() & STRATEGY_CHECKS.keys():
            field(f"strategy {strategy.name!r}: {name}", getattr(strategy, name),
                  STRATEGY_CHECKS[name])
    techniques = config.techniques
    if isinstance(techniques, str):
        techniques = techniques.split(",")
    try:
        techniques = tuple(t.strip() if isinstance(t, str) else t for t in techniques)
    except TypeError:
        techniques = None
    if not techniques or not all(isinstance(t, str) and t for t in techniques):
        raise ValueError(f"techniques: expected technique names (a tuple, or a comma-separated "
                         f"string), got {config.techniques!r}")
    if zero_floor:
        problem = zero_floor_problem(techniques, values["light_selection"])
        if problem:
            expected = CONFIG_CHECKS["selection_floor"].expected
            raise ValueError(f"selection_floor: expected {expected}, got {floor!r} ({problem})")
        values["selection_floor"] = 0.0
    if values["spp"] is not None and values["time_budget"] is not None:
        raise ValueError("give spp or time_budget, not both")
    if values["spp"] is not None:
        strategy.check(values["spp"])
    return values | {"strategy": strategy, "techniques": techniques}


class RenderResult(NamedTuple):
    image: np.ndarray  # [H, W, 3] float32
    layers: dict  # name -> [H, W, ...] float32
    stats: dict  # JSON-ready metadata: timings, spp, samples/s, non-finite samples


def state_bytes(strategy: Strategy, counts, layers: bool, dtype) -> int:
    """Bytes per pixel of `strategy`'s state and, with `layers`, its finalized layers."""
    def size(tree):
        return sum(leaf.size * leaf.dtype.itemsize for leaf in jax.tree.leaves(tree))

    state = jax.eval_shape(lambda: strategy.init(counts, (1,), 3, dtype))
    if not layers:
        return size(state)
    return size(state) + size(jax.eval_shape(lambda s: strategy.finalize(counts, s).layers,
                                             state))


def _with_trained_selection(prepared, config, dtype):
    """`(arrays, training)`: the prepared arrays with the pmf `train_selection` learns in the
    slots of trained light selection (training None, arrays unchanged, where there is none)."""
    tech = prepared.techniques
    if "trained" not in tech.pmfs:
        return prepared.arrays, None
    training = train_selection(prepared, passes=config.selection_training,
                               tile=config.selection_tile, floor=config.selection_floor,
                               seed=config.seed, chunk_pixels=config.tile_pixels,
                               devices=config.devices)
    pmf = jnp.asarray(training.pmf, dtype)
    return prepared.arrays._replace(selection=tuple(
        pmf if kind == "trained" else p
        for kind, p in zip(tech.pmfs, prepared.arrays.selection))), training


def _check_memory(pixels: int, strategy: Strategy, counts, layers: bool, dtype,
                  selection_lights: int = 0, *, extra_per_pixel: int = 0) -> None:
    """Refuse a film whose per-pixel buffers (strategy state, image, emission, a trained
    selection pmf over `selection_lights` lights, `extra_per_pixel` bytes more and, with
    `layers`, the finalized layers) would not fit in `MEMORY_FRACTION` of the memory."""
    per_pixel = state_bytes(strategy, counts, layers, dtype) + 4 * 3 + 8 * 3 + 4
    # + image, emission, non-finite counts
    per_pixel += (16 + jnp.dtype(dtype).itemsize) * selection_lights  # host, device
    need = pixels * (per_pixel + extra_per_pixel)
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


def budget_spent(strategy: Strategy, passes: int, seconds: float, budget: float) -> bool:
    """Whether a time-budgeted render stops after `passes` passes that took `seconds`
    (the final solve included): at least two passes and the strategy's minimum, a whole
    number of its granules, and the budget spent."""
    return (passes >= max(strategy.min_iterations, 2) and passes % strategy.granule == 0
            and seconds >= budget)


def render(scene: Scene, config: RenderConfig, *, progress: bool = True,
           checkpoint=None, checkpoint_seconds: float = 60.0, resume=None) -> RenderResult:
    """Render `scene` with `config`; see `RenderConfig`.

    Strategies that solve per-pixel systems report in `stats['solve_status']` how many
    pixels' solves were OK, RANK_DEFICIENT (dependent techniques dropped: an exact
    least-squares solution) or FAILED (the pixel falls back to the strategy's documented
    fallback, and its `status` layer says so).

    Non-finite samples are dropped and counted per pixel (layer `nonfinite`) and by material
    and light (`stats['nonfinite_sources']`); above `config.max_nonfinite` of all samples the
    render raises, naming the materials and lights they came from. Pixels whose layers are
    non-finite all the same (second moments overflowing) are counted per layer in
    `stats['nonfinite_layers']` and warned of.

    `checkpoint` (a path): the accumulated state is written there (`.npz` plus a `.json`
    sidecar, atomically) every `checkpoint_seconds`, at the end and on an interrupt, as of
    the last pass every tile has finished (a film much smaller than `tile_pixels` takes
    several passes per kernel call, up to all of them). `resume` (a checkpoint path)
    continues that render (same scene, configuration and seed; spp the new total): the
    image equals an uninterrupted render's.
    """
    integrator, max_depth, rr_depth = resolve_integrator(scene, config)
    if integrator == "path":
        check_strategy(config.strategy, config.techniques)
        return render_path(scene, config, progress=progress, max_depth=max_depth,
                           rr_depth=rr_depth, checkpoint=checkpoint,
                           checkpoint_seconds=checkpoint_seconds, resume=resume)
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
    trained = "trained" in tech.pmfs
    if trained or config.light_selection == "trained":
        check_trainable(prepared)
    _check_memory(pixels_total, strategy, counts, config.layers, dtype,
                  len(tech.light_kinds) if trained else 0)
    # a resumed render trains again: the pmf is reproducible from the seed
    arrays, training = _with_trained_selection(prepared, config, dtype)
    training_seconds = training.stats["seconds"] if trained else 0.0
    key = checkpoint_key(scene, config, prepared, arrays)
    layout = Layout.of(strategy, counts, dtype, pixels_total)
    hist = (jnp.zeros(len(prepared.material_names), jnp.int32),
            jnp.zeros(len(tech.light_kinds), jnp.int32))
    start_passes, loaded = 0, None
    if resume is not None:
        start_passes, loaded = read_checkpoint(resume, key, layout, hist)
        if config.time_budget is None and start_passes > spp:
            raise ValueError(f"resume: {resume} holds {start_passes} passes, more than spp "
                             f"= {spp}")
    pipeline = Pipeline(prepared, config.seed, config.tile_pixels, devices=config.devices,
                        total_passes=(max(spp - start_passes, 1)
                                      if config.time_budget is None else None), arrays=arrays)
    tile, n_tiles = pipeline.tile, pipeline.n_tiles
    if loaded is None:
        acc = [pipeline.place(zero_tile(strategy, counts, tile, dtype))
               for _ in range(n_tiles)]
    else:
        acc = [pipeline.place(layout.tile_of(loaded[0], rows)) for rows in pipeline.rows]
        hist = loaded[1]
    timing = {"strategy": 0.0, "checkpoint": 0.0}
    # Compile every kernel on a discarded pass first, so timings and time budgets measure
    # rendering only; time a finalize of every tile, which a time budget must leave room for.
    compile_start = time.perf_counter()
    warm = pipeline.warm_up()
    warm_state, warm_rest = acc[0][0], (acc[0][1:], hist)
    for _ in range(2):  # the second call takes the first's output shardings, as the loop does
        warm_state = strategy.add_passes(counts, warm_state, warm.evaluation.pdfs,
                                         warm.evaluation.f, warm.count)
        warm_rest = _add_passes(warm_rest, _tile_increment(warm), warm.count)
    jax.block_until_ready((strategy.finalize(counts, warm_state), warm_rest))
    pipeline.timing = {k: 0.0 for k in pipeline.timing}
    pipeline.whole_items = 0
    compile_seconds = time.perf_counter() - compile_start
    if trained:
        compile_seconds += training.stats["compile_seconds"]
    s0 = time.perf_counter()
    jax.block_until_ready(strategy.finalize(counts, warm_state))
    finalize_seconds = (time.perf_counter() - s0) * n_tiles
    start = time.perf_counter()
    passes = start_passes
    done = [passes] * n_tiles  # passes added per tile
    snapshot = (passes, list(acc), hist) if loaded is not None else None
    last_write = start

    def save(snap):
        s0 = time.perf_counter()
        write_checkpoint(checkpoint, key, snap, layout, pipeline.order)
        timing["checkpoint"] += time.perf_counter() - s0

    with tqdm(total=None if config.time_budget else spp, initial=passes, unit="pass",
              disable=not progress, desc=f"{scene.name} {strategy.name}") as bar:
        try:
            while True:
                if config.time_budget is None:
                    if passes >= spp:
                        break
                    count = spp - passes
                elif budget_spent(strategy, passes, time.perf_counter() - start
                                  + training_seconds + finalize_seconds, config.time_budget):
                    break
                else:
                    count = pipeline.passes_per_call
                for res in pipeline.run(passes, count):
                    interrupt.check()  # SIGINT, SIGTERM: stop between kernel calls
                    t, ev = res.tile, res.evaluation
                    s0 = time.perf_counter()
                    state = strategy.add_passes(counts, acc[t][0], ev.pdfs, ev.f, res.count)
                    timing["strategy"] += time.perf_counter() - s0  # dispatch; work is queued
                    rest, hist = _add_passes((acc[t][1:], hist), _tile_increment(res), res.count)
                    acc[t] = (state, *rest)
                    done[t] = res.pass0 + res.count
                    if t == n_tiles - 1:
                        rate = ((done[t] - start_passes) * pixels_total
                                / (time.perf_counter() - start))
                        # an interrupt inside tqdm could leave its lock held for close()
                        with io.signals_deferred():
                            bar.update(res.count)
                            bar.set_postfix(Msamples_s=f"{rate / 1e6:.2f}")
                    if checkpoint is not None and done.count(done[t]) == n_tiles:
                        snapshot = (done[t], list(acc), hist)
                        if time.perf_counter() - last_write >= checkpoint_seconds:
                            save(snapshot)
                            last_write = time.perf_counter()
                passes += count
        except KeyboardInterrupt:
            if checkpoint is not None and snapshot is not None:
                save(snapshot)
            raise
    if checkpoint is not None:
        save((passes, acc, hist))
    s0 = time.perf_counter()
    jax.block_until_ready(acc)
    timing["strategy"] += time.perf_counter() - s0
    s0 = time.perf_counter()
    images, layer_parts = [], []
    for state, *_ in acc:
        est = strategy.finalize(counts, state)
        images.append(np.asarray(est.value))
        layer_parts.append({k: np.asarray(v) for k, v in est.layers.items()})
    timing["strategy"] += time.perf_counter() - s0
    wall = time.perf_counter() - start + training_seconds

    def in_order(parts):
        return pixel_order(np.concatenate(parts), pipeline.order)

    emission = in_order([np.asarray(a[1], np.float64) for a in acc])
    nonfinite = in_order([np.asarray(a[2]) for a in acc])
    image = in_order(images) + emission / passes
    image = image.reshape(cam.height, cam.width, 3).astype(np.float32)
    all_layers = {k: in_order([lp[k] for lp in layer_parts])
                  for k in layer_parts[0]} | {"nonfinite": nonfinite}
    layers = {k: v.reshape((cam.height, cam.width) + v.shape[1:]).astype(np.float32)
              for k, v in all_layers.items()} if config.layers else {}
    bad = int(nonfinite.sum())
    sources = _nonfinite_sources(prepared, *(np.asarray(h) for h in hist))
    samples = passes * pixels_total * (len(tech) + 1)
    if bad > config.max_nonfinite * samples:
        top = sorted(((n, f"{kind} {name}") for kind in sources
                      for name, n in sources[kind].items()), reverse=True)
        raise ValueError(
            f"{bad} of {samples} samples ({bad / samples:.3g}) were non-finite, more than "
            f"max_nonfinite = {config.max_nonfinite:g}; they came from "
            + ", ".join(f"{what} ({n})" for n, what in top[:3])
            + (f" and {len(top) - 3} more" if len(top) > 3 else ""))
    stats = {
        "scene": scene.name, "source": scene.source, "strategy": strategy.name,
        "techniques": list(config.techniques), "technique_slots": list(tech.labels),
        "light_selection": config.light_selection, "spp": passes, "seed": config.seed,
        "resolution": [cam.width, cam.height], "integrator": "direct", "wall_seconds": wall,
        "samples_per_second": (passes - start_passes) * pixels_total / wall,
        "phase_seconds": {**pipeline.timing, **timing}, "compile_seconds": compile_seconds,
        "timing_note": TIMING_NOTE,
        "intersection": "kernel" if prepared.in_kernel else "embree",
        "densities": prepared.densities,
        # true densities: summed over every light in the kernel, or over the lights Embree
        # found each ray crossing (beyond `integrator.TRUE_DENSITIES_MAX_LIGHTS` lights)
        "true_density_lights": (None if prepared.densities != "true" else "every light"
                                if prepared.crossings is None else
                                f"crossed (Embree, at most {prepared.crossings.max_hits} a ray)"),
        "passes_per_call": pipeline.passes_per_call,
        # the share of samples shaded (the seen prefixes, see `passes.SEEN_STEPS`), and the
        # work items that ran whole because a camera ray outside their prefix hit
        "shaded_share": pipeline.shaded_share, "whole_items": pipeline.whole_items,
        "nonfinite_samples": bad, "nonfinite_sources": sources,
        # what was rendered: the kernel arrays' digest (geometry, meshes, materials, lights,
        # camera; whatever files they came from) and the scene file's own
        "scene_digest": key["scene_digest"],
        "scene_file_sha256": (io.file_sha256(scene.source)
                              if scene.source and os.path.isfile(scene.source) else None),
        "code": io.code_version(),
        "config": dataclasses.asdict(config) | {"strategy": {
            "name": strategy.name, **dataclasses.asdict(strategy)}},
    }
    if trained:
        stats["selection_training"] = training.stats
    if resume is not None:
        stats["resumed_from_spp"] = start_passes
    warnings = []
    if bad:
        warnings.append(f"{bad} samples had non-finite values and were dropped")
    # finite samples can still overflow a layer's second moments (radiance ~1e17 in float32)
    stats["nonfinite_layers"] = {k: n for k, v in all_layers.items() if k != "nonfinite" and (
        n := int(np.sum(np.any(~np.isfinite(v.reshape(len(v), -1)), axis=1))))}
    warnings += [f"the {k} layer is non-finite in {n} pixels (overflow)"
                 for k, n in stats["nonfinite_layers"].items()]
    if "status" in all_layers:
        stats["solve_status"] = _status_counts(all_layers["status"])
        failed = stats["solve_status"]["FAILED"]
        if failed:
            warnings.append(f"{failed} pixels' alpha solves failed (balance fallback)")
    if warnings:
        stats["warning"] = "; ".join(warnings)
    return RenderResult(image, layers, stats)


def _nonfinite_sources(prepared: PreparedScene, materials, lights) -> dict:
    """Non-finite sample counts by material (named by its shapes) and light (its shape)."""
    by_group = [int(lights[a:b].sum()) for a, b in prepared.techniques.groups]
    return {"material of": {n: int(c) for n, c in zip(prepared.material_names, materials) if c},
            "light": {n: c for n, c in zip(prepared.light_names, by_group) if c}}


def _tile_increment(res):
    """What an item's passes add to a tile's emission and non-finite counts, and to the
    histograms (stacked by pass)."""
    nf = res.nonfinite
    return (res.emission, nf.pixels), (nf.materials, nf.lights)


@jax.jit
def _add_passes(acc, increments, count):
    """`acc` plus the sum of the first `count` passes of the stacked `increments`."""
    def total(a):
        keep = (jnp.arange(a.shape[0]) < count).reshape((-1,) + (1,) * (a.ndim - 1))
        return jnp.sum(jnp.where(keep, a, 0), axis=0, dtype=a.dtype)

    return jax.tree.map(lambda a, b: a + total(b), acc, increments)


class _CallableModule(types.ModuleType):
    """This module, callable as its `render` function: `from jaxmis.render import render`
    gives the module (the package's submodule of that name), and `render(scene, config)`
    then renders, as a newcomer expects."""

    def __call__(self, *args, **kwargs) -> RenderResult:
        return render(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule

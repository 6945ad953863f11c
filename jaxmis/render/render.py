"""The render driver: tiles, passes, Embree queries between jitted kernels, outputs.

`render(scene, config)` checks everything before any work starts, then runs passes over
fixed-size pixel tiles (each kernel compiles once; memory stays bounded by the tile size),
one sample of each technique per pixel per pass, and hands the samples to the strategy.
"""

import dataclasses
import functools
import os
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from ..estimators import Power, Single, Strategy, make_strategy
from ..geometry import PerspectiveCamera, RayTracer, Spheres, merge
from ..solve import SolveStatus
from . import bsdf as B
from . import lights as L
from .integrator import (
    BSDF,
    RANDOMS_PER_SLOT,
    SceneArrays,
    TechniqueSet,
    _v3,
    evaluate,
    rays_of,
    shade,
    stack_evaluation,
)
from .scene import Scene

MEMORY_FRACTION = 0.5  # of physical memory that buffers may take


@dataclasses.dataclass(frozen=True)
class RenderConfig:
    """What to render and how. `strategy` is any `jaxmis.estimators.Strategy` (e.g.
    `Optimal()`, `OptimalProgressive(update=4)`). `spp=None` takes the scene's default;
    `time_budget` (seconds) renders passes until the budget is spent (equal-time comparisons;
    the final solve counts inside the budget) instead. A strategy name stands for that
    strategy with its default parameters."""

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


    def __post_init__(self):
        if isinstance(self.strategy, str):
            object.__setattr__(self, "strategy", make_strategy(self.strategy))


class RenderResult(NamedTuple):
    image: np.ndarray  # [H, W, 3] float32
    layers: dict  # name -> [H, W, ...] float32
    stats: dict  # JSON-ready metadata: timings, spp, samples/s, non-finite samples


@dataclasses.dataclass(frozen=True)
class PreparedScene:
    """A scene turned into a tracer, kernel arrays and a camera."""

    tracer: RayTracer
    arrays: SceneArrays
    camera: PerspectiveCamera
    techniques: TechniqueSet


def _lights_of(shape) -> list:
    """The light descriptions of one emitting shape (a mesh gives one per triangle)."""
    radiance = shape.emitter.radiance
    if shape.sphere is not None:
        return [L.sphere(shape.sphere[0], shape.sphere[1], radiance)]
    v = shape.mesh.vertices
    if shape.rectangle:
        e1, e2 = v[1] - v[0], v[3] - v[0]
        a, b, c = v[shape.mesh.faces[0]]
        if np.dot(np.cross(b - a, c - a), np.cross(e1, e2)) < 0:  # flipped winding
            e1, e2 = e2, e1
        return [L.rectangle(v[0], e1, e2, radiance)]
    return [L.triangle(*tri, radiance) for tri in v[shape.mesh.faces]]


def prepare(scene: Scene, config: RenderConfig, dtype=jnp.float32) -> PreparedScene:
    """Build the tracer and kernel arrays; raises on anything the render could not honour."""
    if scene.point_lights:
        raise ValueError(f"scene {scene.name!r}: point lights are not supported by the "
                         "renderer (area lights only)")
    if not scene.emitters:
        raise ValueError(f"scene {scene.name!r} has no lights (no shape with an emitter)")
    meshes = [s for s in scene.shapes if s.mesh is not None]
    spheres = [s for s in scene.shapes if s.sphere is not None]
    materials = list(dict.fromkeys(s.material for s in scene.shapes))
    material_id = {m: i for i, m in enumerate(materials)}
    merged, source = merge([s.mesh for s in meshes]) if meshes else (None, np.zeros(0, int))
    sph = Spheres(np.array([s.sphere[0] for s in spheres]).reshape(-1, 3),
                  np.array([s.sphere[1] for s in spheres], float))
    tracer = RayTracer(merged, sph, threads=config.threads, chunk_size=1 << 14)
    num_tri = tracer.num_triangles
    prim_material = np.concatenate([
        np.array([material_id[meshes[k].material] for k in source], np.int32),
        np.array([material_id[s.material] for s in spheres], np.int32)])
    prim_light = np.full(num_tri + len(spheres), -1, np.int32)
    light_list = []
    for k, shape in enumerate(meshes):  # shapes by position: equal shapes may repeat
        if shape.emitter is not None:
            faces = np.flatnonzero(source == k)
            prim_light[faces] = len(light_list) + (0 if shape.rectangle else np.arange(len(faces)))
            light_list += _lights_of(shape)
    for k, shape in enumerate(spheres):
        if shape.emitter is not None:
            prim_light[num_tri + k] = len(light_list)
            light_list += _lights_of(shape)
    table = L.LightTable.from_list(light_list, dtype=dtype)
    techniques = TechniqueSet.build(config.techniques, config.light_selection,
                                    [light.kind for light in light_list])
    if "parallel" in techniques.names and spheres and any(s.emitter for s in spheres):
        raise ValueError("technique 'parallel' does not apply to sphere lights (it projects "
                         "polygonal lights only); use 'spherical' or 'area' for this scene")
    selection = L.selection_pmf(table, "uniform" if config.light_selection == "all"
                                else config.light_selection)
    mesh_v = merged.vertices if merged is not None else np.zeros((0, 3))
    mesh_f = merged.faces if merged is not None else np.zeros((0, 3), np.int32)
    arrays = SceneArrays(
        vertices=jnp.asarray(mesh_v, dtype), faces=jnp.asarray(mesh_f, jnp.int32),
        centers=jnp.asarray(sph.centers, dtype), radii=jnp.asarray(sph.radii, dtype),
        prim_material=jnp.asarray(prim_material), prim_light=jnp.asarray(prim_light),
        materials=B.MaterialTable.from_list(materials, dtype=dtype).params,
        lights=table.params, selection=selection)
    width, height = config.resolution or (scene.sensor.width, scene.sensor.height)
    camera = PerspectiveCamera(width, height, scene.sensor.fov, scene.sensor.fov_axis,
                               scene.sensor.to_world)
    return PreparedScene(tracer, arrays, camera, techniques)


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


@functools.partial(jax.jit, static_argnames=("techniques", "eps"))
def _shade_and_rays(arrays, o, d, prim, key, *, techniques, eps):
    u = jax.random.uniform(key, (o.shape[0], RANDOMS_PER_SLOT * len(techniques)), o.dtype)
    sh = shade(arrays, techniques, _v3(o), _v3(d), prim, u)
    return sh, rays_of(sh, techniques, eps)


@functools.partial(jax.jit, static_argnames=("techniques", "eps"))
def _evaluate(arrays, sh, hit_prim, visible, *, techniques, eps):
    return evaluate(arrays, techniques, sh, hit_prim, visible, eps)


_stack_evaluation = jax.jit(stack_evaluation)


def trace_pass(p: PreparedScene, arrays: SceneArrays, pixels, key, timing: dict):
    """One pass over the pixels `pixels` (a tile): (Shading, Evaluation, tracing results).

    `arrays` may differ from `p.arrays` in value (not structure): the tracing uses `p`'s
    geometry, the kernels `arrays`, as for derivatives at fixed intersections.
    """
    tech, tile, eps = p.techniques, pixels.shape[0], p.tracer.epsilon
    k_cam, k_shade = jax.random.split(key)
    start = time.perf_counter()
    jitter = jax.random.uniform(k_cam, (tile, 2), arrays.radii.dtype)
    o, d = p.camera.generate_rays(pixels, jitter)
    o, d = np.asarray(o), np.asarray(d)
    timing["jax"] += time.perf_counter() - start
    start = time.perf_counter()
    prim = p.tracer.closest_hit(o, d).prim
    timing["embree"] += time.perf_counter() - start
    start = time.perf_counter()
    sh, rays = _shade_and_rays(arrays, jnp.asarray(o), jnp.asarray(d), jnp.asarray(prim),
                               k_shade, techniques=tech, eps=eps)
    ro = np.stack([np.stack([np.asarray(c) for c in r[0]], -1) for r in rays])  # [S, K, 3]
    rd = np.stack([np.stack([np.asarray(c) for c in r[1]], -1) for r in rays])
    rt = np.stack([np.asarray(r[2]) for r in rays])
    timing["jax"] += time.perf_counter() - start
    start = time.perf_counter()
    slots = len(tech)
    hit_prim = np.full((slots, tile), -1, np.int32)
    visible = np.zeros((slots, tile), bool)
    bsdf = [s for s, n in enumerate(tech.names) if n == BSDF]
    light = [s for s, n in enumerate(tech.names) if n != BSDF]
    if bsdf:
        hit_prim[bsdf] = p.tracer.closest_hit(
            ro[bsdf].reshape(-1, 3), rd[bsdf].reshape(-1, 3)).prim.reshape(len(bsdf), tile)
    if light:
        blocked = p.tracer.occluded(ro[light].reshape(-1, 3), rd[light].reshape(-1, 3),
                                    rt[light].reshape(-1))
        visible[light] = ~blocked.reshape(len(light), tile)
    timing["embree"] += time.perf_counter() - start
    start = time.perf_counter()
    ev = _stack_evaluation(_evaluate(arrays, sh, jnp.asarray(hit_prim), jnp.asarray(visible),
                                     techniques=tech, eps=eps))
    jax.block_until_ready(ev)
    timing["jax"] += time.perf_counter() - start
    return sh, ev, (prim, hit_prim, visible)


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
    tile = min(config.tile_pixels, pixels_total)
    n_tiles = -(-pixels_total // tile)
    states = [strategy.init(counts, (tile,), 3, dtype) for _ in range(n_tiles)]
    emission = np.zeros((n_tiles * tile, 3), np.float64)
    bad = 0
    timing = {"embree": 0.0, "jax": 0.0, "strategy": 0.0}
    base = jax.random.key(config.seed)
    # Compile every kernel on a discarded pass first, so timings and time budgets measure
    # rendering only; time a finalize of every tile, which the time budget must leave room for.
    compile_start = time.perf_counter()
    warm = {k: 0.0 for k in timing}
    pixels0 = jnp.asarray(np.minimum(np.arange(tile), pixels_total - 1), jnp.int32)
    warm_key = jax.random.fold_in(base, 2**32 - 1)
    _, ev, _ = trace_pass(prepared, prepared.arrays, pixels0, warm_key, warm)
    warm_state = strategy.add(counts, states[0], ev.pdfs, ev.f)
    jax.block_until_ready(strategy.finalize(counts, warm_state))
    compile_seconds = time.perf_counter() - compile_start
    s0 = time.perf_counter()
    jax.block_until_ready(strategy.finalize(counts, warm_state))
    finalize_seconds = (time.perf_counter() - s0) * n_tiles
    start = time.perf_counter()
    passes = 0
    least = max(strategy.min_iterations, 2)
    with tqdm(total=None if config.time_budget else spp, unit="pass", disable=not progress,
              desc=f"{scene.name} {strategy.name}") as bar:
        while True:
            if config.time_budget is None:
                if passes >= spp:
                    break
            elif (passes >= least and passes % strategy.granule == 0
                  and time.perf_counter() - start + finalize_seconds >= config.time_budget):
                break
            key = jax.random.fold_in(base, passes)
            for t in range(n_tiles):
                pixels = np.minimum(np.arange(t * tile, (t + 1) * tile), pixels_total - 1)
                sh, ev, _ = trace_pass(prepared, prepared.arrays, jnp.asarray(pixels, jnp.int32),
                                       jax.random.fold_in(key, t), timing)
                s0 = time.perf_counter()
                states[t] = strategy.add(counts, states[t], ev.pdfs, ev.f)
                jax.block_until_ready(states[t])
                timing["strategy"] += time.perf_counter() - s0
                emission[t * tile:(t + 1) * tile] += np.stack(sh.emission, -1)
                bad += int(ev.bad.sum())
            passes += 1
            elapsed = time.perf_counter() - start
            bar.update(1)
            bar.set_postfix(Msamples_s=f"{passes * pixels_total / elapsed / 1e6:.2f}")
    s0 = time.perf_counter()
    images, layer_parts = [], []
    for state in states:
        est = strategy.finalize(counts, state)
        images.append(np.asarray(est.value))
        layer_parts.append({k: np.asarray(v) for k, v in est.layers.items()})
    timing["strategy"] += time.perf_counter() - s0
    wall = time.perf_counter() - start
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
        "phase_seconds": timing, "compile_seconds": compile_seconds,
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


def fixed_intersection_estimate(prepared: PreparedScene, pixels, key, *, beta: float = 2.0):
    """One pass's per-pixel power-heuristic estimate as a function of the scene arrays.

    Traces the pass once with `prepared.arrays` and returns `fn(arrays) -> [K, 3]`, which
    recomputes camera hits, sampled directions, light points, integrand and densities in JAX
    with the intersections (which primitive each ray hits, which light samples are occluded)
    held fixed: differentiable with respect to materials, lights and geometry. Finite
    differences of full renders with the same `key` (common random numbers) converge to its
    derivatives.
    """
    tech, eps = prepared.techniques, prepared.tracer.epsilon
    pixels = jnp.asarray(pixels, jnp.int32)
    timing = {"embree": 0.0, "jax": 0.0}
    _, _, (prim, hit_prim, visible) = trace_pass(prepared, prepared.arrays, pixels, key, timing)
    k_cam, k_shade = jax.random.split(key)
    strategy, counts = Power(beta), (1,) * len(tech)

    def estimate(arrays: SceneArrays):
        jitter = jax.random.uniform(k_cam, (pixels.shape[0], 2), arrays.radii.dtype)
        o, d = prepared.camera.generate_rays(pixels, jitter)
        sh, _ = _shade_and_rays(arrays, o, d, jnp.asarray(prim), k_shade, techniques=tech,
                                eps=eps)
        ev = stack_evaluation(evaluate(arrays, tech, sh, jnp.asarray(hit_prim),
                                       jnp.asarray(visible), eps))
        state = strategy.add(counts, strategy.init(counts, (pixels.shape[0],), 3, o.dtype),
                             ev.pdfs, ev.f)
        return state["sum"] + jnp.stack(sh.emission, -1)

    return estimate

"""The pass pipeline: work items of (tile, passes), their kernels and Embree queries.

A work item is one tile of pixels for `npasses` consecutive passes (a small film takes many
passes per kernel call, so per-call costs are shared). Each sample's random numbers come from
(seed, pass, pixel, dimension) alone (`rng`), so images do not depend on tiling or threads.

Pixels that cannot see the scene (the background) are ordered last, and their samples are
not shaded (`SEEN_STEPS`). Two ways through an item:

- in-kernel (`PreparedScene.in_kernel`, scenes of a few dozen primitives): one jitted kernel
  makes the camera rays, intersects them and the technique rays by looping over the
  primitives, shades and evaluates: no host round trip.
- Embree: a kernel emits the camera rays as the contiguous float32 arrays Embree takes;
  Embree finds triangle hits; the shading kernel adds sphere hits (intersected in the
  kernel), samples and emits the technique rays; Embree traces them; the evaluation kernel
  adds sphere hits and occlusion. Several items are in flight on worker threads (Embree and
  XLA both release the GIL), so Embree overlaps kernels.

XLA's CPU runtime splits each fused loop of a computation over the cores by itself. The
pipeline can also split each item's samples over several CPU devices (`jax_num_cpu_devices`,
set to the core count when this module is imported before JAX starts; the strategy's updates
follow the samples' sharding), which on 2 cores measured 4-10% slower than one device.

`Pipeline.run` yields one `ItemResult` (a tile's passes of one kernel call, stacked) per
finished work item, in pass order per tile.
"""

import collections
import functools
import os
import time
from concurrent.futures import Future, ThreadPoolExecutor
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ..geometry.camera import pixel_rays
from ..geometry.inkernel import Rows, TriangleLayout, closest_hits, triangle_rows
from ..geometry.sphere import Spheres, spheres_closest_hit
from .integrator import (
    BSDF,
    RANDOMS_PER_SLOT,
    Evaluation,
    SceneArrays,
    TechniqueSet,
    _prim_lookup,
    closest_slots,
    evaluate,
    rays_of,
    shade,
    stack_evaluation,
    triangle_t,
)
from .prepare import PreparedScene, seen_pixels
from .rng import seed_word, uniforms
from .vec import Vec3

try:  # one CPU device per core (only possible before JAX's backends start)
    jax.config.update("jax_num_cpu_devices", len(os.sched_getaffinity(0)))
except RuntimeError:
    pass
if jax.config.jax_compilation_cache_dir is None:  # keep compiled kernels across runs
    jax.config.update("jax_compilation_cache_dir", os.environ.get(
        "JAXMIS_COMPILATION_CACHE", os.path.expanduser("~/.cache/jaxmis/xla")))

CAMERA_DIMS = 2  # random dimensions 0, 1: the pixel jitter; then 3 per technique slot
FIXED_JITTER_SEED = seed_word(0)  # `Static.camera_jitter` off: the jitter of seed 0, pass 0
# Work items in flight at once. Embree path: traced concurrently on worker threads; more items
# keep both cores busy through each item's Embree calls and kernels (box_area_v3 on 2 cores,
# 256x256 to 1080p: 8 items 10-17% faster than 2, no gain beyond). In-kernel path: items
# dispatched ahead (4 or 8 measured 4-9% slower than 2); with a seen prefix (`SEEN_STEPS`),
# on worker threads that wait for the camera hits (spheres_v05, meshlight_v05 at 256x256:
# 3 items 3-9% faster than 2, 4 no faster than 3).
IN_FLIGHT = {"embree": 8, "kernel": 2, "kernel_seen": 3}
#: Seen prefix (one device): the film's pixels are ordered so that those whose footprint may
#: see the scene (`prepare.seen_pixels`) come first, and a tile's shading, technique rays and
#: evaluation run on the prefix that holds them, in steps of 1/SEEN_STEPS of the tile, where
#: that is at most SEEN_MAX_SHARE of it. The other pixels' camera rays escape (checked every
#: item, else it runs whole) and their samples' evaluations are constants (`_finish`).
#: box_area_v3 (a third of the film sees nothing) 1.24x faster at 256x256, 1.10x at 1080p;
#: spheres_v05 and meshlight_v05 (a seventh) 1.12x and 1.16x at 256x256.
SEEN_STEPS = 16
SEEN_MAX_SHARE = 0.875
MIN_DEVICE_PIXELS = 8192  # smaller shards are not worth a device (dispatch costs)
# Passes per kernel call at most: compile time grows with their number at the extremes
# (veach 8x8: 8 s at 16 passes, 115 s at 1024). On 32x24 films, 64 passes per call ran 1.4-1.5x
# faster than 16 (a 49k-sample call, near the best tile size) and compiled no slower (12 s).
MAX_PASSES_PER_CALL = 64


class Static(NamedTuple):
    """The static (compile-time) part of a kernel call."""

    techniques: TechniqueSet
    eps: float
    width: int
    height: int
    npasses: int
    devices: int = 1  # the samples are split in this many equal shards, one per device
    camera_jitter: bool = True  # diagnostics (`RenderConfig`)
    visibility: bool = True
    triangles: TriangleLayout | None = None  # in-kernel rows (`PreparedScene.triangles`)
    emitters_first: TriangleLayout | None = None  # `PreparedScene.emitters_first`
    split_materials: bool = False  # `PreparedScene.split_materials`
    densities: str = "split"  # `integrator.DENSITIES`


class NonFinite(NamedTuple):
    """Samples dropped as non-finite (a pass draws, per pixel, the camera sample with its
    directly visible emission and one sample per technique slot), and what they came from."""

    pixels: jax.Array  # [K] per pixel
    materials: jax.Array  # [M] by the camera hit's material
    lights: jax.Array  # [L] by the light with non-finite radiance, density or direction


class ItemResult(NamedTuple):
    """The passes `pass0 .. pass0 + count - 1` of one tile, stacked (leading axis: the work
    item's passes; those from `count` on are padding, to be ignored)."""

    tile: int
    pass0: int
    count: int
    evaluation: Evaluation  # [T, K, S, 3], [T, K, S, N], [T, K, S]
    emission: jax.Array  # [T, K, 3] directly visible emission (non-finite values dropped)
    nonfinite: NonFinite  # [T, K], [T, M], [T, L]


def _sample_pixels(pixels, devices: int, npasses: int):
    """The pixel of each of `_samples`' samples (ordered device shard, pass, pixel)."""
    shape = (devices, npasses, pixels.shape[0] // devices)
    return jnp.broadcast_to(pixels.reshape(devices, 1, -1), shape).reshape(-1)


def _sample_passes(pass0, pixels, devices: int, npasses: int):
    """The pass index of each of `_samples`' samples (ordered as `_sample_pixels`)."""
    shape = (devices, npasses, pixels.shape[0] // devices)
    return (pass0 + jnp.broadcast_to(jnp.arange(npasses, dtype=jnp.int32)[None, :, None],
                                     shape)).reshape(-1)


def _samples(cam, seed, pass0, pixels, st: Static):
    """Camera rays and slot random numbers for `st.npasses` passes over `pixels`, ordered
    (device shard, pass, pixel): each device's shard holds all passes of its pixels."""
    pixel = _sample_pixels(pixels, st.devices, st.npasses)
    pass_index = _sample_passes(pass0, pixels, st.devices, st.npasses)
    dims = CAMERA_DIMS + RANDOMS_PER_SLOT * len(st.techniques)
    u = uniforms(seed, pass_index, pixel, dims, cam[0].dtype)
    # without camera jitter, every pass and seed takes pass 0's of seed 0: one fixed camera
    # sample per pixel, so renders with different seeds share the integrand
    jitter = (u[:CAMERA_DIMS] if st.camera_jitter
              else uniforms(FIXED_JITTER_SEED, 0, pixel, CAMERA_DIMS, cam[0].dtype))
    o, d = pixel_rays(st.width, st.height, cam, pixel, *jitter)
    return Vec3(*o), Vec3(*d), u[CAMERA_DIMS:]


# The in-kernel path runs as separate jitted stages, dispatched asynchronously (no host round
# trip): fused into one computation, XLA's CPU fusion recomputes each stage's shared work in
# every consumer (measured 2-3x slower, and 10x the compile time).
@functools.partial(jax.jit, static_argnames="st")
def _camera_hits(arrays: SceneArrays, cam, seed, pass0, pixels, *, st: Static):
    o, d, _ = _samples(cam, seed, pass0, pixels, st)
    rows = triangle_rows(arrays.vertices, arrays.faces, st.triangles)
    inf = jnp.full(o.x.shape, jnp.inf, o.x.dtype)
    t, prim = closest_hits(rows, arrays.centers, arrays.radii, [(o, d, inf, None)])[0]
    return prim, t


@functools.partial(jax.jit, static_argnames="st")
def _shade(arrays: SceneArrays, cam, seed, pass0, pixels, prim, t, *, st: Static):
    o, d, u = _samples(cam, seed, pass0, pixels, st)
    return shade(arrays, st.techniques, o, d, prim, u,
                 _sample_pixels(pixels, st.devices, st.npasses), t, st.split_materials,
                 st.densities)


def _technique_geometry(arrays: SceneArrays, rows: Rows | None, st: Static):
    """Triangle rows (None: Embree's) and sphere radii that technique rays intersect: all, or
    without `st.visibility` the emitters' only (zero edges fail the determinant test, a NaN
    radius has no root; the triangles of a row are both emitters or neither)."""
    if st.visibility:
        return rows, arrays.radii
    emits = arrays.prim_light >= 0
    num_tri = arrays.faces.shape[0]
    if rows is not None:
        rows = rows._replace(
            quads=jnp.where(emits[rows.quad_ids[:, 0], None], rows.quads, 0.0),
            singles=jnp.where(emits[rows.single_ids, None], rows.singles, 0.0))
    return rows, jnp.where(emits[num_tri:], arrays.radii, jnp.nan)


@functools.partial(jax.jit, static_argnames="st")
def _technique_hits(arrays: SceneArrays, sh, *, st: Static):
    """In-kernel hits of the technique rays: `(hit_prim, visible, t)`, `[S, K]` each."""
    rays = rays_of(sh, st.techniques, st.eps, st.densities)
    rows, radii = _technique_geometry(
        arrays, triangle_rows(arrays.vertices, arrays.faces, st.triangles), st)
    hits = closest_hits(rows, arrays.centers, radii, [(o, d, tmax, None) for o, d, tmax in rays])
    return tuple(jnp.stack(a) for a in ([p for _, p in hits], [p < 0 for _, p in hits],
                                         [t for t, _ in hits]))


@functools.partial(jax.jit, static_argnames="st")
def _evaluate(arrays: SceneArrays, sh, hit_prim, visible, hit_t, *, st: Static):
    return evaluate(arrays, st.techniques, sh, hit_prim, visible, st.eps, hit_t, st.densities)


def _in_kernel_pass(arrays: SceneArrays, cam, seed, pass0, pixels, st: Static, *, seen=None,
                    timing=None):
    """`(parts, sh, prim, hit_prim, visible)` of one item, all on the device. `seen` as in
    `_trace_embree` (the check of the other pixels' camera hits waits for them)."""
    prim, t = _camera_hits(arrays, cam, seed, pass0, pixels, st=st)
    if seen is not None:
        prefix = _seen_split(prim, t, npasses=st.npasses, n=seen.shape[0])
        if bool(prefix[2]):
            timing["whole"] = timing.get("whole", 0) + 1
        else:
            (prim, t, _), pixels = prefix, seen
    sh = _shade(arrays, cam, seed, pass0, pixels, prim, t, st=st)
    hit_prim, visible, hit_t = _technique_hits(arrays, sh, st=st)
    return _evaluate(arrays, sh, hit_prim, visible, hit_t, st=st), sh, prim, hit_prim, visible


@functools.partial(jax.jit, static_argnames=("npasses", "n"))
def _seen_split(prim, t, *, npasses: int, n: int):
    """Camera hits `(prim, t)` of each pass's first `n` pixels, and whether another hits."""
    prim, t = (a.reshape(npasses, -1) for a in (prim, t))
    return prim[:, :n].reshape(-1), t[:, :n].reshape(-1), jnp.any(prim[:, n:] >= 0)


@functools.partial(jax.jit, static_argnames="st")
def _camera_rays(cam, seed, pass0, pixels, *, st: Static):
    o, d, _ = _samples(cam, seed, pass0, pixels, st)
    return tuple(jnp.stack(v, -1).astype(jnp.float32) for v in (o, d))


@functools.partial(jax.jit, static_argnames="st")
def _shade_rays(arrays: SceneArrays, cam, seed, pass0, pixels, tri_prim, *, st: Static):
    """Shading from Embree's camera triangle hits plus in-kernel sphere hits; the technique
    rays stacked `[S, K, 3]` float32 for Embree."""
    o, d, u = _samples(cam, seed, pass0, pixels, st)
    [(t, prim)] = closest_hits(None, arrays.centers, arrays.radii,
                               [(o, d, triangle_t(arrays, tri_prim, o, d), tri_prim)],
                               num_triangles=arrays.faces.shape[0])
    sh = shade(arrays, st.techniques, o, d, prim, u,
               _sample_pixels(pixels, st.devices, st.npasses), t, st.split_materials,
               st.densities)
    rays, first = _emitters_first(arrays, jax.lax.optimization_barrier(
        rays_of(sh, st.techniques, st.eps, st.densities)), st)
    ro, rd, rt = (jnp.stack([jnp.stack(r[i], -1) if i < 2 else r[i] for r in rays])
                  .astype(jnp.float32) for i in range(3))
    return sh, prim, ro, rd, rt, first


def _emitters_first(arrays: SceneArrays, rays, st: Static):
    """`(rays, first)`. With `st.emitters_first`, `first[s]` is `(t, prim)`, the nearest
    emitting triangle or sphere of closest-hit slot `s`'s ray (BSDF slots, every slot with
    true densities: `closest_slots`; None for the other slots), and that
    slot's ray stops `2 eps` short of it where it is an emitter (Embree then only tests its
    occlusion), else at 0 (nothing to test). Without: the rays as given and None."""
    if st.emitters_first is None:
        return rays, None
    rows = triangle_rows(arrays.vertices, arrays.faces, st.emitters_first)
    slots = [s for s, closest in enumerate(closest_slots(st.techniques, st.densities))
             if closest]
    inf = jnp.full(rays[0][2].shape, jnp.inf, rays[0][2].dtype)
    hits = closest_hits(rows, arrays.centers, arrays.radii,
                        [(rays[s][0], rays[s][1], inf, None) for s in slots],
                        num_triangles=arrays.faces.shape[0])
    rays, first = list(rays), [None] * len(rays)
    for s, (t, prim) in zip(slots, hits):
        emitter = _prim_lookup(arrays.prim_light, prim) >= 0
        rays[s] = (*rays[s][:2], jnp.where(emitter, jnp.maximum(t - 2 * st.eps, 0.0), 0.0))
        first[s] = (t, prim)
    return tuple(rays), tuple(first)


@functools.partial(jax.jit, static_argnames=("st", "full"))
def _evaluate_embree(arrays: SceneArrays, sh, tri_prim, tri_t, tri_blocked, first=None,
                     crossed=None, *, st: Static, full=False):
    """Evaluation from Embree's technique-ray triangle hits (`[S, K]`) plus sphere hits;
    `first`: `_shade_rays`' emitter hits, whose occlusion `tri_blocked` then holds;
    `crossed` (`[S, K, M]`): the lights each ray crosses (`_enumerate_crossings`), or None."""
    rays = rays_of(sh, st.techniques, st.eps, st.densities)
    first = first or (None,) * len(rays)
    queries = [(o, d, tri_t[s].astype(o.x.dtype), tri_prim[s]) if closest
               else (o, d, tmax, jnp.where(tri_blocked[s], 0, -1))
               for s, ((o, d, tmax), closest) in enumerate(
                   zip(rays, closest_slots(st.techniques, st.densities)))
               if first[s] is None]
    found = iter(closest_hits(None, arrays.centers, _technique_geometry(arrays, None, st)[1],
                              queries, num_triangles=arrays.faces.shape[0]))
    # an occluded emitter hit is nothing (the occluder itself is not needed)
    hits = [next(found) if f is None else (jnp.where(tri_blocked[s], jnp.inf, f[0]),
                                           jnp.where(tri_blocked[s], -1, f[1]))
            for s, f in enumerate(first)]
    hit_prim = tuple(p for _, p in hits)
    visible = tuple(p < 0 for _, p in hits)
    parts = evaluate(arrays, st.techniques, sh, hit_prim, visible, st.eps,
                     tuple(t for t, _ in hits), st.densities, crossed)
    if full:
        return parts, jnp.stack(hit_prim), jnp.stack(visible)
    return parts


@functools.partial(jax.jit, static_argnames=("npasses", "devices", "num_materials",
                                             "num_lights", "pixels", "densities"))
def _finish(parts, sh, real, *, npasses: int, devices: int, num_materials: int,
            num_lights: int, pixels: int | None = None, densities: str = "split"):
    """Evaluations, emission and `NonFinite` counts, stacked by pass; the histograms count
    the tile's first `real` pixels (the others are padding). With `pixels`, the samples are
    of each pass's first pixels of a tile of that many: the others' camera rays escaped,
    and they get what `evaluate` gives such samples (no value, only their own technique's
    density)."""
    ev = stack_evaluation(parts, densities)
    emission = jnp.stack(sh.emission, -1)
    emission_ok = jnp.all(jnp.isfinite(emission), -1)
    emission = jnp.where(emission_ok[:, None], emission, 0.0)
    emission_bad = (~emission_ok).astype(jnp.int32)
    blame = jnp.stack(parts[2], -1)  # [K, S]
    by_light = (ev.bad & (blame >= 0)).astype(jnp.int32)
    by_material = jnp.sum(ev.bad & (blame < 0), -1, dtype=jnp.int32)

    def per_pass(a):  # (device, pass, pixel) -> pass, (device, pixel)
        a = a.reshape(devices, npasses, -1, *a.shape[1:]).swapaxes(0, 1)
        return a.reshape(npasses, -1, *a.shape[3:])

    def histograms(by_material, by_light, emission_bad):
        position = jnp.arange(emission_bad.shape[0] // npasses, dtype=jnp.int32)  # in the tile
        counted = _sample_pixels(position, devices, npasses) < real
        by_material, emission_bad = (jnp.where(counted, a, 0) for a in (by_material,
                                                                       emission_bad))
        by_light = jnp.where(counted[:, None], by_light, 0)
        rows = jnp.arange(npasses)[:, None]
        materials = jnp.zeros((npasses, num_materials), jnp.int32).at[
            rows, per_pass(sh.material)].add(per_pass(by_material))
        lights = jnp.zeros((npasses, num_lights), jnp.int32).at[
            rows[..., None], per_pass(jnp.maximum(blame, 0))].add(per_pass(by_light))
        return materials, lights.at[rows, per_pass(jnp.maximum(sh.emitter, 0))].add(
            per_pass(emission_bad))

    def none(*_):
        return (jnp.zeros((npasses, num_materials), jnp.int32),
                jnp.zeros((npasses, num_lights), jnp.int32))

    # the scatters cost as much as the rest of this kernel: only where something was dropped
    pixel_bad = jnp.sum(ev.bad, -1, dtype=jnp.int32) + emission_bad
    materials, lights = jax.lax.cond(jnp.any(pixel_bad > 0), histograms, none, by_material,
                                     by_light, emission_bad)
    def out(a, fill=0):  # per pass, padded to the tile with `fill` per sample
        a = per_pass(a)
        pad = (pixels or a.shape[1]) - a.shape[1]
        if pad == 0:
            return a
        fill = jnp.broadcast_to(jnp.asarray(fill, a.dtype), (npasses, pad, *a.shape[2:]))
        return jnp.concatenate([a, fill], 1)

    return (Evaluation(out(ev.f), out(ev.pdfs, jnp.eye(ev.pdfs.shape[-1])), out(ev.bad)),
            out(emission), NonFinite(out(pixel_bad), materials, lights))


def _static(p: PreparedScene, npasses: int, devices: int = 1) -> Static:
    return Static(p.techniques, p.tracer.epsilon, p.camera.width, p.camera.height, npasses,
                  devices, p.camera_jitter, p.visibility, p.triangles, p.emitters_first,
                  p.split_materials, p.densities)


def _put(like, a, slot_axis=False):
    """Host array `a` (`[K]`, or `[S, K]` with `slot_axis`) sharded along K like `like`."""
    sharding = like.sharding
    if isinstance(sharding, NamedSharding) and slot_axis:
        sharding = NamedSharding(sharding.mesh, PartitionSpec(None, *sharding.spec))
    return jax.device_put(a, sharding)


def _trace_embree(p: PreparedScene, arrays, cam, seed, pass0, pixels, st: Static, timing: dict,
                  *, seen=None, full=False):
    """One item through Embree: `(parts, sh, prim, tri results)`; `timing` gets the Embree
    time and the time waited on kernels. `seen`: the first `seen.shape[0]` of `pixels`
    (those that may see the scene), shaded alone where every other pixel's camera ray of
    the item escapes (`timing["whole"]` counts the items where one did not)."""
    tech, tracer = st.techniques, p.tracer
    t0 = time.perf_counter()
    o, d = (np.asarray(a) for a in _camera_rays(cam, seed, pass0, pixels, st=st))
    t1 = time.perf_counter()
    prim, _ = tracer.triangle_hits(o, d, with_t=False)  # the kernel finds t (cheaper)
    if seen is not None:
        prim, pixels = _seen_prefix(tracer, o, d, prim, pixels, seen, st.npasses, timing)
    t2 = time.perf_counter()
    sh, cam_prim, ro, rd, rt, first = _shade_rays(arrays, cam, seed, pass0, pixels,
                                                  _put(pixels, prim), st=st)
    ro, rd, rt = np.asarray(ro), np.asarray(rd), np.asarray(rt)
    t3 = time.perf_counter()
    hit_prim, hit_t, blocked = embree_technique_hits(p, tech.names, ro, rd, rt, first)
    crossed = (None if p.crossings is None else
               _put(pixels, _enumerate_crossings(p.crossings, ro, rd), slot_axis=True))
    t4 = time.perf_counter()
    timing["jax"] += (t1 - t0) + (t3 - t2)
    timing["embree"] += (t2 - t1) + (t4 - t3)
    hit_prim, hit_t, blocked = (_put(pixels, a, slot_axis=True)
                                for a in (hit_prim, hit_t, blocked))
    out = _evaluate_embree(arrays, sh, hit_prim, hit_t, blocked, first, crossed, st=st,
                           full=full)
    return out, sh, cam_prim


def _enumerate_crossings(crossings, ro, rd) -> np.ndarray:
    """`[S, K, M]`: the lights each technique ray (`ro`, `rd` `[S, K, 3]`) crosses, found by
    Embree (`PreparedScene.crossings`; true densities beyond the in-kernel sum's limit)."""
    ids, counts = zip(*(crossings.groups(o, d) for o, d in zip(ro, rd)))
    if max(int(c.max()) for c in counts) > crossings.max_hits:
        raise RuntimeError(
            f"densities 'true': a ray crosses more than {crossings.max_hits} lights "
            "(prepare.CROSSINGS_MAX_HITS, the lights enumerated per ray beyond "
            "integrator.TRUE_DENSITIES_MAX_LIGHTS lights); render with densities 'split'")
    return np.stack(ids)


def _seen_prefix(tracer, o, d, prim, pixels, seen, npasses: int, timing: dict):
    """`(prim, pixels)` of the seen prefix of each pass, or as given where a ray of the
    rest hits a triangle or a sphere."""
    k, n = pixels.shape[0], seen.shape[0]
    rest = np.s_[:, n:]
    escaped = not np.any(prim.reshape(npasses, k)[rest] >= 0)
    if escaped and tracer.num_spheres:
        # radii 0.1% larger: a graze counts as a hit (the kernel's arithmetic may differ)
        o, d = (a.reshape(npasses, k, 3)[rest].reshape(-1, 3) for a in (o, d))
        grown = Spheres(tracer.spheres.centers, tracer.spheres.radii * 1.001)
        escaped = not np.any(spheres_closest_hit(grown, o, d)[1] >= 0)
    if not escaped:
        timing["whole"] = timing.get("whole", 0) + 1
        return prim, pixels
    return np.ascontiguousarray(prim.reshape(npasses, k)[:, :n]).reshape(-1), seen


def embree_technique_hits(p: PreparedScene, names, ro, rd, rt, first,
                          call=lambda label, fn, *args: fn(*args)):
    """Embree on the technique rays of `_shade_rays` (host arrays `[S, K, ...]`):
    `(hit_prim, hit_t, blocked)`, `[S, K]` each. Closest-hit slots (`closest_slots`: BSDF
    slots, every slot with true densities) get closest hits, or with `first` the occlusion
    of the rays that reach an emitter; the other light slots their occlusion.
    `call(label, fn, *args)` makes each Embree call ("Embree BSDF rays", "Embree shadow
    rays"): the benchmark times them."""
    rays_tracer, ids = p.emitter_tracer or (p.tracer, None)  # technique rays' triangles
    k = ro.shape[1]
    hit_prim = np.full((len(names), k), -1, np.int32)
    hit_t = np.full((len(names), k), np.inf, np.float32)
    blocked = np.zeros((len(names), k), bool)
    closest = (name == BSDF or p.densities == "true" for name in names)
    for s, (name, closest) in enumerate(zip(names, closest)):
        label = "Embree BSDF rays" if name == BSDF else "Embree light rays"
        if closest and first is not None:  # only the rays that reach an emitter matter
            reach = rt[s] > 0
            if np.count_nonzero(reach) > reach.size // 2:  # (light slots): all, no gather
                blocked[s] = call(label, rays_tracer.triangles_occluded, ro[s], rd[s],
                                  rt[s]) & reach
            else:
                reach = np.flatnonzero(reach)
                blocked[s, reach] = call(label, rays_tracer.triangles_occluded,
                                         ro[s, reach], rd[s, reach], rt[s, reach])
        elif closest:
            hp, hit_t[s] = call(label, rays_tracer.triangle_hits, ro[s], rd[s])
            hit_prim[s] = hp if ids is None else np.where(hp >= 0, ids[np.maximum(hp, 0)], -1)
        else:
            blocked[s] = call("Embree shadow rays", rays_tracer.triangles_occluded, ro[s],
                              rd[s], rt[s])
    return hit_prim, hit_t, blocked


class Pipeline:
    """Passes over a prepared scene, tile by tile, several work items in flight.

    - `seed`: the render's seed; `tile_pixels`: samples per kernel call (a film smaller than
      that takes several passes per call).
    - `total_passes`: the passes `run` will be asked for, if known: calls then take equal
      numbers of passes (one compiled shape).
    - `sync`: block after every stage, so that `timing` attributes time to stages (slower).
    - `devices`: CPU devices to split the samples over.
    - `in_flight`: work items in flight at once (default: `IN_FLIGHT` of the path).
    """

    def __init__(self, prepared: PreparedScene, seed: int, tile_pixels: int, *,
                 total_passes: int | None = None, in_flight: int | None = None, sync=False,
                 devices: int = 1, arrays: SceneArrays | None = None):
        self.p, self.arrays = prepared, arrays if arrays is not None else prepared.arrays
        cam = prepared.camera
        self.num_pixels = cam.num_pixels
        cpus = jax.devices("cpu")
        n_dev = max(1, min(devices, len(cpus),
                           -(-self.num_pixels // MIN_DEVICE_PIXELS)))
        self.tile = -(-min(tile_pixels, self.num_pixels) // n_dev) * n_dev
        self.n_tiles = -(-self.num_pixels // self.tile)
        batch = max(1, min(tile_pixels // self.tile, MAX_PASSES_PER_CALL))
        if total_passes is not None:
            batch = -(-total_passes // -(-total_passes // batch))
        self.passes_per_call = batch
        self.st = _static(prepared, batch, n_dev)
        mesh = Mesh(np.array(cpus[:n_dev]), ("k",))
        replicated = NamedSharding(mesh, PartitionSpec())
        split = NamedSharding(mesh, PartitionSpec("k"))
        self._split, self._replicated = split, replicated
        self.arrays, self.seed, self.cam = jax.device_put(
            (self.arrays, np.asarray(seed_word(seed)),
             cam.kernel_params(self.arrays.radii.dtype)), replicated)
        # the pixels in tile order (tile t: order[t * tile:], the last repeated as padding),
        # each tile's seen prefix (None: shade it whole), on the device
        self.order, self.rows, prefixes = self._tiling(
            seen_pixels(prepared.tracer, cam) if n_dev == 1 else None)
        self.pixels = [jax.device_put(r, split) for r in self.rows]
        self.seen = [None if n is None else jax.device_put(r[:n], split)
                     for r, n in zip(self.rows, prefixes)]
        self.shaded_share = sum(n or self.tile for n in prefixes) / (self.n_tiles * self.tile)
        waits = not prepared.in_kernel or any(a is not None for a in self.seen)
        if in_flight is None:
            in_flight = IN_FLIGHT[("kernel_seen" if waits else "kernel") if prepared.in_kernel
                                  else "embree"]
        self.sync, self.in_flight = sync, max(1, in_flight)
        self.timing = {"embree": 0.0, "jax": 0.0}
        self.whole_items = 0  # items with a seen prefix that ran whole (see `_trace_embree`)
        self._pool = (ThreadPoolExecutor(self.in_flight)
                      if waits and self.in_flight > 1 and not sync else None)

    def _tiling(self, seen):
        """`(order, rows, prefixes)`: the pixels ordered seen ones first (`seen`, `[H * W]`
        bool, or None), each tile's pixels, and the number of its first pixels that holds
        its seen ones, rounded up to a step of 1/SEEN_STEPS of the tile (None where that is
        more than SEEN_MAX_SHARE of it; the order stays the image's where all are None)."""
        def rows_of(order):
            last = self.num_pixels - 1
            return [order[np.minimum(np.arange(t * self.tile, (t + 1) * self.tile), last)]
                    for t in range(self.n_tiles)]

        image_order = np.arange(self.num_pixels, dtype=np.int32)
        if seen is None or seen.all():  # (all seen: the last tile's padding would be too)
            return image_order, rows_of(image_order), [None] * self.n_tiles
        step = -(-self.tile // SEEN_STEPS)
        prefixes = []
        for t in range(self.n_tiles):
            n = int(np.clip(seen.sum() - t * self.tile, 1, self.tile))
            n = min(-(-n // step) * step, self.tile)
            prefixes.append(n if n <= SEEN_MAX_SHARE * self.tile else None)
        if all(n is None for n in prefixes):
            return image_order, rows_of(image_order), prefixes
        order = np.argsort(~seen, kind="stable").astype(np.int32)
        return order, rows_of(order), prefixes

    def place(self, tree):
        """Put per-pixel arrays (leading axis: the tile's pixels) where the tile's samples
        are, everything else replicated: strategy states then keep one sharding."""
        return jax.tree.map(lambda a: jax.device_put(a, self._split if a.ndim and a.shape[0]
                                                     == self.tile else self._replicated), tree)

    def _item(self, tile: int, pass0: int):
        """Dispatch one work item; returns what `_collect` resolves."""
        args = (self.cam, self.seed, np.int32(pass0), self.pixels[tile])  # host scalar
        seen = self.seen[tile]
        if self.p.in_kernel and seen is None:  # dispatched ahead, nothing to wait for
            start = time.perf_counter()
            parts, sh, *_ = _in_kernel_pass(self.arrays, *args, self.st)
            out = self._finish(parts, sh, tile)
            if self.sync:
                jax.block_until_ready(out)
            return out, {"jax": time.perf_counter() - start}

        def work():
            timing = {"embree": 0.0, "jax": 0.0}
            start = time.perf_counter()
            if self.p.in_kernel:
                parts, sh, *_ = _in_kernel_pass(self.arrays, *args, self.st, seen=seen,
                                                timing=timing)
            else:
                parts, sh, _ = _trace_embree(self.p, self.arrays, *args, self.st, timing,
                                             seen=seen)
                start = time.perf_counter()
            out = self._finish(parts, sh, tile)
            jax.block_until_ready(out)
            timing["jax"] += time.perf_counter() - start
            return out, timing

        return self._pool.submit(work) if self._pool else work()

    def _finish(self, parts, sh, tile: int):
        a = self.arrays
        real = np.int32(min(self.tile, self.num_pixels - tile * self.tile))
        return _finish(parts, sh, real, npasses=self.st.npasses, devices=self.st.devices,
                       num_materials=a.materials.kind.shape[0], num_lights=a.lights.kind.shape[0],
                       pixels=self.tile, densities=self.st.densities)

    def _collect(self, handle):
        out, timing = handle.result() if isinstance(handle, Future) else handle
        self.whole_items += timing.pop("whole", 0)
        for k, v in timing.items():
            self.timing[k] += v
        return out

    def warm_up(self) -> ItemResult:
        """Compile by running discarded items (a pass index no render uses), one per shape of
        the tiles' kernels; returns tile 0's."""
        pass0 = 2**31 - 1 - self.st.npasses
        first_of_shape = {}
        for t, a in enumerate(self.seen):
            first_of_shape.setdefault(None if a is None else a.shape[0], t)
        outs = {t: jax.block_until_ready(self._collect(self._item(t, pass0)))
                for t in sorted(first_of_shape.values())}
        return ItemResult(0, pass0, self.st.npasses, *outs[0])

    def run(self, first_pass: int, count: int):
        """`ItemResult`s of passes `first_pass .. first_pass + count - 1` for every tile, in
        pass order per tile."""
        n = self.st.npasses
        items = ((t, p0) for p0 in range(first_pass, first_pass + count, n)
                 for t in range(self.n_tiles))
        pending = collections.deque()
        for item in items:
            pending.append((item, self._item(*item)))
            if len(pending) > self.in_flight:
                yield self._result(*pending.popleft(), first_pass + count)
        while pending:
            yield self._result(*pending.popleft(), first_pass + count)

    def _result(self, item, handle, end: int) -> ItemResult:
        tile, pass0 = item
        start = time.perf_counter()
        out = jax.block_until_ready(self._collect(handle))  # bounds the queue
        self.timing["jax"] += time.perf_counter() - start
        return ItemResult(tile, pass0, min(self.st.npasses, end - pass0), *out)


def trace_pass(p: PreparedScene, arrays: SceneArrays, pixels, seed: int, pass_index: int,
               timing: dict):
    """One pass over the pixels `pixels`: (Shading, Evaluation, (prim, hit_prim, visible)).

    `arrays` may differ from `p.arrays` in value (not structure): the tracing uses `p`'s
    geometry (Embree) or `arrays`' (in-kernel), the kernels `arrays`.
    """
    st = _static(p, 1)._replace(emitters_first=None)  # hit_prim: the closest hits
    cam = p.camera.kernel_params(arrays.radii.dtype)
    args = (cam, jnp.asarray(seed_word(seed)), jnp.int32(pass_index),
            jnp.asarray(pixels, jnp.int32))
    timing.setdefault("embree", 0.0)
    timing.setdefault("jax", 0.0)
    start = time.perf_counter()
    if p.in_kernel:
        parts, sh, prim, hit_prim, visible = _in_kernel_pass(arrays, *args, st)
    else:
        (parts, hit_prim, visible), sh, prim = _trace_embree(p, arrays, *args, st, timing,
                                                              full=True)
    ev = jax.jit(stack_evaluation, static_argnums=1)(parts, p.densities)
    jax.block_until_ready(ev)
    timing["jax"] += time.perf_counter() - start
    return sh, ev, tuple(np.asarray(a) for a in (prim, hit_prim, visible))


def pass_samples(p: PreparedScene, arrays: SceneArrays, pixels, seed: int, pass_index: int):
    """Camera rays `(o, d)` (`Vec3`) and the slot random numbers of one pass over `pixels`,
    as the pipeline computes them (differentiable code may rebuild a pass from these)."""
    cam = p.camera.kernel_params(arrays.radii.dtype)
    return _samples(cam, jnp.asarray(seed_word(seed)), jnp.int32(pass_index),
                    jnp.asarray(pixels, jnp.int32), _static(p, 1))

r"""Path tracing with MIS at every vertex: a wavefront loop over the direct-light kernels.

A path starts at the camera ray of a pass (the same camera sample and depth-0 technique
samples as `direct`) and, at every vertex $x_v$ ($v = 0$ the camera hit), draws one sample of
each technique (`integrator.shade`: BSDF, light techniques), combines them with the render's
strategy, and continues along a BSDF sample: a fresh one (`continuation` 'fresh') or the
BSDF technique's own ('bsdf': one BSDF sample and one ray less per bounce). The image is

$$L = L_e(x_0) + \sum_{v \ge 0} \tau_v \int L_e(y(\omega))\, f_r(x_v, \omega)\,|\cos\theta|\,
d\omega, \qquad \tau_{v+1} = \tau_v \frac{f_r |\cos\theta|}{p_{\mathrm{bsdf}}} \frac{1}{q_v},$$

emission being counted only at the camera hit and by the technique samples (a continuation
ray that reaches an emitter adds nothing: that light is the previous vertex's integral). The
samples of depth $v$ are those of `direct` with the integrand multiplied by the throughput
$\tau_v$, and one strategy state per depth takes them (`DEPTH_STATES`; the optimal
strategies then solve one system $\hat A[\text{pixel}, v]$, $\hat b$ RGB per pixel and
depth). Techniques' densities are the densities given the vertex; they are normalized at
every vertex, so $\sum_i n_i A_{ik} = 1$ holds per depth as for `direct`, and a terminated
path's samples are failed samples (only their own density, `f = 0`), like a camera ray
that misses the scene.

Why this is unbiased. Given the path prefix up to $x_v$ (drawn by the camera and BSDF
sampling), the depth-$v$ estimate of every strategy is the `direct` estimate of the integral
at $x_v$ times $\tau_v$ (a constant given the prefix); for a heuristic or any fixed α its
conditional expectation is that integral times $\tau_v$, and the expectation over prefixes
is the depth's share of the image. `optimal` and `optimal-indep` solve α from the
depth's own samples (Â and b̂ from the same passes, or from alternate ones: both divide by
a noisy Â) and carry the O(1/N) bias they have for `direct` (consistent);
`optimal-progressive` and `optimal-trained` weigh each pass with an α solved from earlier
passes only, unbiased as there.

The continuation does not change that, for any strategy. With either, the vertex $x_{v+1}$
is drawn from $x_v$ by BSDF sampling and its technique samples are fresh given it, so the
samples of one depth (over all passes) have the same joint distribution with 'fresh' and
'bsdf'. Every depth's estimate, α included, is a function of that depth's samples alone (its
own state), so its expectation is the same with both: unbiased for heuristics, fixed α,
progressive and trained, the same O(1/N) bias for `optimal` and `optimal-indep`. What
'bsdf' changes is the correlation *between* depths (depth $v$'s BSDF sample is the direction
to $x_{v+1}$), hence the image's variance, not any depth's mean: the closed-form furnace
and Mitsuba's `path` agree with both (`experiments/path_continuation.py`). An α solved from
several depths' samples together would see that correlation; none is. Russian roulette as
Mitsuba 3's `path`: after the
continuation of vertex $v$, when $v + 1 \ge$ `rr_depth`, the path goes on with probability
$q = \min(\max_c \tau_c, 0.95)$ and $\tau$ is divided by $q$.

`max_depth` has Mitsuba's meaning: the longest path in segments, camera segment included
(1: emitters seen directly; 2: direct illumination, the same image as `direct`; -1: no limit,
paths end by Russian roulette). Vertices past `DEPTH_STATES` use the balance heuristic,
accumulated into one image (`tail` in the sidecar). Each bounce traces every ray once: the
technique rays and the continuation ray of every sample in one intersection call (in the
kernel for small scenes, else Embree plus in-kernel spheres). A tile's loop stops when all
its paths have ended, and once at most a quarter of them go on, the live paths are gathered
into a smaller batch (a power of two, at least `COMPACT_MIN`; their samples are scattered
back by slot), so that a long tail of few paths (Russian roulette past `rr_depth`) costs
what those paths cost: the same random numbers per sample, the same image.

A trained light selection is `direct`'s (`selection.train_selection`, at the primary
vertex, from the same seed); every vertex of a pixel's paths selects with that pixel's pmf
(the samples carry their pixel through compaction): a valid technique at every depth where
the pmf is positive or has a uniform or power partner, though trained for vertex 0 only.
"""

from __future__ import annotations

import dataclasses
import functools
import numbers
import os
import time

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from .. import interrupt, io
from ..estimators import Balance, Heuristic, Strategy
from ..geometry.inkernel import closest_hits, triangle_rows
from ..solve import SolveStatus
from . import bsdf as B
from . import rng
from . import vec as V
from .checkpoint import Layout, checkpoint_key, read_checkpoint, write_checkpoint
from .frame import frame_from_normal, to_local, to_world
from .integrator import (
    BSDF,
    RANDOMS_PER_SLOT,
    _bsdf,
    evaluate,
    ray_origin,
    rays_of,
    shade,
    stack_evaluation,
)
from .passes import MAX_PASSES_PER_CALL, Static, _sample_passes, _sample_pixels, _samples
from .prepare import PreparedScene, prepare, too_many_lights_for_true
from .vec import Vec3

INTEGRATORS = ("direct", "path")
#: how a path goes on from a vertex: a fresh BSDF sample, or the BSDF technique's sample
CONTINUATIONS = ("fresh", "bsdf")
#: the BSDF technique's sample: the same means and, measured, the same variance as 'fresh'
#: (docs/path.md), with one BSDF sample and one ray less per bounce
DEFAULT_CONTINUATION = "bsdf"
DEFAULT_RR_DEPTH = 5  # Mitsuba 3's
#: Depths with a strategy state of their own (one per-pixel system each for the optimal
#: strategies); deeper vertices are combined by the balance heuristic into one image.
DEPTH_STATES = 8
#: A path longer than this (`max_depth` -1, Russian roulette) fails the render: throughputs
#: that do not decay (albedo 1) would never end.
MAX_BOUNCES = 1024
RR_MAX = 0.95  # Mitsuba's cap on the survival probability
#: the smallest batch the live paths are gathered into (fewer: the batch's fixed cost)
COMPACT_MIN = 1024
#: random dimensions per vertex past the technique slots: the continuation (3) and the
#: Russian roulette (1)
EXTRA_DIMS = RANDOMS_PER_SLOT + 1


@dataclasses.dataclass(frozen=True)
class MaxDepth:
    """`RenderConfig.max_depth`'s check: -1 (no limit) or a depth in [1, MAX_BOUNCES]."""

    expected = f"-1 (no limit) or an integer in [1, {MAX_BOUNCES}]"

    def check(self, value) -> int:
        if (isinstance(value, bool) or not isinstance(value, numbers.Integral)
                or not (value == -1 or 1 <= value <= MAX_BOUNCES)):
            raise ValueError(f"expected {self.expected}, got {value!r}")
        return int(value)

    def parse(self, text: str) -> int:
        try:
            return self.check(int(text))
        except ValueError:
            raise ValueError(f"expected {self.expected}, got {text!r}") from None


def resolve_integrator(scene, config) -> tuple[str, int | None, int | None]:
    """`(integrator, max_depth, rr_depth)` of a render: the config's, else the scene file's
    `<integrator type="path">` (`Scene.integrator`), else 'direct'; raises where max_depth
    or rr_depth is given for 'direct'."""
    spec = getattr(scene, "integrator", None)
    integrator = config.integrator or ("path" if spec is not None else "direct")
    if integrator == "direct":
        for name in ("max_depth", "rr_depth", "optimal_depth", "continuation"):
            if getattr(config, name) is not None:
                raise ValueError(f"{name}: applies to integrator 'path' only (this render is "
                                 "'direct')")
        return "direct", None, None
    max_depth = (config.max_depth if config.max_depth is not None
                 else spec.max_depth if spec is not None else -1)
    rr_depth = (config.rr_depth if config.rr_depth is not None
                else spec.rr_depth if spec is not None else DEFAULT_RR_DEPTH)
    return "path", max_depth, rr_depth


def depth_seed(seed: int, vertex: int) -> np.uint32:
    """The key of vertex `vertex`'s random numbers (vertex 0's technique samples take the
    pass's own, `passes._samples`, so that `max_depth` 2 renders `direct`'s image)."""
    return np.uint32(rng._mix_int((int(rng.seed_word(seed)) ^ (vertex + 1) * 0x9E3779B9)
                                  & 0xFFFFFFFF))


@functools.partial(jax.jit, static_argnames="st")
def _camera(cam, seed, pass0, pixels, *, st: Static):
    """Camera rays and vertex 0's technique random numbers."""
    return _samples(cam, seed, pass0, pixels, st)


@functools.partial(jax.jit, static_argnames=("st", "dtype"))
def _randoms(key, sample_pass, sample_pixel, *, st: Static, dtype):
    """Vertex random numbers keyed by `key` (`depth_seed`) of the samples of passes
    `sample_pass` and pixels `sample_pixel`: the technique slots', then `EXTRA_DIMS` more."""
    return rng.uniforms(key, sample_pass, sample_pixel,
                        RANDOMS_PER_SLOT * len(st.techniques) + EXTRA_DIMS, dtype)


@functools.partial(jax.jit, static_argnames=("st", "reuse"))
def _vertex(arrays, o, d, prim, t, u_slots, u_extra, pixel, *, st: Static,
            reuse: int | None):
    """Shading at the hits of rays `(o, d)`: `(sh, rays, weight, u_rr)`, the technique rays
    (`(origin, direction, tmax)` each) and, for a fresh continuation (`reuse` None), its ray
    last, the continuation's BSDF weight `f_r |cos| / p` (`RGB`, zero where it fails) and
    the roulette's number. `reuse`: the BSDF slot whose sample continues the path.
    `u_slots`: the technique samples' random numbers, `u_extra` the continuation's and the
    roulette's; `pixel`: each sample's pixel."""
    tech = st.techniques
    sh = shade(arrays, tech, o, d, prim, u_slots, pixel, t, st.split_materials, st.densities)
    rays = rays_of(sh, tech, st.eps, st.densities)
    frame = frame_from_normal(sh.n)
    if reuse is None:
        wo = _bsdf(arrays, sh.split, sh.material, B.sample_direction, sh.wi, *u_extra[:3])
        w = to_world(frame, wo)
    else:
        w = sh.directions[reuse]
        wo = to_local(frame, w)
    value, pdf = _bsdf(arrays, sh.split, sh.material, B.eval_pdf, sh.wi, wo)
    ok = sh.valid & (pdf > 0) & jnp.isfinite(pdf)
    ok = ok & jnp.all(jnp.stack([jnp.isfinite(c) for c in (*w, *value)]), 0)
    weight = V.RGB(*(jnp.where(ok, c / jnp.where(ok, pdf, 1.0), 0.0) for c in value))
    if reuse is not None:
        return sh, rays, weight, u_extra[3]
    one, zero = jnp.ones_like(pdf), jnp.zeros_like(pdf)
    w = V.select(ok, w, Vec3(zero, zero, one))
    cont = (ray_origin(sh.x, sh.n, w, st.eps), w, jnp.where(ok, jnp.inf, zero))
    return sh, rays + (cont,), weight, u_extra[3]


@functools.partial(jax.jit, static_argnames="st")
def _hits_in_kernel(arrays, rays, *, st: Static):
    """`(t, prim)` `[R, K]` of every ray (`prim` -1: nothing before its `tmax`)."""
    rows = triangle_rows(arrays.vertices, arrays.faces, st.triangles)
    hits = closest_hits(rows, arrays.centers, arrays.radii,
                        [(o, d, tmax, None) for o, d, tmax in rays])
    return jnp.stack([t for t, _ in hits]), jnp.stack([p for _, p in hits])


@jax.jit
def _stack_rays(rays):
    o = jnp.stack([jnp.stack(r[0], -1) for r in rays]).astype(jnp.float32)
    d = jnp.stack([jnp.stack(r[1], -1) for r in rays]).astype(jnp.float32)
    return o.reshape(-1, 3), d.reshape(-1, 3)


@jax.jit
def _add_spheres(arrays, rays, tri_prim, tri_t):
    """Embree's triangle hits `[R, K]` cut at each ray's `tmax`, plus the spheres."""
    queries = []
    for s, (o, d, tmax) in enumerate(rays):
        t = tri_t[s].astype(tmax.dtype)
        near = t < tmax
        queries.append((o, d, jnp.where(near, t, tmax), jnp.where(near, tri_prim[s], -1)))
    hits = closest_hits(None, arrays.centers, arrays.radii, queries,
                        num_triangles=arrays.faces.shape[0])
    return jnp.stack([t for t, _ in hits]), jnp.stack([p for _, p in hits])


def _hits(p: PreparedScene, arrays, rays, st: Static, timing: dict):
    """Every ray of a bounce in one intersection call: `(t, prim)`, `[R, K]`."""
    if p.in_kernel:
        return _hits_in_kernel(arrays, rays, st=st)
    o, d = (np.asarray(a) for a in _stack_rays(rays))
    start = time.perf_counter()
    prim, t = p.tracer.triangle_hits(o, d)
    timing["embree"] += time.perf_counter() - start
    shape = (len(rays), -1)
    return _add_spheres(arrays, rays, jnp.asarray(prim.reshape(shape)),
                        jnp.asarray(t.reshape(shape)))


@functools.partial(jax.jit, static_argnames="st")
def _evaluate_vertex(arrays, sh, t, prim, *, st: Static):
    slots = len(st.techniques)
    hit_prim = tuple(prim[s] for s in range(slots))
    return evaluate(arrays, st.techniques, sh, hit_prim, tuple(a < 0 for a in hit_prim),
                    st.eps, tuple(t[s] for s in range(slots)), st.densities)


@functools.partial(jax.jit, static_argnames=("st", "tail", "size"))
def _weigh(parts, throughput, slot, *, st: Static, tail: bool, size: int):
    """The vertex's samples with the throughput folded in: `(f, pdfs, bad)`, `f` and `pdfs`
    stacked by pass (`[T, P, S, ...]`), `bad` `[K, S]`; with `tail`, `f` is the
    balance-heuristic estimate `[K, 3]` and `pdfs` None. `slot` (None: the paths are the
    tile's `size` samples in order): each path's sample, where its values go (the rest 0)."""
    ev = stack_evaluation(parts, st.densities)
    f = ev.f * jnp.stack(throughput, -1)[:, None, :]
    pdfs, bad = ev.pdfs, ev.bad
    if tail:
        f, pdfs = jnp.sum(f / jnp.sum(pdfs, -1, keepdims=True), 1), None
    if slot is not None:
        f, pdfs, bad = (None if a is None else _scatter(a, slot, size=size)
                        for a in (f, pdfs, bad))
    if tail:
        return f, None, bad
    t = st.npasses
    return f.reshape(t, -1, *f.shape[1:]), pdfs.reshape(t, -1, *pdfs.shape[1:]), bad


def _scatter(a, slot, *, size: int):
    """`a`'s rows at rows `slot` of `size` zero rows (a slot out of range: dropped)."""
    return jnp.zeros((size,) + a.shape[1:], a.dtype).at[slot].set(a, mode="drop")


@functools.partial(jax.jit, static_argnames="size")
def _compact(alive, paths, *, size: int):
    """The live paths of `paths` (a pytree of `[K, ...]` arrays) gathered into `size`
    rows, live first, and which rows are live paths."""
    rows = jnp.nonzero(alive, size=size, fill_value=0)[0]
    return jax.tree.map(lambda a: a[rows], paths), jnp.arange(size) < jnp.sum(alive)


@functools.partial(jax.jit, static_argnames="roulette")
def _continue(throughput, alive, weight, u_rr, next_prim, *, roulette: bool):
    """The throughput after the continuation (zero for ended paths), Russian roulette
    (Mitsuba 3's rule) where `roulette`, and which paths go on."""
    tau = [a * w for a, w in zip(throughput, weight)]
    largest = functools.reduce(jnp.maximum, tau)
    alive = alive & (largest > 0) & (next_prim >= 0)
    if roulette:
        q = jnp.minimum(largest, RR_MAX)
        alive = alive & (u_rr < q)
        tau = [a / jnp.where(alive, q, 1.0) for a in tau]
    return V.RGB(*(jnp.where(alive, a, 0.0) for a in tau)), alive


@functools.partial(jax.jit, static_argnames="npasses")
def _sum_passes(a, count, *, npasses: int):
    """The sum over the first `count` passes of `a` `[T * P, ...]` (pass-major)."""
    a = a.reshape(npasses, -1, *a.shape[1:])
    keep = (jnp.arange(npasses) < count).reshape((-1,) + (1,) * (a.ndim - 1))
    return jnp.sum(jnp.where(keep, a, 0), 0, dtype=a.dtype)


def vertex_count(max_depth: int) -> int | None:
    """Vertices that gather direct light (None: until the paths end)."""
    return None if max_depth < 0 else max_depth - 1


def check_path_config(config, scene) -> None:
    """Raise on what integrator 'path' does not support yet, naming the option."""
    if config.optimal_depth is not None and isinstance(config.strategy, Heuristic):
        raise ValueError(f"optimal_depth: applies to the strategies that weigh by alpha (the "
                         f"optimal family, fan), not {config.strategy.name!r}")
    if config.continuation == "bsdf" and BSDF not in config.techniques:
        raise ValueError("continuation: 'bsdf' continues paths along the BSDF technique's "
                         "sample: give technique bsdf, or continuation 'fresh'")
    unsupported = {
        "devices": config.devices != 1,
        "visibility": not config.visibility,
    }
    what = {"devices": "devices > 1", "visibility": "--no-visibility"}
    for name, bad in unsupported.items():
        if bad:
            raise ValueError(f"{name}: {what[name]} not supported yet with integrator 'path' "
                             "(direct only)")


def depth_strategies(strategy: Strategy, states: int, optimal_depth: int | None):
    """The strategy of each depth state: `strategy` for the first `optimal_depth` (all
    where None), the balance heuristic past them."""
    optimal = states if optimal_depth is None else min(optimal_depth, states)
    return tuple(strategy if v < optimal else Balance() for v in range(states))


def path_state_bytes(num_pixels: int, strategies, counts, layers: bool, dtype) -> int:
    """Bytes of a path render's per-pixel buffers: every depth's strategy state (and, with
    `layers`, its finalized layers and per-depth image), the tail, emission and non-finite
    count accumulators, and the float64 images the film is assembled in."""
    from .render import state_bytes

    item = jnp.dtype(dtype).itemsize
    per_pixel = sum(state_bytes(s, counts, layers, dtype) + 8 * 3 for s in strategies)
    per_pixel += 3 * item * 2 + 4 + 8 * 3 * 2 + 4 * 3  # tail, emission, count; host images
    if layers:
        per_pixel += 4 * 3 * len(strategies)  # the float32 depth layers
    return num_pixels * per_pixel


def render_path(scene, config, *, progress: bool = True, max_depth: int, rr_depth: int,
                checkpoint=None, checkpoint_seconds: float = 60.0, resume=None):
    """Render `scene` with the path integrator (see the module's docstring); returns a
    `render.RenderResult`. Per depth the sidecar gives the depth's share of the image and,
    for strategies that solve systems, its solve status; with `layers`, every depth's
    strategy layers are prefixed `depth<v>.`. Time budgets, `checkpoint` and `resume` work
    as for `render.render`'s direct integrator (the checkpoint holds every depth's state)."""
    from .render import (
        TIMING_NOTE,
        RenderResult,
        _check_memory,
        _status_counts,
        _with_trained_selection,
        budget_spent,
    )
    from .selection import check_trainable

    check_path_config(config, scene)
    budget = config.time_budget
    spp = config.spp if config.spp is not None else scene.sensor.spp
    strategy: Strategy = config.strategy
    if budget is None:
        strategy.check(spp)
    prepared = prepare(scene, config)
    if prepared.crossings is not None:
        raise ValueError(too_many_lights_for_true(
            scene.name, len(prepared.techniques.light_kinds), "integrator 'path'"))
    tech = prepared.techniques
    counts = (1,) * len(tech)
    cam = prepared.camera
    dtype = prepared.arrays.radii.dtype
    vertices = vertex_count(max_depth)
    states = DEPTH_STATES if vertices is None else min(vertices, DEPTH_STATES)
    strategies = depth_strategies(strategy, states, config.optimal_depth)
    # the default continues along the BSDF technique's sample where there is one
    continuation = config.continuation or (DEFAULT_CONTINUATION if BSDF in tech.names
                                           else "fresh")
    reuse = tech.names.index(BSDF) if continuation == "bsdf" else None
    num_pixels = cam.num_pixels
    trained = "trained" in tech.pmfs
    if trained or config.light_selection == "trained":
        check_trainable(prepared)
    _check_memory(num_pixels, strategies[0] if strategies else strategy, counts,
                  config.layers, dtype, len(tech.light_kinds) if trained else 0,
                  extra_per_pixel=path_state_bytes(1, strategies[1:], counts, config.layers,
                                                   dtype))
    # as `direct`'s (the same pmf): every vertex takes its pixel's pmf
    arrays, training = _with_trained_selection(prepared, config, dtype)
    training_seconds = training.stats["seconds"] if trained else 0.0
    tile = min(config.tile_pixels, num_pixels)
    n_tiles = -(-num_pixels // tile)
    npasses = max(1, min(config.tile_pixels // tile, MAX_PASSES_PER_CALL,
                         spp if budget is None else MAX_PASSES_PER_CALL))
    if budget is None:
        npasses = -(-spp // -(-spp // npasses))  # equal calls
    st = Static(tech, prepared.tracer.epsilon, cam.width, cam.height, npasses, 1,
                prepared.camera_jitter, True, prepared.triangles, None,
                prepared.split_materials, prepared.densities)
    seed = jnp.asarray(rng.seed_word(config.seed))
    cam_params = cam.kernel_params(dtype)
    keys = {}

    def key(v):
        if v not in keys:
            keys[v] = jnp.asarray(depth_seed(config.seed, v))
        return keys[v]

    rows = [jnp.asarray(np.minimum(np.arange(t * tile, (t + 1) * tile), num_pixels - 1),
                        jnp.int32) for t in range(n_tiles)]
    timing = {"embree": 0.0, "jax": 0.0, "strategy": 0.0, "checkpoint": 0.0}
    deepest = [0]  # the most vertices any item's paths reached

    def item(pixels, pass0):
        """One tile's `npasses` passes: yields `(vertex, samples)` per vertex, then the
        emission `[T, P, 3]`; `samples` as `_weigh`'s."""
        o, d, u0 = _camera(cam_params, seed, pass0, pixels, st=st)
        t, prim = _hits(prepared, arrays, ((o, d, jnp.full(o.x.shape, jnp.inf, dtype)),),
                        st, timing)
        t, prim = t[0], prim[0]
        k = o.x.shape[0]
        throughput = V.RGB(*(jnp.ones(k, dtype),) * 3)
        alive = prim >= 0
        # each path's sample: its pass and pixel, and its slot once compacted
        sample_pass = _sample_passes(pass0, pixels, 1, st.npasses)
        sample_pixel = _sample_pixels(pixels, 1, st.npasses)
        slot = None
        v = 0
        emission = None
        while vertices is None or v < max(vertices, 1):
            u = _randoms(key(v), sample_pass, sample_pixel, st=st, dtype=np.dtype(dtype))
            slots = len(u) - EXTRA_DIMS
            sh, rays, weight, u_rr = _vertex(arrays, o, d, prim, t,
                                             u0 if v == 0 else u[:slots], u[slots:],
                                             sample_pixel, st=st, reuse=reuse)
            if v == 0:
                emission = jnp.stack(sh.emission, -1)
            if vertices == 0:  # max_depth 1: the emitters seen directly
                break
            hits_t, hits_prim = _hits(prepared, arrays, rays, st, timing)
            parts = _evaluate_vertex(arrays, sh, hits_t, hits_prim, st=st)
            yield v, _weigh(parts, throughput, slot, st=st, tail=v >= states, size=k)
            cont = len(rays) - 1 if reuse is None else reuse
            throughput, alive = _continue(throughput, alive, weight, u_rr, hits_prim[cont],
                                          roulette=v + 1 >= rr_depth)
            o, d = rays[cont][0], rays[cont][1]
            t, prim = hits_t[cont], jnp.where(alive, hits_prim[cont], -1)
            v += 1
            deepest[0] = max(deepest[0], v)
            live = int(jnp.sum(alive))
            if live == 0:  # the later vertices would add exact zeros
                break
            batch = alive.shape[0]
            if 4 * live <= batch and batch > COMPACT_MIN:
                paths = (o, d, t, prim, throughput, sample_pass, sample_pixel,
                         jnp.arange(k, dtype=jnp.int32) if slot is None else slot)
                paths, alive = _compact(alive, paths,
                                        size=max(COMPACT_MIN, 1 << (live - 1).bit_length()))
                o, d, t, prim, throughput, sample_pass, sample_pixel, slot = paths
                prim = jnp.where(alive, prim, -1)
                throughput = V.RGB(*(jnp.where(alive, c, 0.0) for c in throughput))
                slot = jnp.where(alive, slot, k)  # the padding's samples are dropped
            if v > MAX_BOUNCES:
                raise ValueError(f"max_depth: paths went on past {MAX_BOUNCES} bounces "
                                 "(throughput not decaying: albedo 1?); give a finite "
                                 "max_depth")
        yield None, emission

    def zero_tile(size=tile):
        return {"depth": [s.init(counts, (size,), 3, dtype) for s in strategies],
                "tail": jnp.zeros((size, 3), dtype), "emission": jnp.zeros((size, 3), dtype),
                "nonfinite": jnp.zeros(size, jnp.int32)}

    def add(acc, pixels, pass0, count):
        acc = acc | {"depth": list(acc["depth"])}  # a new tile state: snapshots keep theirs
        for v, out in item(pixels, pass0):
            s0 = time.perf_counter()
            if v is None:
                ok = jnp.all(jnp.isfinite(out), -1)
                acc["emission"] = acc["emission"] + _sum_passes(
                    jnp.where(ok[:, None], out, 0.0), count, npasses=npasses)
                acc["nonfinite"] = acc["nonfinite"] + _sum_passes(
                    (~ok).astype(jnp.int32), count, npasses=npasses)
            else:
                f, pdfs, bad = out
                if v < states:
                    acc["depth"][v] = strategies[v].add_passes(counts, acc["depth"][v], pdfs,
                                                               f, count)
                else:
                    acc["tail"] = acc["tail"] + _sum_passes(f, count, npasses=npasses)
                acc["nonfinite"] = acc["nonfinite"] + _sum_passes(
                    jnp.sum(bad, -1, dtype=jnp.int32), count, npasses=npasses)
            timing["strategy"] += time.perf_counter() - s0
        return acc

    def finalize(a):
        return [s.finalize(counts, state) for s, state in zip(strategies, a["depth"])]

    # the checkpoint's key: what a resumed render must share with this one
    key_stats = checkpoint_key(scene, config, prepared, arrays) | {
        "integrator": "path", "max_depth": max_depth, "rr_depth": rr_depth,
        "optimal_depth": config.optimal_depth, "continuation": continuation}
    layout = Layout.of_tiles(zero_tile, num_pixels)
    order = np.arange(num_pixels)
    start_passes = 0
    acc = [zero_tile() for _ in range(n_tiles)]
    if resume is not None:
        start_passes, (leaves, _) = read_checkpoint(resume, key_stats, layout, ())
        if budget is None and start_passes > spp:
            raise ValueError(f"resume: {resume} holds {start_passes} passes, more than spp "
                             f"= {spp}")
        acc = [layout.tile_of(leaves, np.asarray(r)) for r in rows]
    # compile on a discarded item (a pass index no render uses), and time a finalize of
    # every tile, which a time budget must leave room for
    compile_start = time.perf_counter()
    warm = add(zero_tile(), rows[0], jnp.int32(2**31 - 1 - npasses), npasses)
    jax.block_until_ready(finalize(warm))
    compile_seconds = time.perf_counter() - compile_start
    if trained:
        compile_seconds += training.stats["compile_seconds"]
    s0 = time.perf_counter()
    jax.block_until_ready(finalize(warm))
    finalize_seconds = (time.perf_counter() - s0) * n_tiles
    timing = {k: 0.0 for k in timing}
    deepest[0] = 0
    passes = start_passes
    start = last_write = time.perf_counter()

    def save(snapshot):
        s0 = time.perf_counter()
        write_checkpoint(checkpoint, key_stats, snapshot, layout, order)
        timing["checkpoint"] += time.perf_counter() - s0

    snapshot = (passes, list(acc), ())
    with tqdm(total=None if budget is not None else spp, initial=passes, unit="pass",
              disable=not progress, desc=f"{scene.name} path {strategy.name}") as bar:
        try:
            while True:
                if budget is None:
                    if passes >= spp:
                        break
                    count = min(npasses, spp - passes)
                elif budget_spent(strategy, passes, time.perf_counter() - start
                                  + training_seconds + finalize_seconds, budget):
                    break
                else:
                    count = npasses
                for t in range(n_tiles):
                    interrupt.check()  # SIGINT, SIGTERM: stop between kernel calls
                    acc[t] = add(acc[t], rows[t], jnp.int32(passes), jnp.int32(count))
                jax.block_until_ready(acc)
                passes += count
                snapshot = (passes, list(acc), ())
                rate = (passes - start_passes) * num_pixels / (time.perf_counter() - start)
                with io.signals_deferred():
                    bar.update(count)
                    bar.set_postfix(Msamples_s=f"{rate / 1e6:.2f}")
                if checkpoint is not None and (time.perf_counter() - last_write
                                               >= checkpoint_seconds):
                    save(snapshot)
                    last_write = time.perf_counter()
        except KeyboardInterrupt:
            if checkpoint is not None:
                save(snapshot)
            raise
    if checkpoint is not None:
        save(snapshot)
    spp = passes
    s0 = time.perf_counter()
    per_depth, layer_parts = [], []
    for a in acc:
        ests = finalize(a)
        per_depth.append([np.asarray(e.value, np.float64) for e in ests])
        layer_parts.append([{k: np.asarray(v) for k, v in e.layers.items()} for e in ests])
    timing["strategy"] += time.perf_counter() - s0
    wall = time.perf_counter() - start
    timing["jax"] = wall - timing["embree"] - timing["strategy"] - timing["checkpoint"]
    wall += training_seconds  # as `direct`'s: the training passes are the render's time

    def whole(parts):  # tiles -> the film's pixels
        return np.concatenate(parts)[:num_pixels]

    shape = (cam.height, cam.width)
    depth_images = [whole([p[v] for p in per_depth]).reshape(*shape, 3) for v in range(states)]
    tail = whole([np.asarray(a["tail"], np.float64) for a in acc]).reshape(*shape, 3) / spp
    emission = whole([np.asarray(a["emission"], np.float64) for a in acc]).reshape(*shape, 3)
    emission /= spp
    nonfinite = whole([np.asarray(a["nonfinite"]) for a in acc])
    image = (emission + tail + sum(depth_images, np.zeros(shape + (3,)))).astype(np.float32)
    # every depth's contribution (`depth<v>`), the emission seen directly and the balance
    # tail past the depth states: the image is their sum
    layers = {"nonfinite": nonfinite.reshape(shape).astype(np.float32),
              "emission": emission.astype(np.float32), "tail": tail.astype(np.float32)}
    layers |= {f"depth{v}": a.astype(np.float32) for v, a in enumerate(depth_images)}
    depths = []
    mean = float(image.mean())
    for v in range(states):
        entry = {"depth": v, "share": float(depth_images[v].mean()) / mean if mean else 0.0}
        depth_layers = {k: whole([lp[v][k] for lp in layer_parts]) for k in layer_parts[0][v]}
        if "status" in depth_layers:
            entry["solve_status"] = _status_counts(depth_layers["status"])
        depths.append(entry)
        layers |= {f"depth{v}.{k}": a.reshape(shape + a.shape[1:]).astype(np.float32)
                   for k, a in depth_layers.items()}
    bad = int(nonfinite.sum())
    samples = spp * num_pixels * (len(tech) + 1) * max(1, states)
    if bad > config.max_nonfinite * samples:
        raise ValueError(f"{bad} samples were non-finite, more than max_nonfinite = "
                         f"{config.max_nonfinite:g} of the first {max(1, states)} depths' "
                         f"{samples}")
    stats = {
        "scene": scene.name, "source": scene.source, "strategy": strategy.name,
        "techniques": list(config.techniques), "technique_slots": list(tech.labels),
        "light_selection": config.light_selection, "spp": spp, "seed": config.seed,
        "resolution": [cam.width, cam.height], "integrator": "path",
        "max_depth": max_depth, "rr_depth": rr_depth, "depth_states": states,
        "optimal_depth": config.optimal_depth, "continuation": continuation,
        "depths": depths, "deepest_vertex": deepest[0],
        "emission_share": float(emission.mean()) / mean if mean else 0.0,
        "tail_share": float(tail.mean()) / mean if mean else 0.0,
        "wall_seconds": wall,
        "samples_per_second": (spp - start_passes) * num_pixels / wall,
        "phase_seconds": timing, "compile_seconds": compile_seconds,
        "timing_note": TIMING_NOTE,
        "intersection": "kernel" if prepared.in_kernel else "embree",
        "densities": prepared.densities, "passes_per_call": npasses,
        "nonfinite_samples": bad, "scene_digest": key_stats["scene_digest"],
        "scene_file_sha256": (io.file_sha256(scene.source)
                              if scene.source and os.path.isfile(scene.source) else None),
        "code": io.code_version(),
        "config": dataclasses.asdict(config) | {"strategy": {
            "name": strategy.name, **dataclasses.asdict(strategy)}},
    }
    status = [d["solve_status"] for d in depths if "solve_status" in d]
    if status:
        stats["solve_status"] = {s.name: sum(c[s.name] for c in status) for s in SolveStatus}
    if trained:
        stats["selection_training"] = training.stats
    if resume is not None:
        stats["resumed_from_spp"] = start_passes
    if bad:
        stats["warning"] = f"{bad} samples had non-finite values and were dropped"
    return RenderResult(image, layers if config.layers else {}, stats)

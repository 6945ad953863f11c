r"""Direct illumination: the jitted kernels between the Embree passes.

One *pass* draws, for every pixel, one camera sample and one sample of each technique. Embree
(numpy) finds which primitive each ray hits; the kernels here recompute every hit from the
primitive's parameters in JAX, so a pass is differentiable with respect to the scene arrays
(materials, lights, vertices) for fixed intersections (the render passes take the hit points
from the tracer's `t` instead, which is cheaper):

1. `shade`: camera hit, its material and directly visible emission; one direction per
   technique slot (BSDF sampling, or a light selected and sampled by a light technique).
2. Embree: closest hits of the BSDF rays, occlusion of the light samples.
3. `evaluate`: the integrand $f = L_e\,f_r\,|\cos\theta|\,V$ of every sample and the density
   of *every* technique at it (what MIS needs), `pdfs[k, s, i]`, `f[k, s, c]`.

Two density modes (`DENSITIES`). `split`: technique densities follow the first-hit
convention of pbrt and Mitsuba: a light technique's density at a direction is that of the
light the direction reaches (for light samples: the sampled light; for BSDF samples: the
emitter the ray hits), times its probability under the technique's own light selection
(scene-wide, or the sample's pixel's under a trained selection), whichever technique drew
the sample, and where f = 0 only the drawing technique keeps its density
(`stack_evaluation`). `true`: every technique's density over the sphere of directions, a
light technique's the sum over every light its ray crosses (`light_crossings`) times its
selection probabilities, and a light sample's integrand is the radiance of the first hit
along its direction (see `stack_evaluation` for why both are unbiased). Shading uses the
geometric normal (flat shading).
"""

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array, lax

from .._fusion import materialize
from ..geometry import surface_hit
from . import bsdf as B
from . import lights as L
from . import vec as V
from .frame import frame_from_normal, to_local, to_world
from .vec import RGB, Vec3

BSDF = "bsdf"
TECHNIQUES = (BSDF,) + L.TECHNIQUES
LIGHT_SELECTIONS = ("uniform", "power", "all", "trained")
RANDOMS_PER_SLOT = 3
DENSITIES = ("split", "true")
#: `RenderConfig.densities` also takes 'auto': 'true' where the scene has at most
#: `TRUE_DENSITIES_MAX_LIGHTS` lights, else 'split' (see docs/densities.md)
DENSITY_OPTIONS = ("auto",) + DENSITIES
#: densities 'true' sums every light's crossings at every sample up to this many lights
#: (one per rectangle, triangle of a mesh emitter or sphere), where that costs at most ~1.25x
#: split's time per pass (`benchmarks/bench_true_lights.py`: 0.99-1.25x at 20 lights,
#: 1.01-1.43x at 32, 1.54-2.02x at 64, both paths, shared machine); beyond, Embree
#: enumerates the lights each ray crosses (`prepare.CROSSINGS_MAX_HITS`; `auto` takes split
#: there). Not tied to `prepare.EMITTERS_FIRST_MAX_ROWS` (the Embree path's BSDF-ray emitter
#: test, its own cost)
TRUE_DENSITIES_MAX_LIGHTS = 20
#: light selection 'all' refuses to make more technique slots than this (the per-pixel
#: systems of the optimal strategies grow with the square of the slots, their solves cubed)
MAX_ALL_SLOTS = 16


#: the light selections a light technique can carry as a suffix (`area@trained`)
SELECTION_SUFFIXES = ("uniform", "power", "trained")
#: selections under which a light technique samples every light that can contribute (a
#: light of zero power emits nothing), so that a trained pmf may give lights probability 0
COVERING_SELECTIONS = ("uniform", "power")


def parse_technique(text: str) -> tuple[str, str | None]:
    """`'area@trained'` -> `('area', 'trained')`, `'bsdf'` -> `('bsdf', None)`: a sampling
    method and the light selection it carries (None: the render's `light_selection`)."""
    method, at, suffix = str(text).strip().partition("@")
    if method not in TECHNIQUES:
        raise ValueError(f"techniques: unknown technique {text!r}; expected one of "
                         f"{', '.join(TECHNIQUES)}")
    if not at:
        return method, None
    if method == BSDF:
        raise ValueError(f"techniques: {text!r}: bsdf selects no light, so it takes no "
                         "@selection suffix")
    if suffix not in SELECTION_SUFFIXES:
        raise ValueError(f"techniques: {text!r}: unknown light selection @{suffix}; expected "
                         f"{', '.join('@' + s for s in SELECTION_SUFFIXES)}")
    return method, suffix


def technique_pairs(names, light_selection: str) -> tuple[tuple[str, str | None], ...]:
    """Each technique as `(method, selection)` (selection None for bsdf), unsuffixed light
    techniques taking `light_selection`; raises on unknown names, repeated pairs and a
    suffix mixed with light selection 'all'."""
    if isinstance(names, str):
        raise ValueError(f"techniques: expected a sequence of technique names, got the string "
                         f"{names!r}")
    names = tuple(names)
    if not names:
        raise ValueError(f"techniques: none given; expected some of {', '.join(TECHNIQUES)}")
    if light_selection not in LIGHT_SELECTIONS:
        raise ValueError(f"light selection {light_selection!r}: expected one of "
                         f"{', '.join(LIGHT_SELECTIONS)}")
    unknown = [t for t in names if str(t).strip().partition("@")[0] not in TECHNIQUES]
    if unknown:
        raise ValueError(f"techniques: unknown {unknown}; expected some of "
                         f"{', '.join(TECHNIQUES)}, a light technique optionally with "
                         f"{', '.join('@' + s for s in SELECTION_SUFFIXES)}")
    parsed = [parse_technique(t) for t in names]
    suffixed = [t for t, (_, sel) in zip(names, parsed) if sel is not None]
    if light_selection == "all" and suffixed:
        raise ValueError(f"techniques: {', '.join(suffixed)}: a per-technique light selection "
                         "cannot be mixed with light selection 'all' (one technique slot per "
                         "light); use 'uniform', 'power' or 'trained' for the unsuffixed "
                         "techniques")
    pairs = tuple((m, None if m == BSDF else sel or light_selection) for m, sel in parsed)
    seen = {}
    for text, pair in zip(names, pairs):
        if pair in seen:
            raise ValueError(f"techniques: each technique at most once, got {seen[pair]!r} and "
                             f"{text!r} (both {pair[0]}"
                             + (f" with {pair[1]} selection)" if pair[1] else ")"))
        seen[pair] = text
    return pairs


def covering_technique(names, light_selection: str) -> str | None:
    """The first technique of `names` that samples every light with a density > 0 wherever
    the light can contribute (a light technique with uniform or power selection), or None.
    A trained selection may give lights probability 0 (floor 0) only next to one: elsewhere
    no technique would sample those lights and the estimate would miss their light. (BSDF
    sampling does not count: a glossy lobe, or a light behind the shading point's other
    techniques' reach, can leave parts of a light at density 0.)"""
    for text, (method, sel) in zip(names, technique_pairs(names, light_selection)):
        if method != BSDF and sel in COVERING_SELECTIONS:
            return str(text).strip()
    return None


def zero_floor_problem(names, light_selection: str) -> str | None:
    """Why a trained selection of floor 0 is not allowed with these techniques, or None
    where it is (a trained technique next to a `covering_technique`)."""
    if all(sel != "trained" for _, sel in technique_pairs(names, light_selection)):
        return ("a floor of 0 applies only to a trained selection (a technique @trained or "
                "light selection 'trained') next to a light technique of uniform or power "
                "selection")
    if covering_technique(names, light_selection) is None:
        return ("0 only next to a light technique of uniform or power selection, which samples "
                "every light (e.g. techniques area@trained,area@uniform); else lights of trained "
                "probability 0 would be sampled by no technique and the estimate biased")
    return None


@dataclasses.dataclass(frozen=True)
class TechniqueSet:
    """The sampling techniques of one render, one sample of each per pass.

    `names[i]` is slot `i`'s sampling method, 'bsdf' or a light technique; `lights[i]` is
    the light group (emitting shape) a technique is bound to under light selection 'all' (one
    technique per group), else None. A light slot that is not bound picks its light by the
    selection pmf `SceneArrays.selection[selections[i]]`; `pmfs[g]` names the selection of
    pmf `g` ('uniform', 'power' or 'trained'), one per selection the set uses. `groups[g]`
    is the range `(start, stop)` of the lights of group `g` (a mesh emitter is one light per
    triangle; a bound slot picks one of its group's lights by `SceneArrays.group_pmf`).
    `spelled[i]`: the technique as given (`area@trained`), for labels.
    """

    names: tuple[str, ...]
    lights: tuple[int | None, ...]
    light_kinds: tuple[int, ...]  # kind code of every light of the scene
    groups: tuple[tuple[int, int], ...]
    selections: tuple[int | None, ...]  # per slot: its pmf in `pmfs` (None: bsdf or bound)
    pmfs: tuple[str, ...]
    spelled: tuple[str, ...]

    @staticmethod
    def build(names, light_selection: str, light_kinds, groups=None) -> "TechniqueSet":
        """`names`: techniques, a light technique optionally with its light selection
        (`area@trained`; see `technique_pairs`); `groups`: light index ranges `(start,
        stop)` covering the lights in order (default: one group per light)."""
        pairs = technique_pairs(names, light_selection)
        spelled = tuple(str(t).strip() for t in names)
        num_lights = len(light_kinds)
        groups = (tuple((i, i + 1) for i in range(num_lights)) if groups is None
                  else tuple((int(a), int(b)) for a, b in groups))
        if light_selection == "all":
            light_techniques = sum(m != BSDF for m, _ in pairs)
            total = len(pairs) + light_techniques * (len(groups) - 1)
            if total > MAX_ALL_SLOTS:
                raise ValueError(
                    f"light selection 'all' would make {total} technique slots "
                    f"({light_techniques} light technique(s) x {len(groups)} lights"
                    f"{' + bsdf' if (BSDF, None) in pairs else ''}; at most {MAX_ALL_SLOTS}); "
                    "use 'uniform' or 'power'")
        pmfs = tuple(dict.fromkeys(sel for m, sel in pairs if m != BSDF and sel != "all"))
        slots, bound, selections, labels = [], [], [], []
        for (method, sel), text in zip(pairs, spelled):
            if sel == "all":
                slots += [method] * len(groups)
                bound += list(range(len(groups)))
                selections += [None] * len(groups)
                labels += [text] * len(groups)
            else:
                slots.append(method)
                bound.append(None)
                selections.append(None if sel is None else pmfs.index(sel))
                labels.append(text)
        return TechniqueSet(tuple(slots), tuple(bound), tuple(int(k) for k in light_kinds),
                            groups, tuple(selections), pmfs, tuple(labels))

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(t if b is None else f"{t}[{b}]" for t, b in zip(self.spelled, self.lights))

    def __len__(self) -> int:
        return len(self.names)


class SceneArrays(NamedTuple):
    """Everything the kernels read about the scene (a pytree; floats are differentiable)."""

    vertices: Array  # [V, 3]
    faces: Array  # [F, 3] int
    centers: Array  # [S, 3]
    radii: Array  # [S]
    prim_material: Array  # [F + S] int
    prim_light: Array  # [F + S] int, -1 for non-emitters
    materials: B.MaterialParams  # [M]
    lights: L.LightParams  # [L]
    # one light-selection pmf per `TechniqueSet.pmfs`: `[L]`, or `[P, L]` one per pixel
    # (trained selection)
    selection: tuple[Array, ...]
    group_pmf: Array  # [L] pmf of each light within its group (`TechniqueSet.groups`), by area


class Shading(NamedTuple):
    """Output of `shade` for K pixels and S technique slots."""

    valid: Array  # [K] camera ray hit a surface
    x: Vec3  # shading point
    n: Vec3  # geometric normal
    wi: Vec3  # toward the camera, local frame
    material: Array  # [K] material id at the camera hit
    emitter: Array  # [K] light at the camera hit (-1: none)
    emission: RGB  # directly visible emission
    directions: tuple[Vec3, ...]  # [S] sampled directions (world)
    light: tuple[Array, ...]  # [S] sampled light per light slot (-1 for BSDF slots)
    light_point: tuple[Vec3, ...]  # [S] sampled light points
    light_dist: tuple[Array, ...]  # [S]
    ok: tuple[Array, ...]  # [S] the sample exists (light slots: pdf > 0; BSDF slots: a
    # finite direction, whose density `evaluate` checks)
    pixel: Array | None  # [K] the samples' pixels (for a per-pixel selection pmf)
    split: "MaterialSplit | None"  # the samples on microfacet materials (`material_split`)


def _v3(a) -> Vec3:
    return Vec3(a[:, 0], a[:, 1], a[:, 2])


def _stack(v: Vec3) -> Array:
    return jnp.stack(v, axis=-1)


def _gather_lights(scene: SceneArrays, idx) -> L.LightParams:
    return L.LightTable(scene.lights).gather(idx)


# Up to this many lights, light densities and emission run once per light with that light's
# parameters as scalars (and only its kind's code) and are selected per sample: faster than
# gathering per-sample parameters, which makes those cheap kernels memory-bound. (Sampling,
# which is costlier per light, gathers.)
PER_LIGHT_MAX = 8


def _for_light(scene: SceneArrays, techniques: "TechniqueSet", idx, fn):
    """`fn(light_params)` for the light `idx[k]` of each sample (`idx < 0`: any light; the
    caller masks those samples)."""
    kinds = techniques.light_kinds
    if len(kinds) > PER_LIGHT_MAX:
        return fn(_gather_lights(scene, jnp.maximum(idx, 0)))
    out = None
    for light, kind in enumerate(kinds):
        result = fn(dataclasses.replace(_gather_lights(scene, light), kinds=(kind,)))
        out = result if out is None else jax.tree.map(
            lambda a, b, light=light: jnp.where(idx == light, a, b), result, out)
    return out


#: Kernel calls of at least this many samples split them by material (`MaterialSplit`) when
#: asked to: a 32x24 film's 64 passes per call (49,152 samples) and up. Smaller calls gain
#: less than the split costs to compile (about 3 s per kernel).
SPLIT_MIN_SAMPLES = 1 << 15
#: `MaterialSplit` chunks: `_bsdf` runs the microfacet code on up to this many chunks of
#: `1 / MICROFACET_CHUNKS` of a call's samples, as many as the microfacet samples fill.
MICROFACET_CHUNKS = 8
_SCAN_ROW = 256  # `_running_count`'s row length


class MaterialSplit(NamedTuple):
    """Which of a call's K samples are on microfacet materials, and where they go."""

    micro: Array  # [K] bool
    at: Array  # [N, C] their sample indices in order, chunks of C (0 past `count`)
    slot: Array  # [K] each microfacet sample's index into `at` flattened
    count: Array  # () how many there are


def _running_count(mask):
    """Inclusive running count of `mask` `[K]` (int32): lax.scan over rows of `_SCAN_ROW`
    (XLA's CPU cumsum of 65,536 elements costs 3x as much)."""
    k = mask.shape[0]
    rows = -(-k // _SCAN_ROW)
    m = jnp.pad(mask.astype(jnp.int32), (0, rows * _SCAN_ROW - k)).reshape(rows, _SCAN_ROW)
    within = lax.scan(lambda c, col: (c + col, c + col), jnp.zeros(rows, jnp.int32), m.T)[1].T
    before = lax.scan(lambda c, total: (c + total, c), jnp.int32(0), within[:, -1])[1]
    return (within + before[:, None]).reshape(-1)[:k]


def material_split(scene: SceneArrays, material_id) -> MaterialSplit:
    """The `MaterialSplit` of samples on materials `material_id` `[K]`."""
    k = material_id.shape[0]
    size = -(-k // MICROFACET_CHUNKS)
    micro = V.take(scene.materials.kind, material_id) != B.LAMBERTIAN
    count = _running_count(micro)
    at = jnp.zeros(MICROFACET_CHUNKS * size, jnp.int32).at[
        jnp.where(micro, count - 1, MICROFACET_CHUNKS * size)].set(
        jnp.arange(k, dtype=jnp.int32), mode="drop")
    return MaterialSplit(micro, at.reshape(MICROFACET_CHUNKS, size), jnp.maximum(count - 1, 0),
                         count[-1])


def _bsdf(scene: SceneArrays, split: MaterialSplit | None, material_id, fn, *args):
    """`fn(params, *args)`, `params` the materials `material_id` `[K]` and `args` pytrees of
    `[K]` arrays; the results are buffers (as with `materialize`). With a `split`, the
    diffuse lobe runs on all samples and the microfacet kinds on the chunks of `split.at`
    that hold samples (XLA's CPU gathers do not vectorize: this pays where few samples are
    on microfacet materials, see `PreparedScene.split_materials`)."""
    table = scene.materials

    def with_kinds(kinds, ids, *args):
        return fn(B.MaterialTable(dataclasses.replace(table, kinds=kinds)).gather(ids), *args)

    if split is None:
        return materialize(lambda *a: with_kinds(table.kinds, *a), material_id, *args)

    def microfacet(ids, at, *args):
        return with_kinds(tuple(k for k in table.kinds if k != B.LAMBERTIAN), ids[at],
                          *jax.tree.map(lambda a: a[at], args))

    def nothing(*a):
        return jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(microfacet, *a))

    def with_microfacet(diffuse, ids, *args):
        def chunk(_, xs):
            first, at = xs
            return None, lax.cond(first < split.count, microfacet, nothing, ids, at, *args)

        size = split.at.shape[1]
        starts = jnp.arange(MICROFACET_CHUNKS, dtype=jnp.int32) * size
        gathered = lax.scan(chunk, None, (starts, split.at))[1]
        return jax.tree.map(lambda d, m: jnp.where(split.micro, V.take(m.reshape(-1), split.slot),
                                                   d), diffuse, gathered)

    diffuse = materialize(lambda *a: with_kinds((B.LAMBERTIAN,), *a), material_id, *args)
    return lax.cond(split.count > 0, with_microfacet, lambda d, *_: d, diffuse, material_id,
                    *args)


def _offset(x: Vec3, n: Vec3, w: Vec3, eps) -> Vec3:
    side = jnp.where(V.dot(n, w) < 0, -eps, eps)
    return V.madd(x, n, side)


#: With true densities, closest-hit rays start on the line from the shading point itself,
#: `eps / max(|cos θ|, 1 / ALONG_RAY_MAX)` along it (at height `eps` off a flat surface,
#: at most `ALONG_RAY_MAX eps` from it): what they hit must be what the direction from the
#: shading point crosses, where its densities are evaluated. (Rays offset along the normal
#: see the lights from `eps` closer: a light in front of another one covers a share ~2 eps/h
#: more of it, measured as a +0.15% bias on the `stacked` test scene.)
ALONG_RAY_MAX = 16.0


def ray_origin(x: Vec3, n: Vec3, w: Vec3, eps, densities: str = "split") -> Vec3:
    """Where a technique ray along `w` from the shading point `x` starts: off the surface
    along the normal (`split`), or along the ray itself (`true`, see `ALONG_RAY_MAX`)."""
    if densities != "true":
        return _offset(x, n, w, eps)
    cos = jnp.abs(V.dot(n, w))
    return V.madd(x, w, eps / jnp.maximum(cos, 1.0 / ALONG_RAY_MAX))


def _surface(scene: SceneArrays, prim, origins: Vec3, dirs: Vec3, t=None):
    """`(valid, x, n)` of the hits on `prim`: recomputed from the geometry (differentiable),
    or, given the tracer's `t`, the point `o + t d` with the primitive's normal (cheaper)."""
    if t is None:
        hit = surface_hit(scene.vertices, scene.faces, scene.centers, scene.radii, prim,
                          _stack(origins), _stack(dirs))
        return hit.valid & (prim >= 0), _v3(hit.p), _v3(hit.n)
    valid = prim >= 0
    x = V.madd(origins, dirs, jnp.where(valid, t, 0.0))
    num_faces, num_spheres = scene.faces.shape[0], scene.radii.shape[0]
    at = jnp.maximum(prim, 0)
    if num_faces <= FACE_TABLE_MAX:
        normal, center, inv_radius = _normal_table(scene)
        n = Vec3(*(V.take(nt, at) + (xi - V.take(ct, at)) * V.take(inv_radius, at)
                   for nt, xi, ct in zip(normal, x, center)))
    else:
        n, _ = V.safe_normalize(_face_cross(scene, jnp.minimum(at, num_faces - 1))[0])
        if num_spheres:
            s = jnp.clip(at - num_faces, 0, num_spheres - 1)
            inv_radius = V.take(1.0 / lax.stop_gradient(scene.radii), s)
            center = lax.stop_gradient(scene.centers).T
            n = V.select(at < num_faces, n, Vec3(*((xi - V.take(c, s)) * inv_radius
                                                   for xi, c in zip(x, center))))
    return valid, x, Vec3(*(jnp.where(valid, c, 0.0) for c in n))


#: Up to this many triangles, per-face normals and planes are computed for every face and
#: read per ray; beyond, from each ray's hit triangle: a per-face table costs O(faces) per
#: kernel call (1M faces: 36 ms, against 7 ms from 65,536 rays' own vertices).
FACE_TABLE_MAX = 1 << 16


def _face_cross(scene: SceneArrays, face):
    """Per ray, of triangle `face` (in range): the edges' cross product and the first
    vertex, both `Vec3`, from its own vertices."""
    v = lax.stop_gradient(scene.vertices)
    p0, p1, p2 = (Vec3(*v[scene.faces[face, i]].T) for i in range(3))
    return V.cross(V.sub(p1, p0), V.sub(p2, p0)), p0


def _face_table(scene: SceneArrays):
    """Per triangle: the edges' cross product and the first vertex, `[F, 3]` each."""
    v = lax.stop_gradient(scene.vertices)[scene.faces]
    return jnp.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), v[:, 0]


def _normal_table(scene: SceneArrays):
    """Per primitive (triangles, then spheres): a triangle's unit normal, or a sphere's
    center and inverse radius, so that the normal at a point `x` on it is
    `normal + (x - center) inv_radius` (per component)."""
    n, _ = _face_table(scene)
    n = n / jnp.linalg.norm(n, axis=-1, keepdims=True)
    nf, ns = scene.faces.shape[0], scene.radii.shape[0]
    normal = jnp.concatenate([n, jnp.zeros((ns, 3), n.dtype)])
    center = jnp.concatenate([jnp.zeros((nf, 3), n.dtype), lax.stop_gradient(scene.centers)])
    inv_radius = jnp.concatenate([jnp.zeros(nf, n.dtype), 1.0 / lax.stop_gradient(scene.radii)])
    return normal.T, center.T, inv_radius


def triangle_t(scene: SceneArrays, prim, origins: Vec3, dirs: Vec3):
    """The ray parameter at which each ray meets the plane of its hit triangle `prim` (`inf`
    where `prim < 0`): what a tracer returns besides the primitive, recomputed in the kernel
    (an Embree query without `t` is cheaper)."""
    hit = prim >= 0
    at = jnp.maximum(prim, 0)
    if scene.faces.shape[0] <= FACE_TABLE_MAX:
        n, p0 = _face_table(scene)
        offset = V.take(jnp.sum(n * p0, -1), at)
        n = Vec3(*(V.take(c, at) for c in n.T))
    else:
        n, p0 = _face_cross(scene, at)
        offset = V.dot(n, p0)
    t = (offset - V.dot(n, origins)) / jnp.where(hit, V.dot(n, dirs), 1.0)
    return jnp.where(hit, t, jnp.inf)


def _prim_lookup(table, prim):
    return jnp.where(prim >= 0, V.take(table, jnp.maximum(prim, 0)), -1)


def _emission(scene: SceneArrays, techniques, light, w: Vec3, y: Vec3, valid) -> RGB:
    le = _for_light(scene, techniques, light, lambda params: L.emitted(params, w, y))
    return V.select(valid & (light >= 0), le, RGB(*(jnp.zeros_like(c) for c in le)))


def shade(scene: SceneArrays, techniques: TechniqueSet, origins: Vec3, dirs: Vec3,
          prim, u, pixel=None, hit_t=None, split_materials=False,
          densities: str = "split") -> Shading:
    """Camera hits and one sampled direction per technique slot; `u` holds `3 S` arrays `[K]`
    (`u[3 s + i]`: slot `s`'s `i`-th random number); `pixel` `[K]`: each sample's pixel
    (needed when `scene.selection` is per pixel). `hit_t`: the tracer's ray parameter of the
    camera hits, if known (as in `evaluate`: cheaper, not differentiable in the geometry).
    `split_materials`: run the microfacet BSDF code on the samples on microfacet materials
    only (`MaterialSplit`, from `SPLIT_MIN_SAMPLES` samples on), here and in `evaluate`.
    `densities='true'`: an area sample on a sphere's far side is a sample (of the direction
    through both sides; first-hit densities give it pdf 0)."""
    if any(pmf.ndim == 2 for pmf in scene.selection) and pixel is None:
        raise ValueError("shade: a per-pixel selection pmf needs the samples' pixels")
    valid, x, n = materialize(_surface, scene, prim, origins, dirs, hit_t)
    w_cam = V.neg(dirs)
    emitter = jnp.where(valid, _prim_lookup(scene.prim_light, prim), -1)
    emission = _emission(scene, techniques, emitter, dirs, x, valid)
    material_id = _prim_lookup(scene.prim_material, prim).clip(0)

    def local(n):  # the frame and the camera direction in it
        frame = frame_from_normal(n)
        return frame, to_local(frame, w_cam)

    frame, wi = materialize(local, n)
    split = (material_split(scene, material_id)
             if split_materials and prim.shape[0] >= SPLIT_MIN_SAMPLES else None)
    zero = jnp.zeros_like(x.x)
    directions, light, points, dists, oks = [], [], [], [], []
    for s, (name, bound) in enumerate(zip(techniques.names, techniques.lights)):
        u0, u1, u2 = (u[RANDOMS_PER_SLOT * s + i] for i in range(RANDOMS_PER_SLOT))
        if name == BSDF:  # its density comes with `evaluate`'s (a zero one fails there)
            wo = to_world(frame, _bsdf(scene, split, material_id, B.sample_direction, wi,
                                       u0, u1, u2))
            directions.append(wo)
            light.append(jnp.full(prim.shape, -1, jnp.int32))
            points.append(Vec3(zero, zero, zero))
            dists.append(zero)
            oks.append(functools.reduce(jnp.logical_and, [valid, *map(jnp.isfinite, wo)]))
            continue
        if bound is None:
            pmf = scene.selection[techniques.selections[s]]
            idx = (L.select_light(pmf, u0)[0] if pmf.ndim == 1
                   else L.select_light_rows(pmf[pixel], u0))
            # gathered parameters: sampling every light and selecting costs more here
            ls = L.sample(name, _gather_lights(scene, idx), x, n, u1, u2)
        else:
            start, stop = techniques.groups[bound]
            if stop - start == 1:
                idx = jnp.full(prim.shape, start, jnp.int32)
                ls = L.sample(name, _gather_lights(scene, start), x, n, u1, u2)
            else:  # a light of the group by area, then a point on it
                idx = start + L.select_light(scene.group_pmf[start:stop], u0)[0]
                ls = L.sample(name, _gather_lights(scene, idx), x, n, u1, u2)
        directions.append(ls.w)
        light.append(idx)
        points.append(ls.y)
        dists.append(ls.dist)
        far_side_counts = densities == "true" and name == "area"
        oks.append(valid & ((ls.dist > 0) if far_side_counts else (ls.pdf > 0)))
    return Shading(valid, x, n, wi, material_id, emitter, emission, tuple(directions),
                   tuple(light), tuple(points), tuple(dists), tuple(oks), pixel, split)


def closest_slots(techniques: TechniqueSet, densities: str) -> tuple[bool, ...]:
    """Per slot, whether its ray needs the closest hit: BSDF slots, and with true densities
    every slot (a light sample's integrand is the radiance of the first hit along it);
    otherwise (a light sample, split densities) its occlusion."""
    return tuple(name == BSDF or densities == "true" for name in techniques.names)


def rays_of(sh: Shading, techniques: TechniqueSet, eps: float, densities: str = "split"):
    """Each slot's ray for Embree: `(origin, direction, tmax)` per slot, origin and direction
    as `Vec3` of `[K]` arrays (stack them outside the kernel: see `Evaluation`).

    Rays start at the shading point offset off its surface. A shadow ray aims from there at
    the light point itself (not along the sample direction from the unshifted point, which
    can enter the light before its end) and stops `2 eps` short of it; a closest-hit ray
    (`closest_slots`) goes along the sample direction. Slots without a sample get a
    placeholder ray (unit direction, `tmax = 0`) whose result is ignored.
    """
    rays = []
    one, zero = jnp.ones_like(sh.x.x), jnp.zeros_like(sh.x.x)
    for s, closest in enumerate(closest_slots(techniques, densities)):
        ok = sh.ok[s]
        w = V.select(ok, sh.directions[s], Vec3(zero, zero, one))
        origin = ray_origin(sh.x, sh.n, w, eps, densities)
        if closest:
            far = jnp.full_like(zero, jnp.inf)
        else:
            to_light, dist = V.safe_normalize(V.sub(sh.light_point[s], origin))
            w = V.select(ok & (dist > 0), to_light, w)
            far = jnp.maximum(dist - 2 * eps, 0.0)
        rays.append((origin, w, jnp.where(ok, far, 0.0)))
    return tuple(rays)


class Evaluation(NamedTuple):
    """Samples of one pass: `f[k, s, c]`, `pdfs[k, s, i]` (technique `i`'s density at slot
    `s`'s sample; where `f = 0` only slot `s`'s own, see `weights.isolate_zero_samples`) and
    `bad[k, s]`, the samples with non-finite values (dropped: zero f, failed samples).

    `evaluate` returns the components as tuples of `[K]` arrays and `stack_evaluation`
    assembles the arrays. Keep them in separate jitted calls: stacking inside the kernel lets
    XLA's CPU fusion recompute the shared per-sample work once per stacked element (measured
    5-10x slower).
    """

    f: Array
    pdfs: Array
    bad: Array


def _selection_weight(scene: SceneArrays, techniques: TechniqueSet, sh: Shading, slot: int,
                      light):
    """The probability with which light slot `slot` picks light `light` (`[K]` indices, -1
    for none, or one static index): under its own selection pmf (scene-wide, or the
    sample's pixel's), or, bound to a group under 'all', the light's share of its group."""
    static = isinstance(light, int)
    at = light if static else jnp.maximum(light, 0)
    bound = techniques.lights[slot]
    if bound is None:
        pmf = scene.selection[techniques.selections[slot]]
        if pmf.ndim == 2:
            return pmf[sh.pixel, at]
        return pmf[at] if static else V.take(pmf, at)
    start, stop = techniques.groups[bound]
    if static:
        return scene.group_pmf[at] if start <= at < stop else 0.0
    return jnp.where((light >= start) & (light < stop), V.take(scene.group_pmf, at), 0.0)


def _slot_lights(techniques: TechniqueSet, slot: int) -> range:
    """The lights light slot `slot` can pick."""
    bound = techniques.lights[slot]
    return (range(len(techniques.light_kinds)) if bound is None
            else range(*techniques.groups[bound]))


def light_crossings(scene: SceneArrays, techniques: TechniqueSet, x: Vec3, n: Vec3,
                    w: Vec3) -> dict:
    """`{technique: (density of light 0, light 1, ...)}`, `[K]` each: for every light
    technique of the set and every light of the scene, the solid-angle density with which
    sampling that light produces the direction `w` from `x` (`lights.crossing_densities`:
    summed over the ray's crossings with the light, whatever is hit first; zero where the ray
    misses it). A slot's true density is these times its selection weights, summed."""
    names = tuple(dict.fromkeys(t for t in techniques.names if t != BSDF))
    per_light = [L.crossing_densities(names, dataclasses.replace(_gather_lights(scene, light),
                                                                 kinds=(kind,)), x, n, w)
                 for light, kind in enumerate(techniques.light_kinds)]
    return {name: tuple(d[name] for d in per_light) for name in names}


def gathered_light_crossings(scene: SceneArrays, techniques: TechniqueSet, x: Vec3, n: Vec3,
                             w: Vec3, lights) -> dict:
    """`light_crossings` for given lights only: `lights` a tuple of `[K]` light indices (-1
    none), e.g. the ones each ray crosses (`geometry.CrossingTracer`); returns `{technique:
    (density of lights[0], ...)}` (zero at -1), so that the cost grows with the crossings a
    ray may have, not with the scene's lights."""
    names = tuple(dict.fromkeys(t for t in techniques.names if t != BSDF))
    out = {name: [] for name in names}
    for idx in lights:
        d = L.crossing_densities(names, _gather_lights(scene, jnp.maximum(idx, 0)), x, n, w)
        for name in names:
            out[name].append(jnp.where(idx >= 0, d[name], 0.0))
    return {name: tuple(v) for name, v in out.items()}


def _crossed_lights(techniques: TechniqueSet, ids, own) -> tuple:
    """The lights whose crossings a ray's true densities sum (`[K]` each, -1 none): those
    Embree found it crossing (`ids` `[K, M]`), every sphere light (not in Embree's emitter
    scene), and `own`, the light its slot sampled, unless found (Embree's float32 traversal
    may lose a sampled point within rounding of the light's edge)."""
    found = [ids[:, m] for m in range(ids.shape[1])]
    spheres = [i for i, kind in enumerate(techniques.light_kinds) if kind == L.SPHERE]
    counted = functools.reduce(jnp.logical_or, [f == own for f in found] +
                               [own == i for i in spheres])
    return (*found, jnp.where(counted, -1, own), *(jnp.full_like(own, i) for i in spheres))


def true_light_densities(scene: SceneArrays, techniques: TechniqueSet, sh: Shading, w: Vec3,
                         lights=None) -> tuple:
    """`(totals, crossings)`: per slot, the true density of direction `w` for a light slot
    (`None` for BSDF slots), the sum over the lights it can pick of its probability of
    picking each times the light's crossing density, and the crossing densities summed.
    Over every light (`light_crossings`), or, given `lights` (a tuple of `[K]` indices, -1
    none, holding every light the ray crosses), over those only (`gathered_light_crossings`;
    the same totals)."""
    if lights is None:
        crossings = materialize(lambda w: light_crossings(scene, techniques, sh.x, sh.n, w), w)
        terms = lambda j, name: [(i, crossings[name][i])  # noqa: E731
                                 for i in _slot_lights(techniques, j)]
    else:
        crossings = materialize(lambda w: gathered_light_crossings(
            scene, techniques, sh.x, sh.n, w, lights), w)
        terms = lambda j, name: list(zip(lights, crossings[name]))  # noqa: E731
    return tuple(None if name == BSDF else
                 sum(_selection_weight(scene, techniques, sh, j, i) * d for i, d in terms(j, name))
                 for j, name in enumerate(techniques.names)), crossings


def evaluate(scene: SceneArrays, techniques: TechniqueSet, sh: Shading, hit_prim, visible,
             eps: float, hit_t=None, densities: str = "split", crossed=None):
    """Integrand and every technique's density at each slot's sample, as
    `(f, pdfs, blame)`: `f[s]` an `RGB`, `pdfs[s][i]` arrays `[K]`; `blame[s]` `[K]` names
    what a non-finite sample comes from: the light it reached where the light's radiance,
    densities or sampled direction are non-finite, else -1 (the camera hit's material).

    `hit_prim[s]` `[S, K]`: closest primitive of slot `s`'s ray (used for the slots of
    `closest_slots`); `visible[s]`: slot `s`'s light sample is unoccluded (used for the
    other light slots). `hit_t[s]`: the tracer's ray parameter of that hit, if known: the
    hit points are then `origin + t w` instead of a recomputed intersection (cheaper; not
    differentiable with respect to the geometry).

    `densities` (`DENSITIES`): 'split', first-hit densities (a light technique's density
    is that of the light the sample reached); 'true', every light technique's density of
    the direction over every light its ray crosses (`light_crossings`), and a light
    sample's integrand the radiance of the first hit along its direction (another light
    in front of the sampled one, a sphere's near side), zero behind an occluder.
    `crossed[s]` (true densities; `[K, M]`, -1 padded): the polygon lights that slot `s`'s ray
    crosses (`geometry.CrossingTracer`); the densities then sum over those, the sphere lights
    and the slot's own sampled light only (`gathered_light_crossings`), not every light.
    """
    frame = frame_from_normal(sh.n)
    fs, pdf_rows, blame = [], [], []
    closest = closest_slots(techniques, densities)
    for s, name in enumerate(techniques.names):
        w = sh.directions[s]
        if closest[s]:
            origin = ray_origin(sh.x, sh.n, w, eps, densities)
            hit, y, _ = _surface(scene, hit_prim[s], origin, w,
                                 None if hit_t is None else hit_t[s])
            light = jnp.where(hit & sh.ok[s], _prim_lookup(scene.prim_light, hit_prim[s]), -1)
            seen = light >= 0
        else:
            light, y = sh.light[s], sh.light_point[s]
            seen = sh.ok[s] & visible[s]
        radiance = _emission(scene, techniques, light, w, y, seen)
        value, p_bsdf = _bsdf(scene, sh.split, sh.material, B.eval_pdf, sh.wi,
                               to_local(frame, w))
        keep = sh.ok[s] & sh.valid & ((p_bsdf > 0) if name == BSDF else True)
        fs.append(RGB(*(jnp.where(keep, c, 0.0) for c in V.rgb_mul(radiance, value))))
        row = []
        if densities == "true":
            # every light each slot can pick, weighted by its probability of picking it
            totals, crossings = true_light_densities(
                scene, techniques, sh, w,
                None if crossed is None else _crossed_lights(techniques, crossed[s], sh.light[s]))
            row = [jnp.where(keep, p_bsdf if total is None else total, 0.0)
                   for total in totals]
            finite = [a for d in crossings.values() for a in d]
        else:
            # first hit: a light technique's density is that of the light `light` times its
            # probability under the slot's selection; the density is shared by the slots of
            # one technique (one per group under 'all')
            per_light = {}
            for j, name_j in enumerate(techniques.names):
                if name_j == BSDF:
                    row.append(jnp.where(keep, p_bsdf, 0.0))
                    continue
                if name_j not in per_light:
                    per_light[name_j] = materialize(
                        lambda light, w, y, name_j=name_j: _for_light(
                            scene, techniques, light,
                            lambda params: L.pdf(name_j, params, sh.x, sh.n, w, y)),
                        light, w, y)
                weight = _selection_weight(scene, techniques, sh, j, light)
                row.append(jnp.where(keep & (light >= 0), weight * per_light[name_j], 0.0))
            finite = list(per_light.values())
        pdf_rows.append(tuple(row))
        light_finite = functools.reduce(jnp.logical_and, [
            jnp.isfinite(a) for a in (*radiance, *w, *finite)])
        blame.append(jnp.where(light_finite, -1, light))
    return tuple(fs), tuple(pdf_rows), tuple(blame)


def stack_evaluation(parts, densities: str = "split") -> Evaluation:
    r"""The arrays of `evaluate`'s output, non-finite samples dropped and marked; with
    `densities='split'` occluded, failed and dropped samples keep only their own technique's
    density (see `weights.isolate_zero_samples`), with 'true' only failed samples (own
    density 0: no direction) and dropped ones. Written per component: stacked `[K, S, N]`
    arrays cost XLA's CPU fusion several times as much.

    Why true densities are unbiased. The domain is the sphere of directions $\Omega$ at the
    shading point plus, per technique $i$, a private point $z_i$ for its failed samples (of
    probability $P_i(z_i)$; only technique $i$ has density there, and $f = 0$). On $\Omega$,
    $f(\omega) = L(\text{first hit}) f_r |\cos|$ (zero behind an occluder and below the
    horizon) and every $p_i$ is the true density of its sampler, so $\int_\Omega p_i\,d\omega
    + P_i(z_i) = 1$. The exact system has $A_{ik} = \int_\Omega p_i p_k / \sum_j n_j p_j +
    \delta_{ik} P_i(z_i) / n_i$ and $b_i = \int_\Omega p_i f / \sum_j n_j p_j$, so $\sum_i n_i
    A_{ik} = 1$ and $\sum_i n_i b_i = F$: for its solution $\sum_k \alpha_k = \sum_i n_i
    (A\alpha)_i = \sum_i n_i b_i = F$. The control-variate estimator $\sum_k \alpha_k +
    \sum_i \frac{1}{n_i} \sum_{s} (f - \sum_k \alpha_k p_k) / \sum_j n_j p_j$ has, for *any*
    $\alpha$, the expectation $\sum_k \alpha_k + \int_\Omega (f - \sum_k \alpha_k p_k)
    - \sum_i \alpha_i P_i(z_i) = F$ (a failed sample contributes $-\alpha_i / n_i$), given
    the usual coverage (the mixture is positive wherever $f \ne 0$). Heuristic weights sum to
    one wherever the mixture is positive: unbiased too; they differ from the split's only
    where a ray crosses more than one light point (a light behind a light, a sphere's two
    sides). Unlike the split, no technique's density is discarded at blocked directions, so
    optimal MIS keeps its variance reduction there."""
    fs, pdf_rows, _ = parts
    f_cols, pdf_cols, good = [], [], []
    for s, (c, r) in enumerate(zip(fs, pdf_rows)):
        ok = functools.reduce(jnp.logical_and, [jnp.isfinite(a) for a in (*c, *r)])
        if densities == "true":  # a sample is failed where its own density is zero
            ok_own = ok & (r[s] > 0)
            c = [jnp.where(ok_own, a, 0.0) for a in c]
            alone = ~ok_own
        else:
            c = [jnp.where(ok, a, 0.0) for a in c]
            alone = functools.reduce(jnp.logical_and, [a == 0 for a in c])
        own = jnp.where(ok & (r[s] > 0), r[s], 1.0)
        r = [jnp.where(alone, own if i == s else 0.0, jnp.where(ok, a, 0.0))
             for i, a in enumerate(r)]
        f_cols.append(jnp.stack(c, -1))
        pdf_cols.append(jnp.stack(r, -1))
        good.append(ok)
    return Evaluation(jnp.stack(f_cols, 1), jnp.stack(pdf_cols, 1), ~jnp.stack(good, -1))

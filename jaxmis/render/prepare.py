"""A scene turned into what a render needs: the Embree tracer, kernel arrays, camera and
technique slots, and whether rays are intersected inside the kernels or by Embree."""

import dataclasses

import jax.numpy as jnp
import numpy as np

from ..geometry import CrossingTracer, PerspectiveCamera, RayTracer, Spheres, TriangleMesh, merge
from ..geometry.inkernel import TriangleLayout, pair_parallelograms
from . import bsdf as B
from . import lights as L
from .integrator import DENSITY_OPTIONS, TRUE_DENSITIES_MAX_LIGHTS, SceneArrays, TechniqueSet
from .scene import Scene

INTERSECT = ("auto", "kernel", "embree")
#: Up to this many rows (a triangle, or two forming a parallelogram), `intersect='auto'`
#: loops over the primitives inside the kernels (spheres always are); beyond, Embree is
#: faster (measured: benchmarks/bench_render.py).
IN_KERNEL_MAX_ROWS = 48
#: On the Embree path, when the emitting triangles make at most this many rows, BSDF rays
#: are first intersected with the emitters (and spheres) inside the kernel, and Embree only
#: tests the occlusion of those that reach an emitter: the others contribute nothing, and an
#: occlusion ray is cheaper than a closest hit (measured: benchmarks/bench_render.py).
EMITTERS_FIRST_MAX_ROWS = 16
#: In a scene that mixes diffuse and microfacet materials, where at most this share of the
#: camera rays (probed at `PROBE_SIDE`^2 film positions) hits a microfacet material, the
#: microfacet BSDF code runs on those samples only (`integrator.MaterialSplit`; results
#: unchanged). Gathering them costs more than it saves where they are many.
SPLIT_MAX_SHARE = 0.25
PROBE_SIDE = 64
#: Densities 'true' beyond `TRUE_DENSITIES_MAX_LIGHTS` lights: Embree enumerates the polygon
#: lights each technique ray crosses (`geometry.CrossingTracer`), at most this many per ray
#: (a render whose ray crosses more stops, naming it), and the kernel sums those only
CROSSINGS_MAX_HITS = 8


@dataclasses.dataclass(frozen=True)
class PreparedScene:
    """A scene turned into a tracer, kernel arrays and a camera."""

    tracer: RayTracer
    arrays: SceneArrays
    camera: PerspectiveCamera
    techniques: TechniqueSet
    in_kernel: bool  # intersect inside the kernels (small scenes) rather than with Embree
    material_names: tuple[str, ...]  # per material id: the shapes that use it
    light_names: tuple[str, ...]  # per light group (`techniques.groups`): its shape's name
    camera_jitter: bool = True  # diagnostics: see `RenderConfig`
    visibility: bool = True
    # visibility off, Embree path: a tracer over the emitting triangles and their global ids
    emitter_tracer: tuple[RayTracer, np.ndarray] | None = None
    # in-kernel path: triangle pairs forming parallelograms, each tested once per ray
    triangles: TriangleLayout | None = None
    # Embree path: the emitting triangles' rows, BSDF rays tested against them first
    emitters_first: TriangleLayout | None = None
    split_materials: bool = False  # see `SPLIT_MAX_SHARE`
    densities: str = "split"  # `RenderConfig.densities`, 'auto' resolved
    # true densities beyond `TRUE_DENSITIES_MAX_LIGHTS` lights: the emitting triangles'
    # crossing enumerator (Embree path)
    crossings: CrossingTracer | None = None


def too_many_lights_for_true(scene_name: str, lights: int, where: str) -> str:
    """The refusal of densities 'true' beyond the in-kernel sum's limit, `where` it has no
    Embree enumeration of the crossings."""
    return (f"densities 'true' with {where} sums every light's density at every sample and "
            f"takes at most {TRUE_DENSITIES_MAX_LIGHTS} lights (one per rectangle, sphere or "
            f"mesh emitter triangle); scene {scene_name!r} has {lights}: use densities 'split'"
            " (or, for the direct integrator, intersect 'embree' or 'auto': Embree then "
            "enumerates the lights each ray crosses)")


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


def _shape_name(shape, scene) -> str:
    """The shape's name, quoted, or (unnamed) its position in the scene."""
    return repr(shape.name) if shape.name else f"shape {scene.shapes.index(shape)}"


def prepare(scene: Scene, config, dtype=jnp.float32) -> PreparedScene:
    """Build the tracer and kernel arrays for a `RenderConfig`; raises on anything the render
    could not honour."""
    if scene.point_lights:
        where = scene.point_lights[0].source or f"scene {scene.name!r}"
        raise ValueError(f"{where}: point lights are not supported by the renderer (area "
                         "lights only)")
    if not scene.emitters:
        raise ValueError(f"scene {scene.name!r} has no lights (no shape with an emitter)")
    meshes = [s for s in scene.shapes if s.mesh is not None]
    spheres = [s for s in scene.shapes if s.sphere is not None]
    materials = list(dict.fromkeys(s.material for s in scene.shapes))
    material_id = {m: i for i, m in enumerate(materials)}
    merged, source = merge([s.mesh for s in meshes]) if meshes else (None, np.zeros(0, int))
    sph = Spheres(np.array([s.sphere[0] for s in spheres]).reshape(-1, 3),
                  np.array([s.sphere[1] for s in spheres], float))
    # a work item's rays in one chunk: items in flight keep the cores busy (box_area_v3 256x256,
    # packet queries: 1.11x the renders' rate of 1 << 14 chunks, median of 4 paired rounds)
    tracer = RayTracer(merged, sph, threads=config.threads, chunk_size=1 << 16)
    num_tri = tracer.num_triangles
    prim_material = np.concatenate([
        np.array([material_id[meshes[k].material] for k in source], np.int32),
        np.array([material_id[s.material] for s in spheres], np.int32)])
    prim_light = np.full(num_tri + len(spheres), -1, np.int32)
    light_list, groups, light_names = [], [], []
    for k, shape in enumerate(meshes):  # shapes by position: equal shapes may repeat
        if shape.emitter is not None:
            faces = np.flatnonzero(source == k)
            prim_light[faces] = len(light_list) + (0 if shape.rectangle else np.arange(len(faces)))
            groups.append((len(light_list), len(light_list) + len(_lights_of(shape))))
            light_names.append(_shape_name(shape, scene))
            light_list += _lights_of(shape)
    for k, shape in enumerate(spheres):
        if shape.emitter is not None:
            prim_light[num_tri + k] = len(light_list)
            groups.append((len(light_list), len(light_list) + 1))
            light_names.append(_shape_name(shape, scene))
            light_list += _lights_of(shape)
    densities = getattr(config, "densities", "split")
    if densities not in DENSITY_OPTIONS:
        raise ValueError(f"densities {densities!r}: expected one of "
                         f"{', '.join(DENSITY_OPTIONS)}")
    if densities == "auto":
        densities = "true" if len(light_list) <= TRUE_DENSITIES_MAX_LIGHTS else "split"
    table = L.LightTable.from_list(light_list, dtype=dtype)
    techniques = TechniqueSet.build(config.techniques, config.light_selection,
                                    [light.kind for light in light_list], groups)
    if "parallel" in techniques.names and spheres and any(s.emitter for s in spheres):
        raise ValueError("technique 'parallel' does not apply to sphere lights (it projects "
                         "polygonal lights only); use 'spherical' or 'area' for this scene")
    # one pmf per selection of the set ('trained' trains with uniform selection)
    selection = tuple(L.selection_pmf(table, "power" if kind == "power" else "uniform")
                      for kind in techniques.pmfs)
    mesh_v = merged.vertices if merged is not None else np.zeros((0, 3))
    mesh_f = merged.faces if merged is not None else np.zeros((0, 3), np.int32)
    arrays = SceneArrays(
        vertices=jnp.asarray(mesh_v, dtype), faces=jnp.asarray(mesh_f, jnp.int32),
        centers=jnp.asarray(sph.centers, dtype), radii=jnp.asarray(sph.radii, dtype),
        prim_material=jnp.asarray(prim_material), prim_light=jnp.asarray(prim_light),
        materials=B.MaterialTable.from_list(materials, dtype=dtype).params,
        lights=table.params, selection=selection, group_pmf=L.group_pmf(table, groups))
    width, height = config.resolution or (scene.sensor.width, scene.sensor.height)
    camera = PerspectiveCamera(width, height, scene.sensor.fov, scene.sensor.fov_axis,
                               scene.sensor.to_world, scene.sensor.gaussian_stddev)
    if config.intersect not in INTERSECT:
        raise ValueError(f"intersect {config.intersect!r}: expected one of {', '.join(INTERSECT)}")
    emits = prim_light[:num_tri] >= 0
    # pairing is a Python loop: only for meshes small enough to pay
    layout = (pair_parallelograms(mesh_v, mesh_f, emits) if num_tri <= 2 * IN_KERNEL_MAX_ROWS
              else None)
    rows = len(layout.quads) + len(layout.singles) if layout else num_tri
    # beyond the in-kernel sum's limit, true densities enumerate crossings with Embree
    enumerate_crossings = densities == "true" and len(light_list) > TRUE_DENSITIES_MAX_LIGHTS
    in_kernel = (config.intersect == "kernel" or config.intersect == "auto"
                 and rows <= IN_KERNEL_MAX_ROWS and not enumerate_crossings)
    if enumerate_crossings and in_kernel:
        raise ValueError(too_many_lights_for_true(scene.name, len(light_list),
                                                  "intersect 'kernel'"))
    users = [[] for _ in materials]
    for s in scene.shapes:
        users[material_id[s.material]].append(_shape_name(s, scene))
    material_names = tuple(", ".join(u) for u in users)
    emitting = np.flatnonzero(emits).astype(np.int32)
    emitter_tracer = emitters_first = None
    if not config.visibility and not in_kernel:
        mesh = TriangleMesh(merged.vertices, merged.faces[emitting]) if meshes else None
        emitter_tracer = (RayTracer(mesh, threads=config.threads, chunk_size=1 << 14), emitting)
    elif not in_kernel and len(emitting) <= 2 * EMITTERS_FIRST_MAX_ROWS:
        rows = _layout_of(mesh_v, mesh_f, emitting)
        if len(rows.quads) + len(rows.singles) <= EMITTERS_FIRST_MAX_ROWS:
            emitters_first = rows
    triangles = layout if in_kernel else None
    crossings = (CrossingTracer(mesh_v, mesh_f[emitting], prim_light[emitting],
                                max_hits=CROSSINGS_MAX_HITS, threads=config.threads)
                 if enumerate_crossings and len(emitting) else None)
    kinds = arrays.materials.kinds  # those present
    split = (B.LAMBERTIAN in kinds and len(kinds) > 1 and _microfacet_share(
        tracer, camera, np.asarray(arrays.materials.kind)[prim_material]) <= SPLIT_MAX_SHARE)
    return PreparedScene(tracer, arrays, camera, techniques, in_kernel, material_names,
                         tuple(light_names), config.camera_jitter, config.visibility,
                         emitter_tracer, triangles, emitters_first, bool(split), densities,
                         crossings)


def _microfacet_share(tracer: RayTracer, camera: PerspectiveCamera, prim_kind) -> float:
    """The share of camera rays through a grid of film positions that hit a primitive of a
    microfacet material kind (`prim_kind` per primitive)."""
    grid = (np.arange(PROBE_SIDE) + 0.5) / PROBE_SIDE
    film = np.stack(np.meshgrid(grid, grid), -1).reshape(-1, 2)
    hits = tracer.closest_hit(*(np.asarray(a) for a in camera.film_rays(film)))
    return float(np.mean((hits.prim >= 0) & (prim_kind[np.maximum(hits.prim, 0)]
                                             != B.LAMBERTIAN)))


def seen_pixels(tracer: RayTracer, camera: PerspectiveCamera, chunk: int = 1 << 16) -> np.ndarray:
    """`[H * W]` bool: the pixels whose footprint may see a primitive: those with a corner
    whose ray hits, and their neighbours (a margin for what falls between the probe rays;
    the pipeline still checks every pass's camera hits)."""
    w, h = camera.width, camera.height
    film = np.stack(np.meshgrid(np.arange(w + 1.0) / w, np.arange(h + 1.0) / h), -1)
    film = film.reshape(-1, 2).astype(np.float32)
    hit = np.zeros(len(film) + chunk, bool)
    for s in range(0, len(film), chunk):  # fixed-size chunks: one compiled ray and sphere call
        f = np.zeros((chunk, 2), np.float32)
        f[:min(chunk, len(film) - s)] = film[s:s + chunk]
        hit[s:s + chunk] = tracer.closest_hit(*(np.asarray(a) for a in camera.film_rays(f))
                                              ).prim >= 0
    corner = np.pad(hit[:len(film)].reshape(h + 1, w + 1), 1)
    # pixel (r, c) has corners (r..r+1, c..c+1); with its neighbours', (r-1..r+2, c-1..c+2)
    return np.any([corner[dy:dy + h, dx:dx + w] for dy in range(4) for dx in range(4)],
                  axis=0).reshape(-1)


def _layout_of(vertices, faces, subset) -> TriangleLayout:
    """Rows of the triangles `subset` (global ids), paired into parallelograms."""
    sub = pair_parallelograms(vertices, faces[subset], np.zeros(len(subset), bool))
    return TriangleLayout(tuple((int(subset[a]), int(subset[b]), *rest)
                                for a, b, *rest in sub.quads),
                          tuple(int(subset[f]) for f in sub.singles))

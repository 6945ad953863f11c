"""Built-in scenes: they build, are valid, are framed sensibly and have the advertised lights."""

import numpy as np
import pytest

from jaxmis.geometry import PerspectiveCamera, RayTracer, Spheres, merge
from jaxmis.render.bsdf import CONDUCTOR, LAMBERTIAN, PLASTIC, Material, MaterialTable
from jaxmis.render.builtin import BUILTIN_SCENES, VEACH_RADII, builtin_scene
from jaxmis.render.prepare import IN_KERNEL_MAX_ROWS, prepare
from jaxmis.render.render import RenderConfig
from jaxmis.render.scene import AreaEmitter, Scene, Sensor, Shape

NAMES = sorted(BUILTIN_SCENES)


def _tracer(scene: Scene):
    """RayTracer over the scene, plus `owner[prim]` = index into scene.shapes."""
    mesh_ids = [i for i, s in enumerate(scene.shapes) if s.mesh is not None]
    sphere_ids = [i for i, s in enumerate(scene.shapes) if s.sphere is not None]
    mesh, src = merge([scene.shapes[i].mesh for i in mesh_ids])
    spheres = None
    if sphere_ids:
        spheres = Spheres(np.array([scene.shapes[i].sphere[0] for i in sphere_ids]),
                          np.array([scene.shapes[i].sphere[1] for i in sphere_ids]))
    owner = np.concatenate([np.asarray(mesh_ids, int)[src], np.asarray(sphere_ids, int)])
    return RayTracer(mesh, spheres, threads=2), owner


def _camera_hits(scene: Scene, width=64, height=64):
    s = scene.sensor
    cam = PerspectiveCamera(width, height, s.fov, s.fov_axis, s.to_world)
    idx = np.arange(width * height)
    o, d = (np.asarray(a, np.float64) for a in cam.generate_rays(idx, np.full((len(idx), 2), 0.5)))
    rt, owner = _tracer(scene)
    hits = rt.closest_hit(o, d)
    shape = np.where(hits.prim >= 0, owner[np.maximum(hits.prim, 0)], -1)
    return rt, owner, o, d, hits, shape


def _power(shape: Shape) -> np.ndarray:
    area = 4 * np.pi * shape.sphere[1] ** 2 if shape.sphere is not None else shape.mesh.area()
    return np.pi * area * np.asarray(shape.emitter.radiance)


@pytest.fixture(scope="module", params=NAMES)
def scene(request) -> Scene:
    return builtin_scene(request.param)


def test_registry():
    assert {"veach", "tilted", "many-lights", "boards", "boards-horizon", "room"} <= set(
        BUILTIN_SCENES)
    for name, factory in BUILTIN_SCENES.items():
        assert factory().name == name


def test_defaults(scene):
    s = scene.sensor
    assert isinstance(s, Sensor)
    assert (s.width, s.height, s.spp) == (256, 256, 16)
    assert s.fov_axis == "x" and 0 < s.fov < 180
    assert len(scene.emitters) >= 1


def test_shapes_and_materials_valid(scene):
    names = [s.name for s in scene.shapes]
    assert all(names) and len(set(names)) == len(names), "shape names must be unique, non-empty"
    assert sum(s.mesh.num_faces for s in scene.shapes if s.mesh is not None) <= 500
    for s in scene.shapes:
        assert isinstance(s, Shape) and isinstance(s.material, Material)
        m = s.material
        assert m.kind in (LAMBERTIAN, CONDUCTOR, PLASTIC)
        assert all(0 <= c <= 1 for c in m.reflectance)
        if m.kind != LAMBERTIAN:
            assert min(m.alpha_u, m.alpha_v) >= 1e-3
        if s.mesh is not None:
            assert np.all(s.mesh.face_areas() > 1e-6), f"{s.name}: degenerate triangle"
            if s.rectangle:  # Mitsuba's vertex order: perpendicular edges from vertex 0
                v = s.mesh.vertices
                e1, e2 = v[1] - v[0], v[3] - v[0]
                assert abs(e1 @ e2) < 1e-9 * np.linalg.norm(e1) * np.linalg.norm(e2)
                assert np.allclose(v[2], v[0] + e1 + e2)
        if s.emitter is not None:
            assert isinstance(s.emitter, AreaEmitter)
            assert max(s.emitter.radiance) > 0
    table = MaterialTable.from_list([s.material for s in scene.shapes])
    assert len(table) == len(scene.shapes)


#: fraction of camera rays and light rays that must hit something, for scenes that float in
#: the void (anything behind them would lie in their shadows)
COVERAGE = {"boards": 0.2}


def test_camera_sees_geometry(scene):
    rt, owner, o, d, hits, shape = _camera_hits(scene)
    assert np.mean(hits.prim >= 0) > COVERAGE.get(scene.name, 0.95)
    # something other than a single shape fills the view, and some light is seen directly
    counts = np.bincount(shape[shape >= 0], minlength=len(scene.shapes))
    assert counts.max() < 0.8 * len(shape)
    assert sum(counts[i] for i, s in enumerate(scene.shapes) if s.emitter is not None) > 0
    # the camera is not inside any sphere
    for s in scene.shapes:
        if s.sphere is not None:
            assert np.linalg.norm(o[0] - s.sphere[0]) > s.sphere[1]


def test_lights_face_the_scene_and_are_free(scene):
    rt, owner = _tracer(scene)
    rng = np.random.default_rng(0)
    for k, s in enumerate(scene.shapes):
        if s.emitter is None:
            continue
        if s.sphere is not None:  # no other surface cuts into a sphere light
            c, r = np.asarray(s.sphere[0]), s.sphere[1]
            d = rng.normal(size=(256, 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            h = rt.closest_hit(np.broadcast_to(c, d.shape), d)
            assert np.all(owner[h.prim] == k), f"{s.name} intersects other geometry"
            assert np.allclose(h.t, r, rtol=1e-5)
        else:  # a one-sided rectangle light: most of its emitted power reaches the scene
            assert s.rectangle
            n = s.mesh.face_normals()[0]
            t = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
            t /= np.linalg.norm(t)
            b = np.cross(n, t)
            u1, u2 = rng.random((2, 512))
            rad, phi = np.sqrt(u1), 2 * np.pi * u2  # cosine-weighted hemisphere about n
            d = (rad * np.cos(phi))[:, None] * t + (rad * np.sin(phi))[:, None] * b \
                + np.sqrt(1 - u1)[:, None] * n
            v = s.mesh.vertices
            p = v[0] + rng.random((512, 1)) * (v[1] - v[0]) + rng.random((512, 1)) * (v[3] - v[0])
            h = rt.closest_hit(rt.offset_origin(p, np.broadcast_to(n, p.shape), d), d)
            lit = COVERAGE.get(scene.name, 0.9)
            assert np.mean(h.prim >= 0) > lit, f"{s.name} shines mostly into the void"


def test_veach_lights_equal_power():
    scene = builtin_scene("veach")
    lights = scene.emitters
    assert len(lights) == 4 and all(s.sphere is not None for s in lights)
    radii = sorted(s.sphere[1] for s in lights)
    assert radii == sorted(VEACH_RADII) and radii[-1] / radii[0] >= 20
    power = np.array([_power(s) for s in lights])  # [4, 3]
    assert np.all(np.abs(power / power.mean(0) - 1) < 0.01)
    radiance = np.array([max(s.emitter.radiance) for s in lights])
    assert radiance.max() / radiance.min() > 100


def test_veach_plates_reflect_lights_to_camera():
    """Mirror-reflect camera rays at a grid of points on each plate: every plate shows the
    three larger lights (the smallest is too small for this grid), and the other plates do not
    block those reflections."""
    scene = builtin_scene("veach")
    rt, owner = _tracer(scene)
    cam = scene.sensor.to_world[:3, 3]
    plates = [s for s in scene.shapes if s.material.kind == CONDUCTOR]
    assert len(plates) == 4 and all(s.rectangle for s in plates)
    alphas = sorted(s.material.alpha_u for s in plates)
    assert alphas[0] >= 1e-3 and alphas[-1] / alphas[0] >= 10
    light_ids = [i for i, s in enumerate(scene.shapes) if s.emitter is not None]
    big = sorted(light_ids, key=lambda i: scene.shapes[i].sphere[1])[1:]
    u, v = np.meshgrid(np.linspace(0.005, 0.995, 160), np.linspace(0.01, 0.99, 30))
    u, v = u.reshape(-1, 1), v.reshape(-1, 1)
    for s in plates:
        verts, n = s.mesh.vertices, s.mesh.face_normals()[0]
        assert (cam - verts[0]) @ n > 0, f"{s.name} faces away from the camera"
        p = verts[0] + u * (verts[1] - verts[0]) + v * (verts[3] - verts[0])
        d = (p - cam) / np.linalg.norm(p - cam, axis=1, keepdims=True)
        seen = rt.closest_hit(np.broadcast_to(cam, p.shape), d)
        visible = np.abs(seen.t - np.linalg.norm(p - cam, axis=1)) < 1e-3
        assert visible.mean() > 0.95, f"{s.name} is hidden from the camera"
        r = d - 2 * (d @ n)[:, None] * n
        h = rt.closest_hit(rt.offset_origin(p, np.broadcast_to(n, p.shape), r), r)
        hit_shape = np.where(h.prim >= 0, owner[np.maximum(h.prim, 0)], -1)
        for i in big:
            c, rad = np.asarray(scene.shapes[i].sphere[0]), scene.shapes[i].sphere[1]
            # the mirror ray would reach the light if nothing were in the way ...
            ideal = (np.linalg.norm(np.cross(c - p, r), axis=1) < 0.98 * rad) & ((c - p) @ n > 0)
            assert ideal.sum() >= 5, f"{s.name} does not reflect {scene.shapes[i].name}"
            # ... and nothing is
            reached = np.mean(hit_shape[ideal & visible] == i)
            assert reached > 0.95, f"{s.name}: reflection of {scene.shapes[i].name} occluded"


def test_tilted_light_over_many_orientations():
    scene = builtin_scene("tilted")
    (light,) = scene.emitters
    assert light.rectangle
    n_light = light.mesh.face_normals()[0]
    assert n_light @ [0, -1, 0] > 0.999  # faces down
    area = light.mesh.area()
    y_light = light.mesh.vertices[:, 1].mean()
    cosines = []
    for s in scene.shapes:
        if s is light or s.mesh is None:
            continue
        top = s.mesh.vertices[:, 1].max()
        if s.name not in ("floor", "backwall"):
            assert top < y_light  # below the light
        cosines += list(np.abs(s.mesh.face_normals() @ n_light))
    cosines = np.array(cosines)
    assert area > 10
    # surfaces from nearly perpendicular to parallel to the light, and several in between
    assert cosines.min() < 0.05 and cosines.max() > 0.999
    assert len(np.unique(np.round(cosines[(cosines > 0.05) & (cosines < 0.98)], 2))) >= 5
    # some surface comes very close to the light
    gap = min(y_light - s.mesh.vertices[:, 1].max() for s in scene.shapes
              if s.mesh is not None and s is not light and s.name != "backwall")
    assert gap < 0.15


def test_many_lights_spread():
    scene = builtin_scene("many-lights")
    lights = scene.emitters
    assert len(lights) >= 12
    assert any(s.sphere is not None for s in lights) and sum(s.rectangle for s in lights) >= 2
    radiance = np.array([np.mean(s.emitter.radiance) for s in lights])
    assert radiance.max() / radiance.min() > 1000
    power = np.array([np.mean(_power(s)) for s in lights])
    assert power.max() / power.min() > 100
    assert any(s.material.kind == PLASTIC for s in scene.shapes if s.emitter is None)
    # closed room: rays from the camera in every direction hit something
    rt, _ = _tracer(scene)
    d = np.random.default_rng(1).normal(size=(2000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    h = rt.closest_hit(np.broadcast_to(scene.sensor.to_world[:3, 3], d.shape), d)
    assert np.all(h.prim >= 0)


def test_unknown_name_lists_available():
    with pytest.raises(ValueError) as err:
        builtin_scene("cornell-box")
    msg = str(err.value)
    assert "cornell-box" in msg
    for name in NAMES:
        assert name in msg


@pytest.mark.parametrize("name", NAMES)
def test_overrides(name):
    s = builtin_scene(name, width=40, height=24, spp=3)
    assert (s.sensor.width, s.sensor.height, s.sensor.spp) == (40, 24, 3)
    base = builtin_scene(name)
    assert np.array_equal(s.sensor.to_world, base.sensor.to_world)
    assert s.sensor.fov == base.sensor.fov
    assert builtin_scene(name, spp=5).sensor.spp == 5
    assert builtin_scene(name, height=7).sensor.width == 256
    assert len(s.shapes) == len(base.shapes)


@pytest.mark.parametrize("bad", [{"width": 0}, {"height": -3}, {"spp": 2.5}, {"width": True}])
def test_bad_overrides(bad):
    with pytest.raises(ValueError):
        builtin_scene("veach", **bad)


def _light_points(light, rng, n):
    v = light.mesh.vertices
    u = rng.random((n, 2))
    return v[0] + u[:, :1] * (v[1] - v[0]) + u[:, 1:] * (v[3] - v[0])


def _visible_fraction(rt, p, n, light, rng, samples=64):
    """Per point `p` (normals `n`), the fraction of uniform points on the rectangle `light`
    that the point sees (shadow rays from the side facing each light point)."""
    y = _light_points(light, rng, len(p) * samples).reshape(len(p), samples, 3)
    pp = np.repeat(p[:, None], samples, 1).reshape(-1, 3)
    nn = np.repeat(n[:, None], samples, 1).reshape(-1, 3)
    d = y.reshape(-1, 3) - pp
    a = rt.offset_origin(pp, nn, d)
    return (~rt.occluded(a, y.reshape(-1, 3) - a, 1 - 1e-4)).reshape(len(p), samples).mean(1)


def _boards(scene):
    (light,) = scene.emitters
    boards = [s for s in scene.shapes if s.name.startswith("board")]
    assert len(boards) >= 12 and all(s.rectangle and s.material.twosided for s in boards)
    normals = np.array([s.mesh.face_normals()[0] for s in boards])
    normals *= np.sign(normals[:, 1:2] + 1e-12)  # the side facing up
    return light, boards, normals


def _hardly_shadowed(scene, boards, normals, light):
    rt, _ = _tracer(scene)
    rng = np.random.default_rng(2)
    seen = []
    for s, n in zip(boards, normals):
        p = _light_points(s, rng, 64)
        seen.append(_visible_fraction(rt, p, np.broadcast_to(n, p.shape), light, rng).mean())
    seen = np.array(seen)
    assert seen.mean() > 0.98 and seen.min() > 0.94, seen.round(3)


def test_boards_face_the_whole_light_at_every_tilt():
    scene = builtin_scene("boards")
    light, boards, normals = _boards(scene)
    assert light.rectangle and light.mesh.face_normals()[0] @ [0, -1, 0] > 0.999
    assert prepare(scene, RenderConfig()).in_kernel
    tilts = np.degrees(np.arccos(np.clip(normals[:, 1], -1, 1)))
    assert tilts.min() < 0.01 and tilts.max() > 89.9
    assert np.histogram(tilts, bins=6, range=(0, 90))[0].min() >= 1
    # every light corner is well above every board's tangent plane
    for s, n in zip(boards, normals):
        to_corners = light.mesh.vertices - s.mesh.vertices.mean(0)
        cosines = to_corners @ n / np.linalg.norm(to_corners, axis=1)
        assert cosines.min() > np.sin(np.radians(40)), (s.name, cosines)
    _hardly_shadowed(scene, boards, normals, light)


def test_boards_horizon_orientations_and_little_shadowing():
    scene = builtin_scene("boards-horizon")
    light, boards, normals = _boards(scene)
    assert light.rectangle and light.mesh.face_normals()[0] @ [0, -1, 0] > 0.999
    triangles = sum(s.mesh.num_faces for s in scene.shapes)
    assert triangles <= IN_KERNEL_MAX_ROWS
    assert prepare(scene, RenderConfig()).in_kernel
    cosines = normals[:, 1]
    # parallel to the light, perpendicular to it, and every tilt between
    assert cosines.max() > 0.999 and cosines.min() < 0.01
    assert np.histogram(np.degrees(np.arccos(np.clip(cosines, -1, 1))), bins=6,
                        range=(0, 90))[0].min() >= 1
    # the tilted ones face every way
    azimuth = np.degrees(np.arctan2(normals[:, 0], normals[:, 2]))[cosines < 0.9]
    assert np.histogram(azimuth, bins=4, range=(-180, 180))[0].min() >= 2
    # a large light, near: from every board centre it spans more than 75 degrees
    y_light = light.mesh.vertices[0, 1]
    centres = np.array([s.mesh.vertices.mean(0) for s in boards])
    assert np.all(light.mesh.vertices[:, 1] == y_light)
    assert np.all(2 * np.degrees(np.arctan(1.6 / (y_light - centres[:, 1]))) > 75)
    # boards hardly shadow each other (nor does anything else)
    _hardly_shadowed(scene, boards, normals, light)


def test_room_closed_window_and_penumbrae():
    scene = builtin_scene("room")
    (light,) = scene.emitters
    assert light.rectangle and abs(light.mesh.face_normals()[0][1]) < 1e-9  # on a wall
    assert light.mesh.area() > 4
    furniture = {"table", "chair_front", "chair_back", "shelf"}
    assert furniture <= {s.name for s in scene.shapes}
    rt, _ = _tracer(scene)
    rng = np.random.default_rng(3)
    d = rng.normal(size=(2000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    h = rt.closest_hit(np.broadcast_to(scene.sensor.to_world[:3, 3], d.shape), d)
    assert np.all(h.prim >= 0)  # closed
    # the furniture casts shadows, with wide penumbrae, across the floor
    g = np.linspace(-2.9, 2.9, 30)
    p = np.stack([*np.meshgrid(g, g)], -1).reshape(-1, 2)
    p = np.stack([p[:, 0], np.zeros(len(p)), p[:, 1]], -1)
    seen = _visible_fraction(rt, p, np.broadcast_to([0.0, 1.0, 0.0], p.shape), light, rng)
    umbra, penumbra = np.mean(seen == 0), np.mean((seen > 0) & (seen < 1))
    assert umbra > 0.01 and penumbra > 0.3 and np.mean(seen == 1) > 0.1, (umbra, penumbra)

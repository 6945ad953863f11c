"""Tests for jaxmis.geometry: transforms, meshes, the Embree tracer, JAX hits and the camera."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import jaxmis.geometry as g

try:
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
except Exception:  # mitsuba is an optional extra
    mi = None

needs_mitsuba = pytest.mark.skipif(mi is None, reason="mitsuba not installed")


def _mi_matrix(t):
    return np.array(t.matrix, dtype=np.float64)


def _random_dirs(rng, n):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _random_scene(rng, n_tri=60):
    centers = rng.uniform(-2, 2, size=(n_tri, 1, 3))
    tris = centers + rng.normal(scale=0.5, size=(n_tri, 3, 3))
    mesh = g.TriangleMesh(tris.reshape(-1, 3), np.arange(3 * n_tri).reshape(-1, 3))
    spheres = g.Spheres([[0.0, 0.0, 0.0], [1.5, -1.0, 0.5], [-1.0, 1.5, -1.0]], [0.6, 0.4, 0.3])
    return mesh, spheres


# -- transforms ---


@needs_mitsuba
def test_transforms_match_mitsuba():
    T = mi.ScalarTransform4f
    axis = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)
    cases = [
        (g.translate([1, -2, 3]), T().translate([1, -2, 3])),
        (g.scale([2, 3, -4]), T().scale([2, 3, -4])),
        (g.scale(2.5), T().scale(2.5)),
        (g.rotate(axis, 37.0), T().rotate(axis.tolist(), 37.0)),
        (
            g.look_at([1, 2, 3], [0, -1, 0.5], [0, 0, 1]),
            T().look_at([1, 2, 3], [0, -1, 0.5], [0, 0, 1]),
        ),
        # XML order: scale, then rotate, then translate.
        (
            g.compose(g.scale([1, 2, 3]), g.rotate([0, 1, 0], 30), g.translate([4, 5, 6])),
            T().translate([4, 5, 6]).rotate([0, 1, 0], 30).scale([1, 2, 3]),
        ),
    ]
    for ours, theirs in cases:
        np.testing.assert_allclose(ours, _mi_matrix(theirs), atol=1e-6)


def test_rotate_composition_and_order():
    z = [0, 0, 1]
    np.testing.assert_allclose(
        g.compose(g.rotate(z, 30), g.rotate(z, 60)), g.rotate(z, 90), atol=1e-12
    )
    np.testing.assert_allclose(
        g.transform_points(g.rotate(z, 90), [1, 0, 0]), [0, 1, 0], atol=1e-12
    )
    # translate then rotate: the rotation also moves the translated point.
    m = g.compose(g.translate([1, 0, 0]), g.rotate(z, 90))
    np.testing.assert_allclose(g.transform_points(m, [0, 0, 0]), [0, 1, 0], atol=1e-12)
    r = g.rotate([1, -2, 0.5], 123.0)[:3, :3]
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_normals_under_nonuniform_scale():
    m = g.compose(g.rotate([1, 1, 0], 40), g.scale([1, 5, 0.2]), g.translate([3, 2, 1]))
    rng = np.random.default_rng(0)
    n = _random_dirs(rng, 50)
    t1 = np.cross(n, rng.normal(size=(50, 3)))  # tangents
    t2 = np.cross(n, t1)
    nn = g.transform_normals(m, n)
    for t in (t1, t2):
        np.testing.assert_allclose(np.sum(nn * g.transform_vectors(m, t), -1), 0, atol=1e-10)
    # plain vector transform is not perpendicular any more
    assert np.abs(np.sum(g.transform_vectors(m, n) * g.transform_vectors(m, t1), -1)).max() > 0.1


@pytest.mark.parametrize(
    "values, msg",
    [
        (np.diag([1.0, 1.0, 0.0, 1.0]), "singular"),
        ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]], "not affine"),
        (np.r_[np.nan, np.zeros(15)], "non-finite"),
        (np.ones(12), "16 values"),
    ],
)
def test_matrix_validation(values, msg):
    with pytest.raises(ValueError, match=msg):
        g.matrix(values)


def test_look_at_parallel_up_is_error():
    with pytest.raises(ValueError, match="parallel"):
        g.look_at([0, 0, 0], [0, 0, 5], [0, 0, 1])


# -- meshes ---


def test_shapes():
    cube = g.cube(g.scale(2.0))
    assert cube.area() == pytest.approx(6 * 16)
    centroids = cube.vertices[cube.faces].mean(1)
    assert np.all(np.sum(cube.face_normals() * centroids, -1) > 0)  # outward
    rect = g.rectangle(g.compose(g.scale([2, 3, 1]), g.translate([0, 0, 1])))
    assert rect.area() == pytest.approx(24.0)
    np.testing.assert_allclose(rect.face_normals(), [[0, 0, 1]] * 2)
    np.testing.assert_allclose(rect.flipped().face_normals(), [[0, 0, -1]] * 2)
    d = g.disk(segments=64)
    assert d.area() == pytest.approx(32 * np.sin(2 * np.pi / 64))
    np.testing.assert_allclose(d.face_normals(), np.tile([0, 0, 1.0], (64, 1)))


@needs_mitsuba
def test_shape_normals_match_mitsuba_under_mirroring():
    tw = mi.ScalarTransform4f().rotate([0, 1, 0], 30).scale([1, 2, -1])
    m = _mi_matrix(tw)
    ray = mi.Ray3f([0.1, 0.1, 5.0], [0.0, 0.0, -1.0])
    for name, ours in [("rectangle", g.rectangle(m)), ("disk", g.disk(m)), ("cube", g.cube(m))]:
        scene = mi.load_dict({"type": "scene", "s": {"type": name, "to_world": tw}})
        # rectangle: Mitsuba's position samples (its emitter normal); others: its ray hits
        if name == "rectangle":
            ref = np.array(scene.shapes()[0].sample_position(0.0, [0.3, 0.3]).n)
        else:
            ref = np.array(scene.ray_intersect(ray).n)
        tracer = g.RayTracer(ours)
        hit = tracer.closest_hit(np.array([[0.1, 0.1, 5.0]]), np.array([[0.0, 0.0, -1.0]]))
        assert hit.t[0] == pytest.approx(float(scene.ray_intersect(ray).t), rel=1e-5), name
        np.testing.assert_allclose(ours.face_normals()[hit.prim[0]], ref, atol=1e-5, err_msg=name)


def test_mesh_validation():
    with pytest.raises(ValueError, match="face indices"):
        g.TriangleMesh(np.zeros((3, 3)), [[0, 1, 3]])
    with pytest.raises(ValueError, match="non-finite"):
        g.TriangleMesh([[0, 0, np.inf]] * 3, [[0, 1, 2]])
    with pytest.raises(ValueError, match=r"\[V, 3\]"):
        g.TriangleMesh(np.zeros((3, 2)), [[0, 1, 2]])


def test_load_obj(tmp_path):
    path = tmp_path / "quad.obj"
    path.write_text("v 0 0 0\nv 2 0 0\nv 2 1 0\nv 0 1 0\nf 1 2 3 4\n")
    mesh = g.load_mesh(path, g.translate([0, 0, 3]))
    assert mesh.num_faces == 2 and mesh.faces.dtype == np.int32
    assert mesh.area() == pytest.approx(2.0)
    np.testing.assert_allclose(mesh.vertices[:, 2], 3.0)
    np.testing.assert_allclose(mesh.face_normals(), [[0, 0, 1]] * 2)


def test_load_mesh_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere.obj"):
        g.load_mesh(tmp_path / "nowhere.obj")
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\n")
    with pytest.raises(ValueError, match="empty.obj"):
        g.load_mesh(empty)
    bad = tmp_path / "bad.ply"
    bad.write_bytes(b"this is not a ply file\n")
    with pytest.raises(ValueError, match="bad.ply"):
        g.load_mesh(bad)


def test_merge():
    a, b = g.rectangle(), g.cube(g.translate([5, 0, 0]))
    m, src = g.merge([a, b])
    assert m.num_faces == 14 and list(src) == [0] * 2 + [1] * 12
    np.testing.assert_array_equal(m.vertices[m.faces[2:]], b.vertices[b.faces])


# -- tracer ---


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(1)
    mesh, spheres = _random_scene(rng)
    o = rng.uniform(-3, 3, size=(3000, 3))
    target = rng.uniform(-2, 2, size=(3000, 3))
    d = (target - o) * rng.uniform(0.2, 2, size=(3000, 1))  # aimed into the scene, non-unit
    return mesh, spheres, o, d


def test_embree_matches_brute_force(scene):
    mesh, spheres, o, d = scene
    tracer = g.RayTracer(mesh, spheres, threads=2, chunk_size=256)
    hits = tracer.closest_hit(o, d)
    with jax.enable_x64(True):
        t_ref, p_ref = g.brute_force_closest_hit(
            mesh.vertices, mesh.faces, spheres.centers, spheres.radii, o, d
        )
    t_ref, p_ref = np.asarray(t_ref), np.asarray(p_ref)
    assert 0.3 < np.mean(p_ref >= 0) < 0.95  # a meaningful mix of hits and misses
    assert np.any(p_ref >= mesh.num_faces)  # spheres are hit too
    same = hits.prim == p_ref
    assert np.sum(~same) <= 3, f"{np.sum(~same)} of {len(o)} rays disagree"
    hit = same & (p_ref >= 0)
    np.testing.assert_allclose(hits.t[hit], t_ref[hit], rtol=1e-4, atol=1e-5)
    assert np.all(np.isinf(hits.t[hits.prim < 0]))


def test_occlusion_consistent_with_closest_hit(scene):
    mesh, spheres, o, d = scene
    tracer = g.RayTracer(mesh, spheres, threads=2, chunk_size=500)
    hits = tracer.closest_hit(o, d)
    rng = np.random.default_rng(2)
    finite = np.isfinite(hits.t)
    tmax = np.where(
        finite, hits.t * rng.choice([0.5, 1.5], size=len(o)), rng.uniform(1, 10, len(o))
    )
    np.testing.assert_array_equal(tracer.occluded(o, d, tmax), finite & (hits.t < tmax))
    np.testing.assert_array_equal(tracer.occluded(o, d), finite)
    single = g.RayTracer(mesh, spheres, threads=1)
    np.testing.assert_array_equal(single.closest_hit(o, d).prim, hits.prim)


def _hemisphere_rays(rng, n_hat, n):
    d = _random_dirs(rng, n)
    d[: n // 10] -= (
        0.999 * np.sum(d[: n // 10] * n_hat[: n // 10], -1, keepdims=True) * n_hat[: n // 10]
    )
    return d  # both sides of the surface, 10% near grazing


@pytest.mark.parametrize("offset", [0.0, 100.0])
def test_offset_prevents_self_hits(offset):
    rng = np.random.default_rng(3)
    n = 20000
    shift = np.array([offset, -offset, offset / 2])
    plane = g.rectangle(g.compose(g.scale(3.0), g.rotate([1, 1, 0], 25), g.translate(shift)))
    sph = g.Spheres([shift + [0, 0, 5.0]], [1.3])
    tracer = g.RayTracer(plane, sph)
    # points on the plane
    uv = rng.uniform(-0.95, 0.95, size=(n, 2))
    a, b, c = plane.vertices[0], plane.vertices[1], plane.vertices[3]
    p = a + (uv[:, :1] + 1) / 2 * (b - a) + (uv[:, 1:] + 1) / 2 * (c - a)
    n_p = np.broadcast_to(plane.face_normals()[0], p.shape)
    d = _hemisphere_rays(rng, n_p, n)
    hits = tracer.closest_hit(tracer.offset_origin(p, n_p, d), d)
    assert not np.any(hits.prim == 0) and not np.any(hits.prim == 1), "plane hit itself"
    # points on the sphere
    n_s = _random_dirs(rng, n)
    q = sph.centers[0] + sph.radii[0] * n_s
    d = _hemisphere_rays(rng, n_s, n)
    hits = tracer.closest_hit(tracer.offset_origin(q, n_s, d), d)
    inward = np.sum(d * n_s, -1) < 0
    self_hit = hits.prim == 2
    # outward rays must not return to the sphere; inward ones cross it (chord length > 0)
    assert not np.any(self_hit & ~inward), "sphere hit itself leaving it"
    chord = -2 * sph.radii[0] * np.sum(d * n_s, -1)
    assert np.all(hits.t[self_hit & inward] > 0.5 * chord[self_hit & inward])
    # shadow rays between the two surfaces never see their own endpoints
    m = min(len(p), len(q))
    toward = np.sum((q[:m] - p[:m]) * n_p[:m], -1) > 0
    facing = toward & (np.sum((p[:m] - q[:m]) * n_s[:m], -1) > 0)
    assert facing.sum() > 1000
    assert np.all(tracer.visible(p[:m][facing], n_p[:m][facing], q[:m][facing], n_s[:m][facing]))


def test_visibility_blocked():
    floor = g.rectangle(g.scale(5.0))
    blocker = g.rectangle(g.compose(g.scale(0.5), g.translate([0, 0, 1])))
    mesh, _ = g.merge([floor, blocker])
    tracer = g.RayTracer(mesh)
    p = np.array([[0.0, 0, 0], [3.0, 0, 0]])
    q = np.array([[0.0, 0, 2], [3.0, 0, 2]])
    up, down = np.array([[0, 0, 1.0]] * 2), np.array([[0, 0, -1.0]] * 2)
    np.testing.assert_array_equal(tracer.visible(p, up, q, down), [False, True])


def test_empty_and_sphere_only_scenes():
    o, d = np.zeros((4, 3)), _random_dirs(np.random.default_rng(4), 4)
    empty = g.RayTracer()
    hits = empty.closest_hit(o, d)
    assert np.all(hits.prim == -1) and np.all(np.isinf(hits.t))
    assert not np.any(empty.occluded(o, d, 1.0))
    only = g.RayTracer(spheres=g.Spheres([[0, 0, 0]], [2.0]))
    hits = only.closest_hit(o, d)
    np.testing.assert_allclose(hits.t, 2.0)
    assert np.all(hits.prim == 0)
    np.testing.assert_array_equal(only.occluded(o, d, [1.0, 3.0, 1.0, 3.0]), [False, True] * 2)
    assert only.closest_hit(np.zeros((0, 3)), np.zeros((0, 3))).t.shape == (0,)


# -- differentiable hits ---


def test_surface_hit_matches_tracer(scene):
    mesh, spheres, o, d = scene
    hits = g.RayTracer(mesh, spheres).closest_hit(o, d)
    with jax.enable_x64(True):
        sh = g.surface_hit(
            mesh.vertices, mesh.faces, spheres.centers, spheres.radii, hits.prim, o, d
        )
    valid = np.asarray(sh.valid)
    np.testing.assert_array_equal(valid, hits.prim >= 0)
    np.testing.assert_allclose(np.asarray(sh.t)[valid], hits.t[valid], rtol=1e-4, atol=1e-5)
    n = np.asarray(sh.n)[valid]
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, rtol=1e-12)
    p = np.asarray(sh.p)
    np.testing.assert_allclose(
        n, g.RayTracer(mesh, spheres).normals(hits.prim, p)[valid], atol=1e-9
    )
    tri = hits.prim >= 0
    tri &= hits.prim < mesh.num_faces
    uv = np.asarray(sh.uv)[tri]
    v = mesh.vertices[mesh.faces[hits.prim[tri]]]
    interp = (1 - uv.sum(-1))[:, None] * v[:, 0] + uv[:, :1] * v[:, 1] + uv[:, 1:] * v[:, 2]
    np.testing.assert_allclose(interp, p[tri], atol=1e-9)


def test_hit_gradients():
    rng = np.random.default_rng(5)
    with jax.enable_x64(True):
        verts = jnp.array([[0.0, 0, 0], [1.0, 0.1, 0.2], [0.1, 1.0, -0.1], [0.5, 0.5, 1.0]])
        faces = jnp.array([[0, 1, 2], [1, 3, 2]])
        o = jnp.array(rng.uniform([0.1, 0.1, 2.0], [0.3, 0.3, 2.5], size=(4, 3)))
        d = jnp.array([[0.0, 0.0, -1.0]] * 4) + 0.05 * jnp.array(rng.normal(size=(4, 3)))
        prim = jnp.array([0, 0, 1, 0])

        def point(v):
            h = g.triangle_hit(v, faces, prim, o, d)
            return jnp.sum(h.p * jnp.array([0.3, -0.7, 1.1])) + jnp.sum(h.uv**2)

        check_grads(jax.jit(point), (verts,), order=1, modes=["rev"], eps=1e-5)

        centers, radii = jnp.array([[0.0, 0, 0], [0.1, 0.2, 0.3]]), jnp.array([0.8, 0.5])
        sph = jnp.array([0, 1, 1, 0])

        def sphere_point(c, r):
            h = g.sphere_hit(c, r, sph, o, -o + 0.1 * d)
            return jnp.sum(h.p * jnp.array([0.3, -0.7, 1.1])) + jnp.sum(h.n[:, 0])

        assert bool(jnp.all(g.sphere_hit(centers, radii, sph, o, -o + 0.1 * d).valid))
        check_grads(jax.jit(sphere_point), (centers, radii), order=1, modes=["rev"], eps=1e-5)


# -- camera ---


@needs_mitsuba
@pytest.mark.parametrize(
    "width, height, fov_axis",
    [(64, 48, "x"), (30, 70, "y"), (80, 20, "diagonal"), (33, 57, "smaller"), (90, 40, "larger")],
)
def test_camera_matches_mitsuba(width, height, fov_axis):
    origin, target, up = [1.0, -4.0, 2.5], [0.3, 0.5, -0.2], [0.2, 0.1, 1.0]
    sensor = mi.load_dict(
        {
            "type": "perspective",
            "fov": 52.0,
            "fov_axis": fov_axis,
            "near_clip": 1e-6,  # Mitsuba starts rays on the near plane; we at the pinhole
            "to_world": mi.ScalarTransform4f().look_at(origin=origin, target=target, up=up),
            "film": {
                "type": "hdrfilm",
                "width": width,
                "height": height,
                "rfilter": {"type": "box"},
            },
        }
    )
    cam = g.PerspectiveCamera.from_look_at(
        origin, target, up, width=width, height=height, fov=52.0, fov_axis=fov_axis
    )
    film = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.3, 0.8], [0.5, 0.5], [0.97, 0.12]])
    o, dirs = cam.film_rays(film)
    for f, oo, dd in zip(film, np.asarray(o), np.asarray(dirs)):
        ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(*f), mi.Point2f(0.5, 0.5))
        np.testing.assert_allclose(dd, np.array(ray.d), atol=2e-6)
        np.testing.assert_allclose(oo, np.array(ray.o), atol=1e-5)


def test_camera_pixels():
    cam = g.PerspectiveCamera.from_look_at(
        [0, -5, 0], [0, 0, 0], [0, 0, 1], width=4, height=3, fov=60.0
    )
    # pixel 0 is top-left: looking along +y with z up, top-left is up (+z) and left (-x)
    _, d = cam.generate_rays(jnp.array([0, 3, 8, 11]), jnp.full((4, 2), 0.5))
    d = np.asarray(d)
    assert d[0, 2] > 0 and d[0, 0] < 0 and d[1, 0] > 0 and d[2, 2] < 0 and d[3, 0] > 0
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, rtol=1e-6)
    # jitter spans exactly one pixel: corners match the film-space grid
    _, corner = cam.generate_rays(jnp.array([5]), jnp.array([[1.0, 1.0]]))
    _, film = cam.film_rays(jnp.array([[2 / 4, 2 / 3]]))
    np.testing.assert_allclose(np.asarray(corner), np.asarray(film), atol=1e-6)


# ---------------------------------------------------------------------------- in-kernel loop


def _quad_scene():
    """A rotated cube, a sheared rectangle, a kite (two triangles, not a parallelogram) and
    a lone triangle, plus two spheres."""
    from jaxmis.geometry.inkernel import pair_parallelograms

    kite = g.TriangleMesh([[2, 0, 0], [3, 0.5, 0], [2, 2, 0.2], [1, 0.5, 0]],
                          [[0, 1, 2], [0, 2, 3]])
    lone = g.TriangleMesh([[-2, -2, 1], [-1, -2, 1.5], [-2, -1, 2]], [[0, 1, 2]])
    meshes = [g.cube(g.compose(g.rotate([1, 1, 0], 30), g.translate([0, 0, 2]))),
              g.rectangle(g.compose(g.matrix([[1, 0.4, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0],
                                               [0, 0, 0, 1]]), g.translate([0, 0, -1]))),
              kite, lone]
    mesh, _ = g.merge(meshes)
    spheres = g.Spheres([[1.5, 1.5, 2.5], [-1.5, 0.5, 0.0]], [0.5, 0.7])
    key = np.zeros(mesh.num_faces, bool)
    key[12] = True  # the rectangle's first triangle "emits": it must not pair with its twin
    return mesh, spheres, pair_parallelograms(mesh.vertices, mesh.faces, np.zeros_like(key)), \
        pair_parallelograms(mesh.vertices, mesh.faces, key)


def test_parallelogram_pairing():
    mesh, _, layout, keyed = _quad_scene()
    assert len(layout.quads) == 7 and sorted(layout.singles) == [14, 15, 16]  # cube, rectangle
    assert len(keyed.quads) == 6 and sorted(keyed.singles) == [12, 13, 14, 15, 16]
    v = mesh.vertices
    for a, b, y, x, z in layout.quads:  # a = (y, x, z); b completes the parallelogram
        assert {y, x, z} == set(mesh.faces[a])
        w = (set(mesh.faces[b]) - {x, z}).pop()
        np.testing.assert_allclose(v[w], v[x] + v[z] - v[y], atol=1e-12)


@pytest.mark.parametrize("paired", [True, False])
def test_in_kernel_hits_match_embree(paired):
    """The in-kernel loop, with parallelogram rows or one row per triangle, finds Embree's
    closest primitive and t, and its occlusion agrees with Embree's."""
    from jaxmis.geometry.inkernel import closest_hits, triangle_rows

    mesh, spheres, layout, _ = _quad_scene()
    rng = np.random.default_rng(7)
    o = rng.uniform(-4, 4, (4000, 3)) + [0, 0, 6]
    d = (rng.uniform(-2.5, 2.5, (4000, 3)) + [0, 0, 1] - o) * rng.uniform(0.3, 2, (4000, 1))
    tracer = g.RayTracer(mesh, spheres, threads=1)
    ref = tracer.closest_hit(o, d)
    assert 0.3 < np.mean(ref.prim >= 0) < 0.9 and np.any(ref.prim >= mesh.num_faces)
    rows = triangle_rows(mesh.vertices, mesh.faces, layout if paired else None)
    tmax = np.where(np.isfinite(ref.t), ref.t * rng.choice([0.5, 1.5], len(o)), 10.0)
    comps = [jnp.asarray(a[:, i]) for a in (o, d) for i in range(3)]
    (t, prim), (_, blocker) = closest_hits(
        rows, jnp.asarray(spheres.centers), jnp.asarray(spheres.radii),
        [(comps[:3], comps[3:], jnp.full(len(o), jnp.inf), None),
         (comps[:3], comps[3:], jnp.asarray(tmax), None)])
    prim, t = np.asarray(prim), np.asarray(t)
    same = prim == ref.prim
    assert np.sum(~same) <= 4, f"{np.sum(~same)} of {len(o)} rays disagree"
    np.testing.assert_allclose(t[same & (prim >= 0)], ref.t[same & (prim >= 0)], rtol=1e-4)
    blocked = tracer.occluded(o, d, tmax)
    assert np.sum((np.asarray(blocker) >= 0) != blocked) <= 4


def test_in_kernel_sphere_loop_matches_ray_sphere_and_the_quadratic():
    """The in-kernel loop's sphere hits (one division per sphere, the ray's `1/|d|^2`
    shared) are `ray_sphere`'s, and the smallest positive root of the quadratic (float64,
    away from tangency): rays from outside and inside, tangent and missing rays,
    unnormalized and zero directions."""
    from jaxmis.geometry.inkernel import closest_hits
    from jaxmis.geometry.sphere import ray_sphere

    rng = np.random.default_rng(11)
    center, radius = np.array([0.3, -0.2, 0.5]), 0.8
    o = np.concatenate([rng.uniform(-3, 3, (3000, 3)), center + rng.uniform(-0.4, 0.4, (500, 3)),
                        [[0.3 + radius, -0.2, -4.0]] * 2])  # inside; last two tangent rays
    d = rng.normal(size=(len(o), 3)) * rng.uniform(0.1, 10, (len(o), 1))
    d[-2:] = [[0, 0, 1], [0, 0, -1]]
    d[:20] = 0.0  # no direction: no hit
    o_, d_ = (tuple(jnp.asarray(a[:, i]) for i in range(3)) for a in (o, d))
    t_ref, hit = ray_sphere(tuple(jnp.asarray(center)), jnp.asarray(radius), o_, d_)
    [(t, prim)] = closest_hits(None, jnp.asarray(center[None]), jnp.asarray([radius]),
                               [(o_, d_, jnp.full(len(o), jnp.inf), None)], num_triangles=5)
    hit, t, t_ref, prim = (np.asarray(a) for a in (hit, t, t_ref, prim))
    assert 0.1 < hit.mean() < 0.9 and not hit[:20].any() and hit[3000:3500].all()
    np.testing.assert_array_equal(np.isfinite(t), hit)
    np.testing.assert_array_equal(prim, np.where(hit, 5, -1))
    np.testing.assert_allclose(t[hit], t_ref[hit], rtol=1e-12)
    f = o - center  # the textbook quadratic a t^2 + 2 b t + c
    a, b, c = np.sum(d * d, 1), np.sum(f * d, 1), np.sum(f * f, 1) - radius**2
    disc = b * b - a * c
    clear = (a > 0) & (np.abs(disc) > 1e-6 * b * b)
    with np.errstate(invalid="ignore", divide="ignore"):
        roots = (-b[:, None] + np.array([-1, 1]) * np.sqrt(disc)[:, None]) / a[:, None]
    quadratic = np.where(roots > 0, roots, np.inf).min(1)
    assert clear.mean() > 0.9
    np.testing.assert_allclose(t[clear], quadratic[clear], rtol=1e-9)

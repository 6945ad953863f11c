"""Mitsuba scene files: the XML layer, load_scene against Mitsuba itself, bad input, save_scene."""

import math
import os
import pathlib
import textwrap

import numpy as np
import pytest

from jaxmis.geometry import mesh as M
from jaxmis.geometry import transform as T
from jaxmis.geometry.camera import PerspectiveCamera
from jaxmis.mitsuba import (
    CONDUCTORS,
    SceneFileError,
    SceneFileWarning,
    load_scene,
    parse_file,
    save_scene,
)
from jaxmis.render import bsdf as B
from jaxmis.render.builtin import builtin_scene
from jaxmis.render.render import RenderConfig, render
from jaxmis.render.scene import AreaEmitter, PointLight, Scene, Sensor, Shape
from jaxmis.scenefile._xml import to_snake_case

SCENES = pathlib.Path(__file__).parent / "scenes"
SCENE_FILES = ["veach_v05.xml", "box_v3.xml"]


def write(tmp_path, text, name="scene.xml"):
    p = tmp_path / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(textwrap.dedent(text).lstrip())
    return p


def line_of(path, marker):
    """1-based line of the first line of `path` containing `marker`."""
    for i, line in enumerate(pathlib.Path(path).read_text().splitlines(), 1):
        if marker in line:
            return i
    raise AssertionError(marker)


def scene_xml(body, version="3.0.0", sensor=True):
    cam = """
        <sensor type="perspective">
            <float name="fov" value="40"/>
            <film type="hdrfilm">
                <integer name="width" value="8"/><integer name="height" value="8"/>
                <rfilter type="box"/>
            </film>
        </sensor>""" if sensor else ""
    return f'<scene version="{version}">{cam}\n{textwrap.dedent(body)}\n</scene>\n'


# ---------------------------------------------------------------------------------------
# XML layer
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("camel,snake", [
    ("toWorld", "to_world"), ("sampleCount", "sample_count"), ("intIOR", "int_ior"),
    ("alphaU", "alpha_u"), ("fovAxis", "fov_axis"), ("to_world", "to_world"),
    ("diffuseReflectance", "diffuse_reflectance"), ("width", "width")])
def test_snake_case(camel, snake):
    assert to_snake_case(camel) == snake


def test_defaults_overrides_and_substitution(tmp_path):
    p = write(tmp_path, """
        <scene version="3.0.0">
            <default name="w" value="8"/>
            <default name="col" value="0.25"/>
            <shape type="sphere" id="s">
                <float name="radius" value="$w"/>
                <string name="note" value="cost \\$5 at $col"/>
            </shape>
        </scene>""")
    root = parse_file(p).root
    shape = root.children[0].value
    assert shape.props["radius"].value == 8.0
    assert shape.props["note"].value == "cost $5 at 0.25"
    shape = parse_file(p, overrides={"w": 3}).root.children[0].value
    assert shape.props["radius"].value == 3.0
    with pytest.warns(SceneFileWarning, match="overrides not used by the file: nope"):
        parse_file(p, overrides={"nope": 1})


def test_undefined_parameter(tmp_path):
    p = write(tmp_path, scene_xml('<shape type="sphere"><float name="radius" value="$r"/>'
                                  "</shape>"))
    with pytest.raises(SceneFileError, match=rf"{p}:{line_of(p, '$r')}: undefined parameter \$r"):
        load_scene(p)


def test_transform_forms(tmp_path):
    p = write(tmp_path, """
        <scene version="0.5.0">
            <shape type="sphere" id="a">
                <transform name="toWorld">
                    <scale value="2"/>
                    <scale x="1" y="3"/>
                    <rotate x="1" angle="30"/>
                    <rotate value="0 0 1" angle="45"/>
                    <translate x="1" z="-2"/>
                    <matrix value="1 0 0 0.5  0 1 0 0  0 0 1 0  0 0 0 1"/>
                    <matrix value="0 -1 0  1 0 0  0 0 1"/>
                    <lookat origin="1 2 3" target="1 2 4"/>
                </transform>
            </shape>
        </scene>""")
    got = parse_file(p).root.children[0].value.props["to_world"].value
    m3 = np.eye(4)
    m3[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    # Mitsuba's up for a zero up vector and direction +z: coordinate_system((0,0,1))[0] = +x
    want = T.compose(T.scale(2), T.scale([1, 3, 1]), T.rotate([1, 0, 0], 30),
                     T.rotate([0, 0, 1], 45), T.translate([1, 0, -2]),
                     T.translate([0.5, 0, 0]), m3, T.look_at([1, 2, 3], [1, 2, 4], [1, 0, 0]))
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_include_and_refs(tmp_path):
    write(tmp_path, """
        <scene version="3.0.0">
            <bsdf type="diffuse" id="grey"><rgb name="reflectance" value="0.3"/></bsdf>
        </scene>""", name="mats.xml")
    p = write(tmp_path, scene_xml("""
        <include filename="mats.xml"/>
        <bsdf type="twosided" id="tgrey"><ref id="grey"/></bsdf>
        <shape type="rectangle" id="r1"><ref id="tgrey"/></shape>
        <shape type="rectangle" id="r2"><ref name="bsdf" id="grey"/></shape>
        <shape type="rectangle" id="r3"/>
        <shape type="rectangle" id="r4"><emitter type="area"/></shape>"""))
    s = load_scene(p)
    assert [x.name for x in s.shapes] == ["r1", "r2", "r3", "r4"]
    assert s.shapes[0].material == B.two_sided(B.diffuse(0.3))
    assert s.shapes[1].material == B.diffuse(0.3)
    assert s.shapes[2].material == B.diffuse(0.5)  # Mitsuba's default
    assert s.shapes[3].material == B.diffuse(0.0)  # Mitsuba's default on emitters
    assert s.shapes[3].emitter == AreaEmitter((1.0, 1.0, 1.0))
    assert s.sensor.spp == 4 and s.sensor.width == 8


def test_focal_length_default_and_conductor_names(tmp_path):
    p = write(tmp_path, scene_xml("""
        <shape type="rectangle"><bsdf type="roughconductor">
            <string name="material" value="Au"/></bsdf></shape>
        <shape type="rectangle"><bsdf type="roughconductor"/></shape>""", sensor=False)
        .replace("<scene version=\"3.0.0\">", """<scene version="3.0.0">
        <sensor type="perspective"><film type="hdrfilm"><rfilter type="box"/></film></sensor>"""))
    s = load_scene(p)
    assert (s.sensor.width, s.sensor.height, s.sensor.fov_axis) == (768, 576, "diagonal")
    assert s.sensor.fov == pytest.approx(math.degrees(2 * math.atan(math.hypot(36, 24) / 100)))
    au, none = s.shapes[0].material, s.shapes[1].material
    assert (au.eta, au.k) == CONDUCTORS["Au"]
    assert (none.eta, none.k) == ((0, 0, 0), (1, 1, 1))
    assert au.distribution == B.BECKMANN and au.alpha_u == 0.1  # Mitsuba's defaults
    try:
        mi = _mi()
    except pytest.skip.Exception:
        return
    sensor = mi.load_file(str(p)).sensors()[0]
    cam = PerspectiveCamera(768, 576, s.sensor.fov, s.sensor.fov_axis)
    assert cam.x_fov == pytest.approx(float(mi.traverse(sensor)["x_fov"]), rel=1e-5)


# ---------------------------------------------------------------------------------------
# The test scenes, and Mitsuba as the reference
# ---------------------------------------------------------------------------------------


def test_scene_contents():
    v = load_scene(SCENES / "veach_v05.xml")
    assert v.name == "veach_v05" and v.sensor.spp == 16 and v.sensor.fov_axis == "smaller"
    assert [s.sphere[1] for s in v.shapes if s.sphere] == [0.03, 0.1, 0.3, pytest.approx(0.9)]
    assert {s.material.kind for s in v.shapes} == {B.LAMBERTIAN, B.CONDUCTOR, B.PLASTIC}
    assert all(s.rectangle for s in v.shapes if s.mesh is not None)
    b = load_scene(SCENES / "box_v3.xml", overrides={"spp": 2})
    assert b.sensor.spp == 2 and len(b.point_lights) == 1 and len(b.emitters) == 1
    gem = next(s for s in b.shapes if s.name == "gem")
    assert gem.mesh.num_faces == 6 and gem.material.distribution == B.GGX
    assert (gem.material.alpha_u, gem.material.alpha_v) == (0.05, 0.3)


def _mi():
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    return mi


def _arr(x):
    return np.array(x, dtype=np.float64)


def _covers(a: M.TriangleMesh, b: M.TriangleMesh, tol: float) -> bool:
    """Every triangle centroid of `a` lies on a triangle of `b` facing the same way (so the
    surfaces agree whatever their triangulation)."""
    c = a.vertices[a.faces].mean(axis=1)
    na, nb = a.face_normals(), b.face_normals()
    p0, p1, p2 = (b.vertices[b.faces[:, i]] for i in range(3))
    e1, e2, q = p1 - p0, p2 - p0, c[:, None, :] - p0[None]
    # barycentric coordinates of every centroid in every triangle of b
    d11, d12, d22 = (e1 * e1).sum(-1), (e1 * e2).sum(-1), (e2 * e2).sum(-1)
    q1, q2 = (q * e1).sum(-1), (q * e2).sum(-1)
    den = d11 * d22 - d12 * d12
    u, v = (d22 * q1 - d12 * q2) / den, (d11 * q2 - d12 * q1) / den
    dist = np.abs((q * nb[None]).sum(-1))
    inside = (u > -tol) & (v > -tol) & (u + v < 1 + tol) & (dist < tol)
    same_side = (na[:, None, :] * nb[None]).sum(-1) > 1 - tol
    return bool(np.all((inside & same_side).any(axis=1)))


def _same_surface(ours: M.TriangleMesh, theirs: M.TriangleMesh, tol=1e-5):
    assert ours.area() == pytest.approx(theirs.area(), rel=tol)
    assert _covers(ours, theirs, tol) and _covers(theirs, ours, tol)


def compare_with_mitsuba(path, scene):
    """Geometry, camera, materials and lights of `scene` against `mitsuba.load_file(path)`."""
    mi = _mi()
    ref = mi.load_file(str(path), optimize=False)
    tol = 2e-5
    sensor = ref.sensors()[0]
    sp = mi.traverse(sensor)
    np.testing.assert_allclose(scene.sensor.to_world, _arr(sp["to_world"].matrix), atol=tol)
    cam = PerspectiveCamera(scene.sensor.width, scene.sensor.height, scene.sensor.fov,
                            scene.sensor.fov_axis)
    assert cam.x_fov == pytest.approx(float(sp["x_fov"]), rel=1e-5)
    assert [scene.sensor.width, scene.sensor.height] == list(sensor.film().size())
    assert scene.sensor.spp == sensor.sampler().sample_count()
    rfilter = str(sensor.film().rfilter())
    if scene.sensor.gaussian_stddev == 0:
        assert "BoxFilter" in rfilter
    else:
        assert f"GaussianFilter[stddev={scene.sensor.gaussian_stddev:.2f}" in rfilter

    ours = {s.name: s for s in scene.shapes}
    theirs = {s.id(): s for s in ref.shapes()}
    assert sorted(ours) == sorted(theirs)
    for name, s in ours.items():
        t = theirs[name]
        tp = mi.traverse(t)
        kind = str(t).split("[")[0]
        if s.sphere is not None:
            assert kind == "Sphere"
            bb = t.bbox()
            np.testing.assert_allclose(s.sphere[0], _arr(bb.center()), atol=tol)
            np.testing.assert_allclose(s.sphere[1], _arr(bb.extents())[0] / 2, rtol=1e-5)
        elif kind in ("Rectangle", "Disk"):
            assert s.rectangle == (kind == "Rectangle")
            m = _arr(tp["to_world"].matrix)
            local = [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]] if s.rectangle else \
                np.concatenate([[[0, 0, 0]], M.disk().vertices[1:]])
            np.testing.assert_allclose(s.mesh.vertices, T.transform_points(m, local), atol=tol)
            ps = t.sample_position(0.0, mi.Point2f(0.3, 0.6))
            np.testing.assert_allclose(s.mesh.face_normals(), np.broadcast_to(_arr(ps.n), (
                s.mesh.num_faces, 3)), atol=tol)
            assert s.mesh.area() == pytest.approx(t.surface_area(), rel=2e-3)
        else:
            assert t.is_mesh(), name
            v = _arr(tp["vertex_positions"]).reshape(-1, 3)
            f = np.array(tp["faces"], dtype=np.int64).reshape(-1, 3)
            _same_surface(s.mesh, M.TriangleMesh(v, f))
        _compare_bsdf(s.material, t.bsdf(), tp)
        if s.emitter is None:
            assert t.emitter() is None
        else:
            np.testing.assert_allclose(s.emitter.radiance, _arr(tp["emitter.radiance.value"]),
                                       rtol=1e-5)
    points = [e for e in ref.emitters() if "PointLight" in str(e)]
    assert len(points) == len(scene.point_lights)
    for light, e in zip(scene.point_lights, points):
        ep = mi.traverse(e)
        np.testing.assert_allclose(light.position, _arr(ep["position"]), atol=tol)
        np.testing.assert_allclose(light.intensity, _arr(ep["intensity.value"]), rtol=1e-5)


def _compare_bsdf(m, bsdf, tp):
    desc = str(bsdf)
    prefix = "bsdf."
    if m.twosided:
        assert desc.startswith("TwoSided")
        prefix = "bsdf.brdf_0."
        desc = desc.split("brdf[1]")[0]
    else:
        assert not desc.startswith("TwoSided")

    def val(name, k=None):
        k = prefix + name
        v = tp[k + ".value"] if k + ".value" in tp.keys() else tp[k]
        return np.broadcast_to(_arr(v), (3,)) if np.size(_arr(v)) in (1, 3) else _arr(v)

    dist = {B.BECKMANN: "beckmann", B.GGX: "ggx"}[m.distribution]
    if m.kind == B.LAMBERTIAN:
        assert "SmoothDiffuse" in desc
        np.testing.assert_allclose(m.reflectance, val("reflectance"), rtol=1e-6)
    elif m.kind == B.CONDUCTOR:
        assert "RoughConductor" in desc and f"distribution = {dist}" in desc
        assert f"sample_visible = {int(m.sample_visible)}" in desc
        if prefix + "alpha.value" in tp.keys():
            assert m.alpha_u == m.alpha_v == pytest.approx(val("alpha")[0], rel=1e-6)
        else:
            assert (m.alpha_u, m.alpha_v) == pytest.approx(
                (val("alpha_u")[0], val("alpha_v")[0]), rel=1e-6)
        np.testing.assert_allclose(m.eta, val("eta"), rtol=1e-6)
        np.testing.assert_allclose(m.k, val("k"), rtol=1e-6)
        if prefix + "specular_reflectance.value" in tp.keys():
            np.testing.assert_allclose(m.specular, val("specular_reflectance"), rtol=1e-6)
        else:
            assert m.specular == (1.0, 1.0, 1.0)
    elif m.kind == B.PLASTIC:
        assert "RoughPlastic" in desc and f"distribution = {dist}" in desc
        assert f"sample_visible = {int(m.sample_visible)}" in desc
        np.testing.assert_allclose(m.reflectance, val("diffuse_reflectance"), rtol=1e-6)
        assert m.alpha_u == pytest.approx(float(tp[prefix + "alpha"]), rel=1e-6)
        assert m.int_ior / m.ext_ior == pytest.approx(float(tp[prefix + "eta"]), rel=1e-6)


@pytest.mark.parametrize("name", SCENE_FILES)
def test_matches_mitsuba(name):
    compare_with_mitsuba(SCENES / name, load_scene(SCENES / name))


# ---------------------------------------------------------------------------------------
# Bad input: errors and warnings name file:line and the culprit
# ---------------------------------------------------------------------------------------


def _raises(p, marker, *names):
    with pytest.raises(SceneFileError) as e:
        load_scene(p)
    msg = str(e.value)
    assert f"{p}:{line_of(p, marker)}:" in msg, msg
    for n in names:
        assert n in msg, msg
    return msg


def test_unknown_plugin(tmp_path):
    p = write(tmp_path, scene_xml('<shape type="rectangle"><bsdf type="velvet"/></shape>'))
    msg = _raises(p, "velvet", "'velvet'", "diffuse", "roughconductor")
    assert "supported" in msg


def test_unknown_shape_and_emitter(tmp_path):
    p = write(tmp_path, scene_xml('<shape type="cylinder"/>'))
    _raises(p, "cylinder", "'cylinder'", "sphere")
    p = write(tmp_path, scene_xml('<shape type="cube"/>\n<emitter type="envmap"/>'))
    _raises(p, "envmap", "'envmap'", "point")


def test_dangling_ref(tmp_path):
    p = write(tmp_path, scene_xml("""
        <bsdf type="diffuse" id="white"/>
        <shape type="cube"><ref id="whyte"/></shape>"""))
    _raises(p, "whyte", "'whyte'", "white")


def test_missing_mesh_file(tmp_path):
    p = write(tmp_path, scene_xml("""
        <shape type="obj">
            <string name="filename" value="nothere.obj"/>
            <boolean name="face_normals" value="true"/>
        </shape>"""))
    _raises(p, "nothere", "nothere.obj", "not found")


@pytest.mark.parametrize("value,why", [("1 0 0 0 0 1 0", "16"), ("1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 2",
                                        "affine"), ("1 0 0 0 0 0 0 0 0 0 1 0 0 0 0 1", "singular"),
                                       ("1 0 0 x 0 1 0 0 0 0 1 0 0 0 0 1", "parse")])
def test_bad_matrix(tmp_path, value, why):
    p = write(tmp_path, scene_xml(f"""
        <shape type="cube">
            <transform name="to_world">
                <matrix value="{value}"/>
            </transform>
        </shape>"""))
    _raises(p, "<matrix", "matrix", why)


def test_unknown_parameter_warns(tmp_path):
    p = write(tmp_path, scene_xml("""
        <shape type="cube">
            <bsdf type="diffuse">
                <float name="sheen" value="0.5"/>
            </bsdf>
        </shape>"""))
    with pytest.warns(SceneFileWarning) as w:
        s = load_scene(p)
    assert len(w) == 1
    msg = str(w[0].message)
    assert f"{p}:{line_of(p, 'sheen')}:" in msg and "'sheen'" in msg and "diffuse" in msg
    assert s.shapes[0].material == B.diffuse(0.5)


def test_unsupported_materials_and_textures(tmp_path):
    p = write(tmp_path, scene_xml('<shape type="cube"><bsdf type="dielectric"/></shape>'))
    _raises(p, "dielectric", "'dielectric'", "transmissive")
    p = write(tmp_path, scene_xml('<shape type="cube"><bsdf type="null"/></shape>'))
    _raises(p, "null", "null", "area lights")
    p = write(tmp_path, scene_xml("""
        <shape type="cube"><bsdf type="diffuse">
            <texture type="checkerboard" name="reflectance"/>
        </bsdf></shape>"""))
    _raises(p, "checkerboard", "'reflectance'", "texture")
    p = write(tmp_path, scene_xml('<shape type="cube"><bsdf type="roughconductor">'
                                  '<string name="material" value="Unobtainium"/></bsdf></shape>'))
    _raises(p, "Unobtainium", "Unobtainium", "Au")
    p = write(tmp_path, scene_xml('<shape type="cube"><bsdf type="roughplastic">'
                                  '<string name="distribution" value="phong"/></bsdf></shape>'))
    _raises(p, "phong", "phong", "beckmann")


def test_structural_errors(tmp_path):
    p = write(tmp_path, scene_xml('<shape type="cube"/>', version="4.0.0"))
    _raises(p, "<scene", "4.0.0")
    assert load_scene(write(tmp_path, scene_xml('<shape type="cube"/>', version="0.4.0")))
    p = write(tmp_path, scene_xml('<shape type="cube">\n<float name="x" value="1" bad="2"/>'
                                  "</shape>"))
    _raises(p, 'bad="2"', "'bad'")
    p = write(tmp_path, scene_xml('<shape type="cube">\n<srgb name="x" value="1"/></shape>'))
    _raises(p, "srgb", "<srgb>")
    p = write(tmp_path, scene_xml('<shape type="cube"/>\n<shape type="cube" id="a"/>\n'
                                  '<shape type="cube" id="a"/>'))
    with pytest.raises(SceneFileError, match="duplicate id 'a'"):
        load_scene(p)
    p = write(tmp_path, scene_xml('<shape type="sphere">\n<transform name="to_world">'
                                  '<scale x="2"/></transform></shape>'))
    _raises(p, "<transform", "sphere", "uniform")
    p = write(tmp_path, scene_xml('<shape type="cube"/>') + "<oops")
    with pytest.raises(SceneFileError, match=r"scene.xml:\d+: malformed XML"):
        load_scene(p)


def test_approximation_warnings(tmp_path):
    p = write(tmp_path, scene_xml("""
        <shape type="cube"><bsdf type="conductor"/></shape>
        <shape type="rectangle"><bsdf type="null"/><emitter type="area"/></shape>"""))
    with pytest.warns(SceneFileWarning) as w:
        s = load_scene(p)
    msgs = [str(x.message) for x in w]
    assert any(f"{p}:{line_of(p, 'conductor')}:" in m and "approximated" in m for m in msgs)
    assert any(f"{p}:{line_of(p, 'null')}:" in m and "black" in m for m in msgs)
    assert s.shapes[0].material.alpha_u == B.MIN_ALPHA
    p = write(tmp_path, scene_xml("""
        <shape type="obj"><string name="filename" value="m.obj"/></shape>""").replace(
        '<rfilter type="box"/>', ""))
    (tmp_path / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.warns(SceneFileWarning) as w:
        s = load_scene(p)
    msgs = [str(x.message) for x in w]
    assert s.sensor.gaussian_stddev == 0.5  # no <rfilter>: Mitsuba's default, no warning
    assert len(msgs) == 1 and "face_normals" in msgs[0] and f"{p}:{line_of(p, 'obj')}:" in msgs[0]


@pytest.mark.parametrize("rfilter,stddev,warns", [
    ('<rfilter type="box"/>', 0.0, False), ("", 0.5, False),
    ('<rfilter type="gaussian"/>', 0.5, False),
    ('<rfilter type="gaussian"><float name="stddev" value="0.3"/></rfilter>', 0.3, False),
    ('<rfilter type="tent"/>', 0.0, True)])
def test_reconstruction_filters(tmp_path, rfilter, stddev, warns):
    import warnings

    p = write(tmp_path, scene_xml('<shape type="cube"/>').replace('<rfilter type="box"/>',
                                                                 rfilter))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        s = load_scene(p)
    assert s.sensor.gaussian_stddev == stddev
    assert [("replaced by a box" in str(w.message)) for w in caught] == ([True] if warns else [])
    q = tmp_path / "saved.xml"
    save_scene(s, q)
    assert load_scene(q).sensor.gaussian_stddev == stddev
    p = write(tmp_path, scene_xml('<shape type="cube"/>').replace(
        '<rfilter type="box"/>', '<rfilter type="gaussian"><float name="stddev" value="0"/>'
        "</rfilter>"))
    _raises(p, "stddev", "stddev must lie in")


def test_spectrum_emission_is_equal_energy(tmp_path):
    p = write(tmp_path, scene_xml("""
        <shape type="cube"><emitter type="area"><spectrum name="radiance" value="2"/></emitter>
        </shape>
        <shape type="cube"><emitter type="area"><float name="radiance" value="2"/></emitter>
        </shape>"""))
    s = load_scene(p)
    assert s.shapes[1].emitter.radiance == (2.0, 2.0, 2.0)
    assert s.shapes[0].emitter.radiance == pytest.approx((2.4095878, 1.896582, 1.8178322))


# ---------------------------------------------------------------------------------------
# save_scene
# ---------------------------------------------------------------------------------------


def assert_same_scene(a: Scene, b: Scene):
    for f in ("fov", "fov_axis", "width", "height", "spp"):
        assert getattr(a.sensor, f) == getattr(b.sensor, f), f
    np.testing.assert_array_equal(a.sensor.to_world, b.sensor.to_world)
    assert len(a.shapes) == len(b.shapes)
    for x, y in zip(a.shapes, b.shapes):
        assert (x.name, x.rectangle, x.sphere, x.emitter) == (y.name, y.rectangle, y.sphere,
                                                               y.emitter)
        assert x.material == y.material, x.name
        if x.mesh is not None:
            np.testing.assert_allclose(x.mesh.vertices, y.mesh.vertices, rtol=0, atol=1e-12)
            np.testing.assert_array_equal(x.mesh.faces, y.mesh.faces)
    assert a.point_lights == b.point_lights


def builtin_like_scene() -> Scene:
    sensor = Sensor(to_world=T.look_at([0, 1, 5], [0, 0.5, 0], [0, 1, 0]), fov=35.0,
                    fov_axis="y", width=32, height=24, spp=3)
    light_m = T.compose(T.scale([0.5, 0.3, 1]), T.rotate([1, 0, 0], 120), T.translate([0, 2, 0]))
    shapes = (
        Shape(B.two_sided(B.diffuse([0.5, 0.4, 0.3])), mesh=M.rectangle(T.compose(
            T.scale(3), T.rotate([1, 0, 0], -90))), rectangle=True, name="floor"),
        Shape(B.diffuse(0.0), mesh=M.rectangle(light_m).flipped(), rectangle=True,
              emitter=AreaEmitter((4.0, 5.0, 6.0)), name="light"),
        Shape(B.diffuse(0.0), mesh=M.rectangle(T.compose(light_m, T.scale([-1, 1, 1]))),
              rectangle=True, emitter=AreaEmitter(1.5), name="mirrored"),
        Shape(B.rough_conductor(alpha_u=0.1, alpha_v=0.2, eta=[0.2, 0.3, 0.4], k=[3, 2, 1],
                                distribution="beckmann", specular=[0.9, 0.8, 0.7]),
              mesh=M.cube(T.compose(T.rotate([0, 1, 1], 33), T.translate([1, 0.5, 0]))),
              name="cube"),
        Shape(B.rough_plastic(reflectance=[0.1, 0.2, 0.3], alpha=0.3, distribution="ggx",
                              int_ior=1.6, ext_ior=1.1, sample_visible=False),
              sphere=((-1.0, 0.5, 0.25), 0.5), name="ball"),
        Shape(B.rough_plastic(reflectance=[0.1, 0.2, 0.3], alpha=0.3, distribution="ggx",
                              int_ior=1.6, ext_ior=1.1, sample_visible=False),
              sphere=((1.0, 1.5, 0.25), 0.25), emitter=AreaEmitter(2.0), name="ball2"),
        Shape(B.two_sided(B.rough_conductor(alpha=0.05, distribution="ggx")),
              mesh=M.disk(T.translate([0, 0.01, 1]), segments=9), name="disk"),
    )
    return Scene("builtin", sensor, shapes, point_lights=(PointLight((0, 3, 1), (5, 5, 5)),))


def test_save_round_trip(tmp_path):
    scene = builtin_like_scene()
    out = tmp_path / "sub" / "saved.xml"
    out.parent.mkdir()
    save_scene(scene, out)
    assert (out.parent / "meshes").is_dir()
    back = load_scene(out)
    assert back.source == str(out)
    assert_same_scene(scene, back)
    compare_with_mitsuba(out, back)


@pytest.mark.parametrize("name", SCENE_FILES)
def test_save_round_trip_files(tmp_path, name):
    scene = load_scene(SCENES / name)
    save_scene(scene, tmp_path / name)
    back = load_scene(tmp_path / name)
    assert_same_scene(scene, back)
    compare_with_mitsuba(tmp_path / name, back)


# ---------------------------------------------------------------------------------------
# scene files of built-in scenes, checked in (experiments/write_scenes.py)
# ---------------------------------------------------------------------------------------

BUILTIN_FILES = pathlib.Path(__file__).parents[1] / "experiments" / "scenes"
BUILTIN_FILE_NAMES = ["boards", "boards-horizon", "room"]


@pytest.mark.parametrize("name", BUILTIN_FILE_NAMES)
def test_builtin_scene_file_renders_the_same(name):
    """The checked-in file holds the built-in scene (rerun experiments/write_scenes.py after
    changing one) and renders the same image with the same seed."""
    scene, back = builtin_scene(name), load_scene(BUILTIN_FILES / f"{name}.xml")
    assert_same_scene(scene, back)
    cfg = RenderConfig(strategy="power", techniques=("bsdf", "spherical", "parallel"), spp=2,
                       seed=5, resolution=(12, 10))
    ours, theirs = (render(s, cfg, progress=False).image for s in (scene, back))
    np.testing.assert_allclose(theirs, ours, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("name", BUILTIN_FILE_NAMES)
def test_builtin_scene_file_loads_in_mitsuba(name):
    path = BUILTIN_FILES / f"{name}.xml"
    compare_with_mitsuba(path, load_scene(path))


# ---------------------------------------------------------------------------------------
# Numeric attributes and mesh encodings (issue 23)
# ---------------------------------------------------------------------------------------

#: Every numeric attribute form of the XML layer, with `{v}` where a bad value goes.
NUMERIC_FORMS = [
    ('<shape type="cube"><transform name="to_world"><scale x="0.3" y="{v}"/></transform>'
     "</shape>", "<scale"),
    ('<shape type="cube"><transform name="to_world"><scale value="{v}"/></transform></shape>',
     "<scale"),
    ('<shape type="cube"><transform name="to_world"><translate z="{v}"/></transform></shape>',
     "<translate"),
    ('<shape type="cube"><transform name="to_world"><rotate y="1" angle="{v}"/></transform>'
     "</shape>", "<rotate"),
    ('<shape type="cube"><transform name="to_world"><rotate x="{v}" angle="3"/></transform>'
     "</shape>", "<rotate"),
    ('<shape type="cube"><transform name="to_world"><lookat origin="{v}" target="0 0 1"/>'
     "</transform></shape>", "<lookat"),
    ('<shape type="cube"><transform name="to_world"><matrix value="{v}"/></transform></shape>',
     "<matrix"),
    ('<shape type="sphere"><float name="radius" value="{v}"/></shape>', "<float"),
    ('<shape type="sphere"><point name="center" x="1" y="{v}" z="0"/></shape>', "<point"),
    ('<shape type="sphere"><point name="center" value="{v}"/></shape>', "<point"),
    ('<shape type="cube"><bsdf type="diffuse"><rgb name="reflectance" value="{v}"/></bsdf>'
     "</shape>", "<rgb"),
    ('<shape type="cube"><bsdf type="diffuse"><spectrum name="reflectance" value="{v}"/>'
     "</bsdf></shape>", "<spectrum"),
    ('<shape type="cube"><bsdf type="diffuse"><integer name="n" value="{v}"/></bsdf></shape>',
     "<integer"),
]


@pytest.mark.parametrize("bad", ["", " ", ",", "1_0", "0x10", "abc", "1..2", "\u0663"])
@pytest.mark.parametrize("form,tag", NUMERIC_FORMS)
def test_bad_numbers_name_file_line_and_tag(tmp_path, form, tag, bad):
    p = write(tmp_path, scene_xml(form.replace("{v}", bad)))
    with pytest.raises(SceneFileError) as e:
        load_scene(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}:{line_of(p, '<shape')}: {tag}"), msg


def test_bad_number_on_the_command_line_is_one_line_exit_2(tmp_path, capsys):
    from jaxmis.cli import main

    p = write(tmp_path, scene_xml(NUMERIC_FORMS[0][0].replace("{v}", "")))
    assert main(["render", str(p), "--spp", "1", "--out", str(tmp_path / "y.npy")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"{p}:{line_of(p, '<scale')}: <scale> y:" in err, err


def test_point_light_refusal_names_file_line(tmp_path):
    from jaxmis.render.prepare import prepare

    scene = load_scene(SCENES / "box_v3.xml")
    with pytest.raises(ValueError) as e:
        prepare(scene, RenderConfig())
    line = line_of(SCENES / "box_v3.xml", '<emitter type="point">')
    assert str(e.value).startswith(f"{SCENES / 'box_v3.xml'}:{line}: <emitter type='point'>")


TRIANGLES = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0.5\nf 1 2 3\nf 2 4 3\n"


@pytest.mark.parametrize("encoding,newline", [
    ("latin-1", "\n"), ("cp1252", "\r\n"), ("utf-8", "\n"), ("utf-8-sig", "\r\n"),
    ("utf-16", "\n"), ("utf-16", "\r\n"), ("latin-1", "\r")])
def test_obj_encodings_load(tmp_path, encoding, newline):
    text = "# Modèle exporté — café\n" + TRIANGLES + "# fin\n"
    if encoding == "latin-1":
        text = text.replace("—", "-")
    (tmp_path / "m.obj").write_bytes(text.replace("\n", newline).encode(encoding))
    mesh = M.load_mesh(tmp_path / "m.obj")
    np.testing.assert_array_equal(mesh.vertices, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.5]])
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [1, 3, 2]])


def test_latin1_obj_in_a_scene(tmp_path):
    (tmp_path / "m.obj").write_bytes(("# caf\xe9\n" + TRIANGLES).encode("latin-1"))
    p = write(tmp_path, scene_xml("""
        <shape type="obj"><string name="filename" value="m.obj"/>
            <boolean name="face_normals" value="true"/></shape>"""))
    assert load_scene(p).shapes[0].mesh.num_faces == 2


def test_ply_header_encodings_load(tmp_path):
    body = "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
    header = ("ply\nformat ascii 1.0\ncomment créé par l'exportateur\nelement vertex 3\n"
              "property float x\nproperty float y\nproperty float z\nelement face 1\n"
              "property list uchar int vertex_indices\nend_header\n")
    for encoding in ("latin-1", "utf-8-sig"):
        (tmp_path / "m.ply").write_bytes((header + body).replace("\n", "\r\n").encode(encoding))
        np.testing.assert_array_equal(M.load_mesh(tmp_path / "m.ply").faces, [[0, 1, 2]])


def test_undecodable_mesh_refused_naming_the_file(tmp_path):
    p = tmp_path / "m.obj"
    p.write_bytes(TRIANGLES.encode("utf-16-le"))  # no byte-order mark: NUL bytes
    with pytest.raises(ValueError, match=f"{p}: not a text file"):
        M.load_mesh(p)
    p.write_bytes(b"\xff\xfe" + TRIANGLES.encode("utf-16-le")[:-1])  # a cut UTF-16 code unit
    with pytest.raises(ValueError, match=f"{p}: invalid utf-16-le"):
        M.load_mesh(p)
    s = write(tmp_path, scene_xml("""
        <shape type="obj"><string name="filename" value="m.obj"/>
            <boolean name="face_normals" value="true"/></shape>"""))
    with pytest.raises(SceneFileError, match=f"{s}:{line_of(s, 'filename')}: .*m.obj"):
        load_scene(s)


# ---------------------------------------------------------------------------------------
# The file resolver, forward references and parameters (issue 23)
# ---------------------------------------------------------------------------------------

LAYERED = pathlib.Path(__file__).parent / "layouts" / "layered" / "main.xml"


def test_layered_scene_matches_mitsuba():
    """Fragments in include/, meshes named relative to the main file (decoys next to the
    includes), a <path> folder searched first, an emitter referenced before it is declared:
    the meshes and everything else Mitsuba 3 reads."""
    scene = load_scene(LAYERED)
    panel, block = (next(s for s in scene.shapes if s.name == n) for n in ("panel", "block"))
    assert panel.mesh.vertices.min() == pytest.approx(-1.2)  # not include/meshes/panel.obj
    assert block.mesh.vertices.max() == pytest.approx(0.8)  # library/, not ./block.obj
    light = next(s for s in scene.shapes if s.name == "light")
    assert light.emitter == AreaEmitter((9.0, 8.0, 6.0)) and light.material == B.diffuse(0.0)
    assert (scene.sensor.width, scene.sensor.spp) == (24, 16)
    compare_with_mitsuba(LAYERED, scene)


def _tri(path, z):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"v 0 0 {z}\nv 1 0 {z}\nv 0 1 {z}\nf 1 2 3\n")


def _obj_shape(filename):
    return (f'<shape type="obj"><string name="filename" value="{filename}"/>'
            '<boolean name="face_normals" value="true"/></shape>')


def test_resolver_order(tmp_path, monkeypatch):
    """Mitsuba 3.9.1's order, measured: the main file's <path> folders, the latest first,
    then the main file's folder, then the working directory; never the included file's."""
    for folder, z in (("a", 1), ("b", 2), (".", 3), ("sub", 4)):
        _tri(tmp_path / folder / "m.obj", z)
    _tri(tmp_path / "sub" / "only_sub.obj", 5)
    _tri(tmp_path / "cwd" / "only_cwd.obj", 6)
    write(tmp_path, f'<scene version="3.0.0">{_obj_shape("m.obj")}</scene>', "sub/inc.xml")
    monkeypatch.chdir(tmp_path / "cwd")

    def first_z(body):
        p = write(tmp_path, scene_xml(body))
        return [s.mesh.vertices[0, 2] for s in load_scene(p).shapes]

    assert first_z('<path value="a"/><path value="b"/>' + _obj_shape("m.obj")) == [2]
    assert first_z('<path value="b"/><path value="a"/>' + _obj_shape("m.obj")) == [1]
    assert first_z(_obj_shape("m.obj") + '<path value="a"/>') == [1]  # meshes: at the end
    assert first_z('<include filename="sub/inc.xml"/>') == [3]
    assert first_z(_obj_shape("only_cwd.obj")) == [6]
    p = write(tmp_path, scene_xml('<path value="b"/>' + _obj_shape("sub/../nope.obj")))
    msg = _raises(p, "nope", "nope.obj", "not found")
    for folder in (tmp_path / "b", tmp_path, tmp_path / "cwd"):
        assert os.path.join(folder, "sub/../nope.obj") in msg, msg
    p = write(tmp_path, scene_xml('<include filename="sub/only_sub.xml"/>'))
    msg = _raises(p, "only_sub", "<include>", "not found", str(tmp_path / "cwd"))
    p = write(tmp_path, scene_xml('<include filename="sub/inc.xml"/>' +
                                  _obj_shape("only_sub.obj")))
    _raises(p, "only_sub", "only_sub.obj", "not found")  # not next to the including file
    p = write(tmp_path, scene_xml('<path value="nowhere"/><shape type="cube"/>'))
    _raises(p, "nowhere", "<path>", "folder 'nowhere' not found", str(tmp_path / "nowhere"))


def test_path_in_an_included_file_is_ignored_as_in_mitsuba(tmp_path):
    _tri(tmp_path / "sub" / "p" / "deep.obj", 7)
    write(tmp_path, '<scene version="3.0.0"><path value="sub/p"/></scene>', "sub/inc.xml")
    p = write(tmp_path, scene_xml('<include filename="sub/inc.xml"/>' + _obj_shape("deep.obj")))
    with pytest.warns(SceneFileWarning, match=r"inc.xml:1: <path> in an included file is "
                                              "ignored"):
        with pytest.raises(SceneFileError, match="mesh file 'deep.obj' not found"):
            load_scene(p)


def test_include_found_through_path(tmp_path):
    write(tmp_path, '<scene version="3.0.0"><shape type="cube" id="c"/></scene>',
          "lib/parts.xml")
    p = write(tmp_path, scene_xml('<path value="lib"/><include filename="parts.xml"/>'))
    assert [s.name for s in load_scene(p).shapes] == ["c"]


def test_forward_referenced_area_emitter(tmp_path):
    write(tmp_path, '<scene version="3.0.0"><shape type="rectangle" id="lamp">'
                    '<ref id="glow"/></shape></scene>', "inc.xml")
    p = write(tmp_path, scene_xml("""
        <include filename="inc.xml"/>
        <emitter type="area" id="glow"><rgb name="radiance" value="3"/></emitter>"""))
    (lamp,) = load_scene(p).shapes
    assert lamp.emitter == AreaEmitter((3.0, 3.0, 3.0)) and lamp.material == B.diffuse(0.0)
    p = write(tmp_path, scene_xml("""
        <shape type="cube"/>
        <emitter type="area" id="unused"><rgb name="radiance" value="3"/></emitter>"""))
    _raises(p, "unused", "area emitter", "referenced")


def test_scene_parameters_from_the_caller(tmp_path, capsys):
    from jaxmis.cli import main
    from jaxmis.render.command import load_any_scene

    scene = load_any_scene(str(LAYERED), {"res": "10", "spp": "3"})
    assert (scene.sensor.width, scene.sensor.spp) == (10, 3)
    out = str(tmp_path / "y.npy")
    assert main(["render", str(LAYERED), "-D", "res=ten", "--out", out]) == 2
    err = capsys.readouterr().err.strip()
    camera = LAYERED.parent / "include" / "camera.xml"
    assert "\n" not in err and f"{camera}:{line_of(camera, 'width')}:" in err, err
    assert main(["render", "veach", "-D", "res=10", "--out", out]) == 2
    assert "-D" in capsys.readouterr().err
    assert main(["render", str(LAYERED), "-D", "res", "--out", out]) == 2
    assert "NAME=VALUE" in capsys.readouterr().err


@pytest.mark.parametrize("integrator,expect", [
    ('<integrator type="direct"/>', None),
    ('<integrator type="direct"><integer name="emitter_samples" value="1"/>'
     '<integer name="bsdf_samples" value="1"/></integrator>', None),
    ('<integrator type="path"><integer name="max_depth" value="2"/></integrator>', None),
    ('<integrator type="direct"><integer name="emitter_samples" value="4"/></integrator>',
     "emitter_samples=4, bsdf_samples=1 are not applied"),
    ('<integrator type="direct"><integer name="shading_samples" value="2"/></integrator>',
     "emitter_samples=2, bsdf_samples=2"),
    ('<integrator type="direct"><integer name="emitter_samples" value="0"/>'
     '<integer name="bsdf_samples" value="0"/></integrator>', "only the emitters seen"),
    ('<integrator type="path"><integer name="max_depth" value="5"/></integrator>', None),
    ('<integrator type="path"/>', None),
    ('<integrator type="volpath"/>', "rendering direct illumination"),
])
def test_integrator_is_honoured_or_reported(tmp_path, integrator, expect):
    import warnings

    from jaxmis.render.scene import PathIntegrator

    p = write(tmp_path, scene_xml(integrator + '\n<shape type="cube"/>'))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        scene = load_scene(p)
    msgs = [str(w.message) for w in caught]
    if 'type="path"' in integrator:  # kept for the render (Mitsuba's defaults -1 and 5)
        depth = 5 if 'value="5"' in integrator else 2 if 'value="2"' in integrator else -1
        assert scene.integrator == PathIntegrator(depth, 5)
    else:
        assert scene.integrator is None
    if expect is None:
        assert msgs == []
    else:
        assert len(msgs) == 1 and "\n" not in msgs[0], msgs
        assert msgs[0].startswith(f"{p}:{line_of(p, '<integrator')}: ") and expect in msgs[0]


@pytest.mark.parametrize("sampler", ["ldsampler", "multijitter", "stratified", "orthogonal"])
def test_non_independent_sampler_warns(tmp_path, sampler):
    """jaxmis draws independent samples: a file asking for another sampler renders the same
    expected image with independent noise, and is told so (Mitsuba's QMC noise at equal spp
    can be far lower: veach_v05 with `ldsampler` was 12x lower in relMSE at 64 spp)."""
    p = write(tmp_path, scene_xml('<shape type="cube"/>').replace(
        "<film", f'<sampler type="{sampler}"><integer name="sample_count" value="8"/>'
        "</sampler>\n<film"))
    with pytest.warns(SceneFileWarning) as w:
        s = load_scene(p)
    msgs = [str(x.message) for x in w]
    assert len(msgs) == 1 and f"{p}:{line_of(p, sampler)}:" in msgs[0]
    assert "independent samples" in msgs[0] and repr(sampler) in msgs[0]
    assert s.sensor.spp == 8

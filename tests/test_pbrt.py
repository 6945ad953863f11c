"""pbrt-v3 scene files (`jaxmis.scenefile.pbrt`): pbrt's conventions checked from its own
formulas (camera rays, triangle orientation, roughness remapping), the file rendered by jaxmis
against Mitsuba 3 rendering its `save_scene` export, and bad input naming file:line."""

import math
import pathlib
import textwrap
import warnings

import numpy as np
import pytest

from jaxmis.geometry.camera import PerspectiveCamera
from jaxmis.mitsuba import SceneFileError, SceneFileWarning, save_scene
from jaxmis.render import bsdf as B
from jaxmis.render.render import RenderConfig
from jaxmis.scenefile.pbrt import load_pbrt, roughness_to_alpha

BOX = pathlib.Path(__file__).parent / "layouts" / "pbrt" / "box.pbrt"


def test_box_loads_with_its_include_and_integrator():
    pbrt = load_pbrt(BOX)
    scene = pbrt.scene
    assert pbrt.options == {"strategy": "optimal", "light_selection": "uniform",
                            "techniques": ("bsdf", "area"), "spp": 8}
    assert RenderConfig(**pbrt.options).strategy.name == "optimal"
    assert len(scene.shapes) == 7 and (scene.sensor.width, scene.sensor.height) == (32, 24)
    white, glossy, light = scene.shapes[0], scene.shapes[3], scene.shapes[5]
    assert white.material == B.two_sided(B.diffuse((0.7, 0.68, 0.65)))
    assert glossy.material == B.two_sided(B.rough_plastic(
        distribution="ggx", alpha=0.05, reflectance=0.0, specular=1.0, int_ior=1.5,
        ext_ior=1.0))
    metal = scene.shapes[4].material
    assert metal.alpha_u == pytest.approx(roughness_to_alpha(0.2))  # remapped by default
    # the light's normal follows its shading normals N (downwards), the back wall's winding
    np.testing.assert_allclose(light.mesh.face_normals(), [[0, -1, 0]] * 2, atol=1e-12)
    np.testing.assert_allclose(scene.shapes[1].mesh.face_normals(), [[0, 0, 1]] * 2)
    assert light.emitter.radiance == (9.0, 8.0, 6.0)
    assert scene.shapes[6].emitter.radiance == (4.0, 6.0, 12.0)  # L times scale
    assert scene.shapes[6].sphere == ((0.7, 1.5, 0.4), 0.08)


def _pbrt_ray(eye, target, up, fov, width, height, px, py):
    """pbrt-v3's PerspectiveCamera ray through raster point (px, py), from its definitions:
    camera-to-world columns (cross(up, d), cross(d, cross(up, d)), d), screen window
    [-aspect, aspect] x [-1, 1] (fov on the shorter axis), raster y downwards."""
    d = np.subtract(target, eye) / np.linalg.norm(np.subtract(target, eye))
    right = np.cross(up, d) / np.linalg.norm(np.cross(up, d))
    new_up = np.cross(d, right)
    aspect = width / height
    sx = -aspect + 2 * aspect * px / width if aspect > 1 else -1 + 2 * px / width
    sy = 1 - 2 * py / height if aspect > 1 else 1 / aspect - 2 / aspect * py / height
    t = math.tan(math.radians(fov) / 2)
    w = sx * t * right + sy * t * new_up + d
    return w / np.linalg.norm(w)


@pytest.mark.parametrize("size", [(32, 24), (24, 32)])
def test_camera_rays_follow_pbrt(tmp_path, size):
    width, height = size
    (tmp_path / "c.pbrt").write_text(textwrap.dedent(f"""\
        Film "image" "integer xresolution" {width} "integer yresolution" {height}
        LookAt 1 2 3  0.2 0.5 -1  0 1 0.3
        Camera "perspective" "float fov" 50
        WorldBegin
        Shape "sphere"
        WorldEnd
        """))
    s = load_pbrt(tmp_path / "c.pbrt").scene.sensor
    cam = PerspectiveCamera(s.width, s.height, s.fov, s.fov_axis, s.to_world)
    pixels = np.array([0, width - 1, width * height - 1, width * (height // 2) + 3])
    _, dirs = cam.generate_rays(pixels, np.full((4, 2), 0.5))
    for pixel, got in zip(pixels, np.asarray(dirs)):
        want = _pbrt_ray((1, 2, 3), (0.2, 0.5, -1), (0, 1, 0.3), 50, width, height,
                         pixel % width + 0.5, pixel // width + 0.5)
        np.testing.assert_allclose(got, want, atol=2e-6)


def test_transform_forms_and_orientation(tmp_path):
    """`Transform` is given column by column; without N a mirroring transform or
    ReverseOrientation flips the geometric normal (pbrt-v3's Triangle)."""
    tri = 'Shape "trianglemesh" "integer indices" [0 1 2] "point P" [0 0 0 1 0 0 0 1 0]'
    (tmp_path / "t.pbrt").write_text(textwrap.dedent(f"""\
        LookAt 0 0 5  0 0 0  0 1 0
        Camera "perspective"
        WorldBegin
        AttributeBegin
          Transform [1 0 0 0  0 1 0 0  0 0 1 0  2 3 4 1]
          {tri}
        AttributeEnd
        AttributeBegin
          Scale 1 1 -1
          {tri}
        AttributeEnd
        AttributeBegin
          ReverseOrientation
          {tri}
        AttributeEnd
        AttributeBegin
          ConcatTransform [0 1 0 0  -1 0 0 0  0 0 1 0  0 0 0 1]
          {tri}
        AttributeEnd
        WorldEnd
        """))
    shapes = load_pbrt(tmp_path / "t.pbrt").scene.shapes
    np.testing.assert_allclose(shapes[0].mesh.vertices[0], [2, 3, 4])
    normals = [s.mesh.face_normals()[0] for s in shapes]
    np.testing.assert_allclose(normals[0], [0, 0, 1])
    # Scale 1 1 -1 leaves the z = 0 triangle in place but swaps handedness: flipped
    np.testing.assert_allclose(normals[1], [0, 0, -1])
    np.testing.assert_allclose(normals[2], [0, 0, -1])
    np.testing.assert_allclose(shapes[3].mesh.vertices[1], [0, 1, 0], atol=1e-12)  # x -> y


def test_roughness_to_alpha_is_pbrts_polynomial():
    assert roughness_to_alpha(1.0) == pytest.approx(1.62142)  # log 1 = 0
    assert roughness_to_alpha(1e-5) == roughness_to_alpha(1e-3)  # clamped below 1e-3
    rs = np.geomspace(1e-3, 1, 50)
    assert np.all(np.diff([roughness_to_alpha(r) for r in rs]) > 0)


@pytest.mark.parametrize("text,where,why", [
    ('Camera "orthographic"\nWorldBegin\nShape "sphere"\nWorldEnd', 1, "orthographic"),
    ('Camera "perspective"\nWorldBegin\nShape "cylinder"\nWorldEnd', 3, "'cylinder'"),
    ('Camera "perspective"\nWorldBegin\nMaterial "glass"\nShape "sphere"\nWorldEnd', 3,
     "'glass'"),
    ('Camera "perspective"\nWorldBegin\nNamedMaterial "nope"\nWorldEnd', 3, "'nope'"),
    ('Camera "perspective"\nWorldBegin\nInclude "missing.pbrt"\nWorldEnd', 3, "missing.pbrt"),
    ('Camera "perspective"\nWorldBegin\nLightSource "point"\nWorldEnd', 3, "LightSource"),
    ('Integrator "opti_path" "string heuristic" "naive" "integer BSDF" 1\n'
     'Camera "perspective"\nWorldBegin\nShape "sphere"\nWorldEnd', 1, "'naive'"),
    ('Integrator "opti_path" "integer BSDF" 2 "integer Li" 1\n'
     'Camera "perspective"\nWorldBegin\nShape "sphere"\nWorldEnd', 1, "'BSDF' = 2"),
    ('Integrator "opti_path" "integer BSDF" 1 "string lightsamplestrategy" "spatial"\n'
     'Camera "perspective"\nWorldBegin\nShape "sphere"\nWorldEnd', 1, "'spatial'"),
    ('Integrator "opti_path" "integer BSDF" 1 "integer spatial-SP" 1\n'
     'Camera "perspective"\nWorldBegin\nShape "sphere"\nWorldEnd', 1, "'spatial-SP'"),
    ('Integrator "bdpt"\nCamera "perspective"\nWorldBegin\nShape "sphere"\nWorldEnd', 1,
     "'bdpt'"),
    ('Camera "perspective"\nWorldBegin\nAttributeBegin\nShape "sphere"\nWorldEnd', 3,
     "never closed"),
    ('Camera "perspective"\nWorldBegin\nTranslate 1 x 2\nWorldEnd', 3, "3 finite numbers"),
    ('Camera "perspective" "float fov" [ 40\nWorldBegin\nWorldEnd', 1, "unterminated"),
])
def test_bad_input_names_file_line(tmp_path, text, where, why):
    p = tmp_path / "bad.pbrt"
    p.write_text(text + "\n")
    with pytest.raises(SceneFileError) as e, warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneFileWarning)  # maxdepth 5: tested elsewhere
        load_pbrt(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}:{where}: ") and why in msg, msg


def test_plastic_with_diffuse_warns(tmp_path):
    p = tmp_path / "p.pbrt"
    p.write_text('Camera "perspective"\nWorldBegin\nMaterial "plastic"\nShape "sphere"\n'
                 "WorldEnd\n")
    with pytest.warns(SceneFileWarning, match=r"p.pbrt:3: .*plastic.*approximated"):
        load_pbrt(p)


def test_cli_renders_a_pbrt_file(tmp_path):
    from jaxmis.render.command import load_any_scene

    scene = load_any_scene(str(BOX))
    assert [s.name for s in scene.shapes] == [s.name for s in load_pbrt(BOX).scene.shapes]
    with pytest.raises(ValueError, match="-D"):
        load_any_scene(str(BOX), {"x": "1"})


def test_renders_as_mitsuba_renders_its_export(tmp_path):
    """jaxmis's render of the pbrt file against Mitsuba 3's render of its `save_scene`
    export: image means within 1 % and 8x8 blocks within 4 sigma (the helpers of
    test_mitsuba_render)."""
    mi_render = pytest.importorskip("test_mitsuba_render")
    from jaxmis.render.render import RenderConfig, render

    scene = load_pbrt(BOX).scene
    save_scene(scene, tmp_path / "box.xml")
    ref = mi_render._mitsuba_batches(tmp_path / "box.xml", 512)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneFileWarning)
        jx = np.stack([np.asarray(render(scene, RenderConfig(
            strategy="power", techniques=("bsdf", "area"), spp=128, seed=b),
            progress=False).image, np.float64) for b in range(mi_render.BATCHES)])
    rel = jx.mean() / ref.mean() - 1
    assert abs(rel) < 0.01, f"image mean {100 * rel:+.2f} %"
    mi_render.assert_blocks_match("box.pbrt", jx, ref)


def test_per_technique_light_selection_maps_to_technique_at_selection(tmp_path):
    p = tmp_path / "o.pbrt"
    p.write_text('Integrator "opti_path" "integer maxdepth" 1 "string heuristic" "power"\n'
                 '  "integer BSDF" 1 "integer uniform-Li" 1 "integer power-SP" 1\n'
                 'Camera "perspective"\nWorldBegin\nShape "sphere"\nWorldEnd\n')
    options = load_pbrt(p).options
    assert options["techniques"] == ("bsdf", "area@uniform", "spherical@power")
    assert RenderConfig(**options).techniques == options["techniques"]


@pytest.mark.parametrize("integrator,max_depth", [
    ('Integrator "path" "integer maxdepth" [ 3 ]', 4),  # pbrt's bounces + 1 = Mitsuba's
    ('Integrator "opath" "integer maxdepth" [ 1 ] "integer SS" 1', None),  # direct
    ('Integrator "directlighting" "integer maxdepth" [ 4 ]', None),
    ("", 6),  # pbrt-v3's default: path, maxdepth 5
])
def test_integrator_depth_maps_to_the_path_tracer(tmp_path, integrator, max_depth):
    from jaxmis.mitsuba import load_scene

    p = tmp_path / "d.pbrt"
    p.write_text(f'{integrator}\nCamera "perspective"\nWorldBegin\nShape "sphere"\nWorldEnd\n')
    scene = load_pbrt(p).scene
    assert (scene.integrator.max_depth if scene.integrator else None) == max_depth
    save_scene(scene, tmp_path / "d.xml")  # the export keeps it, for Mitsuba
    assert load_scene(tmp_path / "d.xml").integrator == scene.integrator


def test_cli_applies_the_integrator_options(tmp_path, monkeypatch):
    """`jaxmis render FILE.pbrt` renders with the strategy, techniques and light selection
    the file's optimal-MIS integrator maps to; the command line's choices win."""
    from jaxmis.cli import main
    from jaxmis.render import command

    class Started(Exception):
        pass

    def capture(scene, config, **kwargs):
        raise Started(config)

    monkeypatch.setattr(command, "render", capture)
    for extra, strategy, techniques in (([], "optimal", ("bsdf", "area")),
                                        (["--strategy", "power", "--techniques", "bsdf"],
                                         "power", ("bsdf",))):
        with pytest.raises(Started) as started:
            main(["render", str(BOX), "--quiet", *extra, "--out", str(tmp_path / "o.npy")])
        config = started.value.args[0]
        assert (config.strategy.name, config.techniques, config.light_selection) == (
            strategy, techniques, "uniform")

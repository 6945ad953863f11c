"""The Python API: `RenderConfig` checks every field as the command line checks its option
(same check objects, same words), the package's public surface and the README's example
(run here, so it cannot rot), the sidecar's code version and scene digests, and the command
line's help and warnings."""

import hashlib
import math
import re
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pytest

import jaxmis
from jaxmis.cli import main
from jaxmis.estimators import Fan, Optimal, OptimalProgressive, Power
from jaxmis.render.builtin import BUILTIN_SCENES

ROOT = Path(__file__).parent.parent
SCENES = Path(__file__).parent / "scenes"

# (field, Python value, option, command-line text)
REFUSED = [
    ("seed", -1, "--seed", "-1"),
    ("seed", 2**64, "--seed", str(2**64)),  # used to give seed 0's image, bit for bit
    ("seed", 2**63, "--seed", str(2**63)),
    ("spp", 0, "--spp", "0"),
    ("spp", 2.5, "--spp", "2.5"),  # used to fail inside JAX
    ("time_budget", 0.0, "--time", "0"),
    ("time_budget", math.nan, "--time", "nan"),
    ("time_budget", math.inf, "--time", "inf"),
    ("resolution", (0, 4), "--resolution", "0x4"),
    ("resolution", (4, 65537), "--resolution", "4x65537"),
    ("max_nonfinite", 1.5, "--max-nonfinite", "1.5"),
    ("max_nonfinite", -0.1, "--max-nonfinite", "-0.1"),
    ("selection_training", 0, "--selection-training", "0"),
    ("selection_tile", 0, "--selection-tile", "0"),
    ("selection_floor", 0.0, "--selection-floor", "0"),
    ("selection_floor", 2.0, "--selection-floor", "2"),
    ("max_depth", 0, "--max-depth", "0"),
    ("max_depth", -2, "--max-depth", "-2"),
    ("rr_depth", 0, "--rr-depth", "0"),
    ("optimal_depth", -1, "--optimal-depth", "-1"),
]
# (strategy, option, command-line text): the renderer's limits on strategy parameters
REFUSED_STRATEGIES = [
    (Power(beta=2000.0), "--beta", "2000"),
    (Optimal(beta=1e4), "--beta", "1e4"),
    (Fan(ridge=1e300), "--ridge", "1e300"),
]


def expected_part(message: str) -> str:
    """'expected ...' of a check's message (the value after ', got' is quoted on the
    command line, where it is text; a resolution is `WxH` there, `(width, height)` here)."""
    match = re.search(r"expected (.*), got ", message)
    assert match, message
    return re.sub(r"^(WxH|\(width, height\)) ", "RESOLUTION ", match.group(1))


def cli_error(capsys, argv) -> str:
    status = main([str(a) for a in argv])
    err = capsys.readouterr().err.splitlines()
    assert status == 2 and len(err) == 1, (status, err)
    return err[0]


@pytest.mark.parametrize("name, value, option, text", REFUSED,
                         ids=[f"{r[0]}={r[3]}" for r in REFUSED])
def test_config_refuses_what_the_cli_refuses(tmp_path, capsys, name, value, option, text):
    with pytest.raises(ValueError) as info:
        jaxmis.RenderConfig(**{name: value})
    message = str(info.value)
    assert message.startswith(f"{name}: expected "), message
    extra = ["--light-selection", "trained"] if name.startswith("selection_") else []
    line = cli_error(capsys, ["render", "veach", "--out", tmp_path / "x.npy", *extra,
                              option, text])
    assert line.startswith(f"jaxmis render: argument {option}: expected "), line
    assert expected_part(line) == expected_part(message), (line, message)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("strategy, option, text", REFUSED_STRATEGIES,
                         ids=[r[1] + "=" + r[2] for r in REFUSED_STRATEGIES])
def test_config_refuses_strategy_parameters_as_the_cli(tmp_path, capsys, strategy, option,
                                                       text):
    with pytest.raises(ValueError, match=rf"strategy '{strategy.name}': ") as info:
        jaxmis.RenderConfig(strategy=strategy)
    line = cli_error(capsys, ["render", "veach", "--strategy", strategy.name, "--out",
                              tmp_path / "x.npy", option, text])
    assert expected_part(line) == expected_part(str(info.value)), (line, str(info.value))


@pytest.mark.parametrize("fields, match", [
    (dict(tile_pixels=0), r"tile_pixels: expected an integer in \[1, "),
    (dict(devices=1.0), r"devices: expected an integer in \[1, "),
    (dict(threads=0), r"threads: expected an integer in \[1, "),
    (dict(intersect="gpu"), r"intersect: expected one of auto, kernel, embree, got 'gpu'"),
    (dict(light_selection="best"), r"light_selection: expected one of uniform, .*'best'"),
    (dict(layers="yes"), r"layers: expected True or False, got 'yes'"),
    (dict(camera_jitter=0), r"camera_jitter: expected True or False, got 0"),
    (dict(seed=True), r"seed: expected an integer in \[0, \d+\], got True"),
    (dict(resolution=(4.0, 4)), r"resolution: expected \(width, height\) with sides in"),
    (dict(resolution=16), r"resolution: expected \(width, height\)"),
    (dict(techniques=""), r"techniques: expected technique names"),
    (dict(techniques=("bsdf", 3)), r"techniques: expected technique names"),
    (dict(strategy=object()), r"strategy: expected a jaxmis.estimators.Strategy"),
    (dict(strategy="magic"), r"strategy 'magic': expected one of balance, "),
    (dict(spp=4, time_budget=1.0), r"give spp or time_budget, not both"),
    (dict(strategy="fan", spp=6), r"multiple of the batch size"),
])
def test_config_fields_without_an_option(fields, match):
    with pytest.raises(ValueError, match=match):
        jaxmis.RenderConfig(**fields)


def test_config_normalizes_its_fields():
    config = jaxmis.RenderConfig(strategy="optimal-progressive", techniques="bsdf, area",
                                 seed=np.int64(3), spp=np.int32(4), resolution=[8, 6],
                                 time_budget=None, max_nonfinite=np.float32(0.5))
    assert config.strategy == OptimalProgressive()
    assert config.techniques == ("bsdf", "area")
    assert jaxmis.RenderConfig(techniques="bsdf").techniques == ("bsdf",)  # not b, s, d, f
    assert (config.seed, config.spp, config.resolution) == (3, 4, (8, 6))
    assert type(config.seed) is int and type(config.spp) is int
    assert type(config.max_nonfinite) is float
    assert config == jaxmis.RenderConfig(strategy=OptimalProgressive(),
                                         techniques=("bsdf", "area"), seed=3, spp=4,
                                         resolution=(8, 6), max_nonfinite=0.5)


def test_public_surface():
    import jaxmis.render.render as driver
    from jaxmis.render.command import load_any_scene
    from jaxmis.render.output import write_render

    assert jaxmis.render_scene is driver.render and callable(jaxmis.render_scene)
    assert jaxmis.RenderConfig is driver.RenderConfig
    assert jaxmis.load_scene is load_any_scene and jaxmis.write_render is write_render
    assert set(jaxmis.__all__) <= set(dir(jaxmis))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        jaxmis.nope  # noqa: B018


def test_render_module_renders_when_called():
    """`from jaxmis.render import render` gives the driver's module (its functions and the
    tests' monkeypatching stay reachable); calling it renders."""
    from jaxmis.render import render

    assert render.RenderConfig is jaxmis.RenderConfig and callable(render)
    config = jaxmis.RenderConfig(spp=1, resolution=(4, 3))
    scene = jaxmis.load_scene("veach")
    called = render(scene, config, progress=False)
    np.testing.assert_array_equal(called.image,
                                  render.render(scene, config, progress=False).image)
    assert called.image.shape == (3, 4, 3)


def readme_example() -> str:
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Python"):]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_readme_example_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    exec(compile(readme_example(), "README.md", "exec"), {})
    printed = capsys.readouterr().out
    assert printed == "(24, 32, 3) ['alpha', 'nonfinite', 'variance'] 8\n", \
        printed
    assert sorted(p.name for p in tmp_path.iterdir()) == ["veach.exr", "veach.exr.json"]


def tiny_scene_file(folder: Path) -> Path:
    """A scene file with an included part and an OBJ mesh, 4 x 4 pixels."""
    shutil.copy(SCENES / "pyramid.obj", folder / "pyramid.obj")
    (folder / "part.xml").write_text(textwrap.dedent("""\
        <scene version="3.0.0">
            <shape type="obj"><string name="filename" value="pyramid.obj"/>
                <boolean name="face_normals" value="true"/>
                <transform name="to_world"><translate value="0 -1 4"/></transform></shape>
        </scene>"""))
    path = folder / "scene.xml"
    path.write_text(textwrap.dedent("""\
        <scene version="3.0.0">
            <sensor type="perspective"><float name="fov" value="60"/>
                <film type="hdrfilm"><integer name="width" value="4"/>
                    <integer name="height" value="4"/><rfilter type="box"/></film></sensor>
            <include filename="part.xml"/>
            <shape type="rectangle"><emitter type="area"/>
                <transform name="to_world"><translate value="0 2 4"/></transform></shape>
        </scene>"""))
    return path


def test_sidecar_records_code_and_scene_digests(tmp_path):
    path = tiny_scene_file(tmp_path)
    config = jaxmis.RenderConfig(spp=1)
    stats = jaxmis.render_scene(jaxmis.load_scene(str(path)), config, progress=False).stats
    assert stats["scene_file_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    code = stats["code"]
    assert code["version"] == "0.1.0"
    assert code["git_commit"] is None or re.fullmatch(r"[0-9a-f]{40}", code["git_commit"])
    assert re.fullmatch(r"[0-9a-f]{64}", stats["scene_digest"])
    assert "leave out compile_seconds" in stats["timing_note"]
    # the digest covers the mesh an included file names; the scene file's own does not
    obj = tmp_path / "pyramid.obj"
    obj.write_text(obj.read_text().replace("v 0 1.6 0", "v 0 1.7 0"))  # the apex
    again = jaxmis.render_scene(jaxmis.load_scene(str(path)), config, progress=False).stats
    assert again["scene_file_sha256"] == stats["scene_file_sha256"]
    assert again["scene_digest"] != stats["scene_digest"]
    assert again["code"] == code


def test_help_lists_every_builtin_scene_and_says_what_time_counts(capsys):
    assert main(["render", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    scenes = re.search(r"built-in scene name \(([^)]*)\)", text).group(1)
    assert scenes.split(", ") == list(BUILTIN_SCENES)
    assert "compilation, on a discarded pass first, is not counted" in text


@pytest.mark.filterwarnings("always::jaxmis.mitsuba.SceneFileWarning")
def test_cli_warnings_are_one_line(tmp_path, capsys):
    """A scene-file warning prints as one line naming the file and line (no source line of
    jaxmis after it); the refusal that follows is the last line."""
    path = tmp_path / "scene.xml"
    path.write_text('<scene version="3.0.0">\n<sensor type="perspective"/>\n<shape type="cube">'
                    '\n<bsdf type="diffuse">\n<float name="sheen" value="0.5"/>\n</bsdf>'
                    '</shape>\n</scene>\n')
    status = main(["render", str(path), "--out", str(tmp_path / "x.npy")])
    err = capsys.readouterr().err.splitlines()
    assert status == 2
    *warned, refusal = err
    assert all(line.startswith(f"jaxmis render: warning: {path}:") for line in warned), err
    assert any(line.startswith(f"jaxmis render: warning: {path}:5: ") and "'sheen'" in line
               for line in warned), err
    assert refusal.startswith("jaxmis render: ") and "no lights" in refusal, err

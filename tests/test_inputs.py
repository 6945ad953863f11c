"""Bad input to the command line and the scene loader: refused before any work, with one line
naming the option or file:line, exit status 2 and no file left behind; interrupts (SIGINT,
SIGTERM) end a render with status 130 / 143 and no output."""

import json
import os
import pathlib
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

from jaxmis.cli import main
from jaxmis.mitsuba import SceneFileError, load_scene

ROOT = pathlib.Path(__file__).parent.parent
SCENES = pathlib.Path(__file__).parent / "scenes"
TOY = ROOT / "experiments" / "toy_far.json"
TINY = ["--resolution", "4x4", "--spp", "1", "--quiet"]


def run_cli(capsys, argv):
    """`main(argv)`'s status and its stderr lines."""
    status = main([str(a) for a in argv])
    return status, capsys.readouterr().err.splitlines()


def refused(capsys, argv, *needles):
    status, err = run_cli(capsys, argv)
    assert status == 2 and len(err) == 1, (status, err)
    for needle in needles:
        assert needle in err[0], err[0]
    assert "Traceback" not in err[0]
    return err[0]


# --------------------------------------------------------------------------- render options


@pytest.mark.parametrize("option, value, expected", [
    ("--beta", "nan", "--beta: expected a number in (0, 1000], got 'nan'"),
    ("--beta", "-3", "--beta: expected a number in (0, 1000]"),
    ("--beta", "inf", "--beta: expected a number in (0, 1000]"),
    ("--ridge", "nan", "--ridge: expected a number in [0, 1e+30]"),
    ("--ridge", "-1", "--ridge: expected a number in [0, 1e+30]"),
    ("--ridge", "1e300", "--ridge: expected a number in [0, 1e+30]"),
    ("--cutoff", "nan", "--cutoff: expected a number in (0, 1]"),
    ("--cutoff", "0", "--cutoff: expected a number in (0, 1]"),
    ("--cutoff", "1.5", "--cutoff: expected a number in (0, 1]"),
    ("--update", "0", "--update: expected an integer in [1, "),
    ("--update", "1.5", "--update: expected an integer"),
    ("--train-spp", "0", "--train-spp: expected an integer in [1, "),
    ("--fan-batch", "-2", "--fan-batch: expected an integer in [1, "),
    ("--spp", "0", "--spp: expected an integer in [1, "),
    ("--time", "0", "--time: expected a finite number > 0"),
    ("--time", "nan", "--time: expected a finite number > 0"),
    ("--seed", "-1", "--seed: expected an integer in [0, "),
    ("--seed", str(2**64), "--seed: expected an integer in [0, "),
    ("--resolution", "0x4", "--resolution: expected WxH with sides in [1, 65536]"),
    ("--resolution", "4x", "--resolution: expected WxH"),
    ("--techniques", "bsdf,laser", "--techniques: unknown technique"),
    ("--strategy", "magic", "--strategy: invalid choice"),
])
def test_render_options(tmp_path, capsys, option, value, expected):
    argv = ["render", "veach", "--out", tmp_path / "x.exr", option, value]
    line = refused(capsys, argv, expected)
    assert line.startswith("jaxmis render: argument ")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("out, expected", [
    ("x.txt", "x.txt: unsupported image format (expected .exr, .npy or .png)"),
    ("x", "unsupported image format"),
    (".", "expected a file name, got the folder"),
    ("file.npy/x.npy", "is not a writable folder"),
])
def test_render_output_refused(tmp_path, capsys, out, expected):
    (tmp_path / "file.npy").write_bytes(b"")
    os.chdir(tmp_path)
    refused(capsys, ["render", "veach", "--out", out], "--out", expected)
    assert [p.name for p in tmp_path.iterdir()] == ["file.npy"]


def test_scene_errors_through_the_cli(tmp_path, capsys):
    scene = tmp_path / "bad.xml"
    scene.write_text((SCENES / "box_area_v3.xml").read_text().replace(
        'value="$light_radiance"', 'value="-1 1 1"').replace(
        "box_materials.xml", str(SCENES / "box_materials.xml")))
    line = refused(capsys, ["render", scene, *TINY, "--out", tmp_path / "x.exr"],
                   f"{scene}:", "radiance", "must lie in [0,")
    assert "shape 3 <shape type='rectangle' id='light'>" in line
    assert [p.name for p in tmp_path.iterdir()] == ["bad.xml"]
    refused(capsys, ["render", tmp_path / "missing.xml", "--out", tmp_path / "x.exr"],
            "scene file not found")


# --------------------------------------------------------------------------- scene files


def write(tmp_path, body, name="scene.xml"):
    path = tmp_path / name
    path.write_text(f"""<scene version="3.0.0">
    <sensor type="perspective"><float name="fov" value="40"/>
        <film type="hdrfilm"><integer name="width" value="8"/>
            <integer name="height" value="8"/><rfilter type="box"/></film></sensor>
{textwrap.dedent(body)}
</scene>
""")
    return path


def load_error(path, marker) -> str:
    """The message of `load_scene(path)`'s error, checked to start with file:line of the
    first line containing `marker`."""
    line = next(i for i, text in enumerate(path.read_text().splitlines(), 1) if marker in text)
    with pytest.raises(SceneFileError) as info:
        load_scene(path)
    message = str(info.value)
    assert message.startswith(f"{path}:{line}: "), message
    return message


LIGHT = '<shape type="rectangle" id="lamp"><emitter type="area">{}</emitter></shape>'


@pytest.mark.parametrize("body, marker, expected", [
    (LIGHT.format('<rgb name="radiance" value="nan 1 1"/>'), "radiance", "non-finite value"),
    (LIGHT.format('<rgb name="radiance" value="1 -1 1"/>'), "radiance",
     "<emitter type='area'> of shape 0 <shape type='rectangle' id='lamp'>: 'radiance' must "
     "lie in [0, 1e+18]"),
    (LIGHT.format('<float name="radiance" value="inf"/>'), "radiance", "non-finite value"),
    (LIGHT.format('<float name="radiance" value="1e30"/>'), "radiance", "must lie in [0, 1e+18]"),
    ('<shape type="cube"><bsdf type="roughconductor"><float name="alpha" value="0"/></bsdf>'
     "</shape>", "alpha", "roughness must be positive (for a smooth surface use 'conductor')"),
    ('<shape type="cube"><bsdf type="roughplastic"><float name="alpha" value="-1"/></bsdf>'
     "</shape>", "alpha", "(the BSDF of shape 0 <shape type='cube'>)"),
    ('<shape type="cube"><bsdf type="roughplastic"><float name="int_ior" value="inf"/></bsdf>'
     "</shape>", "int_ior", "non-finite value"),
    ('<shape type="cube"><bsdf type="roughplastic"><float name="int_ior" value="1.5"/>'
     '<float name="ext_ior" value="1.5"/></bsdf></shape>', "<bsdf",
     "rough_plastic: the IORs must be positive and differ"),
    ('<shape type="cube"><bsdf type="diffuse"><rgb name="reflectance" value="0.5 -0.1 0"/>'
     "</bsdf></shape>", "reflectance", "'reflectance' must lie in [0, 1e+18]"),
    ('<shape type="cube" id="big"><transform name="to_world"><scale value="1e19"/></transform>'
     "</shape>", '"big"', "shape 0 <shape type='cube' id='big'>: coordinates beyond 1e+18"),
    ('<shape type="cube"><transform name="to_world"><scale value="1e200"/>'
     '<scale value="1e200"/></transform></shape>', "to_world", "transform overflows"),
    ('<shape type="cube"/><shape type="rectangle"><emitter type="area"/>'
     '<transform name="to_world"><matrix value="1 1 0 0 0 1 0 0 0 0 1 0 0 0 0 1"/></transform>'
     "</shape>", "rectangle", "shape 1 <shape type='rectangle'>: a rectangle emitter's "
     "to_world must keep its edges perpendicular"),
    ('<shape type="disk"><emitter type="area"/><transform name="to_world">'
     '<scale value="1e-30"/></transform></shape>', "disk",
     "emitter triangle 0 is degenerate (collinear, or an area below 1e-30)"),
    ('<shape type="sphere"><emitter type="area"/><float name="radius" value="1e-16"/>'
     "</shape>", "sphere", "an emitting sphere needs a radius of at least 1e-15"),
])
def test_scene_errors_name_file_line_and_shape(tmp_path, body, marker, expected):
    assert expected in load_error(write(tmp_path, body), marker)


def test_degenerate_emitter_mesh(tmp_path):
    (tmp_path / "flat.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\n")
    path = write(tmp_path, '<shape type="obj" id="panel"><string name="filename" '
                           'value="flat.obj"/><boolean name="face_normals" value="true"/>'
                           '<emitter type="area"/></shape>')
    message = load_error(path, "panel")
    assert "shape 0 <shape type='obj' id='panel'>: emitter triangle 1 is degenerate" in message


@pytest.mark.parametrize("body, marker, expected", [
    ('<shape type="cube"><sampler type="independent"/></shape>', "sampler", "nested"),
])
def test_scene_structure_errors(tmp_path, body, marker, expected):
    assert expected in load_error(write(tmp_path, body), marker)


def test_sensor_limits(tmp_path):
    path = write(tmp_path, '<shape type="cube"/>')
    text = path.read_text()
    path.write_text(text.replace('value="8"/>\n', 'value="100000"/>\n', 1))
    assert "sides must lie in [1, 65536]" in load_error(path, "hdrfilm")
    path.write_text(text.replace("<film", '<sampler type="independent"><integer '
                                 'name="sample_count" value="0"/></sampler><film'))
    assert "sample_count must lie in [1, " in load_error(path, "sample_count")


def test_include_twice_is_not_a_cycle(tmp_path):
    (tmp_path / "part.xml").write_text('<scene version="3.0.0"><shape type="cube"/></scene>')
    path = write(tmp_path, '<include filename="part.xml"/>\n<include filename="part.xml"/>')
    assert len(load_scene(path).shapes) == 2
    (tmp_path / "loop.xml").write_text('<scene version="3.0.0">\n<include filename="loop.xml"/>'
                                       "</scene>")
    path = write(tmp_path, '<include filename="loop.xml"/>')
    with pytest.raises(SceneFileError, match=r"loop.xml:2: <include> of .* forms a cycle"):
        load_scene(path)


# --------------------------------------------------------------------------- toy options


@pytest.mark.parametrize("argv, expected", [
    (["--repetitions", "0"], "--repetitions: expected an integer in [2, "),
    (["--repetitions", "-5"], "--repetitions: expected an integer in [2, "),
    (["--repetitions", "1"], "--repetitions: expected an integer in [2, "),
    (["--iterations", "1"], "--iterations: expected an integer in [2, "),
    (["--update", "0"], "--update: expected an integer in [1, "),
    (["--power-beta", "nan"], "--power-beta: expected a number in (0, 1000]"),
    (["--power-beta", "0"], "--power-beta: expected a number in (0, 1000]"),
    (["--power-beta", "1e300"], "--power-beta: expected a number in (0, 1000]"),
    (["--cutoff", "2"], "--cutoff: expected a number in (0, 1]"),
    (["--ridge", "-0.5"], "--ridge: expected a finite number >= 0"),
    (["--seed", "x"], "--seed: expected an integer"),
    (["--json", "."], "--json: expected a file name, got the folder"),
])
def test_toy_options(capsys, argv, expected):
    line = refused(capsys, ["toy", TOY, *argv], expected)
    assert line.startswith("jaxmis toy: argument ")


def test_toy_problem_files(tmp_path, capsys):
    bad = tmp_path / "latin1.json"
    bad.write_bytes('{"name": "caf\xe9"}'.encode("latin-1"))
    refused(capsys, ["toy", bad], f"{bad}: not UTF-8 text (invalid continuation byte at byte")
    huge = json.loads(TOY.read_text())
    huge["domain"] = [-1e308, 1e308]
    (tmp_path / "huge.json").write_text(json.dumps(huge))
    refused(capsys, ["toy", tmp_path / "huge.json"],
            "domain: the width b - a must lie in [1e-100, 1e+100], got inf")
    (tmp_path / "deep.json").write_text("[" * 100000 + "]" * 100000)
    refused(capsys, ["toy", tmp_path / "deep.json"], "nested too deeply")
    refused(capsys, ["toy", tmp_path / "missing.json"], "No such file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deep.json", "huge.json", "latin1.json"]


# --------------------------------------------------------------------------- interrupts


@pytest.fixture(scope="module")
def compile_cache(tmp_path_factory):
    """A persistent JAX compilation cache shared by the subprocesses below (after the first,
    they compile little)."""
    return tmp_path_factory.mktemp("jax_cache")


def jaxmis_process(cache, *argv, **kwargs):
    """`python -m jaxmis render veach --resolution 8x8 --layers ...` as a subprocess."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu",
           "JAX_COMPILATION_CACHE_DIR": str(cache),
           "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0", "PYTHONFAULTHANDLER": "1"}
    return subprocess.Popen([sys.executable, "-m", "jaxmis", "render", "veach", "--resolution",
                             "8x8", "--layers", *map(str, argv)], env=env, **kwargs)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_interrupted_render_leaves_nothing(tmp_path, compile_cache, signum):
    """A render of a built-in scene with a long --spp, interrupted once its progress bar
    shows (after compilation): one line, 128 + signum, no output and no temporary file."""
    out = tmp_path / "out" / "x.npy"
    err = bytearray()
    started = threading.Event()
    with jaxmis_process(compile_cache, "--spp", 10**8, "--out", out,
                        stderr=subprocess.PIPE) as proc:

        def read():
            while chunk := proc.stderr.read1(4096):
                err.extend(chunk)
                if b"pass" in err:
                    started.set()

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        try:
            assert started.wait(120), f"no progress within 120 s: {bytes(err)!r}"
            time.sleep(0.5)
            proc.send_signal(signum)
            try:
                status = proc.wait(60)
            except subprocess.TimeoutExpired:
                proc.send_signal(signal.SIGABRT)  # faulthandler: every thread's traceback
                proc.wait(10)
                reader.join(10)
                pytest.fail(f"no exit within 60 s of the signal: {bytes(err)[-6000:]!r}")
        finally:
            proc.kill()
            reader.join(10)
    last = bytes(err).decode().replace("\r", "\n").splitlines()[-1]
    assert status == 128 + signum, bytes(err)
    assert last == f"jaxmis render: interrupted ({signal.Signals(signum).name})"
    assert "Traceback" not in err.decode()
    assert not out.parent.exists() or list(out.parent.iterdir()) == []


def test_upper_case_extension_and_edge_values(tmp_path, compile_cache):
    """`X.NPY` holds the image (np.save on a name would have appended .npy), written with
    its sidecars; values at the edges of their ranges render a finite image."""
    out = tmp_path / "X.NPY"
    status = jaxmis_process(compile_cache, "--spp", 2, "--quiet", "--strategy", "fan",
                            "--fan-batch", 1, "--ridge", 0, "--seed", 2**63 - 1, "--out",
                            out).wait(120)
    assert status == 0
    image = np.load(out)
    assert image.shape == (8, 8, 3) and np.all(np.isfinite(image))
    assert json.loads((tmp_path / "X.NPY.json").read_text())["spp"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["X.NPY", "X.NPY.json",
                                                          "X.NPY.layers.npz"]

"""Spectra in scene files against Mitsuba 3's own conversion to RGB.

`tests/data/mitsuba_spectra_rgb.json` holds the RGB that Mitsuba 3.9.1 gives each case (written
by `experiments/mitsuba_spectra_table.py` from Mitsuba's Python API, not from jaxmis); jaxmis
must reproduce it to Mitsuba's float32 precision. Where `mitsuba` imports, the table is also
recomputed live."""

import importlib.util
import json
import pathlib
import textwrap
import warnings

import numpy as np
import pytest

from jaxmis.mitsuba import SceneFileError, SceneFileWarning, load_scene

ROOT = pathlib.Path(__file__).parent.parent
TABLE = json.loads((ROOT / "tests" / "data" / "mitsuba_spectra_rgb.json").read_text())
CAMERA = """<sensor type="perspective"><film type="hdrfilm"><integer name="width" value="4"/>
<integer name="height" value="4"/><rfilter type="box"/></film></sensor>"""


def _scene(plugin: str, prop: str) -> str:
    if plugin in ("diffuse", "roughplastic", "roughconductor"):
        body = f'<shape type="cube"><bsdf type="{plugin}">{prop}</bsdf></shape>'
    elif plugin == "area":
        body = f'<shape type="cube"><emitter type="area">{prop}</emitter></shape>'
    else:
        body = f'<shape type="cube"/><emitter type="point">{prop}</emitter>'
    return f'<scene version="3.0.0">{CAMERA}\n{body}\n</scene>\n'


def _jaxmis_rgb(case, tmp_path):
    prop = case["xml"]
    if "file" in case:
        (tmp_path / "s.spd").write_text(case["file"])
        prop = prop.replace("{file}", "s.spd")
    path = tmp_path / "scene.xml"
    path.write_text(_scene(case["plugin"], prop))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneFileWarning)  # clamping: tested below
        scene = load_scene(path)
    shape = scene.shapes[0]
    return {("diffuse", "reflectance"): lambda: shape.material.reflectance,
            ("roughplastic", "diffuse_reflectance"): lambda: shape.material.reflectance,
            ("roughplastic", "specular_reflectance"): lambda: shape.material.specular,
            ("roughconductor", "eta"): lambda: shape.material.eta,
            ("roughconductor", "k"): lambda: shape.material.k,
            ("area", "radiance"): lambda: shape.emitter.radiance,
            ("point", "intensity"): lambda: scene.point_lights[0].intensity,
            }[case["plugin"], case["param"]]()


@pytest.mark.parametrize("index", range(len(TABLE["cases"])))
def test_spectrum_rgb_matches_mitsuba(index, tmp_path):
    case = TABLE["cases"][index]
    got = np.array(_jaxmis_rgb(case, tmp_path), float)
    want = np.array(case["rgb"])
    # Mitsuba integrates in float32: 1e-5 of the largest channel
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-5 * max(1.0, np.abs(want).max()))


def test_table_is_mitsubas_own():
    """The stored table is what the installed Mitsuba gives (live)."""
    pytest.importorskip("mitsuba")
    spec = importlib.util.spec_from_file_location(
        "mitsuba_spectra_table", ROOT / "experiments" / "mitsuba_spectra_table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    live = module.mitsuba_table()["cases"]
    assert [c["xml"] for c in live] == [c["xml"] for c in TABLE["cases"]]
    for row, stored in zip(live, TABLE["cases"]):
        np.testing.assert_allclose(row["rgb"], stored["rgb"], rtol=1e-6, atol=1e-7)


def test_clamped_reflectance_warns(tmp_path):
    path = tmp_path / "scene.xml"
    path.write_text(_scene("diffuse", '<spectrum name="reflectance" value="400:2.5, 700:1.5"/>'))
    with pytest.warns(SceneFileWarning, match=r"scene.xml:3: .*'reflectance'.*clamped"):
        load_scene(path)


@pytest.mark.parametrize("prop,why", [
    ('<spectrum name="reflectance" value="400:0.5"/>', "at least two"),
    ('<spectrum name="reflectance" value="500:0.5, 400:0.2"/>', "increasing"),
    ('<spectrum name="reflectance" value="400: 0.5, 500:0.2"/>', "'400:'"),
    ('<spectrum name="reflectance" value="400:0.5, 500:x"/>', "'500:x'"),
    ('<spectrum name="reflectance" value="400:0.5, 500:nan"/>', "'500:nan'"),
    ('<spectrum name="reflectance" value="0.5, 0.6"/>', "expected 1 number"),
    ('<spectrum name="reflectance" value="0.5" filename="a.spd"/>', "either"),
    ('<spectrum name="reflectance" filename="nope.spd"/>', "nope.spd' not found"),
    ('<spectrum type="blackbody" name="reflectance"><float name="temperature" value="5000"/>'
     "</spectrum>", "only emitters"),
])
def test_bad_spectra_name_file_line(tmp_path, prop, why):
    path = tmp_path / "scene.xml"
    path.write_text(_scene("diffuse", prop))
    with pytest.raises(SceneFileError, match=f"^{path}:3: .*{why}"):
        load_scene(path)


def test_bad_blackbody_and_spectrum_file(tmp_path):
    path = tmp_path / "scene.xml"
    path.write_text(_scene("area", '<spectrum type="blackbody" name="radiance"/>'))
    with pytest.raises(SceneFileError, match=f"^{path}:3: .*temperature"):
        load_scene(path)
    (tmp_path / "s.spd").write_text(textwrap.dedent("""\
        # wavelength value
        400 0.5
        500 0.5 0.7
        """))
    path.write_text(_scene("diffuse", '<spectrum name="reflectance" filename="s.spd"/>'))
    with pytest.raises(SceneFileError, match=f"^{tmp_path / 's.spd'}:3: spectrum file "
                                             f"\\(read by .* at {path}:3\\)"):
        load_scene(path)

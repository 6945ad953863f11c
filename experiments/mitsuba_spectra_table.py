"""Writes `tests/data/mitsuba_spectra_rgb.json`: the RGB that Mitsuba 3 itself gives spectra in
scene files, the oracle of jaxmis's spectrum conversion (`tests/test_spectra.py`).

Each case is a scene-file property (a `<spectrum>` list, a spectrum file or a blackbody) in a
plugin; Mitsuba loads the plugin with `mi.load_string` in `scalar_rgb` and `mi.traverse` gives
the parameter's RGB. A blackbody cannot be evaluated in Mitsuba's RGB variants, so its oracle is
Mitsuba's `BlackBodySpectrum` evaluated in `scalar_spectral` at 1 nm steps over 360-830 nm and
converted by Mitsuba's `spectrum_list_to_srgb` (as emission: no D65, unbounded), the colour a
spectral render of it shows.

    python experiments/mitsuba_spectra_table.py [--check]   # --check: compare, do not write
"""

import json
import math
import pathlib
import sys
import tempfile

OUT = pathlib.Path(__file__).parent.parent / "tests" / "data" / "mitsuba_spectra_rgb.json"


def _smooth(lo, hi, step, f):
    return ", ".join(f"{w}:{f(w):.4g}" for w in range(lo, hi + 1, step))


#: (plugin, parameter, property XML); `{file}` names a spectrum file written from FILES.
CASES = [
    ("diffuse", "reflectance", '<spectrum name="reflectance" value="400:0.1, 500:0.8, '
     '600:0.3, 700:0.6"/>'),
    ("diffuse", "reflectance", '<spectrum name="reflectance" value="' + _smooth(
        400, 700, 4, lambda w: 0.45 + 0.3 * math.sin(w / 37.0)) + '"/>'),
    ("diffuse", "reflectance", '<spectrum name="reflectance" value="' + _smooth(
        380, 720, 10, lambda w: 0.05 + 0.6 / (1 + math.exp(-(w - 590) / 12))) + '"/>'),
    ("diffuse", "reflectance", '<spectrum name="reflectance" value="400:0.78 500:0.78 '
     '600:0.78 700:0.78"/>'),
    ("diffuse", "reflectance", '<spectrum name="reflectance" value="450:0.9, 470:0.9"/>'),
    ("diffuse", "reflectance", '<spectrum name="reflectance" value="300:0.2, 900:0.7"/>'),
    ("diffuse", "reflectance", '<spectrum name="reflectance" value="400:2.5, 700:1.5"/>'),
    ("diffuse", "reflectance", '<spectrum name="reflectance" value="400:0.5, 600:-0.2"/>'),
    ("diffuse", "reflectance", '<spectrum name="reflectance" filename="{file}"/>'),
    ("roughplastic", "diffuse_reflectance", '<spectrum name="diffuse_reflectance" '
     'value="420:0.2, 520:0.6, 640:0.1"/>'),
    ("roughplastic", "specular_reflectance", '<spectrum name="specular_reflectance" '
     'value="400:0.5, 700:0.9"/>'),
    ("roughconductor", "eta", '<spectrum name="eta" value="400:1.5, 700:2.5"/>'),
    ("roughconductor", "k", '<spectrum name="k" value="380:4.1, 550:3.0, 780:2.2"/>'),
    ("area", "radiance", '<spectrum name="radiance" value="400:0, 500:7, 600:14, 700:19"/>'),
    ("area", "radiance", '<spectrum name="radiance" value="' + _smooth(
        360, 830, 5, lambda w: 3.0 * math.exp(-((w - 520) / 60) ** 2)) + '"/>'),
    ("area", "radiance", '<spectrum name="radiance" filename="{file}"/>'),
    ("point", "intensity", '<spectrum name="intensity" value="450:2, 650:5"/>'),
    ("area", "radiance", '<spectrum type="blackbody" name="radiance">'
     '<float name="temperature" value="5000"/></spectrum>'),
    ("area", "radiance", '<spectrum type="blackbody" name="radiance">'
     '<float name="temperature" value="2700"/></spectrum>'),
]

#: Spectrum files, by case index: Mitsuba's `.spd` format (`wavelength value`, `#` comments).
FILES = {
    8: "# a reflectance\n400 0.1\n500 0.8\n\n600 0.3   # a comment\n700 0.6\n",
    15: "# an emission spectrum\n380 1.0\n480 4.0\n580 2.0\n780 6.0\n",
}


def _plugin_xml(plugin, prop):
    if plugin in ("diffuse", "roughplastic", "roughconductor"):
        return f'<bsdf version="3.0.0" type="{plugin}">{prop}</bsdf>'
    if plugin == "area":
        return (f'<scene version="3.0.0"><shape type="sphere"><emitter type="area">{prop}'
                "</emitter></shape></scene>")
    return f'<scene version="3.0.0"><emitter type="point">{prop}</emitter></scene>'


def _blackbody_rgb(temperature):
    import mitsuba as mi

    mi.set_variant("scalar_spectral")
    bb = mi.load_dict({"type": "blackbody", "temperature": temperature})
    si = mi.SurfaceInteraction3f()
    wavelengths, values = list(range(360, 831)), []
    for w in wavelengths:
        si.wavelengths = mi.UnpolarizedSpectrum(w)
        values.append(float(bb.eval(si)[0]))
    mi.set_variant("scalar_rgb")
    return [float(c) for c in mi.spectrum_list_to_srgb(wavelengths, values, False, False)]


def mitsuba_table():
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for i, (plugin, param, prop) in enumerate(CASES):
            row = {"plugin": plugin, "param": param, "xml": prop}
            if "{file}" in prop:
                row["file"] = FILES[i]
                path = pathlib.Path(folder) / f"case{i}.spd"
                path.write_text(FILES[i])
                prop = prop.replace("{file}", str(path))
            if "blackbody" in prop:
                temperature = float(prop.split('value="')[1].split('"')[0])
                rgb = _blackbody_rgb(temperature)
            else:
                obj = mi.load_string(_plugin_xml(plugin, prop))
                if plugin == "area":
                    obj = obj.shapes()[0].emitter()
                elif plugin == "point":
                    obj = obj.emitters()[0]
                value = mi.traverse(obj)[f"{param}.value"]
                rgb = [float(c) for c in value] if hasattr(value, "__len__") else [
                    float(value)] * 3
            row["rgb"] = rgb
            rows.append(row)
    return {"comment": "RGB of each spectrum as Mitsuba " + mi.__version__ + " gives it: "
            "written by experiments/mitsuba_spectra_table.py (mi.load_string in scalar_rgb and "
            "mi.traverse; blackbody: Mitsuba's BlackBodySpectrum in scalar_spectral at 1 nm "
            "through mi.spectrum_list_to_srgb as emission). Not derived from jaxmis.",
            "cases": rows}


if __name__ == "__main__":
    table = mitsuba_table()
    if "--check" in sys.argv:
        old = json.loads(OUT.read_text())
        print("same" if old["cases"] == table["cases"] else "differs")
    else:
        OUT.write_text(json.dumps(table, indent=1) + "\n")
        print(f"wrote {OUT} ({len(table['cases'])} cases)")

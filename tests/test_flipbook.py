"""The flip-book page (`experiments/flipbook.py`): self-contained, the maps it embeds against
numpy, the RGBE images, bad input, and its self-test in headless Chromium where installed."""

import base64
import importlib.util
import json
import os
import re
import subprocess
import sys
from io import BytesIO
from pathlib import Path

import imageio.v3 as iio
import matplotlib
import numpy as np
import PIL.Image
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "experiments"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, EXPERIMENTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


flipbook = _load("flipbook")
check_html = _load("check_html")
CHROMIUM = check_html.find_chromium()
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="no chromium binary installed")
PIXELS = [(0, 0), (5, 17), (31, 40), (63, 63)]  # (x, y) checked by hand


def payload(page: Path) -> dict:
    text = page.read_text(encoding="utf-8")
    match = re.search(r"<script type=application/json id=flipbook-data>(.*?)</script>", text,
                      re.DOTALL)
    return json.loads(match.group(1))


def png(uri: str) -> np.ndarray:
    assert uri.startswith("data:image/png;base64,")
    return iio.imread(base64.b64decode(uri.split(",", 1)[1]), extension=".png")


def palette_png(uri: str) -> tuple[np.ndarray, np.ndarray]:
    """The colour indices `[H, W]` and the palette `[N, 3]` of a palette PNG data URI."""
    image = PIL.Image.open(BytesIO(base64.b64decode(uri.split(",", 1)[1])))
    assert image.mode == "P"
    return np.asarray(image), np.reshape(image.getpalette(), (-1, 3))


def test_demo_page_is_self_contained(tmp_path):
    page = tmp_path / "demo.html"
    flipbook.write_demo(page)
    text = page.read_text(encoding="utf-8")
    assert "http://" not in text and "https://" not in text
    assert check_html.external_references(text) == []
    assert "Content-Security-Policy\" content=\"default-src 'none'" in text
    data = payload(page)
    _, methods = flipbook.demo_images()
    assert [e["name"] for e in data["entries"]] == ["reference", *methods]
    for entry in data["entries"]:
        assert set(entry["maps"]) >= {"relse", "signed"}
        assert png(entry["rgbe"]).shape == (2 * data["height"], data["width"], 3)
    assert [e["name"] for e in data["entries"] if "layer:alpha bsdf" in e["maps"]] == ["16 spp"]
    maps = sum(len(e["maps"]) for e in data["entries"])
    legends = len(data["modes"]) - 1
    assert text.count("data:image/png;base64,") == len(data["entries"]) + maps + legends


def test_error_maps_match_numpy(tmp_path):
    reference, methods = flipbook.demo_images(size=64, seed=1)
    page = tmp_path / "page.html"
    shown = flipbook.write_flipbook(page, "errors", reference, methods)
    data = payload(page)
    levels = flipbook.COLOR_LEVELS
    inferno = matplotlib.colormaps["inferno"].resampled(levels)(np.arange(levels))[:, :3]
    for entry in data["entries"][1:]:
        image = methods[entry["name"]]["image"]
        indices, colors = palette_png(entry["maps"]["relse"])
        assert np.array_equal(colors[:levels], np.round(inferno * 255))
        for x, y in PIXELS:
            r, v = reference[y, x], image[y, x]
            relse = sum((v[c] - r[c]) ** 2 / (r[c] ** 2 + 0.01) for c in range(3)) / 3
            signed = sum((v[c] - r[c]) / (r[c] ** 2 + 0.01) ** 0.5 for c in range(3)) / 3
            assert shown.maps["relse"][entry["name"]][y, x] == pytest.approx(relse, rel=1e-12)
            assert shown.maps["signed"][entry["name"]][y, x] == pytest.approx(signed, rel=1e-12)
            lo, hi = shown.scales["relse"]  # a log scale
            position = np.clip(np.log10(relse / lo) / np.log10(hi / lo), 0, 1)
            expected = min(int(position * levels), levels - 1)
            assert abs(int(indices[y, x]) - expected) <= 1, (entry["name"], x, y)
        assert entry["relmse"] == pytest.approx(
            np.mean((image - reference) ** 2 / (reference**2 + 0.01)), rel=1e-12)
    pooled = np.concatenate([np.mean((m["image"] - reference) ** 2 / (reference**2 + 0.01), -1)
                             .ravel() for m in methods.values()])
    assert shown.scales["relse"] == pytest.approx(tuple(np.percentile(pooled[pooled > 0], [1, 99])))
    layer = methods["16 spp"]["layers"]["alpha bsdf"]
    assert shown.scales["layer:alpha bsdf"] == pytest.approx(
        (-np.percentile(np.abs(layer), 99), np.percentile(np.abs(layer), 99)))
    assert shown.kinds == {"relse": "log", "signed": "diverging", "layer:alpha bsdf": "diverging"}


def edge_case_page(folder: Path) -> tuple[Path, np.ndarray, np.ndarray]:
    """An 8×8 page with a black and a very bright pixel, and a NaN in the method."""
    reference = np.full((8, 8, 3), 0.25)
    reference[0, 0] = 0.0
    reference[1, 1] = [1e4, 3.0, 1e-3]
    noisy = reference * 1.1
    noisy[2, 2] = np.nan
    page = folder / "page.html"
    flipbook.write_flipbook(page, "edges", reference, {"noisy": {"image": noisy}},
                            crops=[(1, 1, 3, 2)])
    return page, reference, noisy


def test_rgbe_images_black_bright_and_nan(tmp_path):
    page, reference, noisy = edge_case_page(tmp_path)
    entries = payload(page)["entries"]
    for entry, image in zip(entries, (reference, noisy)):
        mantissa, stored = np.split(png(entry["rgbe"]).astype(float), 2)
        decoded = np.where(stored > 0, (mantissa + 0.5) * 2.0 ** (stored - 136), 0.0)
        expected = np.nan_to_num(image, nan=0.0)
        bound = expected.max(-1, keepdims=True) * 2.0**-8  # half a mantissa step
        assert np.all(np.abs(decoded - expected) <= bound)
        assert decoded[0, 0].tolist() == [0, 0, 0]
    indices, colors = palette_png(entries[1]["maps"]["relse"])
    assert colors[indices[2, 2]].tolist() == [255, 0, 255]  # BAD_COLOR
    assert entries[1]["relmse"] is None  # NaN is no JSON


@pytest.mark.parametrize("change, message", [
    (lambda ref, m: (ref[..., :2], m), "expected \\[H, W, 3\\]"),
    (lambda ref, m: (ref, {"a": {"image": ref[:4]}}), "a: image"),
    (lambda ref, m: (ref, {"a": {"image": ref, "layers": {"l": ref[..., :2]}}}), "layer l"),
    (lambda ref, m: (ref, {"reference": {"image": ref}}), "names the reference"),
])
def test_rejects_bad_input(tmp_path, change, message):
    reference, methods = change(np.ones((8, 8, 3)), {"a": {"image": np.ones((8, 8, 3))}})
    with pytest.raises(ValueError, match=message):
        flipbook.write_flipbook(tmp_path / "page.html", "bad", reference, methods)


def test_rejects_crops_outside_the_image(tmp_path):
    image = np.ones((8, 8, 3))
    with pytest.raises(ValueError, match="not inside"):
        flipbook.write_flipbook(tmp_path / "page.html", "bad", image, {"a": {"image": image}},
                                crops=[(4, 4, 5, 2)])


def _check_command(*arguments):
    return subprocess.run([sys.executable, str(EXPERIMENTS / "check_html.py"), *arguments],
                          capture_output=True, text=True,
                          env=os.environ | {"PYTHONPATH": str(ROOT)})


def test_check_html_needs_chromium(tmp_path):
    page = tmp_path / "page.html"
    page.write_text("<!doctype html>")
    run = _check_command(str(page), "--chromium", str(tmp_path / "no-such-browser"))
    assert run.returncode != 0 and "no chromium binary found" in run.stderr


@needs_chromium
def test_self_test_passes_on_the_edge_case_page(tmp_path):
    passed, verdict = check_html.self_test(edge_case_page(tmp_path)[0], CHROMIUM)
    assert passed, verdict


@needs_chromium
def test_self_test_passes_in_chromium(tmp_path):
    page, shot = tmp_path / "demo.html", tmp_path / "demo.png"
    flipbook.write_demo(page)
    run = _check_command(str(page), "--screenshot", str(shot))
    assert run.returncode == 0, run.stdout + run.stderr
    assert "ok " in run.stdout and "FAIL" not in run.stdout
    assert iio.imread(shot).shape[:2] == (1100, 1400)


SYNCED = "for (const view of [current, reference]) {"
E_KEY = 'else if (event.key === "e") setMode((state.mode + 1) % data.modes.length);'
SET_MODE = "function setMode(mode) { state.mode = mode; render(); }"


@needs_chromium
@pytest.mark.parametrize("original, broken, failure", [
    (SYNCED, "for (const view of [current]) {", "FAIL zoom is synchronized"),
    (E_KEY, "", "FAIL e shows the relative squared error map"),
    (SET_MODE, SET_MODE.replace("render(); }", "render(); setTimeout(() => null.x); }"),
     "FAIL no JavaScript errors"),
], ids=["unsynchronized zoom", "no e key", "asynchronous error"])
def test_self_test_catches_a_broken_page(tmp_path, original, broken, failure):
    page = tmp_path / "demo.html"
    flipbook.write_demo(page)
    text = page.read_text(encoding="utf-8")
    assert text.count(original) == 1
    page.write_text(text.replace(original, broken), encoding="utf-8")
    passed, verdict = check_html.self_test(page, CHROMIUM)
    assert not passed and failure in verdict, verdict

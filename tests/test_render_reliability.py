"""Renderer reliability: light selection 'all' on mesh lights, non-finite samples, checkpoints.

Scenes come from tests/render_helpers.py (a diffuse plane seen straight down through a
1-degree field of view, 8x8 pixels: every pixel is a replicate of nearly the same integral).
Statistical bounds use the renderer's variance layers, as in tests/test_render.py: two
renders agree when |mean_a - mean_b| < K_SIGMA * sqrt(se_a^2 + se_b^2). Seeds are fixed.
"""

import dataclasses
import math
import re
import time

import numpy as np
import pytest
import render_helpers as H

from jaxmis.cli import main
from jaxmis.geometry import compose, rotate, translate
from jaxmis.geometry.mesh import TriangleMesh
from jaxmis.render import bsdf as B
from jaxmis.render import command
from jaxmis.render import render as R
from jaxmis.render.render import RenderConfig, render
from jaxmis.render.scene import AreaEmitter, Shape

K_SIGMA = 4.0


# ------------------------------------------------------------------------------------------
# 1. light selection 'all' groups a mesh emitter's triangles into one technique slot
# ------------------------------------------------------------------------------------------

FAN = 64


def fan_light(radiance=4.0) -> Shape:
    """A 64-triangle fan of radius 0.4 at height 1 facing down, its hub off centre so that
    the triangles' areas differ (area-proportional selection is not uniform)."""
    phi = 2 * np.pi * np.arange(FAN) / FAN
    v = np.concatenate([[[0.15, 0.05, 0.0]], np.stack([np.cos(phi), np.sin(phi), 0 * phi], -1)])
    i = np.arange(FAN)
    faces = np.stack([np.zeros_like(i), 1 + i, 1 + (i + 1) % FAN], -1)
    m = compose(np.diag([0.4, 0.4, 1.0, 1.0]), rotate([1, 0, 0], 180), translate([0, 0, 1]))
    return Shape(H.LIGHT_MATERIAL, mesh=TriangleMesh(v, faces).transformed(m),
                 emitter=AreaEmitter(radiance), name="fan light")


def fan_scene():
    """The fan and a second mesh light (a 2-triangle quad, triangle lights too: one light
    kind compiles faster)."""
    base = H.rect_scene(lights=H.RECT_LIGHTS[1:2])
    quad = dataclasses.replace(base.shapes[1], rectangle=False)
    return dataclasses.replace(base, name="fan", shapes=(base.shapes[0], quad, fan_light()))


def mean_and_se(res):
    img, var = res.image[..., 0].astype(np.float64), res.layers["variance"][..., 0]
    return float(img.mean()), float(np.sqrt(var.astype(np.float64).sum()) / img.size)


def test_all_selection_groups_mesh_lights():
    """A 64-triangle light and a 2-triangle one under 'all': one slot per emitting shape (was
    one per triangle: 67 slots; 65 for the fan alone did not finish in 240 s at 4x4, 1 spp),
    fast, and equal in expectation to 'uniform' (64 spp, balance heuristic, bsdf +
    spherical)."""
    cfg = RenderConfig(strategy="balance", techniques=("bsdf", "spherical"), spp=64, seed=5,
                       layers=True)
    start = time.perf_counter()
    grouped = render(fan_scene(), dataclasses.replace(cfg, light_selection="all"),
                     progress=False)
    seconds = time.perf_counter() - start
    assert grouped.stats["technique_slots"] == ["bsdf", "spherical[0]", "spherical[1]"]
    assert seconds < 30, f"'all' on a 64-triangle light took {seconds:.1f} s"
    uniform = render(fan_scene(), cfg, progress=False)
    (a, se_a), (b, se_b) = mean_and_se(grouped), mean_and_se(uniform)
    assert se_a < 0.05 * a and se_b < 0.05 * b, "stderr too large to test"
    bound = K_SIGMA * math.hypot(se_a, se_b)
    assert abs(a - b) < bound, f"'all' {a:.5f} +- {se_a:.1e} vs 'uniform' {b:.5f} +- {se_b:.1e}"
    for res in (grouped, uniform):
        assert res.stats["nonfinite_samples"] == 0


def test_all_selection_slot_cap(monkeypatch):
    """Too many emitting shapes for 'all': refused before any work, with the way out."""
    monkeypatch.setattr(R, "Pipeline", None)  # any pass would fail
    lights = [((0.3 * i, 0.0, 1.0), (0.1, 0.1), 1.0) for i in range(9)]
    with pytest.raises(ValueError, match=r"would make 19 technique slots .*'uniform' or "
                       r"'power'"):
        render(H.rect_scene(lights), RenderConfig(techniques=("bsdf", "spherical", "area"),
                                                  light_selection="all"), progress=False)


# ------------------------------------------------------------------------------------------
# 2. non-finite samples: counted per pixel, attributed, and fatal above the threshold
# ------------------------------------------------------------------------------------------

NAN_CFG = RenderConfig(strategy="balance", techniques=("bsdf", "spherical"), spp=4,
                       layers=True)
SAMPLES = NAN_CFG.spp * H.WIDTH * H.HEIGHT * (1 + len(NAN_CFG.techniques))


def nan_material_scene():
    return H.rect_scene(plane_material=dataclasses.replace(B.diffuse(0.5),
                                                           reflectance=(math.nan,) * 3))


def nan_light_scene():
    emitter = AreaEmitter(1.0)
    object.__setattr__(emitter, "radiance", (math.nan,) * 3)  # past AreaEmitter's check
    scene = H.rect_scene()
    return dataclasses.replace(scene, shapes=scene.shapes[:-1] + (
        dataclasses.replace(scene.shapes[-1], emitter=emitter),))


NAN_LIGHT = repr(f"light{H.RECT_LIGHTS[2][0]}")


def test_nan_material_counted_per_pixel_and_named():
    ok = render(nan_material_scene(), dataclasses.replace(NAN_CFG, max_nonfinite=1.0),
                progress=False)
    per_pixel = NAN_CFG.spp * len(NAN_CFG.techniques)  # every technique sample; no emission
    np.testing.assert_array_equal(ok.layers["nonfinite"], per_pixel)
    assert ok.stats["nonfinite_samples"] == per_pixel * H.WIDTH * H.HEIGHT
    assert ok.stats["nonfinite_sources"] == {
        "material of": {"'plane'": per_pixel * H.WIDTH * H.HEIGHT}, "light": {}}
    with pytest.raises(ValueError, match=r"were non-finite, more than max_nonfinite = 0.001; "
                       r"they came from material of 'plane' \(512\)$"):
        render(nan_material_scene(), NAN_CFG, progress=False)


def test_nan_sources_leave_out_tile_padding():
    """Tiles of 48 pixels on the 64-pixel film: the second tile's 32 padding pixels repeat a
    real one, and the attribution counts only the real pixels' samples."""
    ok = render(nan_material_scene(), dataclasses.replace(NAN_CFG, max_nonfinite=1.0,
                                                          tile_pixels=48), progress=False)
    bad = NAN_CFG.spp * len(NAN_CFG.techniques) * H.WIDTH * H.HEIGHT
    assert ok.stats["nonfinite_samples"] == bad
    assert ok.stats["nonfinite_sources"] == {"material of": {"'plane'": bad}, "light": {}}


def test_nan_light_counted_per_pixel_and_named():
    ok = render(nan_light_scene(), dataclasses.replace(NAN_CFG, max_nonfinite=1.0),
                progress=False)
    bad = ok.stats["nonfinite_samples"]
    assert 0 < bad < SAMPLES / 4
    assert ok.layers["nonfinite"].sum() == bad and ok.layers["nonfinite"].max() >= 1
    assert ok.stats["nonfinite_sources"] == {"material of": {}, "light": {NAN_LIGHT: bad}}
    assert np.all(np.isfinite(ok.image))
    with pytest.raises(ValueError, match=rf"they came from light {re.escape(NAN_LIGHT)} "
                       rf"\({bad}\)$"):
        render(nan_light_scene(), NAN_CFG, progress=False)
    # below the threshold: a warning only
    fine = render(nan_light_scene(),
                  dataclasses.replace(NAN_CFG, max_nonfinite=(bad + 0.5) / SAMPLES),
                  progress=False)
    assert "non-finite" in fine.stats["warning"]


def test_nan_render_exits_2_without_output(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(command, "load_any_scene", lambda name, params=None: nan_light_scene())
    out = tmp_path / "out.exr"
    status = main(["render", "nan", "--strategy", "balance", "--spp", "4", "--quiet",
                   "--out", str(out)])
    err = capsys.readouterr().err.splitlines()
    assert status == 2 and len(err) == 1 and NAN_LIGHT in err[0], err
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------------
# 3. checkpoints: resuming gives the uninterrupted render
# ------------------------------------------------------------------------------------------

CK_CFG = RenderConfig(strategy="optimal", techniques=("bsdf", "spherical"), seed=3,
                      layers=True)


def assert_same(a, b):
    np.testing.assert_allclose(a.image, b.image, rtol=1e-6, atol=1e-9)
    assert a.layers.keys() == b.layers.keys()
    for k in a.layers:
        np.testing.assert_allclose(a.layers[k], b.layers[k], rtol=1e-5, atol=1e-9, err_msg=k)
    assert a.stats["spp"] == b.stats["spp"]


@pytest.fixture(scope="module")
def straight():
    return render(H.sphere_scene(), dataclasses.replace(CK_CFG, spp=8), progress=False)


def test_resume_equals_straight_render(tmp_path, straight):
    ck = tmp_path / "ck.npz"
    half = render(H.sphere_scene(), dataclasses.replace(CK_CFG, spp=4), progress=False,
                  checkpoint=ck)
    assert half.stats["spp"] == 4 and ck.exists() and (tmp_path / "ck.npz.json").exists()
    resumed = render(H.sphere_scene(), dataclasses.replace(CK_CFG, spp=8), progress=False,
                     resume=ck)
    assert resumed.stats["resumed_from_spp"] == 4
    assert_same(resumed, straight)
    for kw, match in [(dict(seed=4), "seed"), (dict(strategy="power"), "strategy"),
                      (dict(spp=2), "holds 4 passes")]:
        with pytest.raises(ValueError, match=match):
            render(H.sphere_scene(), dataclasses.replace(CK_CFG, **{"spp": 8, **kw}),
                   progress=False, resume=ck)


def test_interrupt_writes_checkpoint(tmp_path, monkeypatch, straight):
    """Interrupted in pass 3 of a film in 4 tiles (one pass per kernel call): the checkpoint
    holds the 2 passes every tile finished, and resuming on another tiling completes it."""
    ck = tmp_path / "ck.npz"
    run = R.Pipeline.run

    def interrupted(self, first, count):
        for i, res in enumerate(run(self, first, count)):
            if i == 2 * 4 + 1:
                raise KeyboardInterrupt
            yield res

    monkeypatch.setattr(R.Pipeline, "run", interrupted)
    with pytest.raises(KeyboardInterrupt):
        render(H.sphere_scene(), dataclasses.replace(CK_CFG, spp=8, tile_pixels=16),
               progress=False, checkpoint=ck, checkpoint_seconds=math.inf)
    monkeypatch.setattr(R.Pipeline, "run", run)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck.npz", "ck.npz.json"]
    resumed = render(H.sphere_scene(), dataclasses.replace(CK_CFG, spp=8), progress=False,
                     resume=ck)
    assert resumed.stats["resumed_from_spp"] == 2
    assert_same(resumed, straight)


def test_cli_checkpoint_and_resume(tmp_path, monkeypatch, straight):
    monkeypatch.setattr(command, "load_any_scene", lambda name, params=None: H.sphere_scene())
    ck, out = tmp_path / "ck.npz", tmp_path / "out.npy"
    common = ["render", "sphere", "--strategy", "optimal", "--seed", "3", "--quiet"]
    assert main(common + ["--spp", "4", "--checkpoint", str(ck), "--out", str(out)]) == 0
    assert main(common + ["--spp", "8", "--resume", str(ck), "--out", str(out)]) == 0
    np.testing.assert_allclose(np.load(out), straight.image, rtol=1e-6, atol=1e-9)
    assert main(common + ["--spp", "8", "--resume", str(tmp_path / "none.npz"),
                          "--out", str(tmp_path / "x.npy")]) == 2
    assert not (tmp_path / "x.npy").exists()

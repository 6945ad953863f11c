"""Trained light selection (jaxmis.render.selection): the pmf, unbiasedness, options.

Scenes: `dark_scene`, the closed-form plane of tests/render_helpers.py under its three
rectangle lights plus a fourth light facing away from the plane (it contributes nothing
anywhere, so the expected image is the three lights' closed form), and `many-lights` at
16 x 16. Statistical bounds use the renderer's variance layers as in tests/test_render.py:
the mean error over P pixels has standard error se = sqrt(sum_k v_k) / P, and unbiased means
satisfy |error| < K_SIGMA * se (two renders: K_SIGMA * sqrt(se_a^2 + se_b^2)). Seeds fixed.
"""

import dataclasses
import functools
import math

import numpy as np
import pytest
import render_helpers as H

from jaxmis.cli import main
from jaxmis.render import command
from jaxmis.render import selection as S
from jaxmis.render.builtin import builtin_scene
from jaxmis.render.render import RenderConfig, prepare, render

K_SIGMA = 4.0
FLOOR = 0.1
UNBIASED_SPP = 32768  # passes of the unbiasedness test: se ~ 0.055% of the value
TRAINED = RenderConfig(techniques=("bsdf", "spherical"), light_selection="trained",
                       selection_tile=1, selection_floor=FLOOR, seed=5, layers=True)


EXPECTED = H.expected_image(H.rect_radiance)


@functools.cache
def trained_pmf(seed=TRAINED.seed, tile=1, scene="dark"):
    s = H.dark_scene() if scene == "dark" else builtin_scene("many-lights", width=16, height=16)
    prepared = prepare(s, dataclasses.replace(TRAINED, seed=seed))
    return S.train_selection(prepared, passes=8, tile=tile, floor=FLOOR, seed=seed,
                             chunk_pixels=1 << 16).pmf


def mean_and_se(res):
    """Image mean per channel and its standard error from the variance layer."""
    p = res.image.shape[0] * res.image.shape[1]
    var = res.layers["variance"].astype(np.float64).reshape(p, 3)
    return res.image.astype(np.float64).reshape(p, 3).mean(0), np.sqrt(var.sum(0)) / p


# ------------------------------------------------------------------------------------------
# 1. the pmf
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("scene", ["dark", "many-lights"])
def test_pmf_rows_sum_to_one_and_respect_the_floor(scene):
    pmf = trained_pmf(scene=scene)
    num_lights = pmf.shape[1]
    np.testing.assert_allclose(pmf.sum(1), 1.0, rtol=0, atol=1e-12)
    assert pmf.min() >= FLOOR / num_lights * (1 - 1e-12), (pmf.min(), FLOOR / num_lights)
    # the training learnt something: rows differ from the uniform pmf
    assert np.abs(pmf - 1 / num_lights).max() > 0.1


def test_light_that_contributes_nothing_gets_the_floor():
    pmf = trained_pmf()
    np.testing.assert_allclose(pmf[:, 3], FLOOR / 4, rtol=1e-12)
    # pooled over the film, the brightest light (radiance 10, right above the footprint)
    # gets most of the rest (per pixel, 8 passes miss it in some pixels)
    assert trained_pmf(tile=8)[0, 0] > 0.5, trained_pmf(tile=8)[0]


def test_tiles_pool_pixels():
    per_pixel, pooled = trained_pmf(), trained_pmf(tile=8)  # 8 x 8 film: one tile
    np.testing.assert_array_equal(pooled, np.broadcast_to(pooled[0], pooled.shape))
    # pooled over 64 pixels the estimate is closer to the pixels' average than any pixel's
    assert np.abs(per_pixel - pooled[0]).max() > 1e-3


def test_tile_pmf_uniform_where_no_light_is_seen():
    contributions = np.zeros((6, 3))
    contributions[0] = (2.0, 0.0, 0.0)  # pixel (0, 0) of a 3 x 2 film, tiles of 2 x 2
    pmf = S.tile_pmf(contributions, width=3, height=2, tile=2, floor=0.25)
    hot = (0.75 + 0.25 / 3, 0.25 / 3, 0.25 / 3)
    np.testing.assert_allclose(pmf, [hot, hot, [1 / 3] * 3, hot, hot, [1 / 3] * 3])


def test_pmf_reproducible_with_the_seed():
    np.testing.assert_array_equal(trained_pmf(), trained_pmf.__wrapped__())
    assert not np.array_equal(trained_pmf(), trained_pmf(seed=6))


# ------------------------------------------------------------------------------------------
# 2. renders with the trained pmf
# ------------------------------------------------------------------------------------------

@functools.cache
def rendered(strategy="power", intersect="auto", spp=64, **kw):
    cfg = dataclasses.replace(TRAINED, strategy=strategy, spp=spp, intersect=intersect, **kw)
    return render(H.dark_scene(), cfg, progress=False)


@pytest.mark.parametrize("scale", [1.0, 1.005, 0.995], ids=["as-rendered", "+0.5%", "-0.5%"])
@pytest.mark.parametrize("strategy", ["power", "optimal"])
def test_trained_selection_unbiased(strategy, scale):
    """|image mean - closed form| < K_SIGMA * se at UNBIASED_SPP passes (2M samples on the
    8 x 8 film): se is about 0.055% of the value (seeds 5 and 6, power and optimal: errors
    +0.04% to +0.11%, z <= 1.9), so K_SIGMA * se < 0.25% of it and the same image scaled by
    1 +- 0.5% (a 0.5% bias) fails the bound (z >= 7 measured)."""
    res = rendered(strategy, spp=UNBIASED_SPP)
    img = scale * res.image[..., 0].astype(np.float64)
    var = res.layers["variance"][..., 0].astype(np.float64)
    err, se = (img - EXPECTED).mean(), np.sqrt(var.sum()) / img.size
    assert K_SIGMA * se < 0.0025 * EXPECTED.mean(), f"bound {K_SIGMA * se:.3e} too wide"
    within = abs(err) < K_SIGMA * se
    assert within == (scale == 1.0), (
        f"{strategy} x {scale}: err = {err:+.3e} ({err / EXPECTED.mean():+.3%}), "
        f"bound {K_SIGMA} * se = {K_SIGMA * se:.3e}")
    training = res.stats["selection_training"]
    assert training["passes"] == 8 and training["tile"] == 1 and training["floor"] == FLOOR
    assert 0 < training["seconds"] <= res.stats["wall_seconds"]


def test_trained_selection_lowers_the_variance():
    """The pmf favours the lights that matter here, so the power heuristic's per-pixel
    variance drops below uniform selection's (same samples otherwise)."""
    uniform = render(H.dark_scene(), dataclasses.replace(TRAINED, strategy="power", spp=64,
                                                         light_selection="uniform"),
                     progress=False)
    ratio = rendered().layers["variance"].mean() / uniform.layers["variance"].mean()
    assert ratio < 0.7, ratio


def test_embree_and_in_kernel_intersection_agree():
    np.testing.assert_allclose(rendered("optimal", "embree", spp=8).image,
                               rendered("optimal", "kernel", spp=8).image, rtol=1e-4, atol=1e-6)


def test_trained_agrees_with_uniform_on_many_lights():
    scene = builtin_scene("many-lights", width=16, height=16)
    cfg = RenderConfig(strategy="optimal", spp=128, seed=2, layers=True)
    (m_u, se_u), (m_t, se_t) = (
        mean_and_se(render(scene, dataclasses.replace(cfg, light_selection=sel),
                           progress=False)) for sel in ("uniform", "trained"))
    bound = K_SIGMA * np.hypot(se_u, se_t)
    assert np.all(np.abs(m_t - m_u) < bound), (m_t, m_u, bound)


def test_resume_equals_straight_render(tmp_path):
    ck = tmp_path / "ck.npz"
    render(H.dark_scene(), dataclasses.replace(TRAINED, strategy="optimal", spp=4),
           progress=False, checkpoint=ck)
    resumed = render(H.dark_scene(), dataclasses.replace(TRAINED, strategy="optimal", spp=8),
                     progress=False, resume=ck)
    np.testing.assert_allclose(resumed.image, rendered("optimal", spp=8).image, rtol=1e-6,
                               atol=1e-9)
    with pytest.raises(ValueError, match="scene_digest"):  # another pmf
        render(H.dark_scene(), dataclasses.replace(TRAINED, strategy="optimal", spp=8,
                                                   selection_floor=0.2), progress=False, resume=ck)


# ------------------------------------------------------------------------------------------
# 3. bad options
# ------------------------------------------------------------------------------------------

BAD = [
    (dict(selection_training=0), r"selection_training: expected an integer in \[1, \d+\], got 0"),
    (dict(selection_training=2.5), r"selection_training: expected an integer in .*, got 2.5"),
    (dict(selection_tile=0), r"selection_tile: expected an integer in \[1, "),
    (dict(selection_floor=0.0), r"selection_floor: expected a number in \(0, 1\], got 0.0"),
    (dict(selection_floor=1.5), r"selection_floor: expected a number in \(0, 1\]"),
    (dict(selection_floor=math.nan), r"selection_floor: expected a number in \(0, 1\], got nan"),
    (dict(techniques=("bsdf",)), r"'trained' needs a light technique"),
]


@pytest.mark.parametrize("kw, match", BAD, ids=[
    "training0", "training-float", "tile0", "floor0", "floor-big", "floor-nan", "bsdf-only"])
def test_bad_options_rejected_before_work(no_work, kw, match):
    with pytest.raises(ValueError, match=match):
        render(H.dark_scene(), dataclasses.replace(TRAINED, spp=4, **kw), progress=False)


def test_too_many_lights_rejected(no_work, monkeypatch):
    monkeypatch.setattr(S, "MAX_TRAINED_LIGHTS", 3)
    with pytest.raises(ValueError, match=r"has 4 lights .* at most 3; use 'power'"):
        render(H.dark_scene(), dataclasses.replace(TRAINED, spp=4), progress=False)


def test_cli_selection_options(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(command, "load_any_scene", lambda name, params=None: H.dark_scene())
    out = tmp_path / "out.npy"
    common = ["render", "dark", "--spp", "2", "--quiet", "--out", str(out)]
    assert main(common + ["--selection-floor", "0.2"]) == 2
    assert "--selection-floor: only with --light-selection trained" in capsys.readouterr().err
    assert main(common + ["--light-selection", "trained", "--selection-floor", "0"]) == 2
    assert "--selection-floor: expected a number in (0, 1]" in capsys.readouterr().err
    assert not out.exists()
    assert main(common + ["--light-selection", "trained", "--selection-training", "2",
                          "--selection-tile", "4"]) == 0
    assert out.exists()

"""Diagnostic render options: `camera_jitter=False` (a fixed camera sample per pixel) and
`visibility=False` (technique rays see the emitters only).

Scenes: the diffuse plane of `render_helpers` under one rectangle light (centre height 1,
0.6 x 0.4, facing down), seen from height 0.5 straight down with a 40-degree field of view
(8 x 8 pixels, so the footprints differ: each pixel sees its own point). `OCCLUDED` adds a
two-sided 0.2 x 0.2 square at height 0.35 between plane and light: it shadows most of the
visible plane (penumbrae) and fills the pixels of one side of the view. The closed form
of `render_helpers.rect_radiance` gives the unoccluded plane's radiance at any point.

Statistical bounds as in tests/test_render.py: the mean error over pixels against the closed
form, within K_SIGMA standard errors from the variance layer; fixed seeds.
"""

import functools

import numpy as np
import pytest
import render_helpers as H

from jaxmis.cli import main
from jaxmis.geometry import PerspectiveCamera, compose, rectangle, scale, translate
from jaxmis.render import bsdf as B
from jaxmis.render.render import RenderConfig, prepare, render, trace_pass
from jaxmis.render.scene import Scene, Sensor, Shape

K_SIGMA = 4.0
TRIPLE = ("bsdf", "spherical", "parallel")
LIGHT = ((0.0, 0.0, 1.0), (0.3, 0.2), 10.0)
SENSOR = Sensor(H.CAMERA, fov=40.0, width=H.WIDTH, height=H.HEIGHT, spp=16)
OCCLUDER = Shape(B.two_sided(B.diffuse(0.3)), mesh=rectangle(compose(
    scale(0.1), translate((0.13, 0.0, 0.35)))), rectangle=True, name="occluder")
FREE = Scene("free", SENSOR, (H.plane(), H.rect_light(*LIGHT)))
OCCLUDED = Scene("occluded", SENSOR, FREE.shapes + (OCCLUDER,))
SCENES = {"free": FREE, "occluded": OCCLUDED}
PIXELS = np.arange(H.WIDTH * H.HEIGHT)


def _config(**kw) -> RenderConfig:
    return RenderConfig(**{"strategy": "power", "techniques": TRIPLE, "spp": 4, "seed": 2,
                           "layers": True} | kw)


@functools.cache
def rendered(scene: str, **kw):
    return render(SCENES[scene], _config(**kw), progress=False)


def camera_hits(scene: str, pass_index: int = 0, seed: int = 2, **kw):
    """`(points [K, 3] float64, prim [K])` of the camera rays of one pass."""
    p = prepare(SCENES[scene], _config(**kw))
    sh, _, (prim, _, _) = trace_pass(p, p.arrays, PIXELS, seed, pass_index, {})
    return np.stack([np.asarray(c, np.float64) for c in sh.x], -1), prim


def always(shape: str, spp: int, **kw):
    """Pixels of `OCCLUDED` whose camera rays hit `shape` (plane: triangles 0, 1; light: 2,
    3; occluder: 4, 5) in each of the first `spp` passes."""
    first = 2 * [s.name for s in OCCLUDED.shapes].index(shape)
    return np.all([np.isin(camera_hits("occluded", k, **kw)[1], (first, first + 1))
                   for k in range(spp)], 0).reshape(H.HEIGHT, H.WIDTH)


def assert_matches(res, expected, mask, what: str):
    """Mean error within K_SIGMA standard errors, or 1e-3 relative (float32 solves of the
    optimal systems, whose variance here is nearly zero)."""
    img, var = res.image[..., 0].astype(np.float64), res.layers["variance"][..., 0]
    err = float((img - expected)[mask].mean())
    se = float(np.sqrt(var[mask].astype(np.float64).sum()) / mask.sum())
    bound = max(K_SIGMA * se, 1e-3 * float(expected[mask].mean()))
    assert abs(err) < bound, (f"{what}: |mean - expected| = {abs(err):.3e} >= "
                              f"max({K_SIGMA}*stderr, 1e-3 * mean) = {bound:.3e}")


def test_fixed_camera_sample_is_the_same_in_every_pass():
    """Without jitter every pass's (and seed's) camera ray is pass 0's with seed 0 (jittered,
    not the pixel centre)."""
    x0, prim0 = camera_hits("occluded", 0, camera_jitter=False)
    for k in (1, 5, 17):
        x, prim = camera_hits("occluded", k, camera_jitter=False)
        np.testing.assert_array_equal(x, x0, err_msg=f"pass {k}")
        np.testing.assert_array_equal(prim, prim0)
    np.testing.assert_array_equal(camera_hits("occluded", 3, seed=9, camera_jitter=False)[0],
                                  x0)
    np.testing.assert_array_equal(camera_hits("occluded", 0, seed=0)[0], x0)
    assert np.all(np.abs(camera_hits("occluded", 1)[0] - x0).max(-1) > 0)
    cam = PerspectiveCamera(H.WIDTH, H.HEIGHT, SENSOR.fov, "x", SENSOR.to_world)
    o, d = (np.asarray(a, np.float64) for a in cam.generate_rays(
        PIXELS, np.full((len(PIXELS), 2), 0.5)))
    centre = o + (-o[:, 2] / d[:, 2])[:, None] * d  # on the plane z = 0
    plane = prim0 <= 1
    assert np.all(np.abs(centre - x0)[plane].max(-1) > 1e-5)


def test_fixed_camera_sample_converges_to_the_point_integrand():
    """One technique, 256 passes, no jitter: the image converges to the closed form at each
    pixel's fixed point, not to its footprint average."""
    res = rendered("free", strategy="single", techniques=("spherical",), spp=256,
                   camera_jitter=False)
    x, _ = camera_hits("free", camera_jitter=False)
    expected = H.rect_radiance(x, (LIGHT,)).reshape(H.HEIGHT, H.WIDTH)
    everywhere = np.ones((H.HEIGHT, H.WIDTH), bool)
    assert_matches(res, expected, everywhere, "fixed camera sample")
    z = (res.image[..., 0] - expected) / np.sqrt(res.layers["variance"][..., 0])
    assert np.abs(z).max() < 5, f"per-pixel errors up to {np.abs(z).max():.2f} sigma"


@pytest.mark.parametrize("intersect", ["kernel", "embree"])
def test_no_visibility_is_the_scene_without_the_occluder(intersect):
    """Same seed: where the camera sees the plane, `visibility=False` renders the scene
    without the occluder (to float tolerance); where it sees the occluder, the occluder
    (which nothing shadows) as with visibility."""
    blind = rendered("occluded", visibility=False, intersect=intersect).image
    free = rendered("free", intersect=intersect).image
    seen = rendered("occluded", intersect=intersect).image
    plane, occluder = always("plane", 4), always("occluder", 4)
    assert plane.sum() > 32 and occluder.sum() >= 4
    np.testing.assert_allclose(blind[plane], free[plane], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(blind[occluder], seen[occluder], rtol=1e-5, atol=1e-7)
    assert np.all(np.abs(blind[occluder] - free[occluder]) > 1e-3)  # camera rays see it
    assert np.mean(seen[plane] < 0.9 * blind[plane]) > 0.5  # it does shadow the plane
    if intersect == "embree":
        kernel = rendered("occluded", visibility=False, intersect="kernel").image
        np.testing.assert_allclose(blind, kernel, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("strategy", ["power", "optimal"])
def test_no_visibility_unbiased(strategy):
    """Both diagnostics and three techniques: power and optimal MIS converge to the
    unoccluded closed form at the fixed points on the plane."""
    res = rendered("occluded", strategy=strategy, spp=64, seed=3, camera_jitter=False,
                   visibility=False)
    x, _ = camera_hits("occluded", camera_jitter=False)
    expected = H.rect_radiance(x, (LIGHT,)).reshape(H.HEIGHT, H.WIDTH)
    plane = always("plane", 1, camera_jitter=False)
    assert_matches(res, expected, plane, f"{strategy}, no visibility")


def test_options_checked_recorded_and_on_the_command_line(tmp_path):
    with pytest.raises(ValueError, match="visibility: expected True or False, got 1"):
        render(FREE, _config(visibility=1), progress=False)
    stats = rendered("free", intersect="kernel").stats["config"]
    assert stats["camera_jitter"] is True and stats["visibility"] is True
    out = tmp_path / "x.npy"
    assert main(["render", "boards", "--resolution", "4x4", "--spp", "1", "--quiet",
                 "--no-camera-jitter", "--no-visibility", "--out", str(out)]) == 0
    text = (tmp_path / "x.npy.json").read_text()
    assert '"camera_jitter": false' in text and '"visibility": false' in text, text

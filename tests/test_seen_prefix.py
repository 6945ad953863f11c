"""The seen prefix (`passes.SEEN_STEPS`): on the Embree path the kernels shade only the pixels
whose footprint may see the scene, and the image is that of shading them all."""

import dataclasses
import warnings
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from jaxmis.mitsuba import load_scene
from jaxmis.render import passes
from jaxmis.render.prepare import prepare, seen_pixels
from jaxmis.render.render import RenderConfig, render

SCENES = Path(__file__).parent / "scenes"
# box_area_v3 at 48x32 through a 60 degree lens: half the film sees nothing
CFG = RenderConfig(strategy="optimal", techniques=("bsdf", "area"), spp=4, seed=5,
                   intersect="embree", layers=True)


def _scene(name="box_area_v3", width=48, height=32, fov=60.0):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = load_scene(SCENES / f"{name}.xml")
    return dataclasses.replace(scene, sensor=dataclasses.replace(
        scene.sensor, width=width, height=height, fov=fov))


@pytest.fixture(scope="module", params=[512, 1 << 12], ids=["3 tiles", "2 passes per call"])
def tiling(request):
    """Tile size, and the render with every pixel shaded: 3 tiles of 512 pixels (all, part
    and none of them seen), or one tile of the whole film with 2 passes per kernel call."""
    cfg = dataclasses.replace(CFG, tile_pixels=request.param)
    with pytest.MonkeyPatch.context() as m:
        m.setattr(passes, "SEEN_MAX_SHARE", -1.0)
        res = render(_scene(), cfg, progress=False)
    assert res.stats["shaded_share"] == 1.0
    return cfg, res


def _assert_same(a, b):
    np.testing.assert_array_equal(a.image, b.image)
    assert a.layers.keys() == b.layers.keys()
    for k in a.layers:
        np.testing.assert_array_equal(a.layers[k], b.layers[k], err_msg=k)


def test_seen_pixels_hold_every_jittered_hit():
    """64 passes of jittered camera rays: every pixel with a hit is in `seen_pixels`, which
    leaves out a good part of the film (else the test has no teeth)."""
    scene = _scene()
    p = prepare(scene, CFG)
    seen = seen_pixels(p.tracer, p.camera)
    assert 0.3 < seen.mean() < 0.7
    st = passes._static(p, 64)
    pixels = jnp.arange(p.camera.num_pixels, dtype=jnp.int32)
    o, d = (np.asarray(a) for a in passes._camera_rays(
        p.camera.kernel_params(jnp.float32), jnp.uint32(7), jnp.int32(0), pixels, st=st))
    hit = (p.tracer.closest_hit(o, d).prim >= 0).reshape(64, -1).any(0)
    assert hit.sum() > 0.25 * hit.size and not np.any(hit & ~seen)


def test_seen_prefix_render_equals_whole(tiling):
    """The image and layers are those of shading every pixel, bit for bit, and no item had
    to run whole."""
    cfg, whole = tiling
    res = render(_scene(), cfg, progress=False)
    assert res.stats["shaded_share"] < 0.6 and res.stats["whole_items"] == 0
    _assert_same(res, whole)


def test_seen_prefix_runs_whole_where_a_ray_outside_hits(monkeypatch, tiling):
    """A probe that leaves out seen pixels: the items whose rays outside the prefix hit run
    whole, and the image is still that of shading every pixel."""
    def too_few(tracer, camera):
        seen = seen_pixels(tracer, camera)
        return seen & (np.arange(seen.size) < seen.size // 3)

    cfg, whole = tiling
    monkeypatch.setattr(passes, "seen_pixels", too_few)
    res = render(_scene(), cfg, progress=False)
    assert res.stats["whole_items"] > 0
    _assert_same(res, whole)


def test_checkpoint_in_image_order(tmp_path, monkeypatch, tiling):
    """A checkpoint written with the seen-first order stores the accumulators in image
    order: a render in image order (every pixel shaded, one tile) resumes from it."""
    cfg, whole = tiling
    ck = tmp_path / "ck.npz"
    half = render(_scene(), dataclasses.replace(cfg, spp=2), progress=False, checkpoint=ck)
    assert half.stats["shaded_share"] < 0.7
    monkeypatch.setattr(passes, "SEEN_MAX_SHARE", -1.0)
    resumed = render(_scene(), dataclasses.replace(cfg, tile_pixels=1 << 12), progress=False,
                     resume=ck)
    assert resumed.stats["resumed_from_spp"] == 2 and resumed.stats["shaded_share"] == 1.0
    np.testing.assert_allclose(resumed.image, whole.image, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("intersect", ["embree", "kernel"])
def test_seen_prefix_with_spheres(monkeypatch, intersect):
    """spheres_v05: sphere lights behind the camera and a sphere in view, intersected inside
    the kernels on both paths (and on the host for the Embree path's check of the rays
    outside the prefix). The image is that of shading every pixel, also where the probe
    leaves out seen pixels and items run whole."""
    scene = _scene("spheres_v05", 40, 30, fov=70.0)
    cfg = RenderConfig(strategy="power", techniques=("bsdf", "spherical"), spp=2, seed=1,
                       intersect=intersect)
    monkeypatch.setattr(passes, "SEEN_MAX_SHARE", -1.0)
    whole = render(scene, cfg, progress=False)
    monkeypatch.setattr(passes, "SEEN_MAX_SHARE", 1.0)
    res = render(scene, cfg, progress=False)
    assert res.stats["shaded_share"] < 0.9 and res.stats["whole_items"] == 0
    np.testing.assert_array_equal(res.image, whole.image)
    monkeypatch.setattr(passes, "seen_pixels", lambda tracer, camera: np.arange(
        camera.num_pixels) < camera.num_pixels // 2)
    res = render(scene, cfg, progress=False)
    assert res.stats["whole_items"] > 0
    np.testing.assert_array_equal(res.image, whole.image)


def test_rest_check_sees_spheres_and_grazes():
    """The Embree path's check of the rays outside the prefix tests the spheres on the host
    (Embree holds only triangles); a ray that grazes a sphere within 0.1% of its radius
    counts as a hit, so the item runs whole rather than trust a rounding."""
    from jaxmis.geometry import RayTracer, Spheres

    tracer = RayTracer(None, Spheres([[0.0, 0.0, 5.0]], [1.0]))
    o = np.zeros((2 * 4, 3), np.float32)  # 2 passes of 4 pixels, the first 2 seen
    d = np.tile(np.float32([0, 0, -1]), (8, 1))
    prim = np.full(8, -1, np.int32)
    seen, pixels = np.arange(2), np.arange(4)

    def check(d):
        timing = {}
        out = passes._seen_prefix(tracer, o, d, prim, pixels, seen, 2, timing)
        return timing.get("whole", 0), out

    def passing_at(distance):  # the direction whose ray passes the centre at `distance`
        sin = distance / 5.0
        return np.float32([sin, 0.0, np.sqrt(1 - sin * sin)])

    whole, (p, px) = check(d)
    assert whole == 0 and px is seen and p.shape == (4,)
    for distance in (0.0, 1.0004):  # through the sphere; a graze
        d2 = d.copy()
        d2[7] = passing_at(distance)
        whole, (p, px) = check(d2)
        assert whole == 1 and px is pixels and p.shape == (8,)
    d2 = d.copy()
    d2[7] = passing_at(1.01)
    assert check(d2)[0] == 0  # a clear miss

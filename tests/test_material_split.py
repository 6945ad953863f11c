"""The split of a kernel call's samples by material (`integrator.MaterialSplit`): the
microfacet BSDF code on the samples on microfacet materials only, gathered in chunks, the
diffuse lobe on all. The same samples through the split and the unsplit code must agree:
per BSDF call with every share of microfacet samples (none, one chunk, several, all) and
per render, where some tiles hold no microfacet sample at all.
"""

import dataclasses
import pathlib
import types
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from render_helpers import plane, rect_light

from jaxmis.geometry import compose, look_at, rectangle, scale, translate
from jaxmis.mitsuba import load_scene
from jaxmis.render import bsdf as B
from jaxmis.render import integrator as I
from jaxmis.render import passes
from jaxmis.render import prepare as P
from jaxmis.render.render import RenderConfig, prepare, render
from jaxmis.render.scene import Scene, Sensor, Shape
from jaxmis.render.vec import Vec3

SCENES = pathlib.Path(__file__).parent / "scenes"
MATERIALS = (B.diffuse(0.6), B.two_sided(B.diffuse(0.3)),
             B.rough_conductor(alpha=0.2, eta=0.2, k=3.0, distribution="ggx"),
             B.rough_conductor(alpha_u=0.1, alpha_v=0.3, distribution="beckmann"),
             B.rough_plastic(0.4, alpha=0.15, distribution="beckmann"),
             B.rough_plastic(0.2, alpha=0.3, distribution="ggx"))


@pytest.mark.parametrize("k", [1, 255, 256, 257, 1000])
def test_running_count_matches_cumsum(k):
    mask = np.random.default_rng(k).random(k) < 0.3
    np.testing.assert_array_equal(np.asarray(I._running_count(jnp.asarray(mask))),
                                  np.cumsum(mask))


def _directions(rng, k):
    v = rng.normal(size=(3, k))
    v /= np.linalg.norm(v, axis=0)
    v[2] = np.where(rng.random(k) < 0.8, np.abs(v[2]), v[2])  # mostly above the horizon
    return Vec3(*(jnp.asarray(c, jnp.float32) for c in v))


def test_split_bsdf_calls_match_unsplit():
    """`eval_pdf` and `sample_direction` on 512 samples, none, 5%, 30% and all of them on
    microfacet materials: no chunk, 1, 3 and all 8 chunks of 64 in use."""
    rng = np.random.default_rng(7)
    k = 512
    scene = types.SimpleNamespace(  # what `_bsdf` and the split read
        materials=B.MaterialTable.from_list(MATERIALS, dtype=jnp.float32).params)
    wi, wo = _directions(rng, k), _directions(rng, k)
    u = [jnp.asarray(rng.random(k), jnp.float32) for _ in range(3)]

    @jax.jit
    def calls(ids, split):
        return (I._bsdf(scene, split, ids, B.eval_pdf, wi, wo),
                I._bsdf(scene, split, ids, B.sample_direction, wi, *u))

    for share in (0.0, 0.05, 0.3, 1.0):
        ids = np.where(rng.random(k) < share, rng.integers(2, 6, k), rng.integers(0, 2, k))
        ids = jnp.asarray(ids, jnp.int32)
        split = I.material_split(scene, ids)
        assert int(split.count) == int(np.sum(np.asarray(ids) >= 2))
        # float32 rounding differs between the two programs' fusions; Beckmann sampling's
        # Newton steps on erfinv amplify it to a few 1e-6 in a direction's components
        for got, want in zip(jax.tree.leaves(calls(ids, split)),
                             jax.tree.leaves(calls(ids, None))):
            np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=2e-5,
                                       atol=2e-5, err_msg=f"share {share}")


def _boards_scene() -> Scene:
    """A diffuse plane with a Beckmann plastic and a GGX conductor board on it, seen
    obliquely: most pixels diffuse, rows of the film without any microfacet sample."""
    def board(x, material, name):
        m = compose(scale([0.15, 0.15, 1.0]), translate([x, 0.1, 0.02]))
        return Shape(material, mesh=rectangle(m), rectangle=True, name=name)

    sensor = Sensor(look_at([0.0, -1.2, 1.0], [0.0, 0.2, 0.0], [0, 0, 1]), fov=50.0,
                    width=24, height=16, spp=4)
    return Scene("boards", sensor, (plane(), board(-0.25, MATERIALS[4], "plastic"),
                                    board(0.25, MATERIALS[2], "conductor"),
                                    rect_light((0.0, 0.0, 1.5), (0.3, 0.3), 4.0)))


def test_split_render_matches_unsplit(monkeypatch):
    """A render in tiles of 96 samples, split into chunks of 6, equals the unsplit render:
    of its four tiles two hold no microfacet sample, the others fill 2 and 3 chunks. (The
    in-kernel path shares the kernels' code; tests/test_mitsuba_render.py checks its split
    renders of meshlight_v05 against Mitsuba 3.)"""
    scene = _boards_scene()
    cfg = RenderConfig(strategy="power", techniques=("bsdf", "area"), spp=4, seed=2,
                       tile_pixels=96, intersect="embree")
    assert prepare(scene, cfg).split_materials
    monkeypatch.setattr(I, "SPLIT_MIN_SAMPLES", 64)
    monkeypatch.setattr(I, "MICROFACET_CHUNKS", 16)
    split = render(scene, cfg, progress=False).image
    monkeypatch.setattr(P, "SPLIT_MAX_SHARE", -1.0)
    assert not prepare(scene, cfg).split_materials
    whole = render(scene, cfg, progress=False).image
    np.testing.assert_allclose(split, whole, rtol=1e-6, atol=1e-7)
    assert np.all(np.isfinite(whole)) and whole.max() > 0


def _scene_file(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_scene(SCENES / f"{name}.xml")


@pytest.mark.parametrize("name, expected", [("box_area_v3", True), ("meshlight_v05", True),
                                            ("veach_v05", False)])
def test_split_where_few_camera_rays_hit_microfacet_materials(name, expected):
    """box_area_v3 and meshlight_v05: 7% and 6% of the camera rays hit their microfacet
    materials (split); veach_v05: its glossy plates fill most of the film (not split). The
    split scenes' 32x24 films take 64 passes per kernel call, enough to split:
    tests/test_mitsuba_render.py checks those renders against Mitsuba 3."""
    scene = _scene_file(name)
    cfg = RenderConfig(strategy="power", techniques=("bsdf", "area"))
    assert prepare(scene, cfg).split_materials is expected
    if expected:
        assert (scene.sensor.width, scene.sensor.height) == (32, 24)
        assert 32 * 24 * passes.MAX_PASSES_PER_CALL >= I.SPLIT_MIN_SAMPLES


def test_no_split_without_both_diffuse_and_microfacet_materials():
    scene = _boards_scene()
    cfg = RenderConfig(strategy="power", techniques=("bsdf", "area"))
    diffuse = dataclasses.replace(scene, shapes=tuple(
        dataclasses.replace(s, material=B.diffuse(0.5)) for s in scene.shapes))
    assert not prepare(diffuse, cfg).split_materials
    glossy = dataclasses.replace(scene, shapes=tuple(
        dataclasses.replace(s, material=MATERIALS[2]) for s in scene.shapes))
    assert not prepare(glossy, cfg).split_materials

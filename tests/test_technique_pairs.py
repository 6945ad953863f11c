"""Light techniques as (sampling method, light selection) pairs: `area@trained,area@uniform`.

Scene: the closed-form plane of tests/render_helpers.py under its three rectangle lights
(8 x 8 pixels, each an independent replicate of nearly the same integral), plus, for the
renders, a fourth light facing away from the plane (it contributes nothing).

1. Unbiasedness, every strategy, with a trained pmf of floor 0 learnt from one training pass
   per pixel (so the pmf is 0 for lights that do contribute in many pixels, and only the
   uniform partner samples them): |mean error| < K_SIGMA * se, se = sqrt(sum_k v_k) / P from
   the renderer's variance layer (calibrated in tests/test_render.py), and the bound itself
   is below 0.5% of the expected mean, so a 0.5% bias fails it.
2. The density of every technique at every sample (drawn by any technique) against a
   brute-force float64 numpy sum over the lights the sample's ray meets, for random
   per-pixel pmfs with zeros, on both intersection paths.
3. Chi-square of `area@trained` and `spherical@trained` samples (pmf times the light's
   sampler, drawn by `shade`) against the density `evaluate` reports, binned per light on
   the light's plane (tests/chi2_helpers.py), and that density's normalisation.
4. Parsing, labels, layers, checkpoints, refusals (Python API and CLI).
Seeds fixed throughout.
"""

import dataclasses
import functools
import zlib
from unittest import mock

import chi2_helpers as C
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import render_helpers as H

from jaxmis.cli import main
from jaxmis.estimators import Single, make_strategy
from jaxmis.geometry import PerspectiveCamera
from jaxmis.render import command
from jaxmis.render import lights as L
from jaxmis.render import render as R
from jaxmis.render.integrator import (
    TechniqueSet,
    covering_technique,
    evaluate,
    shade,
    technique_pairs,
)
from jaxmis.render.output import read_exr, write_render
from jaxmis.render.passes import pass_samples
from jaxmis.render.render import RenderConfig, check_strategy, prepare, render, trace_pass
from jaxmis.render.selection import train_selection
from jaxmis.render.vec import Vec3

K_SIGMA = 4.0
MAX_BIAS = 0.005  # the bound K_SIGMA * se must lie below this share of the expected mean
PAIRS = ("bsdf", "area@trained", "area@uniform")
SIDE = 64  # the renders' film: 4096 replicates, enough to resolve a 0.5% bias
TRAINED = RenderConfig(techniques=PAIRS, selection_training=1, selection_tile=1,
                       selection_floor=0.0, seed=3, layers=True, resolution=(SIDE, SIDE))


def _expected_image(sub=4):
    """`H.expected_image` of `H.rect_radiance` on the SIDE x SIDE film (same field of view)."""
    cam = PerspectiveCamera(SIDE, SIDE, H.FOV, "x", H.CAMERA)
    g = (np.arange(sub) + 0.5) / sub
    jitter = np.tile(np.stack(np.meshgrid(g, g), -1).reshape(-1, 2), (SIDE * SIDE, 1))
    pixel = np.repeat(np.arange(SIDE * SIDE), sub * sub)
    o, d = (np.asarray(a, np.float64) for a in cam.generate_rays(pixel, jitter))
    p = o + (-o[:, 2] / d[:, 2])[:, None] * d
    return H.rect_radiance(p).reshape(SIDE * SIDE, sub * sub).mean(1).reshape(SIDE, SIDE)


EXPECTED = _expected_image()


# ------------------------------------------------------------------------------------------
# 1. unbiased with every strategy
# ------------------------------------------------------------------------------------------

# spp per strategy (multiples of 16: every render shares one compiled kernel); Fan's ridge
# biases by design, so it runs as Owen & Zhou's regression (ridge 0) over large batches
# (bias O(1/M), M samples per batch)
STRATEGIES = {"balance": 256, "power": 256, "cutoff": 256, "maximum": 256, "optimal": 256,
              "optimal-progressive": 256, "optimal-trained": 256, "optimal-indep": 640,
              "fan": 256}
OPTIONS = {"fan": dict(batch=64, ridge=0.0)}


@functools.cache
def rendered(strategy, spp=None):
    """The render of `strategy` and the trained pmf it used (recorded from the render's own
    `train_selection` call)."""
    cfg = dataclasses.replace(TRAINED, strategy=make_strategy(strategy,
                                                              **OPTIONS.get(strategy, {})),
                              spp=spp or STRATEGIES[strategy])
    trainings = []

    def train_and_record(*args, **kwargs):
        trainings.append(train_selection(*args, **kwargs))
        return trainings[-1]

    with mock.patch.object(R, "train_selection", train_and_record):
        result = render(H.dark_scene(), cfg, progress=False)
    (training,) = trainings
    return result, training.pmf


def test_trained_pmf_of_floor_zero_misses_contributing_lights():
    """The premise of the unbiasedness tests: with one training pass per pixel, the trained
    pmf of the renders is 0 for a light that contributes (light 2, the dimmest) in a good
    share of the pixels, so that only area@uniform samples it there."""
    _, pmf = rendered("balance")
    seen = np.any(pmf != 0.25, axis=1)  # pixels whose training pass saw no light: uniform
    assert seen.mean() > 0.9 and np.all(pmf[seen, 3] == 0)  # the light facing away
    missed = np.mean(pmf[seen, :3] == 0, axis=0)
    assert missed[2] > 0.2, missed


@pytest.mark.parametrize("strategy", list(STRATEGIES))
def test_mixed_selections_unbiased(strategy):
    res, _ = rendered(strategy)
    img = res.image[..., 0].astype(np.float64)
    var = res.layers["variance"][..., 0].astype(np.float64)
    err, se = (img - EXPECTED).mean(), np.sqrt(var.sum()) / img.size
    bound = K_SIGMA * se
    print(f"{strategy}: error {err / EXPECTED.mean():+.2e}, bound {bound / EXPECTED.mean():.2e}"
          " of the mean")
    assert abs(err) < bound, f"{strategy}: |err| = {abs(err):.3e} >= {K_SIGMA} * {se:.3e}"
    # resolution: a bias of MAX_BIAS of the value would exceed the bound
    assert bound < MAX_BIAS * EXPECTED.mean(), (strategy, bound, EXPECTED.mean())
    assert res.stats["technique_slots"] == list(PAIRS)
    assert res.stats["selection_training"]["floor"] == 0.0


# ------------------------------------------------------------------------------------------
# 2. densities against a brute-force sum over the lights
# ------------------------------------------------------------------------------------------

DENSITY_SET = ("bsdf", "area@trained", "spherical@trained", "area@uniform",
               "spherical@power")


def _random_pmfs(num_pixels, num_lights, rng):
    """Per-pixel pmfs with some zero entries (never all)."""
    pmf = rng.random((num_pixels, num_lights)) * (rng.random((num_pixels, num_lights)) > 0.3)
    pmf[np.arange(num_pixels), rng.integers(0, num_lights, num_pixels)] += 0.5
    return pmf / pmf.sum(1, keepdims=True)


def _rect_solid_angle(x, corners):
    """Solid angle [K] of the planar quadrilateral `corners` [4, 3] seen from `x` [K, 3]:
    two triangles by van Oosterom and Strackee."""
    total = 0.0
    for a, b, c in ((0, 1, 2), (0, 2, 3)):
        r = [corners[i][None] - x for i in (a, b, c)]
        n = [np.linalg.norm(v, axis=1) for v in r]
        num = np.abs(np.einsum("ki,ki->k", r[0], np.cross(r[1], r[2])))
        den = (n[0] * n[1] * n[2] + np.einsum("ki,ki->k", r[0], r[1]) * n[2]
               + np.einsum("ki,ki->k", r[0], r[2]) * n[1]
               + np.einsum("ki,ki->k", r[1], r[2]) * n[0])
        total = total + 2 * np.arctan2(num, den)
    return total


def brute_force_densities(x, w, pixel, pmfs):
    """`[K, 5]`: each of `DENSITY_SET`'s densities at directions `w` from points `x` on the
    plane (normal +z), summed over every light the ray meets (float64)."""
    dens = np.zeros((len(x), len(DENSITY_SET)))
    dens[:, 0] = np.maximum(w[:, 2], 0) / np.pi  # diffuse BSDF sampling: cos / pi
    for light_id, (center, half, _) in enumerate(H.RECT_LIGHTS):
        center = np.asarray(center, float)
        t = (center[2] - x[:, 2]) / w[:, 2]
        y = x + t[:, None] * w
        hit = (t > 0) & (np.abs(y[:, 0] - center[0]) <= half[0]) & (
            np.abs(y[:, 1] - center[1]) <= half[1])
        area = 4 * half[0] * half[1]
        p_area = t * t / (area * np.abs(w[:, 2]))  # dist^2 / (A cos) with |w| = 1
        corners = np.array([center + [sx * half[0], sy * half[1], 0]
                            for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
        p_sph = 1 / _rect_solid_angle(x, corners)
        for i, (method, sel) in enumerate(technique_pairs(DENSITY_SET, "uniform")):
            if method == "bsdf":
                continue
            prob = pmfs[sel][pixel, light_id] if pmfs[sel].ndim == 2 else pmfs[sel][light_id]
            dens[:, i] += np.where(hit, prob * (p_area if method == "area" else p_sph), 0)
    return dens


@pytest.mark.parametrize("intersect", ["kernel", "embree"])
def test_densities_match_brute_force_sum_over_lights(intersect):
    scene = H.rect_scene()
    prepared = prepare(scene, RenderConfig(techniques=DENSITY_SET, intersect=intersect))
    assert prepared.in_kernel == (intersect == "kernel")
    tech = prepared.techniques
    rng = np.random.default_rng(11)
    num = scene.sensor.width * scene.sensor.height
    table = L.LightTable.from_list([L.rectangle(*_rect_args(c, h), radiance)
                                    for c, h, radiance in H.RECT_LIGHTS])
    pmfs = {"trained": _random_pmfs(num, 3, rng), "uniform": np.full(3, 1 / 3),
            "power": np.asarray(L.selection_pmf(table, "power"), np.float64)}
    np.testing.assert_allclose(np.asarray(prepared.arrays.selection[tech.pmfs.index("power")]),
                               pmfs["power"], rtol=1e-6)
    arrays = prepared.arrays._replace(selection=tuple(
        jnp.asarray(pmfs[kind], jnp.float32) for kind in tech.pmfs))
    pixels = rng.integers(0, num, 48).astype(np.int32)
    checked = np.zeros(len(DENSITY_SET), int)
    for pass_index in range(6):
        sh, ev, _ = trace_pass(prepared, arrays, pixels, 7, pass_index, {})
        f, pdfs = np.asarray(ev.f[..., 0], np.float64), np.asarray(ev.pdfs, np.float64)
        x = np.stack([np.asarray(c, np.float64) for c in sh.x], -1)
        for s in range(len(tech)):
            w = np.stack([np.asarray(c, np.float64) for c in sh.directions[s]], -1)
            w /= np.linalg.norm(w, axis=1, keepdims=True)
            lit = f[:, s] > 0  # elsewhere only the drawing technique's density is kept
            expected = brute_force_densities(x[lit], w[lit], pixels[lit], pmfs)
            np.testing.assert_allclose(pdfs[lit, s], expected, rtol=2e-3, atol=1e-6,
                                       err_msg=f"samples of {DENSITY_SET[s]}")
            checked[s] += lit.sum()
    assert np.all(checked > 20), checked  # every technique's samples reach the lights


def _rect_args(center, half):
    """`L.rectangle`'s corner and edges of a light of `H.RECT_LIGHTS` (facing down)."""
    c = np.asarray(center, float)
    return c + [-half[0], half[1], 0], np.array([2 * half[0], 0, 0]), np.array([0, -2 * half[1], 0])


# ------------------------------------------------------------------------------------------
# 3. chi-square of trained light techniques against the evaluated density
# ------------------------------------------------------------------------------------------

CHI2_SET = ("bsdf", "area@trained", "spherical@trained", "area@uniform")
# Power (experiments/chi2_trained_sweep.py): the bins' quadrature is exact here (the pdf
# is smooth in every bin; sub 4 -> 16 changes no bin by 4e-14), and at this N and LEVEL the
# test fails half the time for a 1.4% error in a light's share of the pmf, a +-2.6% linear
# gradient of the density across the lights or a 17% error in one bin; finer errors of the
# samplers' pdfs are tests/test_lights.py's pointwise Jacobian check's.
N_CHI2 = 200_000
NU = NV = 8
LEVEL = C.sidak(0.01, 2)


@functools.cache
def _chi2_setup():
    scene = H.rect_scene()
    prepared = prepare(scene, RenderConfig(techniques=CHI2_SET, intersect="kernel"),
                       dtype=jnp.float64)
    tech = prepared.techniques
    num = scene.sensor.width * scene.sensor.height
    pmf = np.zeros((num, 3))
    pixel = 21
    pmf[pixel] = (0.55, 0.0, 0.45)  # a light of probability 0: its bins must stay empty
    pmf[pixel - 1] = (0.1, 0.2, 0.7)  # not this pixel's: must not be read
    arrays = prepared.arrays._replace(selection=tuple(
        jnp.asarray(pmf) if kind == "trained" else a
        for kind, a in zip(tech.pmfs, prepared.arrays.selection)))
    o, d, _ = pass_samples(prepared, arrays, np.array([pixel]), 0, 0)
    o, d = (np.array([float(c[0]) for c in v]) for v in (o, d))
    hit = prepared.tracer.closest_hit(o[None].astype(np.float32), d[None].astype(np.float32))
    return prepared, arrays, pixel, o, d, int(hit.prim[0])


def _shading(arrays, tech, o, d, prim, pixel, u):
    """`shade` of `u.shape[1]` samples of one camera ray (`o`, `d`) hitting `prim`."""
    k = u.shape[1]
    return shade(arrays, tech, Vec3(*(jnp.full(k, c) for c in o)),
                 Vec3(*(jnp.full(k, c) for c in d)), jnp.full(k, prim), tuple(u),
                 jnp.full(k, pixel))


@functools.partial(jax.jit, static_argnames=("tech", "eps"))
def _node_densities(arrays, o, d, prim, pixel, x, dom_m, dom_p, face, height, nodes, *,
                    tech, eps):
    """`[S, K]`: every technique's density as `evaluate` reports it at the `K` quadrature
    nodes of one light's plane (`face`: one of its triangles, `height`: its plane's z),
    times the nodes' Jacobians and weights."""
    uu, vv, ww = nodes
    wq, jac = C.forward(3, dom_m, dom_p, uu, vv)
    k = uu.shape[0]
    q = _shading(arrays, tech, o, d, prim, pixel, jnp.full((3 * len(tech), k), 0.5))
    q = q._replace(directions=(wq, *q.directions[1:]))  # the BSDF slot's, at the node
    t = (height - x[2] - eps) / wq.z  # to the light's plane from the offset origin
    _, rows, _ = evaluate(arrays, tech, q, jnp.full((len(tech), k), face),
                          jnp.ones((len(tech), k), bool), eps,
                          jnp.broadcast_to(t, (len(tech), k)))
    return jnp.stack(rows[0]) * jac * ww


def _bin_probabilities(*args, tech, eps):
    """`[fine, coarse]`, each `[S, NU, NV]`: the densities of `_node_densities` integrated
    over the bins with `_NODES`' two rules, evaluated in one call (one compiled shape)."""
    nodes = tuple(np.concatenate(parts) for parts in zip(*_NODES))
    f = np.asarray(_node_densities(*args, nodes, tech=tech, eps=eps))
    out, start = [], 0
    for rule in _NODES:
        size = len(rule[0])
        per = int(round(np.sqrt(size / (NU * NV))))
        out.append(f[:, start:start + size].reshape(len(tech), NU, per, NV, per)
                   .sum(axis=(2, 4)))
        start += size
    return out


@pytest.mark.parametrize("technique", ["area@trained", "spherical@trained"])
def test_chi2_trained_light_technique(technique):
    prepared, arrays, pixel, o, d, prim = _chi2_setup()
    tech = prepared.techniques
    slot = tech.spelled.index(technique)
    u = np.random.default_rng(zlib.crc32(technique.encode())).random((3 * len(tech), N_CHI2))
    sh = jax.jit(_shading, static_argnums=(1,))(arrays, tech, o, d, prim, pixel,
                                                jnp.asarray(u))
    x = np.array([float(c[0]) for c in sh.x])
    light, ok = np.asarray(sh.light[slot]), np.asarray(sh.ok[slot])
    prim_light = np.asarray(prepared.arrays.prim_light)
    observed, prob, coarse_sum = [], [], 0.0
    for light_id, (center, half, _) in enumerate(H.RECT_LIGHTS):
        dom = C.light_plane(L.rectangle(*_rect_args(center, half), 1.0), x)
        w = jax.tree.map(lambda a: a[ok & (light == light_id)], sh.directions[slot])
        bins = np.asarray(C.inverse(3, dom.m, dom.p, w, NU, NV))
        assert np.all(bins < NU * NV), "a sample of light l outside its plane's domain"
        observed.append(np.bincount(bins, minlength=NU * NV))
        face = int(np.flatnonzero(prim_light == light_id)[0])
        fine, coarse = (b[slot].ravel() for b in _bin_probabilities(
            arrays, o, d, prim, pixel, x, dom.m, dom.p, face, center[2], tech=tech,
            eps=prepared.tracer.epsilon))
        prob.append(fine)
        coarse_sum += coarse.sum()
    observed, prob = np.concatenate(observed), np.concatenate(prob)
    # the density integrates to 1 (pmf 0.55 + 0 + 0.45, each light's sampler normalised)
    assert abs(prob.sum() - 1) < 1e-3 + 2 * abs(prob.sum() - coarse_sum), prob.sum()
    assert observed[NU * NV:2 * NU * NV].sum() == 0  # light 1 has probability 0
    failed = int((~ok).sum())
    assert failed < 1e-3 * N_CHI2, failed
    r = C.pearson(observed, prob, 0)
    print(f"{technique}: p = {r.p_value:.3g}, chi2 = {r.chi2:.1f}, dof = {r.dof}")
    assert r.n_zero_cell == 0 and r.p_value > LEVEL, (technique, r)


_NODES = [C.quadrature(NU, NV, sub, 3) for sub in (4, 2)]


# ------------------------------------------------------------------------------------------
# 4. parsing, labels, layers, checkpoints, refusals
# ------------------------------------------------------------------------------------------

def test_parsing_and_slots():
    t = TechniqueSet.build(("bsdf", "area@trained", "area", "spherical@power"), "uniform",
                           [L.RECTANGLE] * 3)
    assert t.names == ("bsdf", "area", "area", "spherical")
    assert t.pmfs == ("trained", "uniform", "power")
    assert t.selections == (None, 0, 1, 2)
    assert t.labels == ("bsdf", "area@trained", "area", "spherical@power")
    assert technique_pairs(("area",), "trained") == (("area", "trained"),)
    assert covering_technique(("bsdf", "area@trained"), "uniform") is None
    assert covering_technique(("area@trained", "spherical"), "power") == "spherical"
    assert covering_technique(("bsdf", "area@trained", "area@uniform"), "trained") == \
        "area@uniform"
    check_strategy(Single(), ("area@trained",))  # one pair technique alone


@pytest.mark.parametrize("techniques, selection, match", [
    (("area@best",), "uniform", r"'area@best': unknown light selection @best"),
    (("bsdf@uniform",), "uniform", r"bsdf selects no light"),
    (("area", "area@uniform"), "uniform", r"at most once, got 'area' and 'area@uniform'"),
    (("area@trained", "area"), "all", r"area@trained: .*cannot be mixed with light "
                                      r"selection 'all'"),
    (("laser@uniform",), "uniform", r"unknown \['laser@uniform'\]"),
])
def test_bad_pairs_refused(techniques, selection, match):
    with pytest.raises(ValueError, match=match):
        TechniqueSet.build(techniques, selection, [L.RECTANGLE] * 2)


@pytest.mark.parametrize("techniques", [("bsdf", "area@trained"),
                                        ("area@trained", "spherical@trained")])
def test_floor_zero_without_covering_partner_refused(no_work, techniques):
    with pytest.raises(ValueError, match=r"selection_floor: expected a number in \(0, 1\], got "
                                         r"0.0 \(0 only next to a light technique of uniform "
                                         r"or power selection, which samples every light"):
        render(H.dark_scene(), dataclasses.replace(TRAINED, techniques=techniques, spp=2),
               progress=False)


def test_alpha_layers_labelled_and_resume(tmp_path):
    cfg = dataclasses.replace(TRAINED, strategy="optimal", spp=16)
    ck = tmp_path / "ck.npz"
    first = render(H.dark_scene(), cfg, progress=False, checkpoint=ck)
    write_render(first, tmp_path / "out.exr")
    channels = read_exr(tmp_path / "out.exr")
    assert {"alpha.area@trained", "alpha.area@uniform", "alpha.bsdf"} <= set(channels)
    resumed = render(H.dark_scene(), dataclasses.replace(cfg, spp=32), progress=False, resume=ck)
    straight = render(H.dark_scene(), dataclasses.replace(cfg, spp=32), progress=False)
    np.testing.assert_allclose(resumed.image, straight.image, rtol=1e-6, atol=1e-9)
    with pytest.raises(ValueError, match="scene_digest"):  # another trained pmf
        render(H.dark_scene(), dataclasses.replace(cfg, spp=32, selection_tile=2),
               progress=False, resume=ck)


def test_cli_pairs(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(command, "load_any_scene", lambda name, params=None: H.dark_scene())
    out = tmp_path / "out.npy"
    common = ["render", "dark", "--quiet", "--out", str(out)]
    cases = [
        (["--techniques", "bsdf,area@sometimes"], "unknown light selection @sometimes"),
        (["--techniques", "bsdf,area@trained", "--selection-floor", "0"],
         "argument --selection-floor: expected a number in (0, 1], got '0' (0 only next to a "
         "light technique of uniform or power selection"),
        (["--techniques", "area@uniform", "--selection-floor", "0"], "--selection-floor: only "
         "with --light-selection trained or a technique @trained"),
        (["--techniques", "area@trained,area", "--light-selection", "all"],
         "cannot be mixed with light selection 'all'"),
        (["--techniques", "area@uniform,area@power", "--selection-tile", "2"],
         "--selection-tile: only with --light-selection trained or a technique @trained"),
    ]
    for extra, message in cases:
        assert main(common + extra) == 2, extra
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()
    # (the film, spp and selection options of `TRAINED`: the kernels are compiled already)
    assert main(common + ["--techniques", "bsdf,area@trained,area@uniform", "--strategy",
                          "optimal", "--selection-floor", "0", "--selection-training", "1",
                          "--selection-tile", "1", "--resolution", f"{SIDE}x{SIDE}",
                          "--spp", "16"]) == 0
    assert out.exists()

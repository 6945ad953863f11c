"""End-to-end tests of the renderer (jaxmis.render.render) against closed forms.

Scenes (tests/render_helpers.py): a diffuse plane lit by three rectangle lights of
different power, or by one sphere light; a camera looks straight down with a 1-degree field
of view, 8x8 pixels, so every pixel is an independent replicate of (nearly) the same
integral; the expected value of each pixel is the closed form averaged over its footprint.

Statistical bounds: for an image of P pixels with per-pixel variance layer v_k (the
renderer's own estimate of the variance of pixel k's value), the mean error
mean_k(image_k - expected_k) has standard error se = sqrt(sum_k v_k) / P; unbiased
estimators must satisfy |mean error| < K_SIGMA * se. `test_variance_layer_is_calibrated`
checks v_k against the spread of the pixel values, so that se cannot silently be inflated.
All seeds are fixed, so the outcomes are deterministic.

Compilation dominates the runtime: each (technique set, scene structure) compiles the
kernels once, so renders are memoized and shared between tests, and every scene of one
kind keeps the same structure (only values change).
"""

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import render_helpers as H

from jaxmis.estimators import Power, make_strategy
from jaxmis.geometry import look_at
from jaxmis.render import bsdf as B
from jaxmis.render import passes
from jaxmis.render.render import (
    RenderConfig,
    fixed_intersection_estimate,
    prepare,
    render,
    trace_pass,
)
from jaxmis.render.scene import AreaEmitter, Scene, Sensor

K_SIGMA = 4.0
SPP = 64
TRIPLE = ("bsdf", "spherical", "parallel")
SPHERE_MIS = ("bsdf", "spherical")

SCENES = {"rects": H.rect_scene(), "grazing": H.rect_scene(H.GRAZING_LIGHTS),
          "sphere": H.sphere_scene()}
EXPECTED = {"rects": H.expected_image(H.rect_radiance),
            "grazing": H.expected_image(lambda p: H.rect_radiance(p, H.GRAZING_LIGHTS)),
            "sphere": H.expected_image(H.sphere_radiance)}

@functools.cache
def rendered(scene: str, techniques: tuple, strategy: str = "single", spp: int = SPP,
             light_selection: str = "uniform", seed: int = 1, **kw):
    cfg = RenderConfig(strategy=make_strategy(strategy, **kw), techniques=techniques, spp=spp,
                       seed=seed, light_selection=light_selection, layers=True)
    return render(SCENES[scene], cfg, progress=False)


@dataclasses.dataclass
class Stats:
    err: float  # mean over pixels of (image - expected)
    se: float  # its standard error from the variance layer
    emp_se: float  # its standard error from the spread of the pixel values
    pixel_sd: float  # sqrt(mean variance layer): per-pixel standard deviation
    rms: float  # per-pixel RMS error against the closed form
    nonfinite: int

    def __str__(self):
        return (f"err {self.err:+.3e}, se {self.se:.3e} (spread {self.emp_se:.3e}), "
                f"err/se {self.err / self.se:+.2f}")


def stats_of(res, scene: str) -> Stats:
    img = res.image.astype(np.float64)
    var = res.layers["variance"].astype(np.float64)
    assert np.all(np.isfinite(img)), "image has non-finite pixels"
    assert np.all(np.isfinite(var)) and np.all(var >= 0), "variance layer not finite/>= 0"
    # grey scene: the three channels hold the same samples (float32 solves of the few-pass
    # systems may round the channels apart by ~1e-5)
    np.testing.assert_allclose(img[..., 1:], img[..., :1].repeat(2, -1), rtol=1e-4, atol=1e-7)
    d = img[..., 0] - EXPECTED[scene]
    p = d.size
    return Stats(err=float(d.mean()), se=float(np.sqrt(var[..., 0].sum()) / p),
                 emp_se=float(d.std(ddof=1) / np.sqrt(p)),
                 pixel_sd=float(np.sqrt(var[..., 0].mean())),
                 rms=float(np.sqrt(np.mean(d**2))), nonfinite=res.stats["nonfinite_samples"])


def assert_unbiased(st: Stats, what: str):
    assert abs(st.err) < K_SIGMA * st.se, (
        f"{what}: |mean - expected| = {abs(st.err):.3e} >= {K_SIGMA}*stderr = "
        f"{K_SIGMA * st.se:.3e} ({st})")


def assert_agree(a: Stats, b: Stats, what: str):
    # same seed: the two renders share samples, so the bound (independent errors) is
    # conservative
    bound = K_SIGMA * math.hypot(a.se, b.se)
    assert abs(a.err - b.err) < bound, (
        f"{what}: |mean_a - mean_b| = {abs(a.err - b.err):.3e} >= {K_SIGMA}*sqrt(se_a^2 + "
        f"se_b^2) = {bound:.3e} (a: {a}; b: {b})")


# ------------------------------------------------------------------------------------------
# 1. closed forms, every applicable technique
# ------------------------------------------------------------------------------------------

def _case(scene, techniques, strategy="single", marks=()):
    return pytest.param(scene, techniques, strategy, marks=marks,
                        id=f"{scene}-{strategy}-{'+'.join(techniques)}")


RECT_CASES = [_case("rects", ("bsdf",)), _case("rects", ("area",)),
              _case("rects", ("spherical",)), _case("rects", ("parallel",)),
              _case("rects", TRIPLE, "power"),
              # bsdf sampling alone is hopeless for these small grazing lights
              _case("grazing", ("area",)),
              _case("grazing", ("spherical",)),
              _case("grazing", ("parallel",)),
              _case("grazing", TRIPLE, "power")]
SPHERE_CASES = [_case("sphere", ("bsdf",)), _case("sphere", ("area",)),
                _case("sphere", ("spherical",)),
                _case("sphere", SPHERE_MIS, "power")]


@pytest.mark.parametrize("scene, techniques, strategy", RECT_CASES + SPHERE_CASES)
def test_closed_form(scene, techniques, strategy):
    """Rectangle lights: L_out = rho sum_j L_j F_j (point-to-rectangle form factors);
    sphere light fully above the horizon: L_out = rho L (r/d)^2 cos(phi) = rho L sin^2(theta)
    cos(phi). Every applicable technique alone and an MIS combination."""
    st = stats_of(rendered(scene, techniques, strategy), scene)
    assert st.nonfinite == 0
    assert_unbiased(st, f"{scene}, {strategy} {techniques}")
    # and the bound is not trivially loose: stderr below 10 % of the value
    assert st.se < 0.1 * EXPECTED[scene].mean(), f"stderr {st.se:.3e} too large to test"


def test_directly_visible_emission():
    """Pixels that see a light's front show its radiance (one-sided); its back shows none."""
    cfg = RenderConfig(strategy="single", techniques=("spherical",), spp=2)
    brightest = H.RECT_LIGHTS[0]
    up = H.rect_scene(to_world=look_at([0, 0, 0.5], [0, 0, 1], [0, 1, 0]))
    np.testing.assert_allclose(render(up, cfg, progress=False).image, brightest[2], rtol=1e-6)
    down = H.rect_scene(to_world=look_at([0, 0, 2.0], [0, 0, 1], [0, 1, 0]))
    np.testing.assert_array_equal(render(down, cfg, progress=False).image, 0.0)


# ------------------------------------------------------------------------------------------
# 2. combination strategies
# ------------------------------------------------------------------------------------------

UNBIASED = ["balance", "power", "cutoff", "maximum", "optimal-progressive", "optimal-trained"]
SINGLES = [(t,) for t in TRIPLE] + [("area",)]


def _strategy_stats(name):
    if isinstance(name, tuple):
        return stats_of(rendered("rects", name, "single"), "rects")
    return stats_of(rendered("rects", TRIPLE, name), "rects")


@pytest.mark.parametrize("strategy", UNBIASED + SINGLES,
                         ids=lambda v: "single-" + v[0] if isinstance(v, tuple) else v)
def test_unbiased_strategies_agree(strategy):
    """bsdf+spherical+parallel on the rectangle scene: every unbiased strategy (and 'single'
    for each technique) matches the closed form and the balance heuristic."""
    st = _strategy_stats(strategy)
    assert st.nonfinite == 0
    assert_unbiased(st, f"strategy {strategy}")
    assert_agree(st, _strategy_stats("balance"), f"{strategy} vs balance")


@pytest.mark.parametrize("strategy", UNBIASED + ["optimal", "optimal-indep"])
def test_variance_layer_is_calibrated(strategy):
    """The variance layer predicts the actual spread of the pixel values (64 replicates)."""
    st = _strategy_stats(strategy)
    ratio = (st.emp_se / st.se) ** 2
    lo, hi = (0.5, 2.0) if strategy != "optimal-indep" else (0.5, 2.5)
    assert lo < ratio < hi, (
        f"{strategy}: empirical variance / variance layer = {ratio:.2f} outside [{lo}, {hi}]")


@pytest.mark.parametrize("strategy", ["optimal", "optimal-indep"])
def test_direct_optimal_estimators_converge(strategy):
    """The direct estimators (alpha from the same / independent passes) are only
    consistent: at high spp they match the closed form within K_SIGMA stderr, and their
    per-pixel RMS error shrinks like 1/sqrt(spp) (more than 2x from 8 to 128 spp)."""
    lo = stats_of(rendered("rects", TRIPLE, strategy, spp=8), "rects")
    hi = stats_of(rendered("rects", TRIPLE, strategy, spp=128), "rects")
    assert_unbiased(hi, f"{strategy} at 128 spp")
    assert hi.rms < lo.rms / 2, (
        f"{strategy}: RMS error {hi.rms:.3e} at 128 spp not < half of {lo.rms:.3e} at 8 spp")
    assert_unbiased(stats_of(rendered("rects", TRIPLE, strategy), "rects"),
                    f"{strategy} at {SPP} spp")


def test_fan_bias_shrinks_with_the_batch():
    """Fan et al.'s per-batch ridge regression is biased by design. Ridge -> 0 does *not*
    remove the bias: it becomes Owen & Zhou's regression on each batch of
    M = batch x techniques samples, biased by O(1/M) (the coefficients are fitted on the
    samples they correct; measured +18 % at batch 4 here). So check the O(1/M) behaviour
    instead: at ridge 1e-3 the bias at least halves from batch 4 to batch 16 (1/M predicts
    4x), and at batch 16 fan agrees with the balance heuristic. Biases are printed."""
    mean = EXPECTED["rects"].mean()
    runs = {(batch, ridge): stats_of(rendered("rects", TRIPLE, "fan", batch=batch,
                                              ridge=ridge), "rects")
            for batch, ridge in [(4, 1.0), (4, 1e-3), (16, 1e-3)]}
    for (batch, ridge), st in runs.items():
        print(f"\nfan batch {batch} ridge {ridge}: relative bias {st.err / mean:+.2%} "
              f"+- {st.se / mean:.2%}")
    small, big = runs[4, 1e-3], runs[16, 1e-3]
    assert abs(big.err) < abs(small.err) / 2, (
        f"fan bias at batch 16 ({big.err:+.3e}) not < half that at batch 4 ({small.err:+.3e})")
    assert_agree(big, _strategy_stats("balance"), "fan (batch 16, ridge 1e-3) vs balance")


# ------------------------------------------------------------------------------------------
# 3. light selection
# ------------------------------------------------------------------------------------------

SELECTION_CASES = [(("spherical",), "single"), (TRIPLE, "balance")]


@pytest.mark.parametrize("techniques, strategy", SELECTION_CASES,
                         ids=lambda v: "+".join(v) if isinstance(v, tuple) else v)
def test_light_selection_agree_and_power_helps(techniques, strategy):
    """Three lights of powers 2.4 : 0.48 : 0.1 (the powerful one also the brightest):
    'uniform', 'power' and 'all' agree with the closed form and each other, and power
    selection has a lower variance than uniform selection."""
    runs = {sel: stats_of(rendered("rects", techniques, strategy, light_selection=sel), "rects")
            for sel in ("uniform", "power")}
    runs["all"] = stats_of(rendered("rects", ("area",), "single", light_selection="all"),
                           "rects")
    for sel, st in runs.items():
        assert_unbiased(st, f"selection {sel}, {strategy} {techniques}")
    for a, b in [("uniform", "power"), ("uniform", "all"), ("power", "all")]:
        assert_agree(runs[a], runs[b], f"selection {a} vs {b}")
    ratio = (runs["power"].pixel_sd / runs["uniform"].pixel_sd) ** 2
    assert ratio < 0.8, f"variance(power) / variance(uniform) = {ratio:.2f}, expected < 0.8"


# ------------------------------------------------------------------------------------------
# 4. derivatives at fixed intersections vs finite differences of full passes
# ------------------------------------------------------------------------------------------

GRAD_ALPHA, GRAD_RADIANCE, GRAD_H = 0.3, 2.0, 1e-5
GRAD_CFG = RenderConfig(strategy="power", techniques=("bsdf", "spherical"))
GRAD_PIXELS = 64


def _grad_scene(alpha, radiance):
    """Rough conductor under one rectangle light, seen at an angle (float64 kernels)."""
    base = H.rect_scene(lights=[((0.0, 0.0, 1.0), (0.3, 0.2), radiance)],
                        plane_material=B.rough_conductor(alpha, eta=0.2, k=3.0))
    sensor = Sensor(look_at([0.3, 0.2, 0.5], [0, 0, 0], [0, 1, 0]), fov=30.0, width=8, height=8)
    return Scene("grad", sensor, base.shapes)


@pytest.fixture(scope="module")
def grad_setup():
    seed = 7  # pass 0 of render(..., seed=7)
    pixels = jnp.arange(GRAD_PIXELS)
    weights = jax.random.uniform(jax.random.key(11), (GRAD_PIXELS, 3), jnp.float64)

    def full_pass(alpha, radiance):
        """A full pass (tracing included) of the rebuilt scene with the same key."""
        p = prepare(_grad_scene(alpha, radiance), GRAD_CFG, dtype=jnp.float64)
        sh, ev, _ = trace_pass(p, p.arrays, pixels, seed, 0, {})
        counts = (1,) * len(p.techniques)
        est = Power().add(counts, Power().init(counts, (GRAD_PIXELS,), 3, jnp.float64),
                          ev.pdfs, ev.f)
        return est["sum"] + jnp.stack(sh.emission, -1)

    prep = prepare(_grad_scene(GRAD_ALPHA, GRAD_RADIANCE), GRAD_CFG, dtype=jnp.float64)
    fn = fixed_intersection_estimate(prep, pixels, seed)

    def with_params(alpha, radiance_scale):
        a = prep.arrays
        m = a.materials  # material 0 is the plane's
        m = dataclasses.replace(m, alpha_u=m.alpha_u.at[0].set(alpha),
                                alpha_v=m.alpha_v.at[0].set(alpha))
        lights = dataclasses.replace(
            a.lights, radiance=jax.tree.map(lambda c: c * radiance_scale, a.lights.radiance))
        return a._replace(materials=m, lights=lights)

    def total(params):
        return jnp.sum(weights * fn(with_params(*params)))

    value, grad = jax.jit(jax.value_and_grad(total))(
        (jnp.float64(GRAD_ALPHA), jnp.float64(1.0)))
    return dict(full_pass=full_pass, fn=fn, prep=prep, weights=weights, value=float(value),
                grad=[float(g) for g in grad])


def test_fixed_intersection_estimate_reproduces_the_pass(grad_setup):
    s = grad_setup
    est = np.asarray(s["fn"](s["prep"].arrays))
    full = np.asarray(s["full_pass"](GRAD_ALPHA, GRAD_RADIANCE))
    assert np.all(np.isfinite(est)) and est.max() > 0 and np.count_nonzero(est) > GRAD_PIXELS
    np.testing.assert_allclose(est, full, rtol=1e-12, atol=1e-14)


def test_gradient_roughness_matches_central_differences(grad_setup):
    """d/d(alpha) by jax.grad at fixed intersections vs central differences (h = 1e-5) of
    full passes (re-traced, same key): relative error < 1e-6 (truncation ~ h^2)."""
    s = grad_setup
    w = np.asarray(s["weights"])

    def total(alpha):
        return float(np.sum(w * np.asarray(s["full_pass"](alpha, GRAD_RADIANCE))))

    fd = (total(GRAD_ALPHA + GRAD_H) - total(GRAD_ALPHA - GRAD_H)) / (2 * GRAD_H)
    g = s["grad"][0]
    assert abs(g) > 1.0, f"roughness derivative {g} is too small to test anything"
    assert abs(fd - g) < 1e-6 * abs(g), f"d/d alpha: grad {g!r} vs central difference {fd!r}"


def test_gradient_radiance_is_linear(grad_setup):
    """The estimate is linear in the light radiance: d/ds at s = 1 equals the estimate,
    and equals central differences of full passes with radiance L (1 +- h)."""
    s = grad_setup
    w = np.asarray(s["weights"])
    g, value = s["grad"][1], s["value"]
    assert value > 0
    assert abs(g - value) < 1e-10 * value, f"d/d(radiance scale) {g!r} != estimate {value!r}"

    def total(scale):
        return float(np.sum(w * np.asarray(s["full_pass"](GRAD_ALPHA, GRAD_RADIANCE * scale))))

    fd = (total(1 + GRAD_H) - total(1 - GRAD_H)) / (2 * GRAD_H)
    assert abs(fd - g) < 1e-8 * value, f"d/d(radiance): grad {g!r} vs central difference {fd!r}"


def _veach_pass(intersect: str):
    """`(prepared, pipeline, kernel args)` of pass 0 on a small veach scene (plates, a back
    wall, sphere lights)."""
    from jaxmis.render.builtin import veach

    p = prepare(veach(48, 32, 1), RenderConfig(techniques=("bsdf", "spherical"),
                                               intersect=intersect))
    pipe = passes.Pipeline(p, 0, 4096)
    return p, pipe, (pipe.cam, pipe.seed, jnp.int32(0), pipe.pixels[0])


def test_camera_hits_from_tracer_t_match_recomputed():
    """The in-kernel pass takes camera hit points from the tracer's `t` and normals from a
    per-primitive table; both match the differentiable recomputation on triangles and
    spheres (veach: plates and sphere lights)."""
    from jaxmis.render.integrator import shade

    p, pipe, args = _veach_pass("kernel")
    prim, t = passes._camera_hits(pipe.arrays, *args, st=pipe.st)
    o, d, u = passes._samples(*args, pipe.st)
    num_faces = pipe.arrays.faces.shape[0]
    prim_np = np.asarray(prim)
    assert np.any((prim_np >= 0) & (prim_np < num_faces)) and np.any(prim_np >= num_faces)
    fast, slow = (shade(pipe.arrays, p.techniques, o, d, prim, u, None, hit_t)
                  for hit_t in (t, None))
    np.testing.assert_array_equal(np.asarray(fast.valid), np.asarray(slow.valid))
    for a, b in zip((*fast.x, *fast.n), (*slow.x, *slow.n)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=2e-5)


def test_embree_camera_t_from_the_hit_triangle_plane():
    """Embree's camera rays return only the primitive; the kernel's ray parameter from the hit
    triangle's plane matches Embree's own `t` (veach: plates, a back wall)."""
    from jaxmis.render.integrator import triangle_t
    from jaxmis.render.vec import Vec3

    p, pipe, args = _veach_pass("embree")
    o, d = (np.asarray(a) for a in passes._camera_rays(*args, st=pipe.st))
    prim, t = p.tracer.triangle_hits(o, d)
    hit = prim >= 0
    assert hit.mean() > 0.5
    o, d = (Vec3(*(jnp.asarray(a[:, i]) for i in range(3))) for a in (o, d))
    planes = np.asarray(triangle_t(pipe.arrays, jnp.asarray(prim), o, d))
    assert np.all(np.isinf(planes[~hit]))
    np.testing.assert_allclose(planes[hit], t[hit], rtol=1e-5)


def test_large_mesh_hit_quantities_per_ray_match_the_face_table(monkeypatch):
    """Beyond `FACE_TABLE_MAX` triangles, hit normals and plane `t` come from each ray's own
    triangle instead of a per-face table; both give the same results (veach: triangles and
    spheres)."""
    from jaxmis.render import integrator as I

    _, pipe, args = _veach_pass("kernel")
    prim, t = passes._camera_hits(pipe.arrays, *args, st=pipe.st)
    o, d, _ = passes._samples(*args, pipe.st)
    num_faces = pipe.arrays.faces.shape[0]
    assert np.any(np.asarray(prim) >= num_faces) and np.any(np.asarray(prim) < num_faces)
    tri = jnp.where(prim < num_faces, prim, -1)

    def quantities():
        valid, x, n = I._surface(pipe.arrays, prim, o, d, t)
        return [np.asarray(a) for a in (valid, *x, *n, I.triangle_t(pipe.arrays, tri, o, d))]

    table = quantities()
    monkeypatch.setattr(I, "FACE_TABLE_MAX", 0)
    for a, b in zip(quantities(), table):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


def test_stacked_evaluation_matches_isolate_zero_samples():
    """`stack_evaluation`, written per component, equals stacking the parts and applying
    `weights.isolate_zero_samples`, with non-finite, zero, failed and occluded samples."""
    from jaxmis.render.integrator import stack_evaluation
    from jaxmis.weights import isolate_zero_samples

    rng = np.random.default_rng(5)
    k, s, n = 64, 3, 3
    f = rng.uniform(0.0, 2.0, (k, s, 3))
    pdfs = rng.uniform(0.0, 3.0, (k, s, n))
    f[:8] = 0.0  # occluded: f = 0 with positive densities
    pdfs[8:16, :, :] = 0.0  # failed: no density at all
    f[8:16] = 0.0
    pdfs[16:20, 0, 1] = np.nan  # non-finite density, value or emitter
    f[20:24, 1, 2] = np.inf
    pdfs[24:28, 2, 2] = 0.0  # own density zero, f > 0
    parts = (tuple(tuple(jnp.asarray(f[:, i, c]) for c in range(3)) for i in range(s)),
             tuple(tuple(jnp.asarray(pdfs[:, i, j]) for j in range(n)) for i in range(s)), None)
    ev = stack_evaluation(parts)
    good = np.isfinite(f).all(-1) & np.isfinite(pdfs).all(-1)
    f0 = np.where(good[..., None], f, 0.0)
    expected = isolate_zero_samples(np.where(good[..., None], pdfs, 0.0), f0, np.arange(s))
    np.testing.assert_array_equal(np.asarray(ev.bad), ~good)
    np.testing.assert_array_equal(np.asarray(ev.f), f0)
    np.testing.assert_array_equal(np.asarray(ev.pdfs), np.asarray(expected))
    assert np.all(np.asarray(ev.pdfs)[8:16][:, np.arange(s), np.arange(s)] == 1.0)


@pytest.mark.parametrize("intersect", ["kernel", "embree"])
def test_image_independent_of_tiling_and_threads(intersect, monkeypatch):
    """Random numbers are keyed by (seed, pass, pixel): tile size (hence passes per kernel
    call), thread/device count and the intersection engine leave the image unchanged."""
    monkeypatch.setattr(passes, "MIN_DEVICE_PIXELS", 8)  # let the 8x8 film use 2 devices
    cfg = RenderConfig(strategy="power", techniques=SPHERE_MIS, spp=6, seed=3,
                       intersect=intersect)
    ref = render(SCENES["sphere"], cfg, progress=False).image
    for kw in (dict(tile_pixels=24), dict(tile_pixels=1000, threads=1), dict(threads=2, devices=2)):
        img = render(SCENES["sphere"], dataclasses.replace(cfg, **kw), progress=False).image
        np.testing.assert_allclose(img, ref, rtol=1e-6, atol=1e-9, err_msg=str(kw))
    if intersect == "embree":
        other = render(SCENES["sphere"], dataclasses.replace(cfg, intersect="kernel"),
                       progress=False).image
        np.testing.assert_allclose(other, ref, rtol=1e-6, atol=1e-9)


# ------------------------------------------------------------------------------------------
# 5. bad input and non-finite samples
# ------------------------------------------------------------------------------------------


NO_LIGHTS = Scene("dark", H.sensor(), (H.plane(),))

BAD_INPUT = [
    ("rects", dict(strategy="bogus"), r"strategy 'bogus'"),
    ("rects", dict(techniques=("bsdf", "magic")), r"unknown \['magic'\]"),
    ("rects", dict(techniques=()), r"techniques"),
    ("rects", dict(techniques=("bsdf", "bsdf")), r"at most once"),
    ("rects", dict(light_selection="best"), r"light_selection: expected one of .*, got 'best'"),
    ("sphere", dict(techniques=("bsdf", "parallel")), r"'parallel' does not apply to sphere"),
    ("rects", dict(spp=0), r"spp: expected an integer in \[1, "),
    ("rects", dict(spp=-4), r"spp: expected an integer in \[1, "),
    ("rects", dict(resolution=(60000, 60000)), r"resolution: .* GiB"),
    ("rects", dict(resolution=(10**6, 10**6)), r"resolution: expected \(width, height\)"),
    ("dark", dict(), r"no lights"),
    ("rects", dict(strategy="single", techniques=("bsdf", "spherical")),
     r"'single' takes exactly one technique"),
    ("rects", dict(strategy="fan", spp=10), r"multiple of the batch size"),
    ("rects", dict(strategy="optimal-trained", spp=4), r"needs at least 5 passes"),
    ("rects", dict(spp=4, time_budget=1.0), r"spp or time_budget"),
]


@pytest.mark.parametrize("scene, kw, match", BAD_INPUT, ids=[
    "strategy", "technique", "no-technique", "duplicate", "selection", "parallel-sphere",
    "spp0", "spp-neg", "resolution", "resolution-side", "no-lights", "single-two", "fan-batch",
    "trained-spp",
    "spp-and-budget"])
def test_bad_input_rejected_before_work(no_work, scene, kw, match):
    s = NO_LIGHTS if scene == "dark" else SCENES[scene]
    with pytest.raises(ValueError, match=match):
        render(s, RenderConfig(**kw), progress=False)


@pytest.mark.parametrize("radiance", [math.nan, (1.0, math.nan, 1.0), math.inf, -1.0])
def test_area_emitter_rejects_bad_radiance(radiance):
    with pytest.raises(ValueError, match="non-negative finite"):
        AreaEmitter(radiance)


def test_nan_material_samples_dropped_and_counted():
    """A NaN reflectance (materials are not validated) makes every sample non-finite: all
    are counted and dropped, the image stays finite (zero)."""
    with pytest.raises(ValueError, match="finite"):
        B.diffuse(math.nan)
    # bypass the constructor's check, as a corrupted material table would
    scene = H.rect_scene(plane_material=dataclasses.replace(B.diffuse(0.5),
                                                            reflectance=(math.nan,) * 3))
    spp = 4
    res = render(scene, RenderConfig(strategy="single", techniques=("spherical",), spp=spp,
                                     max_nonfinite=1.0), progress=False)
    assert res.stats["nonfinite_samples"] == spp * H.WIDTH * H.HEIGHT
    assert "warning" in res.stats
    assert np.all(np.isfinite(res.image))
    np.testing.assert_array_equal(res.image, 0.0)


def test_nan_light_samples_dropped_not_averaged():
    """One light's radiance NaN (smuggled past AreaEmitter's check, as if the kernel arrays
    held it): the samples that reach it are counted and dropped, so the image equals the
    render with that light's radiance 0 (same samples, same weights), and is finite."""
    emitter = AreaEmitter(1.0)
    object.__setattr__(emitter, "radiance", (math.nan,) * 3)
    center, half, _ = H.RECT_LIGHTS[2]
    dark_scene = H.rect_scene(H.RECT_LIGHTS[:2] + ((center, half, 0.0),))
    shapes = dark_scene.shapes[:-1] + (dataclasses.replace(dark_scene.shapes[-1],
                                                           emitter=emitter),)
    nan_scene = dataclasses.replace(dark_scene, shapes=shapes)
    cfg = RenderConfig(strategy="balance", techniques=TRIPLE, spp=8, max_nonfinite=1.0)
    with_nan = render(nan_scene, cfg, progress=False)
    dark = render(dark_scene, cfg, progress=False)
    bad = with_nan.stats["nonfinite_samples"]
    total = 8 * H.WIDTH * H.HEIGHT * len(TRIPLE)
    assert 0 < bad < total / 2, f"{bad} of {total} samples non-finite"
    assert dark.stats["nonfinite_samples"] == 0
    assert np.all(np.isfinite(with_nan.image))
    np.testing.assert_allclose(with_nan.image, dark.image, rtol=1e-6, atol=1e-9)

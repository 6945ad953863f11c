"""True (direction-domain) densities: `lights.crossing_densities`, every crossing of a ray
with a light, against quadrature and brute force (fixed seeds, float64).

- Normalisation by quadrature: a technique's direction density integrates to 1 over the
  sphere of directions (a uniform point on a whole sphere always gives a direction: the
  near and far roots together), where the first-hit `pdf_area` integrates to the visible
  cap's share of the area, (1 - r / d) / 2.
- Brute force: the sampler's own directions, `E[h(w) / p(w)] = ∫ h dω` over the light's
  projection for the true density `p` (|error| < 4 standard errors); and at a direction
  whose ray crosses the light once, the crossing density equals the sampler's own pdf.
- The renderer against the 1D study of zero densities (`experiments/zero_density_study.py`):
  its exact variances, by quadrature, for a blocked case in both modes.
"""

import importlib.util
import json
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmis.render import lights as L
from jaxmis.render.frame import frame_from_normal, to_world
from jaxmis.render.vec import Vec3

X = Vec3(*(jnp.asarray(a) for a in (0.1, 0.05, 0.0)))
N_UP = Vec3(*(jnp.asarray(a) for a in (0.0, 0.0, 1.0)))
LIGHTS = {
    "rectangle": L.rectangle([-0.5, -0.3, 1.0], [1.0, 0.0, 0.2], [0.0, 0.8, 0.0]),
    "triangle": L.triangle([-0.5, -0.3, 1.0], [0.7, 0.1, 1.3], [0.0, 0.6, 0.8]),
    "sphere": L.sphere([0.3, 0.2, 1.2], 0.4),
    # a rectangle seen from behind its emitting side (the techniques are geometric)
    "back_rectangle": L.rectangle([-0.5, -0.3, 1.0], [0.0, 0.8, 0.0], [1.0, 0.0, 0.2]),
}
TECHNIQUES = {"sphere": ("area", "spherical")}
SAMPLES = 60_000


def _params(light, k):
    table = L.LightTable.from_list([light], dtype=jnp.float64)
    return table.gather(jnp.zeros(k, jnp.int32))


def _bcast(v: Vec3, k):
    return Vec3(*(jnp.broadcast_to(c, (k,)) for c in v))


def _cone_quadrature(center, radius, order=300):
    """Directions, weights (solid angle) of a Gauss-Legendre rule over the cone around the
    sphere `(center, radius)` seen from X, in `u` with `cos θ = cos_max + (1 - cos_max) u^2`
    (the area density's 1 / |cos β| ~ 1 / u singularity at the silhouette cancels)."""
    v = np.asarray(center) - np.asarray(X)
    d = np.linalg.norm(v)
    cos_max = np.sqrt(1 - (radius / d) ** 2)
    frame = frame_from_normal(Vec3(*(jnp.asarray(a) for a in v / d)))
    x, w = np.polynomial.legendre.leggauss(order)
    u = (x + 1) / 2
    cos_t = cos_max + (1 - cos_max) * u**2
    phi = np.pi * (x + 1)
    C, P = np.meshgrid(cos_t, phi, indexing="ij")
    S = np.sqrt(1 - C**2)
    local = Vec3(*(jnp.asarray(a.ravel()) for a in (S * np.cos(P), S * np.sin(P), C)))
    weights = np.outer(w * (1 - cos_max) * u, w * np.pi).ravel()
    return to_world(frame, local), weights, d


def test_sphere_two_roots_integrate_to_one():
    """Both roots: the area technique's direction density over the sphere's cone integrates
    to 1; the near root alone (the first-hit density) to the visible cap, (1 - r/d) / 2;
    spherical (cone) sampling to 1."""
    light = LIGHTS["sphere"]
    w, weights, d = _cone_quadrature(light.p0, light.radius)
    k = weights.size
    lp = _params(light, k)
    x, n = _bcast(X, k), _bcast(N_UP, k)
    dens = L.crossing_densities(("area", "spherical"), lp, x, n, w)
    np.testing.assert_allclose(np.sum(weights * np.asarray(dens["area"])), 1.0, rtol=2e-4)
    np.testing.assert_allclose(np.sum(weights * np.asarray(dens["spherical"])), 1.0, rtol=1e-9)
    _, dist, y = L.intersect(lp, x, w)
    near = np.asarray(L.pdf_area(lp, x, n, w, y))
    np.testing.assert_allclose(np.sum(weights * near), (1 - light.radius / d) / 2, rtol=2e-4)


def _cases():
    for name, light in LIGHTS.items():
        for technique in TECHNIQUES.get(name, ("area", "spherical", "parallel")):
            yield pytest.param(name, technique, id=f"{name}-{technique}")


@pytest.mark.parametrize("name, technique", list(_cases()))
def test_sampled_directions_against_brute_force(name, technique):
    """The sampler's own directions: E[h / p] over them is ∫ h dω over the light's
    projection (h = 1: its solid angle, from `solid_angle`; h = max(0, w_z)^2: by the
    estimator of the uniform-solid-angle sampler); where the ray crosses the light once,
    p equals the sampler's pdf (polygons)."""
    light = LIGHTS[name]
    rng = np.random.default_rng(11)
    u1, u2 = (jnp.asarray(rng.random(SAMPLES)) for _ in range(2))
    lp, x, n = _params(light, SAMPLES), _bcast(X, SAMPLES), _bcast(N_UP, SAMPLES)
    # the area sampler's far-side sphere points are directions too (pdf 0 first-hit)
    ls = L.sample(technique, lp, x, n, u1, u2)
    exists = np.asarray(ls.dist > 0) if technique == "area" else np.asarray(ls.pdf > 0)
    p = np.asarray(L.crossing_densities((technique,), lp, x, n, ls.w)[technique])
    assert np.all(p[exists] > 0), "a sampled direction has zero true density"
    omega = float(L.solid_angle(_params(light, 1), _bcast(X, 1), )[0])
    wz = np.asarray(ls.w.z)
    for h, exact in ((np.ones(SAMPLES), omega), (np.maximum(wz, 0) ** 2, None)):
        values = np.where(exists, h / np.where(exists, p, 1.0), 0.0)
        estimate, se = values.mean(), values.std() / np.sqrt(SAMPLES)
        if exact is None:  # the same integral by uniform solid-angle sampling
            ref = L.sample("spherical", lp, x, n, jnp.asarray(rng.random(SAMPLES)),
                           jnp.asarray(rng.random(SAMPLES)))
            g = np.maximum(np.asarray(ref.w.z), 0) ** 2 * omega
            exact, se = g.mean(), np.hypot(se, g.std() / np.sqrt(SAMPLES))
        assert abs(estimate - exact) < 4 * se + 1e-9 * exact, (
            f"{name} {technique}: E[h/p] {estimate:.6f} vs {exact:.6f} (se {se:.1e})")
    if light.kind == L.SPHERE:  # every ray through a sphere crosses it twice
        return
    once = exists & (np.asarray(ls.pdf) > 0)
    np.testing.assert_allclose(p[once], np.asarray(ls.pdf)[once], rtol=1e-6)


def test_sphere_far_side_area_sample_has_both_roots():
    """An area sample on a sphere's far side gives the direction through both roots: its
    true density is (t_near^2 + t_far^2) / (A |cos β|), the first-hit density of its near
    point plus that of the far point."""
    light = LIGHTS["sphere"]
    lp, x, n = _params(light, 1), _bcast(X, 1), _bcast(N_UP, 1)
    c, r = np.asarray(light.p0), light.radius
    far_point = c + r * np.array([0.2, 0.1, 1.0]) / np.linalg.norm([0.2, 0.1, 1.0])
    v = far_point - np.asarray(X)
    w = Vec3(*(jnp.asarray([a]) for a in v / np.linalg.norm(v)))
    # roots by numpy: |X + t w - c|^2 = r^2
    wn = v / np.linalg.norm(v)
    f = np.asarray(X) - c
    t = np.roots([1.0, 2 * wn @ f, f @ f - r * r]).real
    cos_b = np.abs(((np.asarray(X) + t[0] * wn - c) / r) @ wn)
    expected = np.sum(t**2) / (4 * np.pi * r * r * cos_b)
    got = float(L.crossing_densities(("area",), lp, x, n, w)["area"][0])
    np.testing.assert_allclose(got, expected, rtol=1e-10)
    assert float(L.pdf_area(lp, x, n, w, Vec3(*(jnp.asarray([a]) for a in far_point)))[0]) == 0


def _light_samples(scene, techniques, densities, passes=8, size=8):
    """Shading points, light-slot directions, sampled light points and lights, and the
    integrand `f[..., 0]` of `passes` passes of `scene` (in-kernel), stacked over passes."""
    from jaxmis.render.passes import trace_pass
    from jaxmis.render.prepare import prepare
    from jaxmis.render.render import RenderConfig

    cfg = RenderConfig(techniques=techniques, resolution=(size, size), densities=densities)
    p = prepare(scene, cfg)
    out = []
    for k in range(passes):
        sh, ev, _ = trace_pass(p, p.arrays, np.arange(size * size), 5, k, {})
        for s, name in enumerate(p.techniques.names):
            if name != "bsdf":
                out.append((np.stack(sh.x, -1), np.stack(sh.directions[s], -1),
                            np.stack(sh.light_point[s], -1), np.asarray(sh.light[s]),
                            np.asarray(ev.f[:, s, 0])))
    return [np.concatenate(a) for a in zip(*out)]


def _crosses(x, w, center, half):
    t = (center[2] - x[:, 2]) / w[:, 2]
    q = x + t[:, None] * w
    return (t > 0) & (np.abs(q[:, 0] - center[0]) < half[0]) & (np.abs(q[:, 1] - center[1])
                                                                 < half[1])


@pytest.mark.parametrize("densities", ["split", "true"])
def test_light_behind_a_light_sees_the_front_light(densities):
    """`stacked` (a small light below a large one): with true densities a sample of the
    upper light whose ray crosses the lower light has the lower light's radiance, closed
    form rho / pi cos θ L_lower (the split's occlusion ray sees the lower light as an
    occluder: 0); every other light sample has its own light's."""
    import hard_scenes as HS
    from render_helpers import RHO

    x, w, _, light, f = _light_samples(HS.stacked(), ("area", "spherical"), densities)
    (cu, hu, lu), (cl, hl, ll) = HS.STACK_UPPER, HS.STACK_LOWER
    front = _crosses(x, w, cl, hl)
    behind = front & (light == 0)  # light 0: the upper one
    assert behind.sum() > 100, "too few samples of the upper light behind the lower one"
    radiance = np.where(front, ll, np.where(_crosses(x, w, cu, hu), lu, 0.0))
    if densities == "split":
        radiance = np.where(behind, 0.0, radiance)
    expected = RHO / np.pi * np.maximum(w[:, 2], 0) * radiance
    # float32 kernels; rays through a light's edge may go either way
    wrong = ~np.isclose(f, expected, rtol=1e-4, atol=1e-7)
    assert wrong.mean() < 1e-3, f"{wrong.sum()} of {f.size} light samples disagree"


def test_sphere_far_side_area_sample_sees_the_near_side():
    """`sphere_horizon` with true densities: an area sample on the sphere's far side is the
    direction through its near side, of radiance L: f = rho / pi max(0, cos θ) L (first-hit
    densities fail it)."""
    import hard_scenes as HS
    from render_helpers import RHO

    x, w, y, _, f = _light_samples(HS.sphere_horizon(), ("area",), "true")
    center, _, radiance = HS.SPHERE
    far = np.sum((y - np.asarray(center)) * w, -1) > 0
    assert far.mean() > 0.3
    expected = RHO / np.pi * np.maximum(w[:, 2], 0) * radiance
    np.testing.assert_allclose(f[far], expected[far], rtol=1e-4, atol=1e-7)
    assert np.mean(f[far] > 0) > 0.5


def test_densities_option_checked_recorded_and_on_the_command_line(tmp_path, capsys):
    """A bad mode, and a scene with more lights than the in-kernel sum of true densities
    takes where no Embree enumeration replaces it (intersect 'kernel', the path integrator),
    are refused naming the option and the limit; `--densities` reaches the sidecar and the
    checkpoint key."""
    import hard_scenes as HS

    from jaxmis.cli import main
    from jaxmis.render.integrator import TRUE_DENSITIES_MAX_LIGHTS
    from jaxmis.render.prepare import prepare
    from jaxmis.render.render import RenderConfig, render
    from jaxmis.render.scene import Scene

    with pytest.raises(ValueError, match="densities: expected one of auto, split, true"):
        RenderConfig(densities="exact")
    many = HS.occluded()
    lights = tuple(HS._light((0.1 * i, 0.0, 1.5), (0.04, 0.04), 1.0)
                   for i in range(TRUE_DENSITIES_MAX_LIGHTS + 1))
    many = Scene("many", many.sensor, many.shapes + lights)
    with pytest.raises(ValueError, match=f"intersect 'kernel' .* at most "
                       f"{TRUE_DENSITIES_MAX_LIGHTS} lights.*has {TRUE_DENSITIES_MAX_LIGHTS + 2}"):
        prepare(many, RenderConfig(densities="true", intersect="kernel"))
    with pytest.raises(ValueError, match=f"integrator 'path' .* at most "
                       f"{TRUE_DENSITIES_MAX_LIGHTS} lights"):
        render(many, RenderConfig(densities="true", integrator="path", spp=1), progress=False)
    # beyond the limit Embree enumerates each ray's crossings (test_crossings_route_renders_...)
    assert prepare(many, RenderConfig(densities="true")).crossings is not None
    assert prepare(many, RenderConfig(densities="split")).densities == "split"
    # 'auto' (the default): true densities up to the limit, else split
    assert prepare(many, RenderConfig()).densities == "split"
    assert prepare(HS.stacked(), RenderConfig(densities="auto")).densities == "true"
    assert prepare(HS.stacked(), RenderConfig()).densities == "true"
    out = tmp_path / "x.npy"
    assert main(["render", "boards", "--resolution", "4x4", "--spp", "1", "--quiet",
                 "--densities", "true", "--checkpoint", str(tmp_path / "c"),
                 "--out", str(out)]) == 0
    assert '"densities": "true"' in (tmp_path / "x.npy.json").read_text()
    assert '"true_density_lights": "every light"' in (tmp_path / "x.npy.json").read_text()
    assert main(["render", "boards", "--resolution", "4x4", "--spp", "1", "--quiet",
                 "--densities", "auto", "--out", str(tmp_path / "y.npy")]) == 0
    sidecar = json.loads((tmp_path / "y.npy.json").read_text())
    assert sidecar["densities"] == "true" and sidecar["config"]["densities"] == "auto"
    assert main(["render", "boards", "--resolution", "4x4", "--spp", "2", "--quiet",
                 "--densities", "split", "--resume", str(tmp_path / "c"), "--out",
                 str(out)]) == 2
    assert "densities" in capsys.readouterr().err
    assert main(["render", "boards", "--densities", "exact", "--out", str(out)]) == 2


@pytest.mark.parametrize("selection", ["all", "trained", "power", "pairs"])
@pytest.mark.parametrize("strategy", ["power", "optimal-progressive"])
def test_true_densities_with_every_light_selection(selection, strategy):
    """`stacked` (two lights, one behind the other) with true densities under light
    selection 'all' (one slot per light: each slot's density sums only its own light's
    crossings), 'trained' (per-pixel pmfs), 'power', and selection pairs (`area@trained`
    beside `area@uniform`: each slot's density with its own pmf): unbiased against the
    closed form, |mean error| < 4 se (se from the variance layer over the 1024 replicate
    pixels)."""
    import hard_scenes as HS

    from jaxmis.render.render import RenderConfig, render

    techniques = (("bsdf", "area@trained", "area@uniform", "spherical") if selection == "pairs"
                  else ("bsdf", "area", "spherical"))
    cfg = RenderConfig(strategy=strategy, techniques=techniques, spp=64, seed=2,
                       resolution=(HS.WIDTH, HS.HEIGHT), layers=True, densities="true",
                       light_selection="uniform" if selection == "pairs" else selection)
    result = render(HS.stacked(), cfg, progress=False)
    image = result.image[..., 0].reshape(-1).astype(np.float64)
    variance = result.layers["variance"][..., 0].reshape(-1).astype(np.float64)
    reference = HS.reference_image("stacked")
    d = image - reference
    se = np.sqrt(variance.sum()) / d.size
    assert abs(d.mean()) < 4 * se, f"error {d.mean():+.2e} vs bound {4 * se:.2e}"
    assert 0.8 < d.var(ddof=1) / variance.mean() < 1.25


# twenty small lights facing the closed-form plane (more than the 16 the limit once was):
# distinct radiances, a 5 x 4 grid at height 1, no light hiding another from the footprint
MANY_LIGHTS = tuple(((0.5 * (i - 2), 0.5 * (j - 1.5), 1.0), (0.1, 0.1),
                     1.0 + 3.0 * (7 * (4 * i + j) % 20) / 19)
                    for i in range(5) for j in range(4))


@pytest.mark.parametrize("intersect", ["embree"])  # the cheaper path of the two (13 vs 16 s)
def test_true_densities_unbiased_with_twenty_lights(intersect):
    """A scene with 20 lights renders with densities 'true' (every light's crossings summed at
    every sample, the same analytic sum on both paths) unbiased against the closed-form form
    factors:
    |mean error| < 4 se (se from the variance layer over the 8 x 8 replicate pixels), and that
    bound is below 5% of the mean (3.6% measured), so a 5% bias would fail it."""
    import render_helpers as H

    from jaxmis.render.render import RenderConfig, render

    assert len(MANY_LIGHTS) == 20
    cfg = RenderConfig(strategy="optimal", techniques=("bsdf", "area@trained", "area@uniform"),
                       spp=64, seed=5, layers=True, densities="true", intersect=intersect,
                       light_selection="uniform", selection_training=1, selection_tile=1,
                       selection_floor=0.0)
    result = render(H.rect_scene(MANY_LIGHTS), cfg, progress=False)
    assert result.stats["densities"] == "true" and result.stats["intersection"] == intersect
    expected = H.expected_image(lambda p: H.rect_radiance(p, MANY_LIGHTS))
    d = result.image[..., 0].astype(np.float64) - expected
    se = np.sqrt(result.layers["variance"][..., 0].astype(np.float64).sum()) / d.size
    assert abs(d.mean()) < 4 * se, f"error {d.mean():+.2e} vs bound {4 * se:.2e}"
    assert 4 * se < 0.05 * expected.mean(), (se, expected.mean())


def _zero_density_study():
    path = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "zero_density_study.py"
    spec = importlib.util.spec_from_file_location("zero_density_study", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _occluded_rule(order=32):
    """`occluded` (the light half hidden by a board) at the origin with techniques bsdf and
    area, as a quadrature rule in the light's area measure: nodes on the light's visible
    and blocked parts (tensor Gauss-Legendre), the true densities `[X, 2]` (cos θ / π and
    1 / A, both per unit light area) and f = ρ/π L G V; one last node of weight P (the
    probability of BSDF directions that miss the light) where only bsdf has density and
    f = 0."""
    import hard_scenes as HS
    from render_helpers import RHO

    (cx, cy, h), (hx, hy), radiance = HS.OCCLUDED_LIGHT
    x0, x1, y0, y1 = cx - hx, cx + hx, cy - hy, cy + hy
    edge = HS.OCCLUDER_EDGE * h / HS.OCCLUDER_HEIGHT  # the board's shadow edge on the light
    t, w = np.polynomial.legendre.leggauss(order)
    xs, ys, ws = [], [], []
    for a, b in ((x0, edge), (edge, x1)):
        gx, gy = np.meshgrid(a + (b - a) * (t + 1) / 2, y0 + (y1 - y0) * (t + 1) / 2,
                             indexing="ij")
        xs.append(gx.ravel())
        ys.append(gy.ravel())
        ws.append(np.outer(w, w).ravel() * (b - a) * (y1 - y0) / 4)
    x, y, weights = map(np.concatenate, (xs, ys, ws))
    g = h * h / (x**2 + y**2 + h**2) ** 2  # cos θ cos β / d²
    p = np.stack([g / np.pi, np.full_like(g, 1 / ((x1 - x0) * (y1 - y0)))], -1)
    f = RHO / np.pi * radiance * g * (x < edge)
    miss = 1 - np.sum(weights * p[:, 0])
    return np.append(weights, miss), np.vstack([p, [1.0, 0.0]]), np.append(f, 0.0)


def test_renderer_reproduces_the_zero_density_study():
    """The 1D study's exact variances (`experiments/zero_density_study.py`, `exact_cv`: the
    optimal control-variate estimator at its system's limit α, one sample per technique)
    for a blocked case in the renderer: `occluded` (the board blocks the light beyond its
    shadow edge, as the study's blocked interval), bsdf + area, by quadrature over the
    light, split (b) 1.056x true (a). Per sample: the renderer's f and densities of 8
    passes x 1024 pixels give h = (f - q α) / Σ q with each mode's exact α; the variance of h
    summed over the techniques matches the exact variance of each mode and the split-true
    difference (paired: the same samples) within 4 se, se from the squared deviations
    (fourth moments). Estimator: the renderer's `optimal` with true densities at 32 spp
    has pixel variance x spp (over the 1024 replicate pixels, around their closed-form
    values) equal to the exact one within 4 se of a sample variance (from its kurtosis)
    + 5% (the direct estimator's O(1/spp) excess), and is unbiased (4 se)."""
    import hard_scenes as HS

    from jaxmis.render.passes import trace_pass
    from jaxmis.render.prepare import prepare
    from jaxmis.render.render import RenderConfig, render

    study = _zero_density_study()
    weights, p, f = _occluded_rule()
    F = np.sum(weights * f)
    np.testing.assert_allclose(F, HS.occluded_reference(np.zeros((1, 3)))[0], rtol=1e-9)
    exact = {m: study.exact_cv(weights, p, f, study.reported_densities(p, f, m))
             for m in ("true", "split")}
    assert exact["split"]["variance"] > 1.05 * exact["true"]["variance"]
    size, techniques, deviations = HS.WIDTH, ("bsdf", "area"), {}
    for mode, e in exact.items():
        prepared = prepare(HS.occluded(), RenderConfig(techniques=techniques,
                                                       resolution=(size, size),
                                                       densities=mode))
        h = []
        for k in range(8):
            _, ev, _ = trace_pass(prepared, prepared.arrays, np.arange(size * size), 5, k, {})
            q = np.asarray(ev.pdfs)
            h.append((np.asarray(ev.f[..., 0]) - q @ np.asarray(e["alpha"])) / q.sum(-1))
        h = np.concatenate(h)  # [samples, technique]
        squares = (h - h.mean(0)) ** 2
        deviations[mode] = squares
        variance, se = squares.sum(1).mean(), np.sqrt(np.sum(squares.var(0) / len(h)))
        assert abs(variance - e["variance"]) < 4 * se, (
            f"{mode}: per-sample variance {variance:.6g} vs exact {e['variance']:.6g} "
            f"(se {se:.2g})")
    paired = deviations["split"] - deviations["true"]
    difference, se = paired.sum(1).mean(), np.sqrt(np.sum(paired.var(0) / len(paired)))
    expected = exact["split"]["variance"] - exact["true"]["variance"]
    assert abs(difference - expected) < 4 * se, (
        f"split - true: {difference:.3g} vs exact {expected:.3g} (se {se:.2g})")

    spp = 32
    result = render(HS.occluded(), RenderConfig(strategy="optimal", techniques=techniques,
                                                spp=spp, seed=3, resolution=(size, size),
                                                densities="true"), progress=False)
    d = result.image[..., 0].reshape(-1).astype(np.float64) - HS.reference_image("occluded")
    ratio = d.var(ddof=1) * spp / exact["true"]["variance"]
    kurtosis = np.mean((d - d.mean()) ** 4) / d.var() ** 2
    se = np.sqrt((kurtosis - 1) / d.size)
    assert abs(ratio - 1) < 4 * se + 0.05, f"pixel variance / exact {ratio:.3f} (se {se:.3f})"
    assert abs(d.mean()) < 4 * d.std(ddof=1) / np.sqrt(d.size)


def test_point_on_a_lights_plane_does_not_see_it_spherically():
    """A shading point on an emitting wall lies on its plane up to rounding; from just
    behind it (one ulp) the wall would fill a hemisphere that the spherical sampler cannot
    resolve but that true densities counted as a crossing at t ~ 0. Such a light is unseen
    by the solid-angle technique (`lights.ON_PLANE_ULPS`): failed samples, zero crossing
    density, on both sides of the plane; a point 1e-3 behind it still sees it."""
    k = 64
    rng = np.random.default_rng(3)
    u1, u2 = (jnp.asarray(rng.random(k), jnp.float32) for _ in range(2))
    table = L.LightTable.from_list([L.rectangle([-1, -1, -1], [2, 0, 0], [0, 2, 0]),
                                    L.triangle([-1, -1, -1], [1, -1, -1], [-1, 1, -1])],
                                   dtype=jnp.float32)
    xy = rng.uniform(-0.6, -0.1, (2, k)).astype(np.float32)  # inside both lights
    below = np.float32(-1)
    heights = [np.nextafter(below, np.float32(-2)), np.nextafter(below, np.float32(0)),
               np.float32(-1 - 1e-3)]
    seen = np.repeat([False, False, True], k)
    x = Vec3(*(jnp.asarray(np.tile(c, 3)) for c in xy), jnp.asarray(np.repeat(heights, k)))
    up = Vec3(*(jnp.full(3 * k, a, jnp.float32) for a in (0.0, 0.0, 1.0)))
    u1, u2 = (jnp.tile(u, 3) for u in (u1, u2))

    @jax.jit
    def spherical(lp):  # the sampler's pdf; the true density of the ray straight up
        return (L.sample_spherical(lp, x, up, u1, u2).pdf,
                L.crossing_densities(("spherical",), lp, x, up, up)["spherical"])

    for light in range(2):
        pdf, dens = map(np.asarray, spherical(table.gather(jnp.full(3 * k, light, jnp.int32))))
        np.testing.assert_array_equal(pdf > 0, seen)
        np.testing.assert_array_equal(dens > 0, seen)


@pytest.mark.parametrize("densities, technique", [("true", "area"), ("true", "spherical"),
                                                  ("true", "parallel")])
def test_furnace_unbiased_with_every_light_technique(densities, technique):
    """The furnace of six emitting diffuse walls (albedo 0.5, Le 1: every pixel exactly 1.5
    with direct lighting), each light technique alone: |mean - 1.5| < 4 se (se from the
    variance layer, 8x8 pixels, 256 spp, seed 7). Shading points lie on their own wall;
    before `lights.ON_PLANE_ULPS`, true densities with `spherical` gave 1.4727 (z -8.1)
    here, split 1.5002 (z +0.1; split is not rerun here, to keep the suite short)."""
    import path_scenes

    from jaxmis.render.render import RenderConfig, render

    scene = path_scenes.furnace(0.5, 1.0, sphere=False, width=8, height=8)
    cfg = RenderConfig(strategy="power", techniques=technique, spp=256, seed=7, layers=True,
                       densities=densities)
    result = render(scene, cfg, progress=False)
    image = result.image[..., 0].astype(np.float64)
    se = np.sqrt(result.layers["variance"][..., 0].astype(np.float64).sum()) / image.size
    error = image.mean() - 1.5
    assert abs(error) < 4 * se, f"error {error:+.4f} vs bound {4 * se:.4f}"


def _layered_lights():
    """Eight rectangle lights over the closed-form plane: four edge to edge at height 1, two
    above them at 1.6, two of `render_helpers.RECT_LIGHTS`."""
    import render_helpers as H

    low = [((0.6 * i - 0.3, 0.6 * j - 0.3, 1.0), (0.3, 0.3), 2.0)
           for i in range(2) for j in range(2)]
    high = [((0.6 * i, 0.0, 1.6), (0.28, 0.28), 3.0) for i in range(2)]
    return tuple(low + high) + H.RECT_LIGHTS[1:]


def test_embree_crossings_give_the_in_kernel_densities():
    """Beyond the in-kernel sum: the lights each ray crosses, enumerated by Embree on the
    emitting triangles alone (`geometry.CrossingTracer`: repeated closest hits), give every
    light slot the same true density as the sum over all 8 lights
    (`integrator.true_light_densities`), on rays from a plane under two overlapping layers
    of lights, one of them edge to edge (2-3 crossings on many rays; exact to 1e-12 on every
    ray of this seed, though float32 traversal within rounding of an edge could differ)."""
    import render_helpers as H

    from jaxmis.geometry import CrossingTracer
    from jaxmis.render import integrator as I
    from jaxmis.render.prepare import prepare
    from jaxmis.render.render import RenderConfig

    lights = _layered_lights()
    config = RenderConfig(techniques=("bsdf", "area", "spherical"), light_selection="power",
                          densities="split")
    p = prepare(H.rect_scene(lights), config, dtype=jnp.float64)
    assert len(p.techniques.light_kinds) == 8
    emitting = np.flatnonzero(np.asarray(p.arrays.prim_light) >= 0)
    crossings = CrossingTracer(np.asarray(p.arrays.vertices), np.asarray(p.arrays.faces)[emitting],
                               np.asarray(p.arrays.prim_light)[emitting], max_hits=4)
    rng = np.random.default_rng(3)
    k = 4096
    x = np.column_stack([rng.uniform(-0.6, 0.6, (k, 2)), np.zeros(k)])
    z = np.sqrt(rng.uniform(0, 1, k))  # cosine-distributed
    phi = rng.uniform(0, 2 * np.pi, k)
    w = np.column_stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z])
    ids, count = crossings.groups(x, w)
    assert count.max() <= 4 and (count >= 2).sum() > k // 16, np.bincount(count)
    sh = I.Shading(*[None] * len(I.Shading._fields))._replace(
        x=Vec3(*(jnp.asarray(c) for c in x.T)), n=_bcast(N_UP, k))
    wv = Vec3(*(jnp.asarray(c) for c in w.T))
    every, gathered = jax.jit(lambda sh, wv, ids: tuple(
        I.true_light_densities(p.arrays, p.techniques, sh, wv, subset)[0]
        for subset in (None, tuple(ids.T))))(sh, wv, jnp.asarray(ids))
    for slot, (a, b) in enumerate(zip(every, gathered)):
        if a is None:
            continue
        a, b = np.asarray(a), np.asarray(b)
        assert (a > 0).sum() > k // 8
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=0, err_msg=f"slot {slot}")


def test_crossings_route_renders_as_the_in_kernel_sum(monkeypatch):
    """Beyond `TRUE_DENSITIES_MAX_LIGHTS` (lowered to 4 here) a true-density pass takes each
    ray's crossed lights from Embree (`PreparedScene.crossings`, through the Embree path's
    pipeline); its integrand and every technique's density at every sample equal the
    in-kernel sum's pass (same seed) to float32 rounding."""
    import render_helpers as H

    from jaxmis.render import prepare as P
    from jaxmis.render.render import RenderConfig, trace_pass

    scene = H.rect_scene(_layered_lights())
    cfg = RenderConfig(techniques=("bsdf", "area"), seed=2, densities="true",
                       intersect="embree", resolution=(8, 8))
    summed = P.prepare(scene, cfg)
    monkeypatch.setattr(P, "TRUE_DENSITIES_MAX_LIGHTS", 4)
    enumerated = P.prepare(scene, cfg)
    assert summed.crossings is None and enumerated.crossings is not None
    pixels = np.arange(64)
    (_, a, _), (_, b, _) = (trace_pass(p, p.arrays, pixels, 2, 0, {})
                            for p in (summed, enumerated))
    assert np.count_nonzero(np.asarray(a.pdfs)[..., 1]) > 20  # area densities reached
    np.testing.assert_allclose(np.asarray(b.pdfs), np.asarray(a.pdfs), rtol=1e-5, atol=0)
    np.testing.assert_allclose(np.asarray(b.f), np.asarray(a.f), rtol=1e-5, atol=0)

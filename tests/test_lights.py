"""Tests of jaxmis.render.lights: light-sampling techniques, their pdfs, selection, emission.

Integrals over directions use a stratified (jittered) grid of directions in a cone that
contains the light, with analytic ray–light intersection; fixed seeds throughout.
"""

from functools import cache, partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads
from scipy import stats

from jaxmis.render import lights as L
from jaxmis.render import vec as V
from jaxmis.render.frame import frame_from_normal, to_world
from jaxmis.render.vec import Vec3

X = (0.1, 0.05, 0.0)
N_UP = (0.0, 0.0, 1.0)
N_TILT = tuple(np.array([1.0, 0.0, 0.3]) / np.linalg.norm([1.0, 0.0, 0.3]))

LIGHTS = {
    "rectangle": lambda: L.rectangle([-0.5, -0.3, 1.0], [1.0, 0.0, 0.2], [0.0, 0.8, 0.0],
                                     [1.0, 2.0, 3.0]),
    "triangle": lambda: L.triangle([-0.5, -0.3, 1.0], [0.7, 0.1, 1.3], [0.0, 0.6, 0.8]),
    "sphere": lambda: L.sphere([0.3, 0.2, 1.2], 0.4),
    # small and distant: stresses the solid-angle formulas
    "small_rectangle": lambda: L.rectangle([2.0, 1.0, 6.0], [0.05, 0.0, 0.0],
                                           [0.0, 0.03, 0.01]),
}

# (light, technique, normal): every technique × light kind. The parallel technique with a
# polygon straddling the horizon (TILT_CASES, N_TILT puts part of the light below the
# tangent plane) has a density ~ 1/cos^3 that jumps at the clip line, which a direction grid
# resolves to ~0.5% only: it is checked loosely here and exactly in the area domain below.
CASES = [
    ("rectangle", "area", N_UP), ("rectangle", "spherical", N_UP),
    ("rectangle", "parallel", N_UP),
    ("triangle", "area", N_UP), ("triangle", "spherical", N_UP),
    ("triangle", "parallel", N_UP),
    ("sphere", "area", N_UP), ("sphere", "spherical", N_UP),
    ("small_rectangle", "spherical", N_UP), ("small_rectangle", "parallel", N_UP),
]
TILT_CASES = [("rectangle", "parallel", N_TILT), ("triangle", "parallel", N_TILT)]
CASE_IDS = [f"{a}-{b}" for a, b, _ in CASES]
TILT_IDS = [f"{a}-{b}-tilt" for a, b, _ in TILT_CASES]

GRID_SIDE = 400  # 160k stratified directions per integral
N_SAMPLES = 60_000


def _bcast(v, k):
    return Vec3(*(jnp.full((k,), float(a)) for a in v))


def _bound(light):
    if light.kind == L.SPHERE:
        return np.array(light.p0), light.radius * 1.0001
    p0, e1, e2 = (np.array(a) for a in (light.p0, light.e1, light.e2))
    vs = [p0, p0 + e1, p0 + e2] + ([p0 + e1 + e2] if light.kind == L.RECTANGLE else [])
    c = np.mean(vs, axis=0)
    return c, max(np.linalg.norm(v - c) for v in vs) * 1.001


def _cone(light, x):
    c, r = _bound(light)
    d = c - np.array(x)
    dl = np.linalg.norm(d)
    cos_c = np.sqrt(1 - (r / dl) ** 2)
    return d / dl, cos_c


def _kw(tech, tilt):
    # tilted parallel: clip well above the horizon (horizon_eps = 0.3) so that the grid
    # resolves the 1/cos^3 density next to the clip line
    return {"horizon_eps": 0.3} if (tech == "parallel" and tilt) else {}


@partial(jax.jit, static_argnames=("tech", "tilt"))
def _grid_eval(lt, x, n, ux, uy, axis, cos_c, tech, tilt):
    k = ux.shape[0]
    ct = 1 - ux * (1 - cos_c)  # ux is already warped towards the cone's rim
    st = jnp.sqrt(jnp.maximum(0.0, 1 - ct * ct))
    ph = 2 * jnp.pi * uy
    fr = frame_from_normal(Vec3(*(jnp.full((k,), a) for a in axis)))
    w = to_world(fr, Vec3(st * jnp.cos(ph), st * jnp.sin(ph), ct))
    lp = lt.gather(jnp.zeros(k, jnp.int32))
    hit, dist, y = L.intersect(lp, x, w)
    p = L.pdf(tech, lp, x, n, w, y, **_kw(tech, tilt))
    return hit, jnp.where(hit, p, 0.0)


@cache
def _grid(light_name, tech, normal):
    """Stratified directions in the light's bounding cone -> (u, v, pdf, cone solid angle)."""
    light = LIGHTS[light_name]()
    rng = np.random.default_rng(1)
    i, j = np.meshgrid(np.arange(GRID_SIDE), np.arange(GRID_SIDE), indexing="ij")
    t = (i.ravel() + rng.random(i.size)) / GRID_SIDE
    uy = (j.ravel() + rng.random(i.size)) / GRID_SIDE
    # u = 1 - (1 - t)^2 clusters the grid at the rim, where the area density of a sphere
    # has its integrable 1/cos(beta) singularity; jac = du/dt weights the points
    ux = 1 - (1 - t) ** 2
    jac = 2 * (1 - t)
    axis, cos_c = _cone(light, X)
    k = ux.size
    lt = L.LightTable.from_list([light])
    x, n = _bcast(X, k), _bcast(normal, k)
    hit, p = _grid_eval(lt, x, n, jnp.asarray(ux), jnp.asarray(uy),
                        jnp.asarray(axis), jnp.asarray(cos_c), tech, normal == N_TILT)
    return ux, uy, np.asarray(p) * jac, 2 * np.pi * (1 - cos_c), np.asarray(hit) * jac


def _to_cone_coords(light, w):
    axis, cos_c = _cone(light, X)
    fr = frame_from_normal(Vec3(*(jnp.full(w.x.shape, a) for a in axis)))
    loc = np.stack([np.asarray(c) for c in (
        fr.s.x * w.x + fr.s.y * w.y + fr.s.z * w.z,
        fr.t.x * w.x + fr.t.y * w.y + fr.t.z * w.z,
        fr.n.x * w.x + fr.n.y * w.y + fr.n.z * w.z)])
    u = (1 - loc[2]) / (1 - cos_c)
    v = (np.arctan2(loc[1], loc[0]) / (2 * np.pi)) % 1.0
    return u, v


@partial(jax.jit, static_argnames=("tech", "tilt"))
def _run_sampler(lt, x, n, u1, u2, tech, tilt):
    k = u1.shape[0]
    lp = lt.gather(jnp.zeros(k, jnp.int32))
    s = L.sample(tech, lp, x, n, u1, u2, **_kw(tech, tilt))
    hit, dist, _ = L.intersect(lp, x, s.w)
    return s, L.pdf(tech, lp, x, n, s.w, s.y, **_kw(tech, tilt)), hit, dist


@cache
def _samples(light_name, tech, normal):
    light = LIGHTS[light_name]()
    lt = L.LightTable.from_list([light])
    u = np.random.default_rng(2).random((2, N_SAMPLES))
    x, n = _bcast(X, N_SAMPLES), _bcast(normal, N_SAMPLES)
    s, p_again, hit, dist = _run_sampler(lt, x, n, jnp.asarray(u[0]), jnp.asarray(u[1]), tech,
                                        normal == N_TILT)
    return s, np.asarray(p_again), np.asarray(hit), np.asarray(dist)


def _expected_fraction(light_name, tech):
    """Fraction of the technique's samples that are valid (pdf > 0), analytically."""
    light = LIGHTS[light_name]()
    if light.kind == L.SPHERE and tech == "area":  # only the visible cap of the sphere
        d = np.linalg.norm(np.array(light.p0) - np.array(X))
        return (1 - light.radius / d) / 2
    return 1.0


@pytest.mark.parametrize(("light_name", "tech", "normal"), CASES + TILT_CASES,
                         ids=CASE_IDS + TILT_IDS)
def test_pdf_integrates_to_sampled_fraction(light_name, tech, normal):
    _, _, p, omega_cone, _ = _grid(light_name, tech, normal)
    integral = omega_cone * p.mean()
    s, _, _, _ = _samples(light_name, tech, normal)
    valid = float(np.mean(np.asarray(s.pdf) > 0))
    expected = _expected_fraction(light_name, tech)
    tol = 1e-2 if normal == N_TILT else 2e-3
    assert abs(integral - expected) < tol * expected, (light_name, tech, integral, expected)
    # the sampler's fraction of valid samples agrees (binomial, 5 sigma)
    sd = np.sqrt(expected * (1 - expected) / N_SAMPLES) + 1e-12
    assert abs(valid - expected) <= 5 * sd + 1e-12, (valid, expected)


@pytest.mark.parametrize(("light_name", "tech", "normal"), CASES, ids=CASE_IDS)
def test_sampler_chi_square(light_name, tech, normal):
    """Binned sample directions against the pdf integrated over the bins; p > 1e-3."""
    light = LIGHTS[light_name]()
    ux, uy, p, _, _ = _grid(light_name, tech, normal)
    nb = 12
    bins = (np.minimum((ux * nb).astype(int), nb - 1) * nb
            + np.minimum((uy * nb).astype(int), nb - 1))
    expected_p = np.bincount(bins, weights=p, minlength=nb * nb)
    expected_p /= expected_p.sum()
    s, _, _, _ = _samples(light_name, tech, normal)
    valid = np.asarray(s.pdf) > 0
    u, v = _to_cone_coords(light, Vec3(*(c[valid] for c in s.w)))
    assert u.min() >= -1e-9 and u.max() <= 1 + 1e-9, "sample outside the light's cone"
    sb = (np.minimum((np.clip(u, 0, 1) * nb).astype(int), nb - 1) * nb
          + np.minimum((v * nb).astype(int), nb - 1))
    observed = np.bincount(sb, minlength=nb * nb).astype(float)
    expected = expected_p * valid.sum()
    # pool the bins with small expectation into one
    small = expected < 5
    obs = np.append(observed[~small], observed[small].sum())
    exp = np.append(expected[~small], expected[small].sum())
    keep = exp > 0
    assert observed[expected == 0].sum() <= 1e-4 * valid.sum(), "samples where the pdf is 0"
    chi2 = np.sum((obs[keep] - exp[keep]) ** 2 / exp[keep])
    dof = keep.sum() - 1
    pval = stats.chi2.sf(chi2, dof)
    assert pval > 1e-3, f"{light_name}/{tech}: chi2={chi2:.1f}, dof={dof}, p={pval:.2e}"


@pytest.mark.parametrize(("light_name", "tech", "normal"), CASES + TILT_CASES,
                         ids=CASE_IDS + TILT_IDS)
def test_pdf_function_matches_sampler(light_name, tech, normal):
    s, p_again, hit, dist = _samples(light_name, tech, normal)
    p = np.asarray(s.pdf)
    valid = p > 0
    assert np.all(np.isfinite(p)) and np.all(np.isfinite(np.asarray(s.dist)))
    np.testing.assert_allclose(p_again[valid], p[valid], rtol=1e-8)
    assert np.all(p_again[~valid] == 0)
    # the returned point lies on the light along w at the returned distance
    assert hit[valid].mean() > 0.999
    np.testing.assert_allclose(dist[valid & hit], np.asarray(s.dist)[valid & hit], rtol=1e-6)
    w = np.stack([np.asarray(c) for c in s.w])
    np.testing.assert_allclose(np.linalg.norm(w, axis=0)[valid], 1.0, rtol=1e-12)


def test_parallel_clipped_rectangle_in_area_domain():
    """Rectangle straddling the horizon: integrate the parallel pdf over the light's area on
    a grid aligned with the clip line (h depends on the e1 coordinate only), and chi-square
    the samples' positions on the light against it (p > 1e-3)."""
    light = LIGHTS["rectangle"]()
    p0, e1, e2 = (np.array(a) for a in (light.p0, light.e1, light.e2))
    nrm = np.array(N_TILT)
    assert abs(e2 @ nrm) < 1e-15
    kw = _kw("parallel", True)
    verts = [p0, p0 + e1, p0 + e1 + e2, p0 + e2]
    delta = kw["horizon_eps"] * max(np.linalg.norm(v - X) for v in verts)
    a_clip = (delta - (p0 - X) @ nrm) / (e1 @ nrm)
    assert 0.1 < a_clip < 0.9
    m = 600
    a = a_clip + (1 - a_clip) * (np.arange(m) + 0.5) / m
    c = (np.arange(m) + 0.5) / m
    aa, cc = (g.ravel() for g in np.meshgrid(a, c, indexing="ij"))
    y = p0[:, None] + e1[:, None] * aa + e2[:, None] * cc
    d = y - np.array(X)[:, None]
    dist = np.linalg.norm(d, axis=0)
    w = d / dist
    ng = np.cross(e1, e2)
    area = np.linalg.norm(ng)
    cos_b = np.abs(ng @ w) / area
    k = aa.size
    lt = L.LightTable.from_list([light])
    pdf = jax.jit(lambda lp, x, n, w, y: L.pdf_parallel(lp, x, n, w, y, **kw))(
        lt.gather(jnp.zeros(k, jnp.int32)), _bcast(X, k), _bcast(N_TILT, k),
        Vec3(*map(jnp.asarray, w)), Vec3(*map(jnp.asarray, y)))
    dens = np.asarray(pdf) * cos_b / dist ** 2 * area * (1 - a_clip) / m ** 2
    assert abs(dens.sum() - 1) < 1e-4, dens.sum()
    nb = 10
    ia = np.minimum(((aa - a_clip) / (1 - a_clip) * nb).astype(int), nb - 1)
    ic = np.minimum((cc * nb).astype(int), nb - 1)
    expected = np.bincount(ia * nb + ic, weights=dens, minlength=nb * nb)
    s, _, _, _ = _samples("rectangle", "parallel", N_TILT)
    ys = np.stack([np.asarray(q) for q in s.y]) - p0[:, None]
    sa, sc = (e1 @ ys) / (e1 @ e1), (e2 @ ys) / (e2 @ e2)
    assert sa.min() > a_clip - 1e-9, "sample below the clip line"
    ja = np.clip(((sa - a_clip) / (1 - a_clip) * nb).astype(int), 0, nb - 1)
    jc = np.clip((sc * nb).astype(int), 0, nb - 1)
    observed = np.bincount(ja * nb + jc, minlength=nb * nb)
    exp = expected * observed.sum()
    chi2 = np.sum((observed - exp) ** 2 / exp)
    pval = stats.chi2.sf(chi2, nb * nb - 1)
    assert pval > 1e-3, f"chi2={chi2:.1f}, dof={nb * nb - 1}, p={pval:.2e}"


@pytest.mark.parametrize("light_name", ["rectangle", "triangle", "sphere", "small_rectangle"])
def test_solid_angle_vs_numerical_integration(light_name):
    light = LIGHTS[light_name]()
    _, _, _, omega_cone, hit = _grid(light_name, "spherical", N_UP)
    numeric = omega_cone * hit.mean()
    lp = L.LightTable.from_list([light]).gather(jnp.zeros(1, jnp.int32))
    omega = float(L.solid_angle(lp, _bcast(X, 1))[0])
    assert abs(omega - numeric) < 2e-3 * omega, (omega, numeric)


def test_rectangle_solid_angle_equals_two_triangles():
    """Ureña's spherical-rectangle area vs two Van Oosterom–Strackee triangles."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        p0 = rng.normal(size=3) * 2 + [0, 0, 3]
        e1 = rng.normal(size=3)
        e2 = np.cross(e1, rng.normal(size=3))
        e2 *= rng.uniform(0.1, 2) / np.linalg.norm(e2)
        x = rng.normal(size=3)
        rect = L.rectangle(p0, e1, e2)
        t1 = L.triangle(p0, p0 + e1, p0 + e1 + e2)
        t2 = L.triangle(p0, p0 + e1 + e2, p0 + e2)
        lt = L.LightTable.from_list([rect, t1, t2])
        om = np.asarray(L.solid_angle(lt.params, _bcast(x, 3)))
        np.testing.assert_allclose(om[0], om[1] + om[2], rtol=1e-9)


def test_float32_solid_angle_accuracy():
    """Float32 solid angles of small, distant rectangles stay within 1e-4 relative."""
    rng = np.random.default_rng(4)
    lights = []
    for _ in range(50):
        e1 = rng.normal(size=3)
        e2 = np.cross(e1, rng.normal(size=3))
        s = rng.uniform(0.01, 1.0)
        lights.append(L.rectangle(rng.normal(size=3) * 3 + [0, 0, 8], e1 * s,
                                  e2 * s / np.linalg.norm(e2)))
    x = _bcast((0.0, 0.0, 0.0), 50)
    om64 = np.asarray(L.solid_angle(L.LightTable.from_list(lights, jnp.float64).params, x))
    x32 = Vec3(*(c.astype(jnp.float32) for c in x))
    om32 = L.solid_angle(L.LightTable.from_list(lights, jnp.float32).params, x32)
    assert om32.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(om32), om64, rtol=1e-4)


def test_parallel_pdf_formula_and_below_horizon():
    rect = LIGHTS["rectangle"]()
    lt = L.LightTable.from_list([rect])
    lp = lt.gather(jnp.zeros(1, jnp.int32))
    x = _bcast(X, 1)
    n = _bcast(N_UP, 1)
    area = float(L.parallel_area(lp, x, n)[0])
    # the rectangle projected centrally onto z = 1 (all of it is above the horizon)
    p0, e1, e2 = (np.array(a) for a in (rect.p0, rect.e1, rect.e2))
    pts = [p0, p0 + e1, p0 + e1 + e2, p0 + e2]
    proj = [(q - X)[:2] / (q - X)[2] for q in pts]
    shoelace = 0.5 * abs(sum(a[0] * b[1] - a[1] * b[0]
                             for a, b in zip(proj, proj[1:] + proj[:1], strict=True)))
    assert abs(area - shoelace) < 1e-12 * shoelace
    s = L.sample_parallel(lp, x, n, jnp.array([0.3]), jnp.array([0.6]))
    cos_t = float(s.w.z[0])
    np.testing.assert_allclose(float(s.pdf[0]), 1 / (shoelace * cos_t ** 3), rtol=1e-12)
    # light entirely below the tangent plane: no sample, pdf 0, no NaN
    n_down = _bcast((0.0, 0.0, -1.0), 4)
    u = jnp.linspace(0.1, 0.9, 4)
    l4 = lt.gather(jnp.zeros(4, jnp.int32))
    s = L.sample_parallel(l4, _bcast(X, 4), n_down, u, u)
    assert np.all(np.asarray(s.pdf) == 0)
    assert all(np.all(np.isfinite(np.asarray(c))) for c in (*s.w, s.dist, *s.y))
    assert np.all(np.asarray(L.pdf_parallel(l4, _bcast(X, 4), n_down, s.w, s.y)) == 0)


def test_parallel_rejects_spheres():
    lt = L.LightTable.from_list([LIGHTS["sphere"](), LIGHTS["rectangle"]()])
    lp = lt.gather(jnp.array([0, 1]))
    x, n, u = _bcast(X, 2), _bcast(N_UP, 2), jnp.array([0.5, 0.5])
    with pytest.raises(ValueError, match="sphere"):
        L.sample_parallel(lp, x, n, u, u)
    with pytest.raises(ValueError, match="sphere"):
        L.pdf("parallel", lp, x, n, _bcast(N_UP, 2), x)
    s = L.sample_parallel(lp, x, n, u, u, on_sphere="zero")
    assert float(s.pdf[0]) == 0 and float(s.pdf[1]) > 0


def test_mixed_table_matches_single_kind_tables():
    names = ["rectangle", "triangle", "sphere"]
    lights = [LIGHTS[k]() for k in names]
    mixed = L.LightTable.from_list(lights)
    k = 3000
    rng = np.random.default_rng(5)
    idx = jnp.asarray(rng.integers(0, 3, k), jnp.int32)
    u1, u2 = (jnp.asarray(rng.random(k)) for _ in range(2))
    x, n = _bcast(X, k), _bcast(N_UP, k)
    for tech in ("area", "spherical"):
        sm = L.sample(tech, mixed.gather(idx), x, n, u1, u2)
        for i, light in enumerate(lights):
            sel = np.asarray(idx) == i
            single = L.LightTable.from_list([light]).gather(jnp.zeros(k, jnp.int32))
            ss = L.sample(tech, single, x, n, u1, u2)
            np.testing.assert_allclose(np.asarray(sm.pdf)[sel], np.asarray(ss.pdf)[sel],
                                       rtol=1e-12)
            np.testing.assert_allclose(np.asarray(sm.y.x)[sel], np.asarray(ss.y.x)[sel],
                                       rtol=1e-12)


def test_sphere_inside_and_degenerate_give_zero_pdf_without_nan():
    lt = L.LightTable.from_list([L.sphere([0, 0, 0], 1.0), L.rectangle([-1, -1, 0], [2, 0, 0],
                                                                       [0, 2, 0])])
    lp = lt.gather(jnp.array([0, 1]))
    x = _bcast((0.2, 0.1, 0.0), 2)  # inside the sphere; in the rectangle's plane
    n = _bcast(N_UP, 2)
    u = jnp.array([0.4, 0.7])
    for tech in ("area", "spherical"):
        s = jax.jit(lambda lp, x, n, u, tech=tech: L.sample(tech, lp, x, n, u, u))(lp, x, n, u)
        assert np.all(np.asarray(s.pdf) == 0), (tech, s.pdf)
        assert all(np.all(np.isfinite(np.asarray(c))) for c in (*s.w, s.dist, *s.y))

        def f(x0):
            xx = Vec3(x0 + 0 * x.x, x.y, x.z)
            return jnp.sum(L.sample(tech, lp, xx, n, u, u).pdf)

        g = jax.jit(jax.grad(f))(0.2)
        assert np.isfinite(g)


def test_emitted_is_one_sided():
    lt = L.LightTable.from_list([LIGHTS["rectangle"](), LIGHTS["sphere"]()])
    lp = lt.gather(jnp.array([0, 0, 1]))
    x = Vec3(jnp.array([0.0, 0.0, 0.0]), jnp.array([0.0, 0.0, 0.0]),
             jnp.array([0.0, 5.0, 0.0]))
    w = Vec3(jnp.array([0.0, 0.0, 0.1]), jnp.array([0.0, 0.0, 0.0]),
             jnp.array([1.0, -1.0, 1.0]))
    w = Vec3(*(c / jnp.sqrt(w.x ** 2 + w.y ** 2 + w.z ** 2) for c in w))
    hit, dist, y = L.intersect(lp, x, w)
    assert np.all(np.asarray(hit))
    e = L.emitted(lp, w, y)
    ny = L.light_normal(lp, y)
    # rectangle normal e1 x e2 points to +z: seen from below (x.z = 0) is its back
    assert float(ny.z[0]) > 0
    assert float(e.r[0]) == 0.0  # back side
    assert float(e.b[1]) == 3.0  # front side (from z = 5)
    assert float(e.r[2]) == 1.0  # sphere


def test_selection_pmfs():
    lights = [L.rectangle([0, 0, 1], [1, 0, 0], [0, 2, 0], 1.0),
              L.triangle([0, 0, 1], [1, 0, 1], [0, 1, 1], [0.0, 2.0, 0.0]),
              L.sphere([0, 0, 3], 0.5, 0.5)]
    lt = L.LightTable.from_list(lights)
    np.testing.assert_allclose(np.asarray(L.selection_pmf(lt, "uniform")), 1 / 3)
    power = np.array([1.0 * 2 * np.pi, 0.7152 * 2 * 0.5 * np.pi,
                      0.5 * 4 * np.pi * 0.25 * np.pi])
    pmf = np.asarray(L.selection_pmf(lt, "power"))
    np.testing.assert_allclose(pmf, power / power.sum(), rtol=1e-12)
    with pytest.raises(ValueError):
        L.selection_pmf(lt, "nope")
    u = jnp.asarray(np.random.default_rng(6).random(200_000))
    idx, prob, u2 = L.select_light(jnp.asarray(pmf), u)
    freq = np.bincount(np.asarray(idx), minlength=3) / u.shape[0]
    sd = np.sqrt(pmf * (1 - pmf) / u.shape[0])
    assert np.all(np.abs(freq - pmf) < 5 * sd), (freq, pmf)
    np.testing.assert_allclose(np.asarray(prob), pmf[np.asarray(idx)])
    assert float(u2.min()) >= 0 and float(u2.max()) < 1
    # the reused uniform is uniform within each bin (KS test, p > 1e-3)
    assert stats.kstest(np.asarray(u2), "uniform").pvalue > 1e-3


@pytest.mark.parametrize(("kind", "tech"), [("rectangle", "area"), ("rectangle", "spherical")])
def test_pdf_gradient_wrt_light_position(kind, tech):
    light = LIGHTS[kind]()
    k = 4
    rng = np.random.default_rng(7)
    lt = L.LightTable.from_list([light])
    x, n = _bcast(X, k), _bcast(N_UP, k)
    s = L.sample(tech, lt.gather(jnp.zeros(k, jnp.int32)), x, n,
                 jnp.asarray(rng.random(k)), jnp.asarray(rng.random(k)))
    w = s.w

    def f(p0):
        params = lt.params
        import dataclasses
        moved = dataclasses.replace(params, p0=Vec3(params.p0.x + p0[0], params.p0.y + p0[1],
                                                    params.p0.z + p0[2]))
        lm = L.LightTable(moved).gather(jnp.zeros(k, jnp.int32))
        hit, dist, y = L.intersect(lm, x, w)
        return jnp.sum(L.pdf(tech, lm, x, n, w, y))

    check_grads(jax.jit(f), (jnp.array([0.01, -0.02, 0.03]),), order=1, modes=("fwd", "rev"),
                atol=1e-5, rtol=1e-5)


def test_triangle_rejects_degenerate_naming_vertices():
    """Collinear, repeated, float32-collinear, tiny and non-finite vertices are refused with
    the vertices in the message; thin or small but well-defined triangles are accepted."""
    bad = [
        ([0, 0, 0], [1, 1, 1], [2, 2, 2]),  # collinear
        ([0.5, 0.2, 1.0], [0.5, 0.2, 1.0], [1.0, 0.0, 1.0]),  # repeated vertex
        ([1, 1, 1], [2, 2, 2], [3, 3, 3 + 1e-8]),  # area > 0 in float64, 0 in float32
        ([0, 0, 0], [1, 0, 0], [2, 1e-7, 0]),  # sine 5e-8 at v0
        ([0, 0, 0], [1e-16, 0, 0], [0, 1e-16, 0]),  # twice the area 1e-32
        ([0, 0, 0], [1, 0, 0], [0, np.nan, 0]),
    ]
    for v0, v1, v2 in bad:
        with pytest.raises(ValueError, match=r"triangle light with vertices v0=\(.*v2=\(.*"
                                             "degenerate"):
            L.triangle(v0, v1, v2)
    f32 = np.asarray([[1, 1, 1], [2, 2, 2], [3, 3, 3 + 1e-8]], np.float32)
    assert np.all(np.cross(f32[1] - f32[0], f32[2] - f32[0]) == 0)  # (the case above)
    for v0, v1, v2 in (([0, 0, 0], [1, 0, 0], [2, 1e-5, 0]),  # sine 5e-6
                       ([0, 0, 0], [1e-14, 0, 0], [0, 1e-14, 0]),  # twice the area 1e-28
                       ([-0.5, -0.3, 1.0], [0.7, 0.1, 1.3], [0.0, 0.6, 0.8])):
        light = L.triangle(v0, v1, v2)
        assert light.kind == L.TRIANGLE
        np.testing.assert_allclose(light.e2, np.subtract(v2, v0))


def test_float32_sincos_against_float64():
    """The float32 polynomial `sincos` (used by every sampler) stays within 1.6 ulp of 1 of
    float64 sin and cos on [-100, 100], quadrant boundaries included; float64 uses XLA's."""

    grid = np.linspace(-100, 100, 400_001)
    quadrants = np.arange(-60, 61) * (np.pi / 2)
    a = np.concatenate([grid, quadrants, np.nextafter(quadrants, 0)]).astype(np.float32)
    s, c = jax.jit(V.sincos)(jnp.asarray(a))
    exact = a.astype(np.float64)
    bound = 1.6 * np.finfo(np.float32).eps
    assert np.max(np.abs(np.asarray(s, np.float64) - np.sin(exact))) < bound
    assert np.max(np.abs(np.asarray(c, np.float64) - np.cos(exact))) < bound
    s64, c64 = V.sincos(jnp.asarray(exact))
    np.testing.assert_allclose(s64, np.sin(exact), atol=1e-15)
    np.testing.assert_allclose(c64, np.cos(exact), atol=1e-15)


@pytest.mark.parametrize("n", [1, 2, 5, 16, 17, 40])
def test_selection_index_and_take_match_numpy(n):
    """The written-out selection and table reads (n <= SELECT_MAX_ROWS) and the searchsorted
    and gather ones (larger n) agree with numpy, ties at the cdf's steps included."""

    rng = np.random.default_rng(n)
    pmf = rng.random(n) * (rng.random(n) > 0.2) + 1e-3
    cdf = np.cumsum(jnp.asarray(pmf)) / np.cumsum(jnp.asarray(pmf))[-1]
    u = np.concatenate([rng.random(5000), np.asarray(cdf[:-1])])
    idx, prob, _ = L.select_light(jnp.asarray(pmf), jnp.asarray(u))
    expected = np.clip(np.searchsorted(np.asarray(cdf), u, side="right"), 0, n - 1)
    np.testing.assert_array_equal(np.asarray(idx), expected)
    np.testing.assert_array_equal(np.asarray(prob), pmf[expected])
    table = jnp.asarray(rng.random(n))
    np.testing.assert_array_equal(np.asarray(V.take(table, jnp.asarray(expected))),
                                  np.asarray(table)[expected])


# every light kind's solid-angle sampler, and the other techniques on a rectangle
JACOBIAN_CASES = [(name, "spherical", N_UP) for name in LIGHTS] + [
    ("rectangle", "area", N_UP), ("rectangle", "parallel", N_UP)]


def test_pdf_is_inverse_jacobian_of_sampling_map():
    """Every sampler's reported pdf is the inverse of its map's solid-angle Jacobian,
    `|w · (∂w/∂u1 × ∂w/∂u2)| · pdf = 1` (forward-mode derivatives, float64), at random `u`
    from random points below the lights: a pointwise check far finer than a chi-square
    (tests/test_technique_pairs.py's, at 2·10⁵ samples, misses a 1.4% error in a light's
    share and a ±2.6% gradient across it half the time)."""
    k = 512
    rng = np.random.default_rng(12)
    x = Vec3(*(jnp.asarray(X[i] + rng.uniform(-0.2, 0.2, k) * (i < 2)) for i in range(3)))
    n = _bcast(N_UP, k)
    u1, u2 = (jnp.asarray(rng.uniform(1e-3, 1 - 1e-3, k)) for _ in range(2))
    for light_name, tech, _ in JACOBIAN_CASES:
        lp = L.LightTable.from_list([LIGHTS[light_name]()]).gather(jnp.zeros(k, jnp.int32))

        @jax.jit
        def check(u1, u2):
            def sample(a, b):
                s = L.sample(tech, lp, x, n, a, b)
                return s.w, s.pdf

            (w, pdf), derivative = jax.linearize(sample, u1, u2)
            dw1, dw2 = (derivative(*t)[0] for t in ((jnp.ones(k), jnp.zeros(k)),
                                                    (jnp.zeros(k), jnp.ones(k))))
            return jnp.abs(V.dot(w, V.cross(dw1, dw2))) * pdf, pdf

        ratio, pdf = (np.asarray(a) for a in check(u1, u2))
        valid = pdf > 0
        assert valid.mean() > 0.25, (light_name, tech)  # a sphere's area: its near cap
        np.testing.assert_allclose(ratio[valid], 1.0, rtol=1e-9, err_msg=f"{light_name}/{tech}")

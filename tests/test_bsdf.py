"""Tests of jaxmis.render.bsdf (and frame): Mitsuba 3 agreement, normalisation, sampling."""

from functools import cache, lru_cache

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads
from scipy import stats

from jaxmis.render import bsdf as B
from jaxmis.render.frame import frame_from_normal, to_local, to_world
from jaxmis.render.vec import Vec3

ETA = [0.2, 0.92, 1.1]
K = [3.9, 2.45, 2.2]
RGB_REFL = [0.2, 0.5, 0.8]


def _rgbd(v):
    return {"type": "rgb", "value": v}


# (id, mitsuba dict, our material)
MATERIALS = [
    ("diffuse", {"type": "diffuse", "reflectance": _rgbd(RGB_REFL)}, lambda: B.diffuse(RGB_REFL)),
    ("cond-ggx", {"type": "roughconductor", "distribution": "ggx", "alpha": 0.3,
                  "eta": _rgbd(ETA), "k": _rgbd(K)},
     lambda: B.rough_conductor(0.3, ETA, K, "ggx")),
    ("cond-beckmann", {"type": "roughconductor", "distribution": "beckmann", "alpha": 0.2,
                       "eta": _rgbd(ETA), "k": _rgbd(K),
                       "specular_reflectance": _rgbd([0.9, 0.8, 0.7])},
     lambda: B.rough_conductor(0.2, ETA, K, "beckmann", specular=[0.9, 0.8, 0.7])),
    ("cond-ggx-aniso-full", {"type": "roughconductor", "distribution": "ggx", "alpha_u": 0.1,
                             "alpha_v": 0.4, "sample_visible": False},
     lambda: B.rough_conductor(alpha_u=0.1, alpha_v=0.4, sample_visible=False)),
    ("cond-beckmann-aniso", {"type": "roughconductor", "distribution": "beckmann",
                             "alpha_u": 0.25, "alpha_v": 0.1},
     lambda: B.rough_conductor(alpha_u=0.25, alpha_v=0.1, distribution="beckmann")),
    ("plastic-ggx", {"type": "roughplastic", "distribution": "ggx", "alpha": 0.3,
                     "diffuse_reflectance": _rgbd(RGB_REFL)},
     lambda: B.rough_plastic(RGB_REFL, 0.3, "ggx")),
    ("plastic-beckmann", {"type": "roughplastic", "distribution": "beckmann", "alpha": 0.1,
                          "int_ior": 1.7, "ext_ior": 1.2,
                          "specular_reflectance": _rgbd([0.5, 0.6, 0.7])},
     lambda: B.rough_plastic(0.5, 0.1, "beckmann", int_ior=1.7, ext_ior=1.2,
                             specular=[0.5, 0.6, 0.7])),
    ("twosided-plastic", {"type": "twosided", "bsdf": {"type": "roughplastic",
                                                       "distribution": "ggx", "alpha": 0.2}},
     lambda: B.two_sided(B.rough_plastic(0.5, 0.2, "ggx"))),
    ("twosided-cond", {"type": "twosided", "bsdf": {"type": "roughconductor",
                                                    "distribution": "ggx", "alpha": 0.4}},
     lambda: B.two_sided(B.rough_conductor(0.4))),
]
MAT_IDS = [m[0] for m in MATERIALS]
#: Materials whose pdf uses the Beckmann visible-normal distribution. Mitsuba 3 normalises
#: that pdf with its rational fit of Smith's G1 (the one it also uses in the BSDF value);
#: jaxmis uses the exact G1 = 1/(1 + Λ), the normaliser of the distribution both samplers
#: actually draw (checked by the normalisation tests of tests/test_chi2.py). The pdfs then
#: differ by G1_fit/G1_exact ∈ [0.9970, 1.0031]; values (fit in both) still agree at 1e-4.
BECKMANN_VISIBLE = {"cond-beckmann", "cond-beckmann-aniso", "plastic-beckmann"}
BECKMANN_PDF_RTOL = 4e-3


def _pdf_rtol(name, default):
    return BECKMANN_PDF_RTOL if name in BECKMANN_VISIBLE else default


def _unit(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _vec(a):
    return Vec3(*(jnp.asarray(c) for c in np.asarray(a).T))


def _params(mat, k):
    return B.MaterialTable.from_list([mat], dtype=jnp.float64).gather(jnp.zeros(k, jnp.int32))


_eval_pdf = jax.jit(B.eval_pdf)
_sample = jax.jit(B.sample)


# --------------------------------------------------------------------------------------
# Mitsuba 3
# --------------------------------------------------------------------------------------


@lru_cache(maxsize=1)
def _mi():
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    return mi


@pytest.mark.parametrize(("name", "mdict", "make"), MATERIALS, ids=MAT_IDS)
def test_eval_pdf_match_mitsuba(name, mdict, make):
    mi = _mi()
    rng = np.random.default_rng(0)
    n = 300
    wi, wo = _unit(rng, n), _unit(rng, n)
    if not name.startswith("twosided"):
        wi[:, 2] = np.abs(wi[:, 2])
    b = mi.load_dict(mdict)
    ctx = mi.BSDFContext()
    ref_v, ref_p = np.zeros((n, 3)), np.zeros(n)
    for i in range(n):
        si = mi.SurfaceInteraction3f()
        si.wi = mi.Vector3f(*wi[i])
        v = b.eval(ctx, si, mi.Vector3f(*wo[i]))
        ref_v[i] = [v[0], v[1], v[2]]
        ref_p[i] = b.pdf(ctx, si, mi.Vector3f(*wo[i]))
    val, pdf = _eval_pdf(_params(make(), n), _vec(wi), _vec(wo))
    val = np.stack([np.asarray(c) for c in val], axis=-1)
    assert np.count_nonzero(ref_p) > n // 4
    # Mitsuba runs in float32: relative 1e-4 with a small absolute floor
    np.testing.assert_allclose(val, ref_v, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(np.asarray(pdf), ref_p, rtol=_pdf_rtol(name, 1e-4), atol=1e-6)


@pytest.mark.parametrize(("name", "mdict", "make"), MATERIALS, ids=MAT_IDS)
def test_sample_matches_mitsuba(name, mdict, make):
    """Same uniforms -> same sampled direction and pdf as Mitsuba's `BSDF.sample`."""
    mi = _mi()
    rng = np.random.default_rng(1)
    n = 200
    wi = _unit(rng, n)
    if not name.startswith("twosided"):
        wi[:, 2] = np.abs(wi[:, 2])
    u = rng.random((n, 3))
    b = mi.load_dict(mdict)
    ctx = mi.BSDFContext()
    ref_w, ref_p = np.zeros((n, 3)), np.zeros(n)
    for i in range(n):
        si = mi.SurfaceInteraction3f()
        si.wi = mi.Vector3f(*wi[i])
        bs, weight = b.sample(ctx, si, u[i, 0], mi.Point2f(u[i, 1], u[i, 2]))
        ref_w[i] = list(bs.wo)
        ref_p[i] = bs.pdf if max(weight) > 0 else 0.0
    wo, pdf = _sample(_params(make(), n), _vec(wi), jnp.asarray(u[:, 0]),
                      (jnp.asarray(u[:, 1]), jnp.asarray(u[:, 2])))
    wo = np.stack([np.asarray(c) for c in wo], axis=-1)
    ok = ref_p > 0
    assert ok.sum() > n // 4
    np.testing.assert_allclose(wo[ok], ref_w[ok], atol=2e-5)
    np.testing.assert_allclose(np.asarray(pdf)[ok], ref_p[ok], rtol=_pdf_rtol(name, 2e-4))


def test_frame_matches_mitsuba():
    mi = _mi()
    rng = np.random.default_rng(2)
    nrm = _unit(rng, 50)
    fr = frame_from_normal(_vec(nrm))
    for i in range(50):
        f = mi.Frame3f(mi.Vector3f(*nrm[i]))
        np.testing.assert_allclose([float(c[i]) for c in fr.s], list(f.s), atol=1e-6)
        np.testing.assert_allclose([float(c[i]) for c in fr.t], list(f.t), atol=1e-6)


# --------------------------------------------------------------------------------------
# Frames
# --------------------------------------------------------------------------------------


def test_frame_orthonormal_and_round_trip():
    rng = np.random.default_rng(3)
    nrm = _unit(rng, 1000)
    nrm[:3] = [[0, 0, 1], [0, 0, -1], [1, 0, 0]]
    fr = frame_from_normal(_vec(nrm))
    s, t, n = (np.stack([np.asarray(c) for c in a], -1) for a in fr)
    for a, b in [(s, t), (s, n), (t, n)]:
        assert np.max(np.abs(np.sum(a * b, -1))) < 1e-12
    for a in (s, t):
        assert np.max(np.abs(np.linalg.norm(a, axis=-1) - 1)) < 1e-12
    assert np.max(np.abs(np.cross(s, t) - n)) < 1e-12  # right-handed
    v = _unit(rng, 1000)
    back = to_world(fr, to_local(fr, _vec(v)))
    np.testing.assert_allclose(np.stack([np.asarray(c) for c in back], -1), v, atol=1e-12)


# --------------------------------------------------------------------------------------
# Normalisation and sampling
# --------------------------------------------------------------------------------------

NG = 600  # (cos θ, φ) grid on the upper hemisphere: 360k directions


@cache
def _hemisphere_grid():
    rng = np.random.default_rng(4)
    i, j = np.meshgrid(np.arange(NG), np.arange(NG), indexing="ij")
    cu = (i.ravel() + rng.random(i.size)) / NG  # cos θ, uniform on [0, 1]
    pu = (j.ravel() + rng.random(i.size)) / NG
    st = np.sqrt(1 - cu ** 2)
    w = np.stack([st * np.cos(2 * np.pi * pu), st * np.sin(2 * np.pi * pu), cu], -1)
    return cu, pu, w  # each direction carries solid angle 2π / NG²


SAMPLING_MATS = [
    ("diffuse", lambda: B.diffuse(0.7)),
    ("cond-ggx-vis", lambda: B.rough_conductor(0.4, distribution="ggx")),
    ("cond-beckmann-full", lambda: B.rough_conductor(0.35, distribution="beckmann",
                                                     sample_visible=False)),
    ("cond-ggx-aniso", lambda: B.rough_conductor(alpha_u=0.5, alpha_v=0.25)),
    ("cond-beckmann-vis", lambda: B.rough_conductor(0.4, distribution="beckmann")),
    ("plastic-ggx", lambda: B.rough_plastic(0.5, 0.3, "ggx")),
]
WI = [(0.0, 0.0, 1.0), (0.6, 0.2, np.sqrt(1 - 0.4))]
N_SAMP = 60_000


@cache
def _pdf_on_grid(name, wi_idx):
    make = dict(SAMPLING_MATS)[name]
    _, _, w = _hemisphere_grid()
    k = w.shape[0]
    wi = np.broadcast_to(np.array(WI[wi_idx]), (k, 3))
    _, p = _eval_pdf(_params(make(), k), _vec(wi), _vec(w))
    return np.asarray(p)


@cache
def _draw(name, wi_idx):
    make = dict(SAMPLING_MATS)[name]
    u = np.random.default_rng(5).random((3, N_SAMP))
    wi = np.broadcast_to(np.array(WI[wi_idx]), (N_SAMP, 3))
    wo, p = _sample(_params(make(), N_SAMP), _vec(wi), jnp.asarray(u[0]),
                    (jnp.asarray(u[1]), jnp.asarray(u[2])))
    return np.stack([np.asarray(c) for c in wo], -1), np.asarray(p)


@pytest.mark.parametrize("wi_idx", [0, 1])
@pytest.mark.parametrize("name", [m[0] for m in SAMPLING_MATS])
def test_pdf_integrates_to_valid_fraction(name, wi_idx):
    """∫ pdf over the hemisphere equals the fraction of valid samples (≤ 1; 1 for diffuse)."""
    integral = _pdf_on_grid(name, wi_idx).mean() * 2 * np.pi
    _, p = _draw(name, wi_idx)
    frac = np.mean(p > 0)
    assert integral <= 1 + 2e-3, integral
    if name == "diffuse":
        assert abs(integral - 1) < 2e-3, integral
    sd = np.sqrt(max(frac * (1 - frac), 1e-4) / N_SAMP)
    assert abs(integral - frac) < 5 * sd + 2e-3, (integral, frac)


@pytest.mark.parametrize("wi_idx", [0, 1])
@pytest.mark.parametrize("name", [m[0] for m in SAMPLING_MATS])
def test_sampler_chi_square(name, wi_idx):
    """Sampled directions binned in (cos θ, φ) vs the integrated pdf; p > 1e-3."""
    cu, pu, _ = _hemisphere_grid()
    p = _pdf_on_grid(name, wi_idx)
    nb = 16
    bins = np.minimum((cu * nb).astype(int), nb - 1) * nb + np.minimum((pu * nb).astype(int),
                                                                       nb - 1)
    expected = np.bincount(bins, weights=p, minlength=nb * nb)
    expected /= expected.sum()
    wo, ps = _draw(name, wi_idx)
    wo = wo[ps > 0]
    assert np.all(wo[:, 2] > 0)
    sb = (np.minimum((wo[:, 2] * nb).astype(int), nb - 1) * nb
          + np.minimum(((np.arctan2(wo[:, 1], wo[:, 0]) / (2 * np.pi)) % 1 * nb).astype(int),
                       nb - 1))
    observed = np.bincount(sb, minlength=nb * nb).astype(float)
    exp = expected * len(wo)
    small = exp < 5
    obs = np.append(observed[~small], observed[small].sum())
    ex = np.append(exp[~small], exp[small].sum())
    keep = ex > 0
    chi2 = np.sum((obs[keep] - ex[keep]) ** 2 / ex[keep])
    dof = keep.sum() - 1
    pval = stats.chi2.sf(chi2, dof)
    assert pval > 1e-3, f"{name}: chi2={chi2:.1f}, dof={dof}, p={pval:.2e}"


def test_sample_pdf_equals_pdf_function():
    mats = [m() for _, m in SAMPLING_MATS] + [B.two_sided(B.rough_plastic(0.3, 0.2))]
    table = B.MaterialTable.from_list(mats, dtype=jnp.float64)
    rng = np.random.default_rng(6)
    n = 5000
    ids = jnp.asarray(rng.integers(0, len(mats), n), jnp.int32)
    wi = _unit(rng, n)
    u = rng.random((3, n))
    p = table.gather(ids)
    wo, pdf = _sample(p, _vec(wi), jnp.asarray(u[0]), (jnp.asarray(u[1]), jnp.asarray(u[2])))
    _, again = _eval_pdf(p, _vec(wi), wo)
    np.testing.assert_allclose(np.asarray(pdf), np.asarray(again), rtol=1e-12)
    # one-sided materials sample nothing from the back
    back = (np.asarray(wi[:, 2]) <= 0) & (np.asarray(ids) < len(mats) - 1)
    assert np.all(np.asarray(pdf)[back] == 0)


def test_mixed_table_matches_single_material_tables():
    mats = [m[2]() for m in MATERIALS[:7]]
    table = B.MaterialTable.from_list(mats, dtype=jnp.float64)
    rng = np.random.default_rng(7)
    n = 4000
    ids = rng.integers(0, len(mats), n)
    wi, wo = _unit(rng, n), _unit(rng, n)
    wi[:, 2] = np.abs(wi[:, 2])
    v, p = _eval_pdf(table.gather(jnp.asarray(ids, jnp.int32)), _vec(wi), _vec(wo))
    for i, m in enumerate(mats):
        sel = ids == i
        vs, ps = _eval_pdf(_params(m, n), _vec(wi), _vec(wo))
        np.testing.assert_allclose(np.asarray(v.g)[sel], np.asarray(vs.g)[sel], rtol=1e-12)
        np.testing.assert_allclose(np.asarray(p)[sel], np.asarray(ps)[sel], rtol=1e-12)


@pytest.mark.parametrize("name", ["cond-ggx", "cond-beckmann", "plastic-ggx"])
def test_reciprocity(name):
    """f_r(wi, wo) = f_r(wo, wi), i.e. eval(wi, wo) / cos θo = eval(wo, wi) / cos θi."""
    make = dict((m[0], m[2]) for m in MATERIALS)[name]
    rng = np.random.default_rng(8)
    n = 500
    wi, wo = _unit(rng, n), _unit(rng, n)
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]) + 0.05, np.abs(wo[:, 2]) + 0.05
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    p = _params(make(), n)
    a, _ = _eval_pdf(p, _vec(wi), _vec(wo))
    b, _ = _eval_pdf(p, _vec(wo), _vec(wi))
    # the plastic's transmittance table is interpolated linearly but the product
    # t(cos θi) t(cos θo) is symmetric, so this holds to rounding
    np.testing.assert_allclose(np.asarray(a.r) / wo[:, 2], np.asarray(b.r) / wi[:, 2],
                               rtol=1e-10)


def test_plastic_table_properties():
    tab, internal = B.plastic_tables(B.GGX, 0.3, 1.49, jnp.float64)
    assert tab.shape == (B.TRANSMITTANCE_RES,)
    assert np.all((tab > 0) & (tab < 1))
    # at normal incidence transmittance ~ 1 - F0 for a smooth-ish coat
    f0 = ((1.49 - 1) / (1.49 + 1)) ** 2
    assert abs(tab[-1] - (1 - f0)) < 0.02, tab[-1]
    assert 0.3 < internal < 0.8, internal


# --------------------------------------------------------------------------------------
# Differentiability and robustness
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("dist", ["ggx", "beckmann"])
@pytest.mark.parametrize("kind", ["conductor", "plastic"])
def test_eval_gradient_wrt_roughness(kind, dist):
    rng = np.random.default_rng(9)
    n = 6
    wi, wo = _unit(rng, n), _unit(rng, n)
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]) + 0.1, np.abs(wo[:, 2]) + 0.1
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    mat = (B.rough_conductor(0.3, ETA, K, dist) if kind == "conductor"
           else B.rough_plastic(0.5, 0.3, dist))
    base = _params(mat, n)

    import dataclasses

    @jax.jit
    def f(alpha):
        p = dataclasses.replace(base, alpha_u=alpha, alpha_v=alpha)
        v, pdf = B.eval_pdf(p, _vec(wi), _vec(wo))
        return jnp.sum(v.r + v.g + v.b) + jnp.sum(pdf)

    check_grads(f, (jnp.full(n, 0.3),), order=1, modes=("fwd", "rev"), atol=1e-6, rtol=1e-5)


def test_degenerate_inputs_finite():
    """wi = -wo, grazing and normal incidence, zero vectors: finite values, pdfs, grads."""
    mats = [m() for _, m in SAMPLING_MATS] + [B.two_sided(B.rough_plastic(0.3, 0.2))]
    table = B.MaterialTable.from_list(mats, dtype=jnp.float64)
    wis = np.array([[0, 0, 1], [1, 0, 0], [0.6, 0, 0.8], [0, 0, -1], [0, 0, 0.0]])
    wos = np.array([[0, 0, 1], [-1, 0, 0], [-0.6, 0, -0.8], [0, 0, 1], [0, 0, 1.0]])
    ids = np.repeat(np.arange(len(mats)), len(wis))
    wi = np.tile(wis, (len(mats), 1))
    wo = np.tile(wos, (len(mats), 1))

    def f(wi, wo):
        p = table.gather(jnp.asarray(ids, jnp.int32))
        v, pdf = B.eval_pdf(p, wi, wo)
        return jnp.sum(v.r + v.g + v.b + pdf)

    args = (_vec(wi), _vec(wo))
    val = jax.jit(f)(*args)
    grads = jax.jit(jax.grad(f, argnums=(0, 1)))(*args)
    assert np.isfinite(float(val))
    for g in jax.tree.leaves(grads):
        assert np.all(np.isfinite(np.asarray(g)))
    # extreme uniforms
    for u in (0.0, 1.0 - 1e-16):
        wsp = jax.jit(B.sample)(table.gather(jnp.asarray(ids, jnp.int32)), _vec(wi),
                                jnp.full(len(ids), u), (jnp.full(len(ids), u),
                                                        jnp.full(len(ids), u)))
        assert all(np.all(np.isfinite(np.asarray(c))) for c in jax.tree.leaves(wsp))


def test_float32_kernel():
    """The renderer's dtype: float32 in, float32 out, close to float64."""
    mats = [B.diffuse(0.5), B.rough_conductor(0.3, ETA, K), B.rough_plastic(0.5, 0.2)]
    rng = np.random.default_rng(10)
    n = 3000
    ids = jnp.asarray(rng.integers(0, 3, n), jnp.int32)
    wi, wo = _unit(rng, n), _unit(rng, n)
    wi[:, 2] = np.abs(wi[:, 2])
    res = {}
    for dt in (jnp.float32, jnp.float64):
        table = B.MaterialTable.from_list(mats, dtype=dt)
        v, p = _eval_pdf(table.gather(ids), Vec3(*(jnp.asarray(c, dt) for c in wi.T)),
                         Vec3(*(jnp.asarray(c, dt) for c in wo.T)))
        assert v.r.dtype == dt and p.dtype == dt
        res[dt] = (np.asarray(v.g, np.float64), np.asarray(p, np.float64))
    np.testing.assert_allclose(res[jnp.float32][0], res[jnp.float64][0], rtol=2e-4, atol=1e-6)
    np.testing.assert_allclose(res[jnp.float32][1], res[jnp.float64][1], rtol=2e-4, atol=1e-6)


def test_constructor_errors():
    with pytest.raises(ValueError, match="distribution"):
        B.rough_conductor(0.1, distribution="phong")
    with pytest.raises(ValueError):
        B.rough_plastic(int_ior=1.0, ext_ior=1.0)
    with pytest.raises(ValueError):
        B.MaterialTable.from_list([])


def test_beckmann_exact_g1():
    """`smith_g1_exact` (Beckmann) is 1/(1 + Λ), Λ = (erf a − 1)/2 + e^{−a²}/(2a√π) with
    a = 1/(α_proj tan θ); 1 at normal incidence, → 0 at grazing, finite gradients at both;
    within [0.99704, 1.00313] of Mitsuba's fit (`smith_g1`)."""
    from scipy.special import erfc

    rng = np.random.default_rng(11)
    n = 2000
    au, av = 0.3, 0.08
    th = np.arccos(rng.random(n))
    ph = 2 * np.pi * rng.random(n)
    v = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    m = _vec(np.tile([0.0, 0.0, 1.0], (n, 1)))
    a = v[:, 2] / np.hypot(au * v[:, 0], av * v[:, 1])
    # Λ with erfc (no cancellation in erf − 1 for the reference's large a)
    lam = 0.5 * (np.exp(-a * a) / (a * np.sqrt(np.pi)) - erfc(a))
    g = np.asarray(B.smith_g1_exact(B.BECKMANN, au, av, _vec(v), m))
    np.testing.assert_allclose(g, 1 / (1 + lam), rtol=1e-12)
    fit = np.asarray(B.smith_g1(B.BECKMANN, au, av, _vec(v), m))
    ok = g > 1e-3
    r = fit[ok] / g[ok]  # extremes 0.997049 (a ≈ 0.56) and 1.003127 (a ≈ 1.34)
    assert np.all((r > 0.99704) & (r < 1.00313)), (r.min(), r.max())
    # GGX: the same function as smith_g1
    np.testing.assert_array_equal(np.asarray(B.smith_g1_exact(B.GGX, au, av, _vec(v), m)),
                                  np.asarray(B.smith_g1(B.GGX, au, av, _vec(v), m)))

    def g1(t, alpha):
        w = Vec3(jnp.sin(t), 0.0 * t, jnp.cos(t))
        return B.smith_g1_exact(B.BECKMANN, alpha, alpha, w, Vec3(0.0 * t, 0.0 * t, 1.0 + 0 * t))

    ts = jnp.array([0.0, 1e-200, 1e-12, 1e-3, 0.7, np.pi / 2 - 1e-9, np.pi / 2])
    vals = g1(ts, 0.3)
    np.testing.assert_array_equal(np.asarray(vals[:3]), 1.0)
    assert 0 < float(vals[5]) < 1e-7 and 0 <= float(vals[6]) < 1e-15
    # the microfacet on the other side of v gives 0
    assert float(B.smith_g1_exact(B.BECKMANN, 0.3, 0.3, Vec3(0.6, 0.0, 0.8),
                                  Vec3(-0.8, 0.0, -0.6))) == 0.0
    for alpha in (1e-4, 0.3, 1.0):
        grads = jax.vmap(jax.grad(g1, argnums=(0, 1)), in_axes=(0, None))(ts, alpha)
        for gr in grads:
            assert np.all(np.isfinite(np.asarray(gr))), (alpha, grads)

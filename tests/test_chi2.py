"""Chi-square goodness-of-fit tests of every direction sampler (BSDFs and light techniques),
Mitsuba-style; the machinery (domains, quadrature, pooling) is in tests/chi2_helpers.py.

For each sampler configuration ("case": a BSDF and incident direction, or a light, a
technique and a shading point with its normal), `N` samples are drawn from fixed uniform
streams, the valid ones (pdf > 0 and finite) are binned in a domain adapted to the case
(a warped hemisphere for BSDFs, the light's own plane for polygons, the subtended cone for
spheres, the gnomonic plane for `parallel` where its clip line cuts the light), and

- `test_chi2`: Pearson's test of the histogram against the sampler's pdf (the BSDF's
  `pdf(wi, wo)`; the technique's `pdf(w, y)` at the first hit `y` of `w`) integrated over
  the bins; family-wise significance `ALPHA = 0.01` over all `N_CHI2` tests (Šidák: each
  at `1 − (1 − ALPHA)^(1/N_CHI2)` ≈ 1.3e-4). The message gives p, χ², dof and the worst
  cells. Light cases also check that the returned pdf equals `pdf(w, first hit)`.
- `test_normalisation`: ∫ pdf dω over the domain (it contains every direction where the
  pdf is non-zero; for BSDFs the pdf on the other hemisphere is checked to be exactly 0)
  equals `1 − P(fail)`, `P(fail)` estimated by the fraction `f` of failed samples:
  `|∫ pdf − (1 − f)| ≤ 4 sqrt(max(f (1 − f), 1/N) / N) + 2 |I_fine − I_coarse| + 1e-6`.
- `test_normalisation_stratified`: the same with `f` from a jittered 1024² grid of the 2D
  sample, for a few microfacet cases, which resolves the Beckmann finding below.

Run with `-rA` to see every case's p-value, failure fraction and side counts.

**Findings.** (1) Beckmann, visible normals: the sampler draws the exact visible-normal
distribution, whose normaliser is the exact Smith G1 (erf form); with Mitsuba's rational fit
of G1 in the pdf D·G1(wi)/(4 cos θi) (as Mitsuba 3 does), the reported pdf was the true
density times G1_fit/G1_exact ∈ [0.9970, 1.0031] (constant per wi: the chi-square shape
tests passed, only the normalisation showed it, e.g. a stratified ratio of 1.0026 for
`cond-beckmann-1.0-85`). `bsdf.eval_pdf` now uses the exact G1 for the pdf (the BSDF value
keeps the fit); these tests check it. (2) Sphere, `area`: a uniform point on the *whole*
sphere; far-side points (not visible from `x`) are returned
with pdf 0, i.e. as failures (probability `(1 + r/d) / 2`), and the pdf of a direction is
that of its near-side (first) hit only. The `sphere-*-area` cases test the valid samples
against this pdf (normalised to the visible fraction `(1 − r/d) / 2`); the
`sphere-*-area-all` cases test the directions of *all* samples against `p_near + p_far`
(normalised to 1): the far-side samples point into the same cone, so an integrator that
traced them (instead of dropping them, as pdf 0 asks) would be sampling with
`p_near + p_far`, not with the pdf the technique reports.
"""

from __future__ import annotations

import zlib
from functools import cache, partial

import chi2_helpers as C
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmis.render import bsdf as B
from jaxmis.render import lights as L
from jaxmis.render import vec as V
from jaxmis.render.vec import Vec3

N = 1 << 19  # samples per case
NU, NV = 20, 32  # bins per domain (radial or u, azimuthal or v): ~800 samples per bin
SUB, Q = 4, 4  # quadrature: SUB² sub-cells per bin, Q² Gauss nodes each (coarse: SUB/2)
ALPHA = 0.01

# ----------------------------------------------------------------------------------------
# BSDF cases: (id, material factory, incident θ in degrees (φ = 30°))
# ----------------------------------------------------------------------------------------


def _dir(theta_deg, phi_deg=30.0):
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def _bsdf_cases():
    cases = [("diffuse-0", lambda: B.diffuse(0.7), 0),
             ("diffuse-85", lambda: B.diffuse(0.7), 85)]
    for dist in ("ggx", "beckmann"):
        for a in (0.05, 0.3, 1.0):
            for th in (0, 45, 85):
                cases.append((f"cond-{dist}-{a}-{th}",
                              partial(B.rough_conductor, a, distribution=dist), th))
        for a, th in ((0.05, 45), (0.3, 85), (1.0, 45)):
            cases.append((f"cond-{dist}-full-{a}-{th}",
                          partial(B.rough_conductor, a, distribution=dist,
                                  sample_visible=False), th))
    for dist, au, av, vis in (("ggx", 0.05, 0.3, True), ("beckmann", 0.3, 0.05, True),
                              ("ggx", 0.1, 0.4, False), ("beckmann", 0.4, 0.1, False)):
        for th in ((45, 85) if vis else (45,)):
            cases.append((f"cond-{dist}-aniso-{au}x{av}{'' if vis else '-full'}-{th}",
                          partial(B.rough_conductor, distribution=dist, alpha_u=au,
                                  alpha_v=av, sample_visible=vis), th))
    for dist, a, ths, vis in (("ggx", 0.05, (0, 85), True), ("ggx", 0.3, (45, 85), True),
                              ("ggx", 1.0, (45,), True), ("beckmann", 0.1, (45, 85), True),
                              ("beckmann", 0.3, (0,), True), ("ggx", 0.3, (45,), False)):
        for th in ths:
            cases.append((f"plastic-{dist}-{a}{'' if vis else '-full'}-{th}",
                          partial(B.rough_plastic, 0.5, a, dist, sample_visible=vis), th))
    # two-sided, seen from below (wi.z < 0), including a grazing one
    cases += [("twosided-diffuse-135", lambda: B.two_sided(B.diffuse(0.5)), 135),
              ("twosided-cond-ggx-0.3-120", lambda: B.two_sided(B.rough_conductor(0.3)), 120),
              ("twosided-plastic-beckmann-0.1-95",
               lambda: B.two_sided(B.rough_plastic(0.5, 0.1, "beckmann")), 95)]
    return cases


BSDF_CASES = {c[0]: c[1:] for c in _bsdf_cases()}

# ----------------------------------------------------------------------------------------
# Light cases: (id) -> (light, x, n, technique, domain, horizon_eps, density)
# ----------------------------------------------------------------------------------------

RECT = L.rectangle([-0.5, -0.3, 1.0], [1.0, 0.0, 0.2], [0.0, 0.8, 0.0])
TRI = L.triangle([-0.5, -0.3, 1.0], [0.7, 0.1, 1.3], [0.0, 0.6, 0.8])
SPH = L.sphere([0.3, 0.2, 1.2], 0.4)


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _vertices(light):
    p0, e1, e2 = (np.array(a) for a in (light.p0, light.e1, light.e2))
    if light.kind == L.RECTANGLE:
        return np.stack([p0, p0 + e1, p0 + e1 + e2, p0 + e2])
    return np.stack([p0, p0 + e1, p0 + e2])


def _polygon_configs(light):
    """(name, x, n): above; partly below the horizon; close by on the emitting side;
    seen at a grazing angle to the light's plane."""
    vs = _vertices(light)
    c = vs.mean(axis=0)
    nl = _unit(np.cross(light.e1, light.e2))
    e = _unit(light.e1)
    return [("above", np.array([0.1, 0.05, 0.0]), np.array([0.0, 0.0, 1.0])),
            ("horizon", np.array([0.1, 0.05, 0.0]), _unit([1.0, 0.0, 0.3])),
            ("close", c + 0.1 * nl, -nl),
            ("grazing", c + 2.5 * e + 0.12 * nl, -e)]


def _parallel_box(light, x, n, eps):
    """Bounding box of the clipped, projected polygon in gnomonic coordinates."""
    fr = C.frame_np(n)
    loc = (_vertices(light) - x) @ fr.T
    delta = eps * np.max(np.linalg.norm(loc, axis=1))
    pts = []
    for i in range(len(loc)):
        p, q = loc[i], loc[(i + 1) % len(loc)]
        if p[2] >= delta:
            pts.append(p)
        if (p[2] >= delta) != (q[2] >= delta):
            pts.append(p + (delta - p[2]) / (q[2] - p[2]) * (q - p))
    pts = np.array(pts)
    ab = pts[:, :2] / pts[:, 2:]
    lo, hi = ab.min(axis=0), ab.max(axis=0)
    pad = 1e-6 * (hi - lo).max()
    return C.gnomonic(n, [lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad])


def _light_cases():
    cases = {}
    for lname, light in (("rect", RECT), ("tri", TRI)):
        for cname, x, n in _polygon_configs(light):
            h = (_vertices(light) - x) @ n
            assert (cname == "horizon") == (h.min() < 0), (lname, cname, h)
            for tech in ("area", "spherical", "parallel"):
                dom = C.light_plane(light, x)
                if tech == "parallel" and cname == "horizon":
                    # the clip line cuts the light: bin where the density is uniform; the
                    # default clip and one further up (as in tests/test_lights.py)
                    cases[f"{lname}-{cname}-parallel-eps0.3"] = (
                        light, x, n, tech, _parallel_box(light, x, n, 0.3), 0.3, "first")
                    dom = _parallel_box(light, x, n, L.HORIZON_EPS)
                cases[f"{lname}-{cname}-{tech}"] = (light, x, n, tech, dom, L.HORIZON_EPS,
                                                    "first")
    c, r = np.array(SPH.p0), SPH.radius
    for cname, x, n in (("above", np.array([0.1, 0.05, 0.0]), np.array([0.0, 0.0, 1.0])),
                        ("close", c - [0.0, 0.0, 1.05 * r], _unit([1.0, 0.0, 1.0])),
                        ("horizon", np.array([1.0, 0.2, 1.1]), np.array([0.0, 0.0, 1.0]))):
        dc = c - x
        th = np.arcsin(r / np.linalg.norm(dc))
        assert (cname != "above") == (np.arccos(_unit(dc) @ n) + th > np.pi / 2)
        dom = C.cap(dc, th, "rim")
        for tech in ("area", "spherical"):
            cases[f"sphere-{cname}-{tech}"] = (SPH, x, n, tech, dom, L.HORIZON_EPS, "first")
        cases[f"sphere-{cname}-area-all"] = (SPH, x, n, "area", dom, L.HORIZON_EPS, "both")
    return cases


LIGHT_CASES = _light_cases()
N_CHI2 = len(BSDF_CASES) + len(LIGHT_CASES)
LEVEL = C.sidak(ALPHA, N_CHI2)

# ----------------------------------------------------------------------------------------
# Kernels (one compilation per static configuration; parameters are traced)
# ----------------------------------------------------------------------------------------


def _full(v, k):
    return Vec3(*(jnp.full((k,), c) for c in v))


def _bsdf_domain(wi, mat, side):
    """The hemisphere of `wi`, bins concentrated around the mirror direction with widths
    from the roughness (diffuse: nearly uniform in (θ, φ))."""
    dom = C.hemisphere(side, 0.0, 1.0, 0.0, 1.0)
    loc = dom.m @ np.array([-wi[0], -wi[1], wi[2]])
    th, ph = np.arccos(np.clip(loc[2], -1, 1)), np.arctan2(loc[1], loc[0])
    if mat.kind == B.LAMBERTIAN:
        return C.hemisphere(side, 0.0, 10.0, 0.0, 10.0)
    # lobe widths ~ 2α (GGX, long tails) or α (Beckmann)
    a = max(mat.alpha_u, mat.alpha_v) * (2.0 if mat.distribution == B.GGX else 1.0)
    return C.hemisphere(side, th, min(a, 2.0), ph, min(a / max(np.sin(th), 1e-3), 10.0))


@cache
def _nodes():
    """Fine (`SUB`) and coarse (`SUB / 2`) quadrature nodes."""
    return tuple(tuple(jnp.asarray(a) for a in C.quadrature(NU, NV, s, Q))
                 for s in (SUB, SUB // 2))


def _histogram(cell, valid):
    """Counts `[NU·NV + 2]`: the bins, outside the domain, failed."""
    return jnp.bincount(jnp.where(valid, cell, NU * NV + 1), length=NU * NV + 2)


@jax.jit
def _bsdf_kernel(table, mid, wi, u, dom_m, dom_p, other_m, other_p, nodes):
    """Histogram of `B.sample`, the bin integrals of `B.pdf` (fine, coarse) and the pdf's
    integral over the other hemisphere."""
    wiv = _full(wi, 1)  # per-case parameters of shape [1], broadcast
    wo, pdf = B.sample(table.gather(jnp.full(1, mid)), wiv, u[0], (u[1], u[2]))
    valid = (pdf > 0) & jnp.isfinite(pdf)
    counts = _histogram(C.inverse(2, dom_m, dom_p, wo, NU, NV), valid)
    below = (wo.z * jnp.sign(wi[2]) <= 0) & ~valid  # failures below the horizon

    def density(w):
        return B.pdf(table.gather(jnp.full(1, mid)), _full(wi, 1), w)

    fine, coarse = (C.bin_integrals(density, 2, dom_m, dom_p, nd, NU, NV) for nd in nodes)
    other = C.bin_integrals(density, 2, other_m, other_p, nodes[1], NU, NV)
    return counts, fine, coarse, dict(failed_below_horizon=jnp.sum(below),
                                      pdf_on_other_hemisphere=jnp.sum(jnp.abs(other)))


def _light_density(lp, x, n, w, tech, eps, both):
    """The technique's pdf at the first hit of `w`; `both`: plus the far-side term of a
    sphere's area density."""
    hit, _, y = L.intersect(lp, x, w)
    kw = {"horizon_eps": eps} if tech == "parallel" else {}
    p = jnp.where(hit, L.pdf(tech, lp, x, n, w, y, **kw), 0.0)
    if tech == "area" and L.SPHERE in lp.kinds:
        dc = V.sub(lp.p0, x)
        b = V.dot(dc, w)
        disc = lp.radius ** 2 - V.squared_norm(V.madd(dc, w, -b))
        t2 = b + V.safe_sqrt(disc)
        y2 = V.madd(x, w, t2)
        cos2 = jnp.abs(V.dot(w, V.normalize(V.sub(y2, lp.p0))))
        den = L.light_area(lp) * cos2
        ok = hit & (den > 0) & both
        p = p + jnp.where(ok, t2 * t2 / jnp.where(ok, den, 1.0), 0.0)
    return p


@partial(jax.jit, static_argnames=("tech",))
def _light_kernel(table, lid, x, nrm, u, kind, dom_m, dom_p, eps, both, nodes, tech):
    """Histogram of the technique's samples (all finite ones if `both`), the bin integrals
    of its pdf (fine, coarse) and side counts."""
    lp = table.gather(jnp.full(1, lid))  # per-case parameters of shape [1], broadcast
    xv, nv = _full(x, 1), _full(nrm, 1)
    kw = {"horizon_eps": eps} if tech == "parallel" else {}
    s = L.sample(tech, lp, xv, nv, u[0], u[1], **kw)
    finite = jnp.isfinite(s.pdf) & jnp.isfinite(s.w.x) & jnp.isfinite(s.w.y) & jnp.isfinite(
        s.w.z)
    valid = finite & ((s.pdf > 0) | both)
    counts = _histogram(C.inverse(kind, dom_m, dom_p, s.w, NU, NV), valid)
    # the technique's pdf function at the first hit of the sampled direction
    p_first = _light_density(lp, xv, nv, s.w, tech, eps, False)
    ok = valid & (s.pdf > 0)
    rel = jnp.where(ok, jnp.abs(p_first / jnp.where(ok, s.pdf, 1.0) - 1), 0.0)
    side = dict(
        below_horizon=jnp.sum(valid & (V.dot(s.w, nv) <= 0)),
        failed_but_pdf_positive=jnp.sum(~(s.pdf > 0) & (p_first > 0)),
        pdf_mismatch_max=jnp.max(rel), pdf_mismatch_1e6=jnp.sum(rel > 1e-6))

    def density(w):
        return _light_density(table.gather(jnp.full(1, lid)), _full(x, 1), _full(nrm, 1), w,
                              tech, eps, both)

    fine, coarse = (C.bin_integrals(density, kind, dom_m, dom_p, nd, NU, NV) for nd in nodes)
    return counts, fine, coarse, side


def _uniforms(name, dim):
    """`[dim, N]` uniforms, a fixed stream per case (numpy: much faster than threefry on the
    CPU)."""
    return jnp.asarray(np.random.default_rng(zlib.crc32(name.encode())).random((dim, N)))


@cache
def _bsdf_table(dist):
    """One table per microfacet distribution holding every case's material of that
    distribution (diffuse with GGX): one compilation per table."""
    names = [k for k, (make, _) in BSDF_CASES.items() if _dist(make()) == dist]
    mats = [BSDF_CASES[k][0]() for k in names]
    return B.MaterialTable.from_list(mats, dtype=jnp.float64), {k: i for i, k in
                                                                enumerate(names)}


def _dist(mat):
    return B.GGX if mat.kind == B.LAMBERTIAN else mat.distribution


@cache
def _light_table(is_sphere):
    """The polygons share a table (and so the compilations), the sphere has its own."""
    lights = [SPH] if is_sphere else [RECT, TRI]
    return L.LightTable.from_list(lights, dtype=jnp.float64), lights


@cache
def _run(name):
    """Counts [NU·NV + 2] (bins, outside, failed), fine/coarse bin integrals, side info."""
    if name in BSDF_CASES:
        make, theta = BSDF_CASES[name]
        wi, mat = _dir(theta), make()
        dom = _bsdf_domain(wi, mat, np.sign(wi[2]))
        other = C.hemisphere(-np.sign(wi[2]), 0.0, 10.0, 0.0, 10.0)
        table, index = _bsdf_table(_dist(mat))
        out = _bsdf_kernel(table, index[name], jnp.asarray(wi), _uniforms(name, 3), dom.m,
                           dom.p, other.m, other.p, _nodes())
    else:
        light, x, nrm, tech, dom, eps, mode = LIGHT_CASES[name]
        table, lights = _light_table(light.kind == L.SPHERE)
        out = _light_kernel(table, lights.index(light), jnp.asarray(x), jnp.asarray(nrm),
                            _uniforms(name, 2), dom.kind, dom.m, dom.p, eps, mode == "both",
                            _nodes(), tech=tech)
    counts, fine, coarse, side = out
    return (dom, np.asarray(counts), np.asarray(fine).ravel(), np.asarray(coarse).ravel(),
            {k: float(v) for k, v in side.items()})


ALL_CASES = list(BSDF_CASES) + list(LIGHT_CASES)


@pytest.mark.parametrize("name", ALL_CASES)
def test_chi2(name, record_property):
    dom, counts, fine, _, side = _run(name)
    r = C.pearson(counts[:NU * NV], fine, int(counts[NU * NV]))
    msg = C.report(name, r, dom, NU, NV, LEVEL)
    print(msg)
    record_property("p_value", float(r.p_value))
    assert r.n_zero_cell <= C.ZERO_CELL_FRACTION * N, "samples where the pdf is 0: " + msg
    assert r.p_value > LEVEL, msg
    if name in LIGHT_CASES:  # the sampled pdf is the pdf function at the first hit (up to
        # rounding of grazing rays at a sphere's silhouette)
        assert side["pdf_mismatch_1e6"] <= 1e-4 * N, (name, side)


@pytest.mark.parametrize("name", ALL_CASES)
def test_normalisation(name, record_property):
    _, counts, fine, coarse, side = _run(name)
    f = counts[NU * NV + 1] / N  # failed samples
    integral, quad_err = fine.sum(), abs(fine.sum() - coarse.sum())
    sd = np.sqrt(max(f * (1 - f), 1.0 / N) / N)
    tol = 4 * sd + 2 * quad_err + 1e-6
    msg = (f"{name}: ∫pdf={integral:.6f}, 1-P(fail)={1 - f:.6f} (fail fraction {f:.5f}), "
           f"|diff|={abs(integral - 1 + f):.2e}, tol={tol:.2e} (quad err {quad_err:.1e}); "
           f"{side}")
    print(msg)
    record_property("fail_fraction", float(f))
    assert abs(integral - (1 - f)) <= tol, msg
    assert side.get("pdf_on_other_hemisphere", 0.0) == 0.0, msg


# ----------------------------------------------------------------------------------------
# Normalisation with stratified samples: P(fail) to ~1e-5 instead of ~1e-3
# ----------------------------------------------------------------------------------------

STRAT_CASES = ["cond-ggx-1.0-45", "cond-ggx-1.0-85", "cond-ggx-0.3-85",
               "cond-beckmann-1.0-45", "cond-beckmann-1.0-85", "cond-beckmann-0.3-85",
               "cond-beckmann-0.05-85", "cond-beckmann-full-1.0-45", "plastic-beckmann-0.1-85"]


@jax.jit
def _bsdf_fail_kernel(table, mid, wi, u):
    _, pdf = B.sample(table.gather(jnp.full(1, mid)), _full(wi, 1), u[0], (u[1], u[2]))
    return jnp.sum(~((pdf > 0) & jnp.isfinite(pdf)))


@pytest.mark.parametrize("name", STRAT_CASES)
def test_normalisation_stratified(name):
    """As `test_normalisation`, with P(fail) from a jittered m × m grid of the 2D sample
    (one point per stratum; the failure region has a smooth boundary, so the estimate's
    error is ~ sqrt(perimeter · m) / m² ≈ 3e-5): `|∫pdf − (1 − f)| ≤ 1.5e-4 + 2 quad err`."""
    _, _, fine, coarse, _ = _run(name)
    make, theta = BSDF_CASES[name]
    table, index = _bsdf_table(_dist(make()))
    m = 1024
    rng = np.random.default_rng(zlib.crc32(name.encode()) + 1)
    i, j = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
    u = np.stack([rng.random(m * m), (i.ravel() + rng.random(m * m)) / m,
                  (j.ravel() + rng.random(m * m)) / m])
    f = float(_bsdf_fail_kernel(table, index[name], jnp.asarray(_dir(theta)),
                                jnp.asarray(u))) / (m * m)
    integral, quad_err = fine.sum(), abs(fine.sum() - coarse.sum())
    msg = (f"{name}: ∫pdf={integral:.6f}, 1-P(fail)={1 - f:.6f}, "
           f"ratio={integral / (1 - f):.5f}, quad err {quad_err:.1e}")
    print(msg)
    assert abs(integral - (1 - f)) <= 1.5e-4 + 2 * quad_err, msg

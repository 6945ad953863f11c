"""Chi-square goodness-of-fit tests of every direction sampler (BSDFs and light techniques),
Mitsuba-style; the machinery and its conventions are in tests/chi2_helpers.py.

For each sampler configuration ("case"), `N` samples are drawn with a fixed key, the valid
ones (pdf > 0 and finite) are binned in a domain adapted to the case, and

- `test_chi2`: Pearson's test of the histogram against the sampler's pdf (the BSDF's
  `pdf(wi, wo)`, the technique's `pdf(w, y)` at the first hit `y` of `w`) integrated over
  the bins; the family-wise significance is `ALPHA = 0.01` over all `N_CHI2` tests
  (Šidák: each test at `1 − (1 − ALPHA)^(1/N_CHI2)`).
- `test_normalisation`: ∫ pdf dω over the domain (which contains every direction the
  sampler can produce and every direction where its pdf is non-zero) equals
  `1 − P(fail)`, `P(fail)` estimated by the fraction `f` of failed samples:
  `|∫ pdf − (1 − f)| ≤ 4 sqrt(max(f (1 − f), 1/N) / N) + 2 |I_fine − I_coarse| + 1e-6`.

Run with `-rP` to see every case's p-value, failure fraction and side counts.

**Sphere, `area`.** A uniform point on the *whole* sphere; points on the far side (not
visible from `x`) are returned with pdf 0, i.e. they are failures, and the pdf of a
direction is that of its near-side (first) hit only. The cases `sphere-*-area` test the
valid samples against this pdf (normalised to the visible fraction `(1 − r/d) / 2`), and
`sphere-*-area-all` test the directions of *all* samples, far side included, against
`p_near + p_far` (normalised to 1): the far-side samples point into the same cone, so an
integrator that traced them (instead of dropping them, as pdf 0 asks) would be sampling
with `p_near + p_far`, not with the pdf the technique reports.
"""

from __future__ import annotations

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

N = 1 << 20  # samples per case
NU, NV = 32, 48  # bins (radial, azimuthal) per domain
SUB, Q = 4, 3  # quadrature: SUB² sub-cells per bin, Q² Gauss nodes each (coarse: SUB/2)
ALPHA = 0.01

# ----------------------------------------------------------------------------------------
# BSDF cases: (id, material factory, incident (θ, φ) in degrees, radial warp)
# ----------------------------------------------------------------------------------------


def _dir(theta_deg, phi_deg=30.0):
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def _bsdf_cases():
    cases = [("diffuse-0", lambda: B.diffuse(0.7), 0, "lin"),
             ("diffuse-85", lambda: B.diffuse(0.7), 85, "lin")]
    for dist in ("ggx", "beckmann"):
        for a in (0.05, 0.3, 1.0):
            warp = "pole" if a < 0.1 else "lin"
            for th in (0, 45, 85):
                cases.append((f"cond-{dist}-{a}-{th}",
                              partial(B.rough_conductor, a, distribution=dist), th, warp))
        for a, th in ((0.05, 45), (0.3, 85), (1.0, 45)):
            cases.append((f"cond-{dist}-full-{a}-{th}",
                          partial(B.rough_conductor, a, distribution=dist,
                                  sample_visible=False), th, "pole" if a < 0.1 else "lin"))
    for dist, au, av, vis in (("ggx", 0.05, 0.3, True), ("beckmann", 0.3, 0.05, True),
                              ("ggx", 0.1, 0.4, False), ("beckmann", 0.4, 0.1, False)):
        for th in ((45, 85) if vis else (45,)):
            cases.append((f"cond-{dist}-aniso-{au}x{av}{'' if vis else '-full'}-{th}",
                          partial(B.rough_conductor, distribution=dist, alpha_u=au,
                                  alpha_v=av, sample_visible=vis), th, "pole"))
    for dist, a, ths, vis in (("ggx", 0.05, (0, 85), True), ("ggx", 0.3, (45, 85), True),
                              ("ggx", 1.0, (45,), True), ("beckmann", 0.1, (45, 85), True),
                              ("beckmann", 0.3, (0,), True), ("ggx", 0.3, (45,), False)):
        for th in ths:
            cases.append((f"plastic-{dist}-{a}{'' if vis else '-full'}-{th}",
                          partial(B.rough_plastic, 0.5, a, dist, sample_visible=vis), th,
                          "pole" if a < 0.2 else "lin"))
    # two-sided, seen from below (wi.z < 0), including a grazing one
    cases += [("twosided-diffuse-135", lambda: B.two_sided(B.diffuse(0.5)), 135, "lin"),
              ("twosided-cond-ggx-0.3-120",
               lambda: B.two_sided(B.rough_conductor(0.3)), 120, "lin"),
              ("twosided-plastic-beckmann-0.1-95",
               lambda: B.two_sided(B.rough_plastic(0.5, 0.1, "beckmann")), 95, "pole")]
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


def _polygon_cap(light, x):
    d = np.stack([_unit(v - x) for v in _vertices(light)])
    nl = _unit(np.cross(light.e1, light.e2))
    # the mean vertex direction, or the direction to the light's plane if that is tighter
    axes = [_unit(d.mean(axis=0)), nl * np.sign(nl @ (light.p0 - x))]
    ths = [np.max(np.arccos(np.clip(d @ a, -1, 1))) for a in axes]
    axis, th = axes[int(np.argmin(ths))], min(ths)
    assert th < np.pi / 2 - 1e-3  # the cap is then convex and contains the polygon
    return C.cap(axis, min(th * 1.001 + 1e-6, np.pi / 2), "lin")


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
                dom = _polygon_cap(light, x)
                if tech == "parallel" and cname == "horizon":
                    # the default clip: pdf ~ 1/cos³ up to the clip line, binned where it is
                    # uniform; and a clip further up in the cap (as tests/test_lights.py)
                    cases[f"{lname}-{cname}-parallel-eps0.3"] = (light, x, n, tech, dom,
                                                                 0.3, "first")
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


def _bsdf_domain(wi, warp, name):
    if name.startswith(("diffuse", "twosided-diffuse")):
        return C.cap([0.0, 0.0, np.sign(wi[2])], np.pi, warp)
    return C.cap([-wi[0], -wi[1], wi[2]], np.pi, warp)  # around the mirror direction


@partial(jax.jit, static_argnames=("n",))
def _bsdf_sample_kernel(table, wi, key, frame, dp, n):
    p = table.gather(jnp.zeros(n, jnp.int32))
    u = jax.random.uniform(key, (3, n), dtype=jnp.float64)
    wiv = _full(wi, n)
    wo, pdf = B.sample(p, wiv, u[0], (u[1], u[2]))
    valid = (pdf > 0) & jnp.isfinite(pdf)
    cell = C.inverse(0, frame, dp, wo, NU, NV)
    counts = jnp.bincount(jnp.where(valid, cell, NU * NV + 1), length=NU * NV + 2)
    below = (wo.z * jnp.sign(wi[2]) <= 0) & ~valid  # failures below the horizon
    return counts, jnp.sum(below)


@partial(jax.jit, static_argnames=("sub",))
def _bsdf_bins_kernel(table, wi, frame, dp, sub):
    def density(w):
        k = w.x.shape[0]
        return B.pdf(table.gather(jnp.zeros(k, jnp.int32)), _full(wi, k), w)
    return C.bin_integrals(density, 0, frame, dp, NU, NV, sub, Q)


def _light_density(lp, x, n, w, tech, eps, mode):
    hit, _, y = L.intersect(lp, x, w)
    kw = {"horizon_eps": eps} if tech == "parallel" else {}
    p = jnp.where(hit, L.pdf(tech, lp, x, n, w, y, **kw), 0.0)
    if mode == "both":  # sphere area sampling: the far-side hit of w as well
        dc = V.sub(lp.p0, x)
        b = V.dot(dc, w)
        disc = lp.radius ** 2 - V.squared_norm(V.madd(dc, w, -b))
        t2 = b + V.safe_sqrt(disc)
        y2 = V.madd(x, w, t2)
        cos2 = jnp.abs(V.dot(w, V.normalize(V.sub(y2, lp.p0))))
        den = L.light_area(lp) * cos2
        ok = hit & (den > 0)
        p = p + jnp.where(ok, t2 * t2 / jnp.where(ok, den, 1.0), 0.0)
    return p


@partial(jax.jit, static_argnames=("tech", "eps", "mode", "kind", "n"))
def _light_sample_kernel(table, x, nrm, key, frame, dp, tech, eps, mode, kind, n):
    lp = table.gather(jnp.zeros(n, jnp.int32))
    u = jax.random.uniform(key, (2, n), dtype=jnp.float64)
    xv, nv = _full(x, n), _full(nrm, n)
    kw = {"horizon_eps": eps} if tech == "parallel" else {}
    s = L.sample(tech, lp, xv, nv, u[0], u[1], **kw)
    finite = jnp.isfinite(s.pdf) & jnp.isfinite(s.w.x) & jnp.isfinite(s.w.y) & jnp.isfinite(
        s.w.z)
    valid = finite & ((s.pdf > 0) | (mode == "both"))
    cell = C.inverse(kind, frame, dp, s.w, NU, NV)
    counts = jnp.bincount(jnp.where(valid, cell, NU * NV + 1), length=NU * NV + 2)
    # the technique's pdf function at the first hit of the sampled direction
    p_first = _light_density(lp, xv, nv, s.w, tech, eps, "first")
    ok = valid & (s.pdf > 0)
    mismatch = jnp.max(jnp.where(ok, jnp.abs(p_first / jnp.where(ok, s.pdf, 1.0) - 1), 0.0))
    side = dict(
        below_horizon=jnp.sum(valid & (V.dot(s.w, nv) <= 0)),
        failed_but_pdf_positive=jnp.sum(~(s.pdf > 0) & (p_first > 0)),
        pdf_mismatch=mismatch)
    return counts, side


@partial(jax.jit, static_argnames=("tech", "eps", "mode", "kind", "sub"))
def _light_bins_kernel(table, x, nrm, frame, dp, tech, eps, mode, kind, sub):
    def density(w):
        k = w.x.shape[0]
        return _light_density(table.gather(jnp.zeros(k, jnp.int32)), _full(x, k),
                              _full(nrm, k), w, tech, eps, mode)
    return C.bin_integrals(density, kind, frame, dp, NU, NV, sub, Q)


def _seed(name):
    return jax.random.key(sum((i + 1) * ord(ch) for i, ch in enumerate(name)))


@cache
def _run(name):
    """Counts [NU·NV + 2] (bins, outside, failed), fine/coarse bin integrals, side info."""
    if name in BSDF_CASES:
        make, theta, warp = BSDF_CASES[name]
        wi = _dir(theta)
        dom = _bsdf_domain(wi, warp, name)
        table = B.MaterialTable.from_list([make()], dtype=jnp.float64)
        args = (jnp.asarray(wi), jnp.asarray(dom.frame), jnp.asarray(dom.p))
        counts, below = _bsdf_sample_kernel(table, args[0], _seed(name), *args[1:], n=N)
        fine = _bsdf_bins_kernel(table, *args, sub=SUB)
        coarse = _bsdf_bins_kernel(table, *args, sub=SUB // 2)
        side = {"failed_below_horizon": int(below)}
    else:
        light, x, nrm, tech, dom, eps, mode = LIGHT_CASES[name]
        table = L.LightTable.from_list([light], dtype=jnp.float64)
        geo = (jnp.asarray(x), jnp.asarray(nrm))
        dargs = (jnp.asarray(dom.frame), jnp.asarray(dom.p))
        st = dict(tech=tech, eps=eps, mode=mode, kind=dom.kind)
        counts, side = _light_sample_kernel(table, *geo, _seed(name), *dargs, n=N, **st)
        fine = _light_bins_kernel(table, *geo, *dargs, sub=SUB, **st)
        coarse = _light_bins_kernel(table, *geo, *dargs, sub=SUB // 2, **st)
        side = {k: float(v) for k, v in side.items()}
    return dom, np.asarray(counts), np.asarray(fine).ravel(), np.asarray(coarse).ravel(), side


ALL_CASES = list(BSDF_CASES) + list(LIGHT_CASES)


@pytest.mark.parametrize("name", ALL_CASES)
def test_chi2(name, record_property):
    dom, counts, fine, _, side = _run(name)
    r = C.pearson(counts[:NU * NV], fine, int(counts[NU * NV]))
    msg = C.report(name, r, dom, NU, NV, LEVEL)
    print(msg)
    record_property("p_value", r.p_value)
    assert r.n_zero_cell <= C.ZERO_CELL_FRACTION * N, "samples where the pdf is 0: " + msg
    assert r.p_value > LEVEL, msg
    if name in LIGHT_CASES:  # the sampled pdf is the pdf function at the first hit
        assert side["pdf_mismatch"] < 1e-8, (name, side)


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
    record_property("fail_fraction", f)
    assert abs(integral - (1 - f)) <= tol, msg

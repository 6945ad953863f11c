"""Chi-square goodness-of-fit machinery for direction samplers (after Mitsuba 3's
`mitsuba/python/chi2.py`, re-derived; used by tests/test_chi2.py).

**Domains.** A domain maps `(u, v) ∈ [0, 1]²` bijectively onto a set of directions that
contains the sampler's support, with the solid-angle Jacobian `dω = J(u, v) du dv`. Any
bijective binning gives a valid chi-square test; these are chosen so that the bins resolve
the densities and, where possible, so that the pdf has no discontinuity inside a bin (a
discontinuity inside a bin makes the quadrature of its expected count inaccurate, which
a 10⁶-sample test notices):

- `cap` (kind 0): a spherical cap of half-angle `theta_max` around `axis`,
  `θ = theta_max · g(u)`, `φ = 2π v`, `J = sin θ · theta_max · g'(u) · 2π`, with a radial
  warp `g`: `lin` (`u`), `pole` (`u²`) or `rim` (`1 − (1 − u)²`, refined at the rim: it
  cancels the integrable `1/cos β` singularity of a sphere's area density at its
  silhouette). Used for spheres, the cap being exactly the cone the sphere subtends.
- `gnomonic` (kind 1): the central projection onto the plane at unit height along a normal,
  `w ∝ (a, b, 1)` in the normal's frame, `(a, b)` uniform over a box, `J = |box| cos³θ`
  (the domain where the `parallel` technique is uniform, used where its clip line cuts
  the light).
- `hemisphere` (kind 2): the hemisphere around `±z` in `(θ, φ)` with smooth `sinh` warps
  that concentrate the bins around a lobe direction `(θ_r, φ_r)` with widths
  `(s_θ, s_φ)`: `θ = θ_r + s_θ sinh(c u + d)` over `[0, π/2]`,
  `φ = φ_r + s_φ sinh(c' (2v − 1))` over `φ_r ± π`. The horizon, where every BSDF pdf
  jumps to 0, is the domain's boundary. Used for BSDFs (the pdf is identically 0 on the
  other hemisphere, which the normalisation test checks separately).
- `light` (kind 3): a direction is binned by the point `y(u, v)` where its ray meets the
  polygon light's plane: `y = p0 + u e1 + v e2` (rectangle), the collapsed square
  `y = p0 + u (1 − v) e1 + u v e2` (triangle); `J = |cos β| / |y − x|² · dA/du dv`. The
  bins are aligned with the light's edges, so the solid-angle pdf is smooth in each bin.
**Expected counts.** The pdf is integrated over every bin by composite Gauss–Legendre
quadrature (`sub × sub` sub-cells per bin, `q × q` nodes each). A second, coarser rule
(`sub / 2`) gives the quadrature-error estimate `|I_fine − I_coarse|` used by the
normalisation checks (the error of both rules is dominated by the pdf's discontinuities,
light silhouettes and the horizon, where it is O(node spacing)).

**Test.** Samples that fail (`pdf == 0` or not finite) are counted, not binned; the
histogram of the valid ones is compared with `N_valid · P_bin / Σ P_bin` (the shape), while
`Σ P_bin = 1 − P(fail)` is checked separately. Bins with expected count < `MIN_EXPECTED`
are pooled into one cell (grown with the next smallest bins until it reaches
`MIN_EXPECTED`); Pearson's statistic has `cells − 1` degrees of freedom. Valid samples that
land outside the domain or in a bin whose integrated pdf is exactly 0 are reported and
fail the test when they exceed `ZERO_CELL_FRACTION` of the samples.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from scipy import stats

from jaxmis.render import vec as V
from jaxmis.render.vec import Vec3

MIN_EXPECTED = 5.0
ZERO_CELL_FRACTION = 1e-4
WARPS = {"lin": 0, "pole": 1, "rim": 2}


def sidak(alpha: float, n_tests: int) -> float:
    """Per-test significance level for a family-wise level `alpha` over `n_tests` tests."""
    return 1.0 - (1.0 - alpha) ** (1.0 / n_tests)


def frame_np(axis) -> np.ndarray:
    """Rows `(s, t, n)`: an orthonormal frame with `n = axis / |axis|`."""
    n = np.asarray(axis, dtype=np.float64)
    n = n / np.linalg.norm(n)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    s = np.cross(helper, n)
    s /= np.linalg.norm(s)
    return np.stack([s, np.cross(n, s), n])


class Domain(NamedTuple):
    """`kind` (static) 0 = cap, 1 = gnomonic, 2 = hemisphere, 3 = light; `m` [3, 3]: the
    rows `(s, t, n)` of a frame (kinds 0–2) or `(p0 − x, e1, e2)` (kind 3); `p` [4]: cap
    `(theta_max, warp, 0, 0)`, gnomonic `(a0, a1, b0, b1)`, hemisphere
    `(θ_r, s_θ, φ_r, s_φ)`, light `(is_triangle, 0, 0, 0)`."""

    kind: int
    m: np.ndarray
    p: np.ndarray

    def describe(self, iu: int, iv: int, nu: int, nv: int) -> str:
        """Bin `(iu, iv)` in words (its centre)."""
        u, v = (iu + 0.5) / nu, (iv + 0.5) / nv
        if self.kind == 0:
            t = [u, u * u, 1 - (1 - u) ** 2][int(self.p[1])]
            return f"bin({iu},{iv}): θ'={np.degrees(self.p[0] * t):.2f}°, φ'={360 * v:.1f}°"
        if self.kind == 1:
            a0, a1, b0, b1 = self.p
            return f"bin({iu},{iv}): a={a0 + u * (a1 - a0):.3f}, b={b0 + v * (b1 - b0):.3f}"
        if self.kind == 2:
            th, ph, _, _ = (float(np.asarray(c)) for c in _hemi(self.p, u, v, np))
            return f"bin({iu},{iv}): θ={np.degrees(th):.2f}°, φ={np.degrees(ph):.1f}°"
        return f"bin({iu},{iv}): light coordinates ({u:.3f}, {v:.3f})"


def cap(axis, theta_max: float, warp: str = "lin") -> Domain:
    return Domain(0, frame_np(axis), np.array([theta_max, WARPS[warp], 0.0, 0.0]))


def gnomonic(normal, box) -> Domain:
    return Domain(1, frame_np(normal), np.asarray(box, dtype=np.float64))


def hemisphere(side: float, theta_r: float, s_theta: float, phi_r: float,
               s_phi: float) -> Domain:
    """`side` ±1: the hemisphere around `±z` (the frame is `(x, ±y, ±z)`, right-handed)."""
    m = np.diag([1.0, side, side])
    return Domain(2, m, np.array([theta_r, s_theta, phi_r, s_phi]))


def light_plane(light, x) -> Domain:
    """Kind 3 for a `jaxmis.render.lights` rectangle or triangle seen from `x`."""
    m = np.stack([np.asarray(light.p0) - np.asarray(x), np.asarray(light.e1),
                  np.asarray(light.e2)])
    return Domain(3, m, np.array([float(light.kind == 1), 0.0, 0.0, 0.0]))


# ----------------------------------------------------------------------------------------
# Forward / inverse maps (jnp, traced inside the tests' jitted kernels; `kind` is static)
# ----------------------------------------------------------------------------------------


def _g(u, warp):
    g = jnp.where(warp == 1, u * u, jnp.where(warp == 2, 1 - (1 - u) ** 2, u))
    dg = jnp.where(warp == 1, 2 * u, jnp.where(warp == 2, 2 * (1 - u), jnp.ones_like(u)))
    return g, dg


def _g_inv(t, warp):
    return jnp.where(warp == 1, jnp.sqrt(t), jnp.where(warp == 2, 1 - jnp.sqrt(1 - t), t))


def _hemi_consts(p, xp):
    d = xp.arcsinh(-p[0] / p[1])
    c = xp.arcsinh((np.pi / 2 - p[0]) / p[1]) - d
    c2 = xp.arcsinh(np.pi / p[3])
    return c, d, c2


def _hemi(p, u, v, xp):
    """Hemisphere warp: `(θ, φ, dθ/du, dφ/dv)`."""
    c, d, c2 = _hemi_consts(p, xp)
    th = p[0] + p[1] * xp.sinh(c * u + d)
    ph = p[2] + p[3] * xp.sinh(c2 * (2 * v - 1))
    return th, ph, p[1] * c * xp.cosh(c * u + d), 2 * p[3] * c2 * xp.cosh(c2 * (2 * v - 1))


def _world(frame, x, y, z):
    return Vec3(*(frame[0, i] * x + frame[1, i] * y + frame[2, i] * z for i in range(3)))


def _local(frame, w: Vec3):
    return tuple(frame[r, 0] * w.x + frame[r, 1] * w.y + frame[r, 2] * w.z for r in range(3))


def _row(m, r):
    return Vec3(m[r, 0], m[r, 1], m[r, 2])


def forward(kind, m, p, u, v):
    """Directions and Jacobians `dω / (du dv)` at `(u, v)`. `kind`: a Python int, or a
    traced one (then every map is evaluated and the right one selected)."""
    if not isinstance(kind, int):
        outs = [forward(k, m, p, u, v) for k in range(4)]
        w, jac = outs[0]
        for k in range(1, 4):
            w = V.select(kind == k, outs[k][0], w)
            jac = jnp.where(kind == k, outs[k][1], jac)
        return w, jac
    if kind == 0:
        g, dg = _g(u, p[1])
        th = p[0] * g
        ph = 2 * jnp.pi * v
        st = jnp.sin(th)
        w = _world(m, st * jnp.cos(ph), st * jnp.sin(ph), jnp.cos(th))
        return w, st * p[0] * dg * 2 * jnp.pi
    if kind == 1:
        a = p[0] + u * (p[1] - p[0])
        b = p[2] + v * (p[3] - p[2])
        inv = 1.0 / jnp.sqrt(1 + a * a + b * b)
        w = _world(m, a * inv, b * inv, inv)
        return w, (p[1] - p[0]) * (p[3] - p[2]) * inv ** 3
    if kind == 2:
        th, ph, dth, dph = _hemi(p, u, v, jnp)
        st = jnp.sin(th)
        w = _world(m, st * jnp.cos(ph), st * jnp.sin(ph), jnp.cos(th))
        return w, st * dth * dph
    tri = p[0] > 0.5
    a = jnp.where(tri, u * (1 - v), u)
    b = jnp.where(tri, u * v, v)
    d0, e1, e2 = _row(m, 0), _row(m, 1), _row(m, 2)
    dv = Vec3(d0.x + a * e1.x + b * e2.x, d0.y + a * e1.y + b * e2.y,
              d0.z + a * e1.z + b * e2.z)
    w, dist = V.safe_normalize(dv)
    ng = V.cross(e1, e2)
    cos_b = jnp.abs(V.dot(w, ng))  # |cos β| · |e1 × e2|
    return w, cos_b / (dist * dist) * jnp.where(tri, u, 1.0)


def inverse(kind, m, p, w: Vec3, nu: int, nv: int):
    """Flat bin index of each direction in `[0, nu·nv)`, or `nu·nv` outside the domain."""
    if not isinstance(kind, int):
        out = inverse(0, m, p, w, nu, nv)
        for k in range(1, 4):
            out = jnp.where(kind == k, inverse(k, m, p, w, nu, nv), out)
        return out
    tol = 1e-9  # rounding at an exact boundary of the domain
    if kind == 3:
        d0, e1, e2 = _row(m, 0), _row(m, 1), _row(m, 2)
        ng = V.cross(e1, e2)
        t = V.safe_div(V.dot(d0, ng), V.dot(w, ng))
        q = V.sub(V.scale(w, t), d0)
        c11, c12, c22 = V.dot(e1, e1), V.dot(e1, e2), V.dot(e2, e2)
        q1, q2 = V.dot(q, e1), V.dot(q, e2)
        det = c11 * c22 - c12 * c12
        a = (q1 * c22 - q2 * c12) / det
        b = (q2 * c11 - q1 * c12) / det
        tri = p[0] > 0.5
        u = jnp.where(tri, a + b, a)
        v = jnp.where(tri, V.safe_div(b, a + b), b)
        inside = (t > 0) & (u >= -tol) & (u <= 1 + tol) & (v >= -tol) & (v <= 1 + tol)
        inside = inside & jnp.where(tri, (a >= -tol) & (b >= -tol), True)
    else:
        x, y, z = _local(m, w)
        if kind == 0:
            th = jnp.arctan2(jnp.sqrt(x * x + y * y), z)
            t = th / p[0]
            inside = t <= 1 + tol
            u = _g_inv(jnp.clip(t, 0, 1), p[1])
            v = (jnp.arctan2(y, x) / (2 * jnp.pi)) % 1.0
        elif kind == 1:
            zs = jnp.where(z > 0, z, 1.0)
            u = (x / zs - p[0]) / (p[1] - p[0])
            v = (y / zs - p[2]) / (p[3] - p[2])
            inside = (z > 0) & (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)
        else:
            c, d, c2 = _hemi_consts(p, jnp)
            th = jnp.arctan2(jnp.sqrt(x * x + y * y), z)
            inside = z > 0
            u = (jnp.arcsinh((th - p[0]) / p[1]) - d) / c
            dphi = (jnp.arctan2(y, x) - p[2] + jnp.pi) % (2 * jnp.pi) - jnp.pi
            v = 0.5 * (jnp.arcsinh(dphi / p[3]) / c2 + 1)
    iu = jnp.clip(jnp.floor(u * nu), 0, nu - 1).astype(jnp.int32)
    iv = jnp.clip(jnp.floor(v * nv), 0, nv - 1).astype(jnp.int32)
    return jnp.where(inside, iu * nv + iv, nu * nv)


# ----------------------------------------------------------------------------------------
# Quadrature
# ----------------------------------------------------------------------------------------


def gauss_nodes(n_bins: int, sub: int, q: int) -> tuple[np.ndarray, np.ndarray]:
    """Composite Gauss–Legendre nodes and weights on [0, 1], `sub · q` nodes per bin,
    ordered bin by bin."""
    x, w = np.polynomial.legendre.leggauss(q)
    h = 1.0 / (n_bins * sub)
    left = np.arange(n_bins * sub) * h
    nodes = (left[:, None] + 0.5 * h * (x[None, :] + 1)).ravel()
    weights = np.broadcast_to(0.5 * h * w, (n_bins * sub, q)).ravel()
    return nodes, weights


def quadrature(nu: int, nv: int, sub: int, q: int):
    """Node and weight arrays `(u, v, weight)` (flat, `nu · sub · q` by `nv · sub · q`)
    for `bin_integrals`."""
    un, uw = gauss_nodes(nu, sub, q)
    vn, vw = gauss_nodes(nv, sub, q)
    uu, vv = np.meshgrid(un, vn, indexing="ij")
    return uu.ravel(), vv.ravel(), np.outer(uw, vw).ravel()


def bin_integrals(density_fn, kind, m, p, nodes, nu: int, nv: int):
    """∫ pdf dω over each bin, `[nu, nv]`; `density_fn(w)` gives the pdf per steradian at
    a flat `Vec3` of directions; `nodes` from `quadrature` (traced)."""
    uu, vv, ww = nodes
    w, jac = forward(kind, m, p, uu, vv)
    f = density_fn(w) * jac * ww
    f = jnp.where(jnp.isfinite(f), f, 0.0)  # a node exactly on a singularity
    per = int(round(np.sqrt(uu.shape[0] / (nu * nv))))  # nodes per bin and axis
    return f.reshape(nu, per, nv, per).sum(axis=(1, 3))


# ----------------------------------------------------------------------------------------
# Pearson's test
# ----------------------------------------------------------------------------------------


class Chi2Result(NamedTuple):
    chi2: float
    dof: int
    p_value: float
    n_valid: int
    n_zero_cell: int  #: valid samples outside the domain or in bins of zero expectation
    worst: list  #: (contribution, flat bin, observed, expected) of the worst cells


def pearson(observed: np.ndarray, prob: np.ndarray, n_outside: int) -> Chi2Result:
    """Pearson's test of the counts `observed` [B] against bin probabilities `prob` [B]
    (normalised here), `n_outside` valid samples outside the domain."""
    observed = np.asarray(observed, dtype=np.float64)
    n = observed.sum() + n_outside
    prob = np.maximum(np.asarray(prob, dtype=np.float64), 0.0)
    expected = prob / prob.sum() * n
    n_zero = int(n_outside + observed[expected == 0].sum())
    order = np.argsort(expected, kind="stable")
    cum = np.cumsum(expected[order])
    # pool the bins below MIN_EXPECTED, grown until the pool reaches MIN_EXPECTED
    k = int(np.searchsorted(expected[order], MIN_EXPECTED))
    if k > 0 and cum[k - 1] < MIN_EXPECTED:
        k = min(int(np.searchsorted(cum, MIN_EXPECTED)) + 1, len(order))
    pooled, kept = order[:k], order[k:]
    obs = observed[kept]
    exp = expected[kept]
    if k > 0:
        obs = np.append(obs, observed[pooled].sum() + n_outside)
        exp = np.append(exp, expected[pooled].sum())
    contrib = (obs - exp) ** 2 / exp
    chi2 = float(contrib.sum())
    dof = len(obs) - 1
    pval = float(stats.chi2.sf(chi2, dof))
    ids = np.append(kept, -1) if k > 0 else kept  # -1: the pooled cell
    worst = [(float(contrib[i]), int(ids[i]), float(obs[i]), float(exp[i]))
             for i in np.argsort(contrib)[::-1][:5]]
    return Chi2Result(chi2, dof, pval, int(n), n_zero, worst)


def report(name: str, r: Chi2Result, dom: Domain, nu: int, nv: int, level: float) -> str:
    cells = "; ".join(
        (dom.describe(b // nv, b % nv, nu, nv) if b >= 0 else "pooled cell")
        + f" obs={o:.0f} exp={e:.1f} (χ² {c:.1f})" for c, b, o, e in r.worst)
    return (f"{name}: p={r.p_value:.3e} (level {level:.2e}), χ²={r.chi2:.1f}, dof={r.dof}, "
            f"valid samples={r.n_valid}, in zero cells={r.n_zero_cell}; worst: {cells}")

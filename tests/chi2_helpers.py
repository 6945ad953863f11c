"""Chi-square goodness-of-fit machinery for direction samplers (after Mitsuba 3's
`mitsuba/python/chi2.py`, re-derived; used by tests/test_chi2.py).

**Domains.** A domain maps `(u, v) ∈ [0, 1]²` bijectively onto a set of directions that
contains the sampler's support, with the solid-angle Jacobian `dω = J(u, v) du dv`:

- `cap`: a spherical cap of half-angle `theta_max` around `axis` (`theta_max = π`: the whole
  sphere), `θ = theta_max · g(u)`, `φ = 2π v`, `J = sin θ · theta_max · g'(u) · 2π`, with a
  radial warp `g`: `lin` (`u`, near equal-angle rings), `pole` (`u²`, rings refined at the
  axis, for peaked lobes) or `rim` (`1 − (1 − u)²`, refined at the rim: it cancels the
  integrable `1/cos β` singularity of a sphere's area density at its silhouette).
- `gnomonic`: the central projection onto the plane at unit height along a normal,
  `w ∝ (a, b, 1)` in the normal's frame, `(a, b)` uniform over a box, `J = |box| cos³θ`
  (the natural domain of the `parallel` light technique).

Any bijective binning gives a valid chi-square test; these are chosen so that the bins
resolve the densities (Mitsuba bins the whole sphere uniformly in `(cos θ, φ)`).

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
    """`kind` 0 = cap, 1 = gnomonic; `frame` rows `(s, t, n)` [3, 3]; `p` = cap:
    `(theta_max, warp, 0, 0)`, gnomonic: `(a0, a1, b0, b1)`."""

    kind: int
    frame: np.ndarray
    p: np.ndarray

    def describe(self, iu: int, iv: int, nu: int, nv: int) -> str:
        """Bin `(iu, iv)` in words (its centre in the domain's frame)."""
        u, v = (iu + 0.5) / nu, (iv + 0.5) / nv
        if self.kind == 0:
            t = _warp_np(u, int(self.p[1]))
            return (f"bin({iu},{iv}): θ'={np.degrees(self.p[0] * t):.2f}°, "
                    f"φ'={360 * v:.1f}°")
        a0, a1, b0, b1 = self.p
        return f"bin({iu},{iv}): a={a0 + u * (a1 - a0):.3f}, b={b0 + v * (b1 - b0):.3f}"


def _warp_np(u, warp):
    return [u, u * u, 1 - (1 - u) ** 2][warp]


def cap(axis, theta_max: float, warp: str = "lin") -> Domain:
    return Domain(0, frame_np(axis), np.array([theta_max, WARPS[warp], 0.0, 0.0]))


def gnomonic(normal, box) -> Domain:
    return Domain(1, frame_np(normal), np.asarray(box, dtype=np.float64))


# ----------------------------------------------------------------------------------------
# Forward / inverse maps (jnp, traced inside the tests' jitted kernels; `kind` is static)
# ----------------------------------------------------------------------------------------


def _g(u, warp):
    g = jnp.where(warp == 1, u * u, jnp.where(warp == 2, 1 - (1 - u) ** 2, u))
    dg = jnp.where(warp == 1, 2 * u, jnp.where(warp == 2, 2 * (1 - u), jnp.ones_like(u)))
    return g, dg


def _g_inv(t, warp):
    return jnp.where(warp == 1, jnp.sqrt(t), jnp.where(warp == 2, 1 - jnp.sqrt(1 - t), t))


def _world(frame, x, y, z):
    return Vec3(*(frame[0, i] * x + frame[1, i] * y + frame[2, i] * z for i in range(3)))


def _local(frame, w: Vec3):
    return tuple(frame[r, 0] * w.x + frame[r, 1] * w.y + frame[r, 2] * w.z for r in range(3))


def forward(kind: int, frame, p, u, v):
    """Directions and Jacobians `dω / (du dv)` at `(u, v)`."""
    if kind == 0:
        g, dg = _g(u, p[1])
        th = p[0] * g
        ph = 2 * jnp.pi * v
        st = jnp.sin(th)
        w = _world(frame, st * jnp.cos(ph), st * jnp.sin(ph), jnp.cos(th))
        return w, st * p[0] * dg * 2 * jnp.pi
    a = p[0] + u * (p[1] - p[0])
    b = p[2] + v * (p[3] - p[2])
    inv = 1.0 / jnp.sqrt(1 + a * a + b * b)
    w = _world(frame, a * inv, b * inv, inv)
    return w, (p[1] - p[0]) * (p[3] - p[2]) * inv ** 3


def inverse(kind: int, frame, p, w: Vec3, nu: int, nv: int):
    """Flat bin index of each direction in `[0, nu·nv)`, or `nu·nv` outside the domain."""
    x, y, z = _local(frame, w)
    if kind == 0:
        th = jnp.arctan2(jnp.sqrt(x * x + y * y), z)
        t = th / p[0]
        inside = t <= 1 + 1e-9  # rounding at the rim of an exact cap
        u = _g_inv(jnp.clip(t, 0, 1), p[1])
        v = (jnp.arctan2(y, x) / (2 * jnp.pi)) % 1.0
    else:
        zs = jnp.where(z > 0, z, 1.0)
        u = (x / zs - p[0]) / (p[1] - p[0])
        v = (y / zs - p[2]) / (p[3] - p[2])
        inside = (z > 0) & (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)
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


def bin_integrals(density_fn, kind, frame, p, nu, nv, sub, q):
    """∫ pdf dω over each bin, `[nu, nv]`; `density_fn(w)` gives the pdf per steradian at
    a flat `Vec3` of directions (traced; nodes built from numpy constants)."""
    un, uw = gauss_nodes(nu, sub, q)
    vn, vw = gauss_nodes(nv, sub, q)
    uu, vv = (jnp.asarray(a.ravel()) for a in np.meshgrid(un, vn, indexing="ij"))
    w, jac = forward(kind, frame, p, uu, vv)
    f = density_fn(w) * jac * jnp.asarray(np.outer(uw, vw).ravel())
    f = jnp.where(jnp.isfinite(f), f, 0.0)  # a node exactly on a singularity
    return f.reshape(nu, sub * q, nv, sub * q).sum(axis=(1, 3))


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

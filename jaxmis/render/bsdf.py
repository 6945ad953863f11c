"""BSDFs in a local shading frame, matching Mitsuba 3, with a branch-free material table.

**Conventions.** Directions are unit `Vec3`s in the local shading frame of
`jaxmis.render.frame` (z = shading normal, `cos θ = v.z`). `wi` points from the surface
towards the viewer (Mitsuba's `si.wi`), `wo` from the surface towards the light (the sampled
direction). Both point *away* from the surface.

- `eval(p, wi, wo) -> RGB` is $f_r(\\omega_i, \\omega_o)\\,|\\cos\\theta_o|$, like Mitsuba's
  `BSDF.eval`: it already contains the cosine foreshortening of `wo`.
- `pdf(p, wi, wo)` is the density of `sample` in solid angle (per steradian) of `wo`.
- `sample(p, wi, u1, u2) -> (wo, pdf)`: `u1` (shape `[K]`) selects the component of
  multi-lobe BSDFs (rough plastic; Mitsuba's `sample1`), `u2 = (ux, uy)` is the 2D sample
  (Mitsuba's `sample2`). `pdf` equals `pdf(p, wi, wo)`; an invalid sample (below the
  horizon, back side of a one-sided BSDF) has `pdf == 0`.

**Materials.** Three kinds (`LAMBERTIAN`, `CONDUCTOR`, `PLASTIC`) and two microfacet
distributions (`BECKMANN`, `GGX`). `MaterialTable.from_list([...])` stores any mix as a
struct of arrays `[M]`; `table.gather(ids)` gives per-sample `MaterialParams` `[K]`. The
dispatch evaluates every kind *present in the table* (a static property of the table, so a
GGX-only table never traces Beckmann code) and selects per sample with `where`: one jitted
kernel handles mixed materials without branches.

**Side.** One-sided (default): a `wi` on the back (`wi.z <= 0`) gives value 0 and pdf 0.
`two_sided(m)`: a back-side `wi` is mirrored to the front together with `wo` (Mitsuba's
`twosided` with the same BSDF on both sides).

**Differentiability.** Values and pdfs are differentiable in the directions and in every
material parameter; the rough-plastic transmittance table is computed once at table
construction (as in Mitsuba) and is constant w.r.t. roughness and IOR. All divisions are
guarded (double `where`), so degenerate inputs give 0 and finite gradients, never NaN.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.scipy.special import erf, erfinv

from .._fusion import materialize
from . import vec as V
from .vec import RGB, Vec3

LAMBERTIAN, CONDUCTOR, PLASTIC = 0, 1, 2
KIND_NAMES = {LAMBERTIAN: "diffuse", CONDUCTOR: "roughconductor", PLASTIC: "roughplastic"}
BECKMANN, GGX = 0, 1
_DIST_CODES = {"beckmann": BECKMANN, "ggx": GGX}

#: Resolution of the rough-plastic external-transmittance table (Mitsuba's
#: `MI_ROUGH_TRANSMITTANCE_RES`).
TRANSMITTANCE_RES = 64
#: Mitsuba clamps microfacet roughness to at least this value.
MIN_ALPHA = 1e-4

_INV_PI = 1.0 / np.pi
_INV_SQRT_PI = float(1.0 / np.sqrt(np.pi))  # a Python float: keeps float32 under x64


# ----------------------------------------------------------------------------------------
# Warps
# ----------------------------------------------------------------------------------------


def square_to_uniform_disk_concentric(ux: Array, uy: Array) -> tuple[Array, Array]:
    """Shirley–Chiu concentric map of `[0,1)^2` to the unit disk (Mitsuba's variant)."""
    r1 = 2.0 * ux - 1.0
    r2 = 2.0 * uy - 1.0
    q13 = jnp.abs(r1) < jnp.abs(r2)
    r = jnp.where(q13, r2, r1)
    rp = jnp.where(q13, r1, r2)
    phi = 0.25 * jnp.pi * V.safe_div(rp, r)
    phi = jnp.where(q13, 0.5 * jnp.pi - phi, phi)
    sin_phi, cos_phi = V.sincos(phi)
    return r * cos_phi, r * sin_phi


def square_to_cosine_hemisphere(ux: Array, uy: Array) -> Vec3:
    """Cosine-weighted hemisphere sample (Mitsuba's `square_to_cosine_hemisphere`)."""
    px, py = square_to_uniform_disk_concentric(ux, uy)
    return Vec3(px, py, V.safe_sqrt(1.0 - px * px - py * py))


def cosine_hemisphere_pdf(v: Vec3) -> Array:
    """Density of `square_to_cosine_hemisphere`: `cos θ / π` (0 below the horizon)."""
    return jnp.maximum(v.z, 0.0) * _INV_PI


# ----------------------------------------------------------------------------------------
# Fresnel
# ----------------------------------------------------------------------------------------


def fresnel_dielectric(cos_theta_i: Array, eta: Array) -> tuple[Array, Array, Array]:
    """Unpolarised dielectric Fresnel reflectance (Mitsuba's `fresnel`).

    Returns `(F, cos_theta_t, eta_ti)`; `cos_theta_t` carries the sign of the transmitted
    side, `eta_ti` is the scale of the tangential components of the refracted direction.
    """
    outside = cos_theta_i >= 0
    rcp_eta = 1.0 / eta
    eta_it = jnp.where(outside, eta, rcp_eta)
    eta_ti = jnp.where(outside, rcp_eta, eta)
    cos_t_sqr = 1.0 - (1.0 - cos_theta_i * cos_theta_i) * eta_ti * eta_ti
    ci = jnp.abs(cos_theta_i)
    ct = V.safe_sqrt(cos_t_sqr)
    special = (eta == 1.0) | (ci == 0.0)
    r_sc = jnp.where(eta == 1.0, 0.0, 1.0)
    a_s = V.safe_div(ci - eta_it * ct, ci + eta_it * ct)
    a_p = V.safe_div(ct - eta_it * ci, ct + eta_it * ci)
    r = 0.5 * (a_s * a_s + a_p * a_p)
    r = jnp.where(special, r_sc, r)
    cos_theta_t = jnp.where(cos_theta_i >= 0, -ct, ct)
    return r, cos_theta_t, eta_ti


def fresnel_conductor(cos_theta_i: Array, eta: Array, k: Array) -> Array:
    """Unpolarised conductor Fresnel reflectance for complex IOR `eta + i k`
    (Mitsuba's `fresnel_conductor`, after Moeller 1988), one channel."""
    c2 = cos_theta_i * cos_theta_i
    s2 = 1.0 - c2
    s4 = s2 * s2
    temp1 = eta * eta - k * k - s2
    a2pb2 = V.safe_sqrt(temp1 * temp1 + 4.0 * k * k * eta * eta)
    a = V.safe_sqrt(0.5 * (a2pb2 + temp1))
    term1 = a2pb2 + c2
    term2 = 2.0 * cos_theta_i * a
    r_s = V.safe_div(term1 - term2, term1 + term2)
    term3 = a2pb2 * c2 + s4
    term4 = term2 * s2
    r_p = r_s * V.safe_div(term3 - term4, term3 + term4)
    return 0.5 * (r_s + r_p)


def reflect(wi: Vec3, m: Vec3) -> Vec3:
    """Mirror `wi` about the (micro)normal `m`: `2 (wi·m) m − wi`."""
    c = 2.0 * V.dot(wi, m)
    return Vec3(c * m.x - wi.x, c * m.y - wi.y, c * m.z - wi.z)


def refract(wi: Vec3, m: Vec3, cos_theta_t: Array, eta_ti: Array) -> Vec3:
    """Refract `wi` through the microfacet `m` (Mitsuba's `refract`)."""
    c = V.dot(wi, m) * eta_ti + cos_theta_t
    return Vec3(m.x * c - wi.x * eta_ti, m.y * c - wi.y * eta_ti, m.z * c - wi.z * eta_ti)


# ----------------------------------------------------------------------------------------
# Microfacet distributions (Mitsuba's MicrofacetDistribution); `dist` is a static code.
# ----------------------------------------------------------------------------------------


def ndf_eval(dist: int, au: Array, av: Array, m: Vec3) -> Array:
    """Microfacet normal distribution $D(m)$ (per steradian of `m`, projected-area normalised)."""
    c2 = m.z * m.z
    ok = c2 > 0
    c2s = jnp.where(ok, c2, 1.0)
    if dist == BECKMANN:
        ex = -((m.x / au) ** 2 + (m.y / av) ** 2) / c2s
        res = jnp.exp(ex) / (jnp.pi * au * av * c2s * c2s)
        res = jnp.where(ok, res, 0.0)
    else:
        t = (m.x / au) ** 2 + (m.y / av) ** 2 + c2
        ts = jnp.where(t > 0, t, 1.0)
        res = jnp.where(t > 0, 1.0 / (jnp.pi * au * av * ts * ts), 0.0)
    return jnp.where(res * m.z > 1e-20, res, 0.0)


def smith_g1(dist: int, au: Array, av: Array, v: Vec3, m: Vec3) -> Array:
    """Smith's shadowing-masking term $G_1(v, m)$ (Beckmann: Mitsuba's rational fit)."""
    xy2 = (au * v.x) ** 2 + (av * v.y) ** 2
    z2 = v.z * v.z
    nz = (xy2 > 0) & (z2 > 0)
    tan2 = jnp.where(nz, xy2 / jnp.where(nz, z2, 1.0), 1.0)
    if dist == BECKMANN:
        a = 1.0 / jnp.sqrt(tan2)
        res = jnp.where(
            a >= 1.6, 1.0, (3.535 * a + 2.181 * a * a) / (1.0 + 2.276 * a + 2.577 * a * a)
        )
    else:
        res = 2.0 / (1.0 + jnp.sqrt(1.0 + tan2))
    res = jnp.where(xy2 == 0, 1.0, res)
    return jnp.where(V.dot(v, m) * v.z <= 0, 0.0, res)


#: Beyond this `a = 1/(α tan θ)` the exact Beckmann Λ(a) is below 1e-300 (G1 = 1 exactly
#: in float64); also keeps `1/sqrt(tan²)` finite (and its gradient) near normal incidence.
_BECKMANN_A_MAX = 30.0


def smith_g1_exact(dist: int, au: Array, av: Array, v: Vec3, m: Vec3) -> Array:
    """The exact Smith $G_1(v, m) = \\chi^+(v\\cdot m\\, v_z) / (1 + \\Lambda(v))$.

    Beckmann: $\\Lambda = (\\operatorname{erf}(a) - 1)/2 + e^{-a^2}/(2a\\sqrt\\pi)$ with
    $a = 1/(\\alpha \\tan\\theta)$ ($\\alpha$ projected onto the azimuth of `v`), written as
    $G_1 = 2a\\sqrt\\pi / (a\\sqrt\\pi\\,(1 + \\operatorname{erf} a) + e^{-a^2})$, which has
    no division by `a` (grazing: `a → 0`, G1 → 0) and tends to 1 at normal incidence
    (`a → ∞`, guarded with a double `where`). This is the normaliser of the visible-normal
    distribution that `sample_visible_normal` draws, so the visible-normal pdf uses it;
    the BSDF value keeps Mitsuba's rational fit (`smith_g1`), which differs by
    G1_fit/G1_exact ∈ [0.9970, 1.0031]. GGX: `smith_g1` (already exact).
    """
    if dist != BECKMANN:
        return smith_g1(dist, au, av, v, m)
    xy2 = (au * v.x) ** 2 + (av * v.y) ** 2
    z2 = v.z * v.z
    # a² = z2 / xy2; "normal" where a ≤ A_MAX (then xy2 > 0), else G1 = 1
    ok = (z2 > 0) & (xy2 * _BECKMANN_A_MAX ** 2 > z2)
    a = jnp.sqrt(jnp.where(ok, z2, 1.0)) / jnp.sqrt(jnp.where(ok, xy2, 1.0))
    sa = float(np.sqrt(np.pi)) * a
    res = jnp.where(ok, 2.0 * sa / (sa * (1.0 + erf(a)) + jnp.exp(-a * a)), 1.0)
    return jnp.where(V.dot(v, m) * v.z <= 0, 0.0, res)


def _sample_visible_11(dist: int, cos_theta_i: Array, ux: Array, uy: Array):
    """Slope sample of the alpha = 1 visible-normal distribution (Mitsuba)."""
    if dist == BECKMANN:
        sin_i = V.safe_sqrt(1.0 - cos_theta_i * cos_theta_i)
        tan_i = jnp.maximum(sin_i / jnp.maximum(cos_theta_i, 1e-12), 1e-7)
        cot_i = 1.0 / tan_i
        maxval = erf(cot_i)
        ux = jnp.clip(ux, 1e-6, 1.0 - 1e-6)
        uy = jnp.clip(uy, 1e-6, 1.0 - 1e-6)
        x = maxval - (maxval + 1.0) * erf(jnp.sqrt(-jnp.log(ux)))
        ux = ux * (1.0 + maxval + _INV_SQRT_PI * tan_i * jnp.exp(-cot_i * cot_i))

        def newton(x, tan_i, ux):
            slope = erfinv(x)
            value = 1.0 + x + _INV_SQRT_PI * tan_i * jnp.exp(-slope * slope) - ux
            return x - V.safe_div(value, 1.0 - slope * tan_i)

        for _ in range(3):
            x = materialize(newton, x, tan_i, ux)
        return materialize(lambda x, uy: (erfinv(x), erfinv(2.0 * uy - 1.0)), x, uy)
    px, py = square_to_uniform_disk_concentric(ux, uy)
    s = 0.5 * (1.0 + cos_theta_i)
    py = V.safe_sqrt(1.0 - px * px) * (1.0 - s) + py * s
    pz = V.safe_sqrt(1.0 - px * px - py * py)
    sin_i = V.safe_sqrt(1.0 - cos_theta_i * cos_theta_i)
    inv = V.safe_div(1.0, sin_i * py + cos_theta_i * pz)
    return (cos_theta_i * py - sin_i * pz) * inv, px * inv


def sample_visible_normal(dist: int, au: Array, av: Array, wi: Vec3, ux: Array, uy: Array) -> Vec3:
    """Sample a microfacet normal from the visible-normal distribution $D_{wi}$ (Heitz & d'Eon
    2014; GGX as in Heitz 2017), following Mitsuba's code."""
    wp, _ = V.safe_normalize(Vec3(au * wi.x, av * wi.y, wi.z))
    st2 = wp.x * wp.x + wp.y * wp.y
    ok = st2 > 4.0 * jnp.finfo(wp.x.dtype).eps
    inv_st = jnp.where(ok, 1.0 / jnp.sqrt(jnp.where(ok, st2, 1.0)), 0.0)
    cos_phi = jnp.where(ok, jnp.clip(wp.x * inv_st, -1.0, 1.0), 1.0)
    sin_phi = jnp.where(ok, jnp.clip(wp.y * inv_st, -1.0, 1.0), 0.0)
    sx, sy = _sample_visible_11(dist, wp.z, ux, uy)
    tx = (cos_phi * sx - sin_phi * sy) * au
    ty = (sin_phi * sx + cos_phi * sy) * av
    return V.normalize(Vec3(-tx, -ty, jnp.ones_like(tx)))


def sample_full_normal(dist: int, au: Array, av: Array, ux: Array, uy: Array) -> Vec3:
    """Sample a microfacet normal with density $D(m) \\cos\\theta_m$ (Walter et al. 2007).

    The azimuth of the anisotropic case is `atan2(av sin 2πu, au cos 2πu)`, which equals
    Mitsuba's `atan(av/au · tan 2πu)` with its quadrant fix and reduces to `2πu` when
    isotropic.
    """
    sin_2pu, cos_2pu = V.sincos(2.0 * jnp.pi * uy)
    (cos_phi, sin_phi, _), _ = V.safe_normalize(Vec3(au * cos_2pu, av * sin_2pu, 0.0 * au))
    alpha_2 = 1.0 / ((cos_phi / au) ** 2 + (sin_phi / av) ** 2)
    one_m = jnp.maximum(1.0 - ux, jnp.finfo(jnp.result_type(ux)).tiny)
    if dist == BECKMANN:
        cos_t = 1.0 / jnp.sqrt(1.0 - alpha_2 * jnp.log(one_m))
    else:
        tan2 = alpha_2 * ux / one_m
        cos_t = 1.0 / jnp.sqrt(1.0 + tan2)
    sin_t = V.safe_sqrt(1.0 - cos_t * cos_t)
    return Vec3(cos_phi * sin_t, sin_phi * sin_t, cos_t)


# ----------------------------------------------------------------------------------------
# Materials
# ----------------------------------------------------------------------------------------


def _rgb3(v) -> tuple[float, float, float]:
    a = np.broadcast_to(np.asarray(v, dtype=np.float64), (3,))
    if not np.all(np.isfinite(a)):
        raise ValueError(f"material parameter must be finite, got {v!r}")
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclasses.dataclass(frozen=True)
class Material:
    """Python-side description of one material; build with `diffuse`, `rough_conductor`,
    `rough_plastic`, `two_sided`, then stack with `MaterialTable.from_list`."""

    kind: int
    reflectance: tuple[float, float, float] = (0.5, 0.5, 0.5)
    specular: tuple[float, float, float] = (1.0, 1.0, 1.0)
    eta: tuple[float, float, float] = (0.0, 0.0, 0.0)
    k: tuple[float, float, float] = (1.0, 1.0, 1.0)
    alpha_u: float = 0.1
    alpha_v: float = 0.1
    distribution: int = GGX
    sample_visible: bool = True
    int_ior: float = 1.49
    ext_ior: float = 1.000277
    twosided: bool = False


def diffuse(reflectance=0.5) -> Material:
    """Lambertian: `eval = R cos θo / π`, cosine-weighted sampling (Mitsuba `diffuse`)."""
    return Material(kind=LAMBERTIAN, reflectance=_rgb3(reflectance))


def _dist_code(distribution: str) -> int:
    try:
        return _DIST_CODES[distribution.lower()]
    except KeyError:
        raise ValueError(f"unknown microfacet distribution {distribution!r}; "
                         "expected 'beckmann' or 'ggx'") from None


def rough_conductor(alpha=0.1, eta=0.0, k=1.0, distribution: str = "ggx", specular=1.0, *,
                    alpha_u=None, alpha_v=None, sample_visible: bool = True) -> Material:
    """Rough conductor (Mitsuba `roughconductor`): microfacet reflection with Smith
    shadowing and the conductor Fresnel term for RGB `eta + i k` (defaults: a perfect
    mirror, F = 1), scaled by `specular`. Anisotropic roughness via `alpha_u`/`alpha_v`
    (along the frame's `s`/`t` axes)."""
    au = float(alpha if alpha_u is None else alpha_u)
    av = float(alpha if alpha_v is None else alpha_v)
    if not (np.isfinite(au) and np.isfinite(av) and au > 0 and av > 0):
        raise ValueError(f"rough_conductor: roughness must be finite and > 0, got {au}, {av}")
    if (alpha_u is None) != (alpha_v is None):
        raise ValueError("give both alpha_u and alpha_v, or neither")
    return Material(kind=CONDUCTOR, specular=_rgb3(specular), eta=_rgb3(eta), k=_rgb3(k),
                    alpha_u=au, alpha_v=av, distribution=_dist_code(distribution),
                    sample_visible=bool(sample_visible))


def rough_plastic(reflectance=0.5, alpha=0.1, distribution: str = "ggx", int_ior: float = 1.49,
                  ext_ior: float = 1.000277, specular=1.0, *,
                  sample_visible: bool = True) -> Material:
    """Rough plastic (Mitsuba `roughplastic`, `nonlinear = false`): a diffuse base
    (`reflectance`) under a rough dielectric coat of relative IOR `int_ior / ext_ior`.
    Isotropic roughness only (as in Mitsuba). Note Mitsuba's default distribution is
    Beckmann; here it is GGX."""
    if not (np.isfinite(alpha) and alpha > 0):
        raise ValueError(f"rough_plastic: roughness must be finite and > 0, got {alpha}")
    if int_ior <= 0 or ext_ior <= 0 or int_ior == ext_ior:
        raise ValueError("rough_plastic: the IORs must be positive and differ")
    return Material(kind=PLASTIC, reflectance=_rgb3(reflectance), specular=_rgb3(specular),
                    alpha_u=float(alpha), alpha_v=float(alpha),
                    distribution=_dist_code(distribution), int_ior=float(int_ior),
                    ext_ior=float(ext_ior), sample_visible=bool(sample_visible))


def two_sided(m: Material) -> Material:
    """The same BSDF on both sides (Mitsuba `twosided` with one nested BSDF)."""
    return dataclasses.replace(m, twosided=True)


@dataclasses.dataclass(frozen=True)
class MaterialParams:
    """Struct of arrays of material parameters.

    In a `MaterialTable` the arrays have shape `[M]` (one entry per material); after
    `MaterialTable.gather(ids)` they have the batch shape `[K]`. `trans_table`
    (`[M * TRANSMITTANCE_RES]`) is shared and never gathered; `trans_offset` points into it.
    The static fields list which kinds / distributions / sampling modes occur, so that the
    dispatch only traces code that can be selected.
    """

    kind: Array
    twosided: Array
    reflectance: RGB
    specular: RGB
    eta: RGB
    k: RGB
    alpha_u: Array
    alpha_v: Array
    distribution: Array
    sample_visible: Array
    ior: Array  #: plastic: int_ior / ext_ior
    spec_weight: Array  #: plastic: specular sampling weight
    internal_refl: Array  #: plastic: diffuse internal reflectance of the coat
    trans_offset: Array  #: plastic: row offset into `trans_table`
    trans_table: Array  #: plastic: external transmittance vs cos θ, flattened `[M * 64]`
    kinds: tuple[int, ...] = (LAMBERTIAN, CONDUCTOR, PLASTIC)
    dists: tuple[int, ...] = (BECKMANN, GGX)
    visible_modes: tuple[bool, ...] = (False, True)


_BATCHED = ("kind", "twosided", "reflectance", "specular", "eta", "k", "alpha_u", "alpha_v",
            "distribution", "sample_visible", "ior", "spec_weight", "internal_refl",
            "trans_offset")
jax.tree_util.register_dataclass(
    MaterialParams, data_fields=list(_BATCHED) + ["trans_table"],
    meta_fields=["kinds", "dists", "visible_modes"])


class MaterialTable(NamedTuple):
    """All materials of a scene as one `MaterialParams` with arrays of shape `[M]`."""

    params: MaterialParams

    @staticmethod
    def from_list(materials: Sequence[Material], dtype=None) -> MaterialTable:
        """Stack materials; precomputes the rough-plastic transmittance tables (Mitsuba's
        Gauss–Legendre quadrature, computed here with the same visible-normal sampler).
        `dtype` defaults to JAX's default float (float32 unless x64 is enabled)."""
        if len(materials) == 0:
            raise ValueError("MaterialTable.from_list: need at least one material")
        dtype = jnp.zeros(()).dtype if dtype is None else jnp.dtype(dtype)
        for m in materials:
            if m.kind == PLASTIC and m.alpha_u != m.alpha_v:
                raise ValueError("rough plastic supports isotropic roughness only")

        def f(vals):
            return jnp.asarray(np.asarray(vals, dtype=np.float64), dtype=dtype)

        def c(attr):
            a = np.array([getattr(m, attr) for m in materials], dtype=np.float64)
            return RGB(f(a[:, 0]), f(a[:, 1]), f(a[:, 2]))

        au = np.maximum([m.alpha_u for m in materials], MIN_ALPHA)
        av = np.maximum([m.alpha_v for m in materials], MIN_ALPHA)
        ior = np.array([m.int_ior / m.ext_ior for m in materials])
        spec_w = np.zeros(len(materials))
        internal = np.zeros(len(materials))
        tables = np.ones((len(materials), TRANSMITTANCE_RES))
        cache = {}
        for i, m in enumerate(materials):
            if m.kind != PLASTIC:
                continue
            d_mean = float(np.mean(m.reflectance))
            s_mean = float(np.mean(m.specular))
            spec_w[i] = s_mean / (d_mean + s_mean)
            key = (m.distribution, float(au[i]), float(ior[i]))
            if key not in cache:
                cache[key] = plastic_tables(m.distribution, au[i], ior[i], dtype)
            tables[i], internal[i] = cache[key]
        params = MaterialParams(
            kind=jnp.asarray([m.kind for m in materials], dtype=jnp.int32),
            twosided=jnp.asarray([m.twosided for m in materials], dtype=bool),
            reflectance=c("reflectance"), specular=c("specular"), eta=c("eta"), k=c("k"),
            alpha_u=f(au), alpha_v=f(av),
            distribution=jnp.asarray([m.distribution for m in materials], dtype=jnp.int32),
            sample_visible=jnp.asarray([m.sample_visible for m in materials], dtype=bool),
            ior=f(ior), spec_weight=f(spec_w), internal_refl=f(internal),
            trans_offset=jnp.arange(len(materials), dtype=jnp.int32) * TRANSMITTANCE_RES,
            trans_table=f(tables.reshape(-1)),
            kinds=tuple(sorted({m.kind for m in materials})),
            dists=tuple(sorted({m.distribution for m in materials if m.kind != LAMBERTIAN}))
            or (GGX,),
            visible_modes=tuple(sorted({m.sample_visible for m in materials
                                        if m.kind != LAMBERTIAN})) or (True,),
        )
        return MaterialTable(params)

    def gather(self, ids: Array) -> MaterialParams:
        """Per-sample parameters for material ids `ids` (`[K]` int)."""
        p = self.params
        upd = {name: jax.tree.map(lambda a: V.take(a, ids), getattr(p, name))
               for name in _BATCHED}
        return dataclasses.replace(p, **upd)

    def __len__(self) -> int:
        return int(self.params.kind.shape[0])


def plastic_tables(dist: int, alpha: float, eta: float, dtype=None) -> tuple[np.ndarray, float]:
    """Mitsuba's rough-plastic precomputation: the external transmittance of the rough
    coat at `TRANSMITTANCE_RES` values of `cos θ ∈ [0, 1]` and the coat's internal
    diffuse reflectance (`2 ∫ R_int(μ) μ dμ`). Gauss–Legendre over the visible-normal
    sample space, 32² nodes for `eta > 1`, 128² for the internal (`1/eta`) side."""
    dtype = jnp.zeros(()).dtype if dtype is None else jnp.dtype(dtype)
    mu = np.maximum(1e-6, np.linspace(0.0, 1.0, TRANSMITTANCE_RES))
    trans = np.asarray(_coat_quadrature(dist, jnp.asarray(mu, dtype), jnp.asarray(alpha, dtype),
                                        jnp.asarray(eta, dtype), transmit=True,
                                        res=32 if eta > 1 else 128))
    refl = np.asarray(_coat_quadrature(dist, jnp.asarray(mu, dtype), jnp.asarray(alpha, dtype),
                                       jnp.asarray(1.0 / eta, dtype), transmit=False,
                                       res=32 if 1.0 / eta > 1 else 128))
    return trans, float(np.mean(refl * mu) * 2.0)


def _coat_quadrature(dist, mu, alpha, eta, transmit, res):
    nodes, weights = np.polynomial.legendre.leggauss(res)
    nx, ny = np.meshgrid(nodes, nodes)
    wx, wy = np.meshgrid(weights, weights)
    ux = jnp.asarray(nx.reshape(-1) * 0.5 + 0.5, mu.dtype)[None, :]
    uy = jnp.asarray(ny.reshape(-1) * 0.5 + 0.5, mu.dtype)[None, :]
    w = jnp.asarray((wx * wy).reshape(-1) * 0.25, mu.dtype)[None, :]
    return _coat_quadrature_jit(dist, transmit, mu, alpha, eta, ux, uy, w)


@jax.jit(static_argnums=(0, 1))
def _coat_quadrature_jit(dist, transmit, mu, alpha, eta, ux, uy, w):
    mu = mu[:, None]
    wi = Vec3(jnp.sqrt(1.0 - mu * mu) + 0.0 * ux, 0.0 * mu + 0.0 * ux, mu + 0.0 * ux)
    m = sample_visible_normal(dist, alpha, alpha, wi, ux + 0.0 * mu, uy + 0.0 * mu)
    f, cos_t, eta_ti = fresnel_dielectric(V.dot(wi, m), eta)
    if transmit:
        wo = refract(wi, m, cos_t, eta_ti)
        val = smith_g1(dist, alpha, alpha, wo, m) * (1.0 - f)
        val = jnp.where(wo.z * wi.z >= 0, 0.0, val)
    else:
        wo = reflect(wi, m)
        val = smith_g1(dist, alpha, alpha, wo, m) * f
        val = jnp.where((wo.z <= 0) | (wi.z <= 0), 0.0, val)
    return jnp.sum(val * w, axis=1)


# ----------------------------------------------------------------------------------------
# Evaluation
# ----------------------------------------------------------------------------------------


def _lerp_gather(table: Array, offset: Array, x: Array) -> Array:
    """Mitsuba's `lerp_gather` over a 64-entry row starting at `offset`."""
    n = TRANSMITTANCE_RES
    x = x * (n - 1)
    idx = jnp.minimum(jnp.floor(jnp.maximum(x, 0.0)), n - 2)
    i = idx.astype(jnp.int32)
    v0 = table[offset + i]
    v1 = table[offset + i + 1]
    return v0 + (v1 - v0) * (x - idx)


def _by_dist(p: MaterialParams, fn):
    """Evaluate `fn(dist)` for each distribution present and select per sample."""
    out = None
    for d in p.dists:
        r = fn(d)
        out = r if out is None else jax.tree.map(
            lambda a, b, d=d: jnp.where(p.distribution == d, a, b), r, out)
    return out


def _flip(p: MaterialParams, wi: Vec3, wo: Vec3 | None):
    """Two-sided handling: mirror (wi, wo) to the front when `wi` is on the back."""
    flip = p.twosided & (wi.z < 0)
    s = jnp.where(flip, -1.0, 1.0).astype(wi.z.dtype)
    wi = Vec3(wi.x, wi.y, wi.z * s)
    if wo is not None:
        wo = Vec3(wo.x, wo.y, wo.z * s)
    return wi, wo, s


def _microfacet_terms(p: MaterialParams, wi: Vec3, wo: Vec3):
    h, _ = V.safe_normalize(V.add(wi, wo))

    def terms(d):
        D = ndf_eval(d, p.alpha_u, p.alpha_v, h)
        g1i = smith_g1(d, p.alpha_u, p.alpha_v, wi, h)
        g1o = smith_g1(d, p.alpha_u, p.alpha_v, wo, h)
        # the visible-normal pdf's normaliser: exact (Beckmann), not the fit of the value
        g1i_pdf = g1i if d == GGX else smith_g1_exact(d, p.alpha_u, p.alpha_v, wi, h)
        return D, g1i, g1o, g1i_pdf

    D, g1i, g1o, g1i_pdf = _by_dist(p, terms)
    return h, V.dot(wi, h), V.dot(wo, h), D, g1i, g1o, g1i_pdf


def _prob_specular(p: MaterialParams, t_i: Array) -> Array:
    ps = (1.0 - t_i) * p.spec_weight
    pd = t_i * (1.0 - p.spec_weight)
    return V.safe_div(ps, ps + pd)


def eval_pdf(p: MaterialParams, wi: Vec3, wo: Vec3, *, want_value: bool = True,
             want_pdf: bool = True):
    """`(eval(p, wi, wo), pdf(p, wi, wo))` sharing the microfacet terms."""
    wi, wo, _ = _flip(p, wi, wo)
    cos_i, cos_o = wi.z, wo.z
    active = (cos_i > 0) & (cos_o > 0)
    inv4ci = jnp.where(active, 0.25 / jnp.where(active, cos_i, 1.0), 0.0)
    zero = jnp.zeros_like(cos_i)
    value = RGB(zero, zero, zero)
    pdf = zero
    kinds = p.kinds
    micro = CONDUCTOR in kinds or PLASTIC in kinds
    if micro:
        h, wih, woh, D, g1i, g1o, g1i_pdf = materialize(_microfacet_terms, p, wi, wo)
        # visible-normal pdf (with the exact G1: the sampler's normaliser), or the
        # full-distribution one
        pdf_vis = D * g1i_pdf * inv4ci
        pdf_full = D * h.z * V.safe_div(0.25, woh)
        pdf_spec = jnp.where(p.sample_visible, pdf_vis, pdf_full)
        spec_base = D * g1i * g1o * inv4ci
    cos_pdf = jnp.where(active, cos_o * _INV_PI, 0.0)

    if LAMBERTIAN in kinds:
        sel = p.kind == LAMBERTIAN
        if want_value:
            value = V.select(sel, V.rgb_scale(p.reflectance, cos_pdf), value)
        pdf = jnp.where(sel, cos_pdf, pdf)

    if CONDUCTOR in kinds:
        sel = p.kind == CONDUCTOR
        if want_value:
            F = RGB(*(fresnel_conductor(wih, e, kk) for e, kk in zip(p.eta, p.k, strict=True)))
            cval = V.rgb_scale(V.rgb_mul(F, p.specular), jnp.where(active, spec_base, 0.0))
            value = V.select(sel, cval, value)
        side_ok = active & (wih > 0) & (woh > 0)
        pdf = jnp.where(sel, jnp.where(side_ok, pdf_spec, 0.0), pdf)

    if PLASTIC in kinds:
        sel = p.kind == PLASTIC
        t_i = _lerp_gather(p.trans_table, p.trans_offset, jnp.where(active, cos_i, 0.0))
        if want_value:
            t_o = _lerp_gather(p.trans_table, p.trans_offset, jnp.where(active, cos_o, 0.0))

            def coat(wih, spec_base, t_i, t_o):  # specular and diffuse scale, all channels
                Fd, _, _ = fresnel_dielectric(wih, p.ior)
                inv_eta2 = 1.0 / (p.ior * p.ior)
                return (jnp.where(active, Fd * spec_base, 0.0), jnp.where(
                    active, cos_pdf * inv_eta2 * t_i * t_o / (1.0 - p.internal_refl), 0.0))

            spec, dscale = materialize(coat, wih, spec_base, t_i, t_o)
            pval = V.rgb_add(V.rgb_scale(p.specular, spec), V.rgb_scale(p.reflectance, dscale))
            value = V.select(sel, pval, value)
        ps = _prob_specular(p, t_i)
        ppdf = jnp.where(active, ps * pdf_spec + (1.0 - ps) * cos_pdf, 0.0)
        pdf = jnp.where(sel, ppdf, pdf)
    return value, pdf


def eval(p: MaterialParams, wi: Vec3, wo: Vec3) -> RGB:  # noqa: A001
    """BSDF value times `|cos θo|` (Mitsuba's `eval`), RGB of `[K]` arrays."""
    return eval_pdf(p, wi, wo, want_pdf=False)[0]


def pdf(p: MaterialParams, wi: Vec3, wo: Vec3) -> Array:
    """Solid-angle density of `sample` at `wo`."""
    return eval_pdf(p, wi, wo, want_value=False)[1]


def sample(p: MaterialParams, wi: Vec3, u1: Array, u2: tuple[Array, Array]) -> tuple[Vec3, Array]:
    """Sample `wo` given `wi`; returns `(wo, pdf)` with `pdf == pdf(p, wi, wo)` (0: invalid).

    Lambertian: cosine-weighted. Conductor: a microfacet normal from the visible normals
    (`sample_visible`, default) or from $D\\cos\\theta_m$, reflected. Plastic: the specular
    lobe with probability `prob_specular(t_i)` (Mitsuba's rule) chosen by `u1`, else the
    diffuse lobe.
    """
    wo = sample_direction(p, wi, u1, *u2)
    return wo, pdf(p, wi, wo)


def sample_direction(p: MaterialParams, wi: Vec3, u1: Array, ux: Array, uy: Array) -> Vec3:
    """The direction `sample` draws, without its density (where that is 0, `wo` is a
    direction the BSDF cannot produce: a caller without the density must check it)."""
    wi_f, _, s = _flip(p, wi, None)
    wo_diff = square_to_cosine_hemisphere(ux, uy)
    kinds = p.kinds
    wo = wo_diff
    if CONDUCTOR in kinds or PLASTIC in kinds:
        def normal(wi_f, ux, uy):  # of every distribution and sampling mode present
            def m_for(d):
                out = None
                for vis in p.visible_modes:
                    if vis:
                        m = sample_visible_normal(d, p.alpha_u, p.alpha_v, wi_f, ux, uy)
                    else:
                        m = sample_full_normal(d, p.alpha_u, p.alpha_v, ux, uy)
                    out = m if out is None else V.select(p.sample_visible == vis, m, out)
                return out

            return _by_dist(p, m_for)

        m = materialize(normal, wi_f, ux, uy)
        wo_spec = reflect(wi_f, m)
        use_spec = p.kind == CONDUCTOR
        if PLASTIC in kinds:
            t_i = _lerp_gather(p.trans_table, p.trans_offset, jnp.clip(wi_f.z, 0.0, 1.0))
            use_spec = use_spec | ((p.kind == PLASTIC) & (u1 < _prob_specular(p, t_i)))
        wo = V.select(use_spec, wo_spec, wo_diff)
    return Vec3(wo.x, wo.y, wo.z * s)

"""True (direction-domain) densities: `lights.crossing_densities`, every crossing of a ray
with a light, against quadrature and brute force (fixed seeds, float64).

- Normalisation by quadrature: a technique's direction density integrates to 1 over the
  sphere of directions (a uniform point on a whole sphere always gives a direction: the
  near and far roots together), where the first-hit `pdf_area` integrates to the visible
  cap's share of the area, (1 - r / d) / 2.
- Brute force: the sampler's own directions, `E[h(w) / p(w)] = ∫ h dω` over the light's
  projection for the true density `p` (|error| < 4 standard errors); and at a direction
  whose ray crosses the light once, the crossing density equals the sampler's own pdf.
"""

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

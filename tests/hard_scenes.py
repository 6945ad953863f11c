"""Scenes that break optimal-MIS estimators, with independent references (tests only).

Each scene is a plane z = 0 seen by a camera at height 0.5 looking straight down with a
0.1-degree field of view, so every pixel is a replicate of (nearly) the same integral at the
origin; each pixel's reference is evaluated at the point its centre sees.

- `occluded`: a rectangle light half hidden behind an occluding board (penumbra at every
  pixel). Closed form: the visible part of the light is a rectangle.
- `stacked`: a small light below a large one, overlapping in direction (a light behind a
  light). Closed form: the lower light plus the upper one minus its part behind the lower.
- `sphere_horizon`: a sphere light partly below the horizon (it sinks into the plane), so
  area samples on its far or lower part fail. Reference: Gauss-Legendre quadrature of
  max(0, cos) over the cone of directions to the sphere.
- `glossy`: a low-roughness conductor (GGX, alpha = 0.05) under a rectangle light whose
  mirror image is cut by an occluding strip. Reference: Gauss-Legendre quadrature over the
  visible parts of the light of L f_r cos cos / d^2 (f_r cos from `jaxmis.render.bsdf.eval`,
  which tests/test_bsdf.py checks against Mitsuba 3).
"""

import numpy as np
from render_helpers import LIGHT_MATERIAL, RHO, _g, plane

from jaxmis.geometry import PerspectiveCamera, compose, look_at, rectangle, rotate, scale, translate
from jaxmis.render import bsdf as B
from jaxmis.render.scene import AreaEmitter, Scene, Sensor, Shape

WIDTH = HEIGHT = 32
FOV = 0.1
CAMERA_POSITION = np.array([0.0, 0.0, 0.5])
CAMERA = look_at(CAMERA_POSITION, [0, 0, 0], [0, 1, 0])
GLOSSY = B.rough_conductor(alpha=0.05, eta=0.2, k=3.0, distribution="ggx")

OCCLUDED_LIGHT = ((0.0, 0.0, 1.5), (0.5, 0.4), 5.0)  # center, half sizes, radiance
OCCLUDER_HEIGHT, OCCLUDER_EDGE = 1.2, 0.1  # the board covers x > edge at that height
STACK_UPPER = ((0.1, 0.0, 2.0), (0.6, 0.5), 2.0)
STACK_LOWER = ((0.0, 0.05, 1.2), (0.2, 0.15), 6.0)
SPHERE = ((0.9, 0.0, 0.1), 0.25, 4.0)  # sinks 0.15 into the plane
GLOSSY_LIGHT = ((0.0, 0.0, 1.5), (0.4, 0.4), 3.0)
STRIP_HEIGHT, STRIP = 1.0, (0.02, 0.12)  # occluding strip over x in STRIP


def _light(center, half, radiance) -> Shape:
    m = compose(scale([half[0], half[1], 1.0]), rotate([1, 0, 0], 180), translate(center))
    return Shape(LIGHT_MATERIAL, mesh=rectangle(m), rectangle=True,
                 emitter=AreaEmitter(radiance), name=f"light{center}")


def _board(x0, x1, y0, y1, height, name) -> Shape:
    m = compose(scale([(x1 - x0) / 2, (y1 - y0) / 2, 1.0]),
                translate([(x0 + x1) / 2, (y0 + y1) / 2, height]))
    return Shape(B.diffuse(0.5), mesh=rectangle(m), rectangle=True, name=name)


def _scene(name, *shapes, material=None) -> Scene:
    sensor = Sensor(CAMERA, fov=FOV, width=WIDTH, height=HEIGHT, spp=16)
    return Scene(name, sensor, (plane(material),) + shapes)


def occluded() -> Scene:
    return _scene("occluded", _light(*OCCLUDED_LIGHT),
                  _board(OCCLUDER_EDGE, 3.0, -3.0, 3.0, OCCLUDER_HEIGHT, "occluder"))


def stacked() -> Scene:
    return _scene("stacked", _light(*STACK_UPPER), _light(*STACK_LOWER))


def sphere_horizon() -> Scene:
    center, radius, radiance = SPHERE
    light = Shape(LIGHT_MATERIAL, sphere=(center, radius), emitter=AreaEmitter(radiance),
                  name="sphere light")
    return _scene("sphere_horizon", light)


def glossy() -> Scene:
    return _scene("glossy", _light(*GLOSSY_LIGHT),
                  _board(*STRIP, -3.0, 3.0, STRIP_HEIGHT, "strip"), material=GLOSSY)


SCENES = {"occluded": occluded, "stacked": stacked, "sphere_horizon": sphere_horizon,
          "glossy": glossy}
TECHNIQUES = {"occluded": ("bsdf", "area", "spherical", "parallel"),
              "stacked": ("bsdf", "area", "spherical", "parallel"),
              "sphere_horizon": ("bsdf", "area", "spherical"),
              "glossy": ("bsdf", "area", "spherical", "parallel")}


def pixel_points() -> np.ndarray:
    """The point each pixel centre sees, [H * W, 3]."""
    cam = PerspectiveCamera(WIDTH, HEIGHT, FOV, "x", CAMERA)
    n = WIDTH * HEIGHT
    o, d = (np.asarray(a, np.float64)
            for a in cam.generate_rays(np.arange(n), np.full((n, 2), 0.5)))
    return o + (-o[:, 2] / d[:, 2])[:, None] * d


# -- references ------------------------------------------------------------------------------


def _form_factor(p, x0, x1, y0, y1, height):
    """Point-to-rectangle form factor: [x0, x1] x [y0, y1] at `height`, facing down."""
    c = height - p[..., 2]
    X0, X1 = (x0 - p[..., 0]) / c, (x1 - p[..., 0]) / c
    Y0, Y1 = (y0 - p[..., 1]) / c, (y1 - p[..., 1]) / c
    return _g(X1, Y1) - _g(X0, Y1) - _g(X1, Y0) + _g(X0, Y0)


def _bounds(center, half):
    return center[0] - half[0], center[0] + half[0], center[1] - half[1], center[1] + half[1]


def _shadow_edge(p, edge, board_height, light_height):
    """x on the light plane where the view from `p` past a board edge at `edge` lands."""
    return p[..., 0] + (edge - p[..., 0]) * (light_height - p[..., 2]) / (board_height - p[..., 2])


def occluded_reference(p):
    center, half, radiance = OCCLUDED_LIGHT
    x0, x1, y0, y1 = _bounds(center, half)
    edge = np.clip(_shadow_edge(p, OCCLUDER_EDGE, OCCLUDER_HEIGHT, center[2]), x0, x1)
    return RHO * radiance * _form_factor(p, x0, edge, y0, y1, center[2])


def stacked_reference(p):
    (cu, hu, lu), (cl, hl, ll) = STACK_UPPER, STACK_LOWER
    lower = _form_factor(p, *_bounds(cl, hl), cl[2])
    upper = _form_factor(p, *_bounds(cu, hu), cu[2])
    # the lower light's outline projected from p onto the upper light's plane, clipped to it
    s = (cu[2] - p[..., 2]) / (cl[2] - p[..., 2])
    ux0, ux1, uy0, uy1 = _bounds(cu, hu)
    lx0, lx1, ly0, ly1 = (p[..., i] + (v - p[..., i]) * s
                          for i, v in zip((0, 0, 1, 1), _bounds(cl, hl)))
    hidden = _form_factor(p, np.maximum(lx0, ux0), np.minimum(lx1, ux1),
                          np.maximum(ly0, uy0), np.minimum(ly1, uy1), cu[2])
    return RHO * (ll * lower + lu * (upper - hidden))


def sphere_reference(p, order=400):
    """rho/pi L * integral of max(0, w_z) over the cone of directions to the sphere."""
    center, radius, radiance = SPHERE
    v = np.asarray(center) - p
    dist = np.linalg.norm(v, axis=-1, keepdims=True)
    axis = v / dist
    cos_max = np.sqrt(1 - (radius / dist[..., 0]) ** 2)
    e1 = np.cross(axis, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(axis, e1)
    x, w = np.polynomial.legendre.leggauss(order)
    u = 0.5 * (x + 1)  # cos(gamma) from cos_max to 1, phi over [0, 2 pi)
    cos_g = cos_max[:, None] + (1 - cos_max[:, None]) * u[None]
    sin_g = np.sqrt(1 - cos_g**2)
    phi = np.pi * (x + 1)
    wz = (cos_g[..., None] * axis[:, None, None, 2]
          + sin_g[..., None] * (np.cos(phi) * e1[:, None, None, 2]
                                + np.sin(phi) * e2[:, None, None, 2]))
    integral = np.einsum("kij,i,j->k", np.maximum(wz, 0.0), w, w)
    integral *= 0.5 * (1 - cos_max) * np.pi  # Jacobians of u and phi
    return RHO / np.pi * radiance * integral


def glossy_reference(p, order=160):
    """Quadrature over the visible parts of the light, the glossy BRDF from jaxmis."""
    import jax.numpy as jnp

    from jaxmis.render.vec import Vec3

    center, half, radiance = GLOSSY_LIGHT
    x0, x1, y0, y1 = _bounds(center, half)
    x, w = np.polynomial.legendre.leggauss(order)
    table = B.MaterialTable.from_list([GLOSSY], dtype=jnp.float64)
    out = np.zeros(len(p))
    for k, q in enumerate(p):
        lo = np.clip(_shadow_edge(q, STRIP[0], STRIP_HEIGHT, center[2]), x0, x1)
        hi = np.clip(_shadow_edge(q, STRIP[1], STRIP_HEIGHT, center[2]), x0, x1)
        total = 0.0
        for a, b in ((x0, lo), (hi, x1)):
            if b <= a:
                continue
            gx = a + (b - a) * 0.5 * (x + 1)
            gy = y0 + (y1 - y0) * 0.5 * (x + 1)
            X, Y = np.meshgrid(gx, gy, indexing="ij")
            d = np.stack([X - q[0], Y - q[1], np.full_like(X, center[2] - q[2])], -1)
            dist = np.linalg.norm(d, axis=-1)
            wo = d / dist[..., None]
            wi = (CAMERA_POSITION - q) / np.linalg.norm(CAMERA_POSITION - q)
            params = table.gather(jnp.zeros(X.shape, jnp.int32))
            f = B.eval(params, Vec3(*(jnp.full(X.shape, c) for c in wi)),
                       Vec3(*(jnp.asarray(wo[..., i]) for i in range(3))))
            cos_light = wo[..., 2]  # the light faces down; eval includes the cosine at q
            g = np.asarray(f[0]) * cos_light / dist**2
            jac = (b - a) * (y1 - y0) / 4
            total += jac * np.einsum("ij,i,j->", g, w, w)
        out[k] = radiance * total
    return out


def smooth_fit(reference, points, grid=7):
    """`reference` at every pixel from its values at a `grid` x `grid` subset of pixels,
    by a quadratic fit in the pixel coordinates (for the costly quadratures; the references
    vary smoothly and by < 2% across the tiny footprint)."""
    rows, cols = np.meshgrid(*(np.linspace(0, n - 1, grid).round().astype(int)
                               for n in (HEIGHT, WIDTH)), indexing="ij")
    values = reference(points[(rows * WIDTH + cols).ravel()])

    def design(r, c):
        r, c = r / HEIGHT - 0.5, c / WIDTH - 0.5
        return np.stack([np.ones_like(r), r, c, r * r, r * c, c * c], -1)

    coef, *_ = np.linalg.lstsq(design(rows.ravel(), cols.ravel()), values, rcond=None)
    r, c = np.divmod(np.arange(HEIGHT * WIDTH), WIDTH)
    return design(r.astype(float), c.astype(float)) @ coef


def reference_image(name: str) -> np.ndarray:
    """The reference value of every pixel of scene `name`, [H * W]."""
    points = pixel_points()
    if name in ("sphere_horizon", "glossy"):
        return smooth_fit(QUADRATURES[name], points)
    return CLOSED_FORMS[name](points)


CLOSED_FORMS = {"occluded": occluded_reference, "stacked": stacked_reference}
QUADRATURES = {"sphere_horizon": sphere_reference, "glossy": glossy_reference}

"""Scenes with closed-form direct illumination, for tests/test_render.py.

Every scene is a diffuse plane z = 0 (reflectance RHO, one-sided, normal +z) lit by area
lights above it, seen by a camera at height 0.5 looking straight down with a narrow field of
view, so that all pixels see (nearly) the same point near the origin. The expected pixel
values are the closed forms evaluated at the points each pixel sees, averaged over a
sub-pixel grid (box filter), so the tiny footprint is accounted for exactly.

- Lambertian plane: L_out(x) = RHO / pi * E(x).
- Rectangle parallel to the plane, facing it, at height c over the rectangle
  [x0, x1] x [y0, y1] (relative to x): E = pi L F with the point-to-rectangle form factor
  F = sum over corners of +-G(X, Y), G(X, Y) = (X/sqrt(1+X^2) atan(Y/sqrt(1+X^2)) +
  Y/sqrt(1+Y^2) atan(X/sqrt(1+Y^2))) / (2 pi), X = x/c, Y = y/c (odd in X and Y).
- Sphere fully above the horizon, centre at distance d, angle phi between the normal and
  the direction to the centre: E = pi L (r/d)^2 cos(phi)  (= pi L sin^2(theta) cos(phi)).
"""

import dataclasses

import numpy as np

from jaxmis.geometry import PerspectiveCamera, compose, look_at, rectangle, rotate, scale, translate
from jaxmis.render import bsdf as B
from jaxmis.render.scene import AreaEmitter, Scene, Sensor, Shape

RHO = 0.5
WIDTH = HEIGHT = 8  # 64 pixels: every render of the diffuse scenes uses the same tile
FOV = 1.0  # degrees; footprint ~ 0.009 wide at height 0.5
CAMERA = look_at([0, 0, 0.5], [0, 0, 0], [0, 1, 0])

# (center, half sizes (hx, hy), radiance): parallel to the plane, facing down. Different
# powers (L * area: 2.4, 0.48, 0.1) with the most powerful light the brightest seen from
# the origin, so power-proportional selection should beat uniform selection. No light
# occludes another as seen from the footprint.
RECT_LIGHTS = (
    ((0.0, 0.0, 1.0), (0.3, 0.2), 10.0),
    ((1.2, 0.0, 1.5), (0.4, 0.3), 1.0),
    ((-0.8, 0.9, 0.8), (0.2, 0.25), 0.5),
)
# Lights seen at grazing angles (elevation ~ 6-10 degrees): same scene structure as
# RECT_LIGHTS (so the same compiled kernels), a hard case for shadow-ray offsets.
GRAZING_LIGHTS = (
    ((2.0, 0.0, 0.2), (0.2, 0.2), 1.0),
    ((0.0, -2.0, 0.3), (0.3, 0.15), 2.0),
    ((-1.5, 1.5, 0.35), (0.25, 0.25), 4.0),
)
SPHERE_LIGHT = ((0.3, -0.2, 1.2), 0.4, 3.0)  # center, radius, radiance


def plane(material=None) -> Shape:
    return Shape(material if material is not None else B.diffuse(RHO),
                 mesh=rectangle(scale(10)), rectangle=True, name="plane")


LIGHT_MATERIAL = B.diffuse(0.0)


def rect_light(center, half, radiance) -> Shape:
    m = compose(scale([half[0], half[1], 1.0]), rotate([1, 0, 0], 180), translate(center))
    return Shape(LIGHT_MATERIAL, mesh=rectangle(m), rectangle=True,
                 emitter=AreaEmitter(radiance), name=f"light{center}")


def sensor(to_world=CAMERA, spp=16) -> Sensor:
    return Sensor(to_world, fov=FOV, width=WIDTH, height=HEIGHT, spp=spp)


def rect_scene(lights=RECT_LIGHTS, plane_material=None, to_world=CAMERA) -> Scene:
    shapes = (plane(plane_material),) + tuple(rect_light(*li) for li in lights)
    return Scene("rects", sensor(to_world), shapes)


def sphere_scene() -> Scene:
    center, radius, radiance = SPHERE_LIGHT
    light = Shape(LIGHT_MATERIAL, sphere=(center, radius), emitter=AreaEmitter(radiance),
                  name="sphere light")
    return Scene("sphere", sensor(), (plane(), light))


# -- closed forms ---------------------------------------------------------------------------


def _g(X, Y):
    sx, sy = np.sqrt(1 + X * X), np.sqrt(1 + Y * Y)
    return (X / sx * np.arctan(Y / sx) + Y / sy * np.arctan(X / sy)) / (2 * np.pi)


def rect_form_factor(p, center, half):
    """Form factor from points `p` [..., 3] on the plane (normal +z) to a facing rectangle
    parallel to it."""
    c = center[2] - p[..., 2]
    x0, x1 = center[0] - half[0] - p[..., 0], center[0] + half[0] - p[..., 0]
    y0, y1 = center[1] - half[1] - p[..., 1], center[1] + half[1] - p[..., 1]
    return (_g(x1 / c, y1 / c) - _g(x0 / c, y1 / c) - _g(x1 / c, y0 / c) + _g(x0 / c, y0 / c))


def rect_radiance(p, lights=RECT_LIGHTS):
    return sum(RHO * L * rect_form_factor(p, c, h) for c, h, L in lights)


def sphere_radiance(p, light=SPHERE_LIGHT):
    center, r, L = light
    v = np.asarray(center) - p
    d = np.linalg.norm(v, axis=-1)
    assert np.all(v[..., 2] > r), "closed form needs the sphere fully above the horizon"
    return RHO * L * (r / d) ** 2 * (v[..., 2] / d)


def footprint(to_world=CAMERA, sub=16):
    """Points on z = 0 seen through a sub x sub grid in every pixel: [H * W, sub^2, 3]."""
    cam = PerspectiveCamera(WIDTH, HEIGHT, FOV, "x", to_world)
    g = (np.arange(sub) + 0.5) / sub
    jitter = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    n = WIDTH * HEIGHT
    pix = np.repeat(np.arange(n), len(jitter))
    o, d = (np.asarray(a, np.float64) for a in cam.generate_rays(pix, np.tile(jitter, (n, 1))))
    t = -o[:, 2] / d[:, 2]
    return (o + t[:, None] * d).reshape(n, len(jitter), 3)


def expected_image(radiance_fn, **kw) -> np.ndarray:
    """Per-pixel expected value [H, W] (grey: the same in every channel)."""
    return radiance_fn(footprint(**kw)).mean(axis=1).reshape(HEIGHT, WIDTH)


def dark_scene():
    """The three closed-form lights and a fourth, above the plane, facing up."""
    base = rect_scene()
    away = Shape(LIGHT_MATERIAL, mesh=rectangle(compose(scale([0.3, 0.3, 1.0]),
                                                        translate((0.0, -1.5, 0.5)))),
                 rectangle=True, emitter=AreaEmitter(50.0), name="away")
    return dataclasses.replace(base, shapes=base.shapes + (away,))

"""Built-in test scenes, made entirely in code (no files).

- `veach`: Veach's multiple-importance-sampling test (Veach & Guibas 1995): four glossy plates
  of increasing roughness lit by four sphere lights of very different size and equal power.
- `tilted`: one large rectangle light just above diffuse boxes and panels of many
  orientations, some nearly perpendicular to the light (where spherical and parallel
  sampling of the rectangle differ most).
- `many-lights`: a closed room lit by a dozen lights (small spheres and rectangles) whose
  power spans about three orders of magnitude, for light-selection studies.
- `boards`: sixteen diffuse boards of every tilt from 0° to 90° facing one rectangle light,
  each seeing all of it above its tangent plane, hardly shadowing each other: the case where
  spherical + parallel sampling spans the diffuse integrand (38 triangles: in-kernel).
- `boards-horizon`: a larger light close above boards of many tilts and azimuths, cut by most
  boards' tangent planes (where that span breaks down).
- `room`: a closed room lit through a large window-sized light on one wall, with a table,
  two chairs, a shelf and boxes casting shadows and penumbrae (Embree).

Use `builtin_scene(name, width=..., height=..., spp=...)`, or the factories in
`BUILTIN_SCENES` (each takes `width`, `height`, `spp` keywords). All cameras use
`fov_axis="x"`, so a non-square override keeps the horizontal framing.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..geometry.mesh import cube, merge, rectangle
from ..geometry.transform import compose, look_at, rotate, scale, translate
from .bsdf import diffuse, rough_conductor, rough_plastic, two_sided
from .scene import AreaEmitter, Scene, Sensor, Shape

__all__ = ["BUILTIN_SCENES", "boards", "boards_horizon", "builtin_scene", "many_lights", "room",
           "tilted", "veach"]

_X, _Y, _Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)


def _sensor(origin, target, fov, width, height, spp, up=_Y) -> Sensor:
    return Sensor(to_world=look_at(origin, target, up), fov=float(fov), fov_axis="x",
                  width=int(width), height=int(height), spp=int(spp))


def _rect(name, material, *transforms, emitter=None) -> Shape:
    return Shape(material=material, mesh=rectangle(compose(*transforms)), rectangle=True,
                 emitter=emitter, name=name)


def _box(name, material, *transforms) -> Shape:
    return Shape(material=material, mesh=cube(compose(*transforms)), name=name)


# ---------------------------------------------------------------------------------------
# veach
# ---------------------------------------------------------------------------------------

#: Sphere-light radii of the Veach scene, left to right.
VEACH_RADII = (0.03, 0.1, 0.3, 0.9)
#: Plate roughness (GGX alpha), from the far (top) plate to the near (bottom) one.
VEACH_ALPHAS = (0.005, 0.02, 0.05, 0.1)

_VEACH_CAMERA = np.array([0.0, 2.0, 15.0])
_VEACH_LIGHT_Y, _VEACH_LIGHT_Z = 2.5, 0.0
# plate centres (y, z), far/top first, as in Veach's figure
_VEACH_PLATES = ((-1.35, 1.4), (-1.95, 3.0), (-2.55, 4.6), (-3.15, 6.2))


def veach(width: int = 256, height: int = 256, spp: int = 16) -> Scene:
    """Veach's MIS scene.

    Four 8 × 1.1 glossy plates (rough conductors, GGX, perfect-mirror Fresnel, alpha
    `VEACH_ALPHAS` from the top plate down) rising in steps away from the camera (centres
    `_VEACH_PLATES`), each tilted (6° to 28° from horizontal) so that its mirror direction at
    the centre takes the camera ray to the middle of the light row; every plate shows the
    mirror images of all four lights unoccluded. Four sphere lights at x = -3.75, -1.25,
    1.25, 3.75 (y = 2.5, z = 0) with radii `VEACH_RADII` and grey radiance `1 / r²`
    (1111.1, 100, 11.1, 1.23), so every light emits the same power `4 π² r² L = 4 π²`. A
    dark diffuse (0.12) floor (y = -4) and back wall (z = -4). Camera at (0, 2, 15) looking at
    (0, -1.1, 2.5), horizontal fov 40°.
    """
    light_c = np.array([0.0, _VEACH_LIGHT_Y, _VEACH_LIGHT_Z])
    shapes = []
    for i, ((y, z), alpha) in enumerate(zip(_VEACH_PLATES, VEACH_ALPHAS)):
        p = np.array([0.0, y, z])
        to_cam = _VEACH_CAMERA - p
        to_light = light_c - p
        n = to_cam / np.linalg.norm(to_cam) + to_light / np.linalg.norm(to_light)
        n /= np.linalg.norm(n)
        tilt = np.degrees(np.arctan2(-n[1], n[2]))  # rotate(x, t) maps +z to (0, -sin t, cos t)
        shapes.append(_rect(f"plate{i + 1}", rough_conductor(alpha=alpha),
                            scale((4.0, 0.55, 1.0)), rotate(_X, tilt), translate(p)))
    shapes.append(_rect("floor", diffuse(0.12), scale(12.0), rotate(_X, -90.0),
                        translate((0.0, -4.0, 4.0))))
    shapes.append(_rect("backwall", diffuse(0.12), scale(12.0), translate((0.0, 4.0, -4.0))))
    for x, r in zip((-3.75, -1.25, 1.25, 3.75), VEACH_RADII):
        shapes.append(Shape(material=diffuse(0.0), sphere=((x, _VEACH_LIGHT_Y, _VEACH_LIGHT_Z), r),
                            emitter=AreaEmitter(1.0 / r**2), name=f"light_r{r:g}"))
    sensor = _sensor(_VEACH_CAMERA, (0.0, -1.1, 2.5), 40.0, width, height, spp)
    return Scene("veach", sensor, tuple(shapes))


# ---------------------------------------------------------------------------------------
# tilted
# ---------------------------------------------------------------------------------------

_TILTED_LIGHT_Y = 1.8


def _resting(name, material, *transforms) -> Shape:
    """A cube under `transforms`, then lifted so its lowest corner touches the floor y = 0."""
    m = compose(*transforms)
    return _box(name, material, m, translate((0.0, -cube(m).vertices[:, 1].min(), 0.0)))


def _panel(half_w, half_h, *transforms):
    """Transforms for a rectangle standing on its lower edge at the origin (before
    `transforms`): x ∈ [-half_w, half_w], y ∈ [0, 2 half_h], normal +z."""
    return (scale((half_w, half_h, 1.0)), translate((0.0, half_h, 0.0)), *transforms)


def tilted(width: int = 256, height: int = 256, spp: int = 16) -> Scene:
    """A large rectangle light close above diffuse surfaces of many orientations.

    Light: a 4.4 × 3.2 rectangle (x ∈ [-2.2, 2.2], z ∈ [-1.6, 1.6]) at y = 1.8 facing down,
    radiance (4, 3.8, 3.4). Below it, on a diffuse floor (y = 0, 16 × 16, reflectance 0.5) in
    front of a back wall (z = -3, 0.5): five diffuse cubes of half size 0.22-0.3 (axis-aligned
    but turned, resting on an edge, on a corner, tilted, and a pillar whose top is 0.12 below
    the light) and five two-sided diffuse panels standing at 90° (perpendicular to the light),
    88°, 80°, 60° and 20° from the horizontal; the tops of the 88° and 80° panels come within
    about 0.1 of the light plane. Camera at (0, 1.65, 4.3), just below the light, looking at
    (0, 0.1, -0.2), horizontal fov 58°.
    """
    grey, warm, cool = diffuse(0.5), diffuse((0.7, 0.5, 0.3)), diffuse((0.3, 0.45, 0.7))
    ly = _TILTED_LIGHT_Y
    corner_up = rotate((-1.0, 0.0, 1.0), np.degrees(np.arccos(1 / np.sqrt(3))))  # (1,1,1) -> +y
    shapes = [
        _rect("floor", diffuse(0.5), scale(8.0), rotate(_X, -90.0)),
        _rect("backwall", diffuse(0.5), scale((8.0, 3.0, 1.0)), translate((0.0, 3.0, -3.0))),
        _resting("cube_flat", grey, scale(0.3), rotate(_Y, 20.0), translate((-1.55, 0.0, 0.75))),
        _resting("cube_edge", warm, scale(0.28), rotate(_Z, 45.0), rotate(_Y, -30.0),
                 translate((-0.55, 0.0, 1.1))),
        _resting("cube_corner", cool, scale(0.25), corner_up, rotate(_Y, 15.0),
                 translate((1.5, 0.0, 1.15))),
        _resting("cube_tilted", warm, scale(0.3), rotate(_X, 25.0), rotate(_Z, 12.0),
                 translate((-0.1, 0.0, -0.55))),
        _box("cube_pillar", grey, scale((0.22, (ly - 0.12) / 2, 0.22)), rotate(_Y, 35.0),
             translate((1.65, (ly - 0.12) / 2, -0.7))),
        _rect("panel_90", two_sided(grey), *_panel(0.5, 0.8, rotate(_Y, -60.0),
                                                  translate((-2.0, 0.0, -0.6)))),
        _rect("panel_88", two_sided(warm), *_panel(0.35, 0.85, rotate(_X, -2.0), rotate(_Y, 75.0),
                                                  translate((2.0, 0.0, 0.15)))),
        _rect("panel_80", two_sided(cool), *_panel(0.45, 0.86, rotate(_X, -10.0), rotate(_Y, 30.0),
                                                  translate((-1.15, 0.0, -1.0)))),
        _rect("panel_60", two_sided(grey), *_panel(0.5, 0.7, rotate(_X, 30.0), rotate(_Y, -20.0),
                                                  translate((0.75, 0.0, -1.55)))),
        _rect("panel_20", two_sided(cool), *_panel(0.45, 0.6, rotate(_X, -70.0), rotate(_Y, 10.0),
                                                  translate((0.45, 0.0, 1.55)))),
        _rect("light", diffuse(0.0), scale((2.2, 1.6, 1.0)), rotate(_X, 90.0),
              translate((0.0, ly, 0.0)), emitter=AreaEmitter((4.0, 3.8, 3.4))),
    ]
    sensor = _sensor((0.0, 1.65, 4.3), (0.0, 0.1, -0.2), 58.0, width, height, spp)
    return Scene("tilted", sensor, tuple(shapes))


# ---------------------------------------------------------------------------------------
# many-lights
# ---------------------------------------------------------------------------------------

# (centre, radius, radiance) of the sphere lights; radiance 0.2 ... 2000
_ROOM_SPHERES = (
    ((-2.6, 3.2, -2.5), 0.06, (2000.0, 1700.0, 1300.0)),
    ((2.7, 3.3, -2.7), 0.05, (600.0, 900.0, 1500.0)),
    ((-0.6, 0.35, 1.6), 0.04, (1200.0, 400.0, 150.0)),
    ((1.2, 1.6, -1.2), 0.10, (60.0, 60.0, 60.0)),
    ((-1.6, 1.3, -0.4), 0.08, (30.0, 80.0, 30.0)),
    ((2.4, 0.6, 1.8), 0.15, (8.0, 6.0, 4.0)),
    ((0.0, 2.6, 0.4), 0.20, (3.0, 3.0, 3.5)),
    ((-2.8, 2.0, 1.2), 0.25, (0.2, 0.25, 0.4)),
)


def many_lights(width: int = 256, height: int = 256, spp: int = 16) -> Scene:
    """A room lit by twelve lights of very different power.

    Room x ∈ [-3.5, 3.5], y ∈ [0, 4], z ∈ [-3.5, 3.5], walls facing inwards: floor 0.6,
    ceiling 0.7, back and front walls 0.6, red left wall (0.6, 0.15, 0.1), green right wall
    (0.15, 0.5, 0.15) (all diffuse). Objects: a rough-plastic sphere (blue base, alpha 0.15),
    a rough-plastic box (orange base, alpha 0.05) and a diffuse box. Lights: eight sphere
    lights of radius 0.04 ... 0.25 and radiance 0.2 ... 2000 (`_ROOM_SPHERES`) and four
    rectangles: two 0.6 × 0.6 ceiling panels (radiance 20 and 2, facing down), a 1.6 × 0.3
    strip on the back wall (radiance 5, facing the room) and a 0.3 × 0.3 tile on the right
    wall (radiance 100). Camera at (0, 1.8, 3.3) looking at (0, 1.3, -1), horizontal fov 70°.
    """
    h, w = 4.0, 3.5
    shapes = [
        _rect("floor", diffuse(0.6), scale(w), rotate(_X, -90.0)),
        _rect("ceiling", diffuse(0.7), scale(w), rotate(_X, 90.0), translate((0.0, h, 0.0))),
        _rect("backwall", diffuse(0.6), scale((w, h / 2, 1.0)), translate((0.0, h / 2, -w))),
        _rect("frontwall", diffuse(0.6), scale((w, h / 2, 1.0)), rotate(_Y, 180.0),
              translate((0.0, h / 2, w))),
        _rect("leftwall", diffuse((0.6, 0.15, 0.1)), scale((w, h / 2, 1.0)), rotate(_Y, 90.0),
              translate((-w, h / 2, 0.0))),
        _rect("rightwall", diffuse((0.15, 0.5, 0.15)), scale((w, h / 2, 1.0)),
              rotate(_Y, -90.0), translate((w, h / 2, 0.0))),
        Shape(material=rough_plastic((0.1, 0.2, 0.6), alpha=0.15), sphere=((-1.1, 0.6, -0.9), 0.6),
              name="plastic_sphere"),
        _box("plastic_box", rough_plastic((0.8, 0.4, 0.1), alpha=0.05), scale((0.45, 0.7, 0.45)),
             rotate(_Y, 25.0), translate((1.3, 0.7, -1.9))),
        _box("diffuse_box", diffuse(0.55), scale((0.5, 0.3, 0.4)), rotate(_Y, -15.0),
             translate((0.6, 0.3, 0.4))),
    ]
    for i, (c, r, rad) in enumerate(_ROOM_SPHERES):
        shapes.append(Shape(material=diffuse(0.0), sphere=(c, r), emitter=AreaEmitter(rad),
                            name=f"sphere_light{i}"))
    off = 1e-3  # lights sit just in front of the surface they are mounted on
    shapes += [
        _rect("ceiling_light_a", diffuse(0.0), scale(0.3), rotate(_X, 90.0),
              translate((-1.2, h - off, 1.0)), emitter=AreaEmitter((20.0, 19.0, 17.0))),
        _rect("ceiling_light_b", diffuse(0.0), scale(0.3), rotate(_X, 90.0),
              translate((1.5, h - off, -1.6)), emitter=AreaEmitter((2.0, 2.0, 2.4))),
        _rect("wall_strip", diffuse(0.0), scale((0.8, 0.15, 1.0)),
              translate((0.2, 2.8, -w + off)), emitter=AreaEmitter((5.0, 4.0, 3.0))),
        _rect("wall_tile", diffuse(0.0), scale(0.15), rotate(_Y, -90.0),
              translate((w - off, 1.2, -0.8)), emitter=AreaEmitter((100.0, 50.0, 100.0))),
    ]
    sensor = _sensor((0.0, 1.8, 3.3), (0.0, 1.3, -1.0), 70.0, width, height, spp)
    return Scene("many-lights", sensor, tuple(shapes))


# ---------------------------------------------------------------------------------------
# boards
# ---------------------------------------------------------------------------------------

# Boards facing the light: centres (x, y, z), rows rising with their distance from the light
# (like seats of a stand, so that nearer boards do not shadow farther ones); each tilt goes to
# the board whose direction to the light's centre is that far from the vertical (nearest
# first), tipped towards the light's axis and turned sideways by the given azimuth offset.
_FACING_CENTRES = tuple((x, 0.45 + 0.3 * row, z) for row, z in enumerate((-0.5, -1.2, -1.9, -2.6))
                        for x in (-1.5, -0.5, 0.5, 1.5))
_FACING_TILTS = (0, 8, 15, 22, 30, 35, 40, 45, 55, 60, 70, 80, 84, 87, 89, 90)
_FACING_TURNS = (0, 30, -30, 20, -20, 35, -35, 10, -10, 25, -25, 15, -15, 30, -30, 0)
_FACING_LIGHT_Y = 2.0


def boards(width: int = 256, height: int = 256, spp: int = 16) -> Scene:
    """Diffuse boards of every tilt from 0° to 90° facing one rectangle light, each seeing the
    whole light above its tangent plane, almost unoccluded: the supplement's case, where
    spherical (∝ 1) and parallel (∝ cos⁻³θ) densities together span the integrand ∝ cos θ.

    Light: a 1.2 × 1.2 square (x, z ∈ [-0.6, 0.6]) at y = 2 facing down, radiance
    (8, 7.6, 6.8); seen from the board centres it spans 30°-53°. Boards: sixteen two-sided
    diffuse 0.68 × 0.47 rectangles with centres on a 4 × 4 grid (x ∈ {-1.5, -0.5, 0.5, 1.5},
    z ∈ {-0.5, -1.2, -1.9, -2.6}; rows at y = 0.45, 0.75, 1.05, 1.35), tilted 0°, 8°, ...,
    89°, 90° from the horizontal (`_FACING_TILTS`): the larger tilts go to the boards farther
    from the light's axis, so every light corner is at least 40° above every board's tangent
    plane; each tilted normal points towards the axis, turned sideways by up to 35°
    (`_FACING_TURNS`). Reflectance grey 0.5, warm (0.7, 0.5, 0.3) or cool (0.3, 0.45, 0.7) in
    turn. Nothing else: a floor or a wall would lie in the boards' shadows, and its penumbrae
    (occlusion, which no weighting of these techniques spans) would dominate the error.
    Camera at (0, 1.7, 2.2) looking at (0, 0.5, -1.5), horizontal fov 50°: the boards fill
    about 30% of the view, the light's edge shows at the top. 34 triangles (in-kernel intersection).
    """
    colours = (diffuse(0.5), diffuse((0.7, 0.5, 0.3)), diffuse((0.3, 0.45, 0.7)))
    shapes = []
    order = sorted(range(len(_FACING_CENTRES)), key=lambda i: (np.arctan2(
        np.hypot(_FACING_CENTRES[i][0], _FACING_CENTRES[i][2]),
        _FACING_LIGHT_Y - _FACING_CENTRES[i][1]), i))
    for rank, i in enumerate(order):
        x, y, z = _FACING_CENTRES[i]
        tilt, azimuth = _FACING_TILTS[rank], np.degrees(np.arctan2(-x, -z)) + _FACING_TURNS[rank]
        # rotate(x, -90) lays the board flat facing up; rotate(x, tilt) tips its normal to +z
        shapes.append(_rect(f"board{rank:02d}_tilt{tilt:g}", two_sided(colours[rank % 3]),
                            scale((0.34, 0.235, 1.0)), rotate(_X, tilt - 90.0),
                            rotate(_Y, azimuth), translate((x, y, z))))
    shapes.append(_rect("light", diffuse(0.0), scale((0.6, 0.6, 1.0)), rotate(_X, 90.0),
                        translate((0.0, _FACING_LIGHT_Y, 0.0)),
                        emitter=AreaEmitter((8.0, 7.6, 6.8))))
    sensor = _sensor((0.0, 1.7, 2.2), (0.0, 0.5, -1.5), 50.0, width, height, spp)
    return Scene("boards", sensor, tuple(shapes))


# (tilt from the horizontal and azimuth of the tilted normal in degrees, centre (x, z)) of
# each board: a 4 x 4 grid of pitch 0.9 under the light
_HORIZON_BOARDS = (
    (0.0, 0.0, (-1.35, -1.35)), (89.0, 20.0, (-0.45, -1.35)),
    (45.0, 300.0, (0.45, -1.35)), (70.0, 250.0, (1.35, -1.35)),
    (15.0, 160.0, (-1.35, -0.45)), (80.0, 110.0, (-0.45, -0.45)),
    (30.0, 60.0, (0.45, -0.45)), (87.0, 200.0, (1.35, -0.45)),
    (60.0, 330.0, (-1.35, 0.45)), (8.0, 140.0, (-0.45, 0.45)),
    (84.0, 45.0, (0.45, 0.45)), (35.0, 230.0, (1.35, 0.45)),
    (90.0, 95.0, (-1.35, 1.35)), (55.0, 120.0, (-0.45, 1.35)),
    (40.0, 20.0, (0.45, 1.35)), (22.0, 270.0, (1.35, 1.35)),
)


def boards_horizon(width: int = 256, height: int = 256, spp: int = 16) -> Scene:
    """Diffuse boards of many orientations under one large rectangle light, almost unoccluded,
    most of them cutting the light with their tangent plane (the case where spherical +
    parallel sampling no longer spans the diffuse integrand: see `boards`).

    Light: a 3.2 × 3.2 square (x, z ∈ [-1.6, 1.6]) at y = 1.6 facing down, radiance
    (3, 2.85, 2.55), 1 above the board centres: seen from them it spans 85°-113° along x.
    Boards: sixteen two-sided diffuse 0.68 × 0.47 rectangles floating on a 4 × 4 grid of
    pitch 0.9 (centres x, z ∈ {-1.35, -0.45, 0.45, 1.35}, all at y = 0.6), tilted 0°
    (parallel to the light), 8°, 15°, 22°, 30°, 35°, 40°, 45°, 55°, 60°, 70°, 80°, 84°,
    87°, 89° and 90° (perpendicular) from the horizontal, their normals turned to azimuths
    all around (`_HORIZON_BOARDS`), reflectance grey 0.5, warm (0.7, 0.5, 0.3) or cool (0.3, 0.45,
    0.7) in turn. At one height they hardly shadow each other: a point on a board sees on
    average 98.7% of the light (at least 95%). A diffuse floor (y = 0, 20 × 20, 0.4) and a
    back wall just behind the light's edge (z = -2, 20 × 4, 0.4; perpendicular to the light).
    Camera at (0, 1.5, 2.6), just below the light plane, looking 28° down at (0, 0.33, 0.39),
    horizontal fov 60°: boards and floor, and the light only as a thin strip seen edge-on at
    the top (1.5% of the pixels). 38 triangles (in-kernel intersection).
    """
    colours = (diffuse(0.5), diffuse((0.7, 0.5, 0.3)), diffuse((0.3, 0.45, 0.7)))
    shapes = [
        _rect("floor", diffuse(0.4), scale(10.0), rotate(_X, -90.0)),
        _rect("backwall", diffuse(0.4), scale((10.0, 2.0, 1.0)), translate((0.0, 2.0, -2.0))),
    ]
    for i, (tilt, azimuth, (x, z)) in enumerate(_HORIZON_BOARDS):
        # rotate(x, -90) lays the board flat facing up; rotate(x, tilt) tips its normal to +z
        shapes.append(_rect(f"board{i:02d}_tilt{tilt:g}", two_sided(colours[i % 3]),
                            scale((0.34, 0.235, 1.0)), rotate(_X, tilt - 90.0),
                            rotate(_Y, azimuth), translate((x, 0.6, z))))
    shapes.append(_rect("light", diffuse(0.0), scale((1.6, 1.6, 1.0)), rotate(_X, 90.0),
                        translate((0.0, 1.6, 0.0)), emitter=AreaEmitter((3.0, 2.85, 2.55))))
    sensor = _sensor((0.0, 1.5, 2.6), (0.0, 0.33, 0.39), 60.0, width, height, spp)
    return Scene("boards-horizon", sensor, tuple(shapes))


# ---------------------------------------------------------------------------------------
# room
# ---------------------------------------------------------------------------------------


def _boxes(*boxes, turn: float = 0.0, at=(0.0, 0.0, 0.0)):
    """One mesh of boxes given as (half sizes, centre), turned by `turn` degrees about the
    vertical and moved to `at`."""
    return merge([cube(compose(scale(h), translate(c), rotate(_Y, turn), translate(at)))
                  for h, c in boxes])[0]


def _chair():
    """A chair at the origin facing -z: seat 0.44 × 0.44 at 0.45 high, four legs, back."""
    legs = [((0.02, 0.21, 0.02), (x, 0.21, z)) for x in (-0.19, 0.19) for z in (-0.19, 0.19)]
    return [((0.22, 0.025, 0.22), (0.0, 0.445, 0.0)), *legs,
            ((0.22, 0.25, 0.02), (0.0, 0.72, 0.2))]


def room(width: int = 256, height: int = 256, spp: int = 16) -> Scene:
    """A furnished room lit through a window-sized light on one wall.

    Room x, z ∈ [-3, 3], y ∈ [0, 2.8], walls facing inwards (diffuse): floor (0.55, 0.45,
    0.35), ceiling 0.75, the other walls 0.6. Light: a 2.4 × 1.8 rectangle on the left wall
    (x = -3 + 1e-3, z ∈ [-1.5, 0.9], y ∈ [0.5, 2.3]) facing +x, radiance (12, 11.4, 10),
    perpendicular to the floor. Furniture (diffuse boxes, each piece one mesh): a table (top
    1.6 × 1.0 × 0.05 at 0.72-0.77 high over x ∈ [-2.1, -0.5], z ∈ [-0.7, 0.3], 0.9 to 2.5
    from the window; four 0.06-square legs), a chair on either side of it (seat 0.44 square
    at 0.45 high, four legs, back up to 0.97), a shelf against the back wall (1.2 wide, 0.36
    deep, 1.8 high: two sides and four boards, centre x = 0.3), a box on the floor by the
    window, one on the table and one on the shelf. The table and chairs cast shadows with
    wide penumbrae across the floor. Camera at (2, 1.55, 2.2) looking at (-1.3, 0.55, -0.5),
    horizontal fov 62°; the window fills about a tenth of the view. 326 triangles (Embree).
    """
    w, h, off = 3.0, 2.8, 1e-3
    wall = diffuse(0.6)
    wood, fabric = diffuse((0.55, 0.35, 0.2)), diffuse((0.25, 0.35, 0.55))
    table = [((0.8, 0.025, 0.5), (0.0, 0.745, 0.0))] + [
        ((0.03, 0.36, 0.03), (x, 0.36, z)) for x in (-0.74, 0.74) for z in (-0.44, 0.44)]
    shelf = [((0.015, 0.9, 0.18), (x, 0.9, 0.0)) for x in (-0.6, 0.6)] + [
        ((0.585, 0.015, 0.18), (0.0, y, 0.0)) for y in (0.015, 0.6, 1.2, 1.785)]
    shapes = [
        _rect("floor", diffuse((0.55, 0.45, 0.35)), scale(w), rotate(_X, -90.0)),
        _rect("ceiling", diffuse(0.75), scale(w), rotate(_X, 90.0), translate((0.0, h, 0.0))),
        _rect("backwall", wall, scale((w, h / 2, 1.0)), translate((0.0, h / 2, -w))),
        _rect("frontwall", wall, scale((w, h / 2, 1.0)), rotate(_Y, 180.0),
              translate((0.0, h / 2, w))),
        _rect("leftwall", wall, scale((w, h / 2, 1.0)), rotate(_Y, 90.0),
              translate((-w, h / 2, 0.0))),
        _rect("rightwall", wall, scale((w, h / 2, 1.0)), rotate(_Y, -90.0),
              translate((w, h / 2, 0.0))),
        Shape(material=wood, mesh=_boxes(*table, at=(-1.3, 0.0, -0.2)), name="table"),
        Shape(material=fabric, mesh=_boxes(*_chair(), turn=180.0, at=(-1.4, 0.0, 0.55)),
              name="chair_front"),
        Shape(material=fabric, mesh=_boxes(*_chair(), turn=-15.0, at=(-1.2, 0.0, -0.95)),
              name="chair_back"),
        Shape(material=wood, mesh=_boxes(*shelf, at=(0.3, 0.0, -w + 0.19)), name="shelf"),
        Shape(material=diffuse(0.5), mesh=_boxes(((0.3, 0.25, 0.25), (0.0, 0.25, 0.0)),
                                                 turn=20.0, at=(-2.2, 0.0, 1.6)),
              name="box_floor"),
        Shape(material=diffuse((0.7, 0.2, 0.15)), mesh=_boxes(
            ((0.15, 0.1, 0.1), (0.0, 0.87, 0.0)), turn=30.0, at=(-1.05, 0.0, -0.3)),
              name="box_table"),
        Shape(material=diffuse((0.2, 0.5, 0.25)), mesh=_boxes(
            ((0.12, 0.12, 0.12), (0.0, 0.735, 0.0)), turn=10.0, at=(0.05, 0.0, -w + 0.19)),
              name="box_shelf"),
        _rect("window", diffuse(0.0), scale((1.2, 0.9, 1.0)), rotate(_Y, 90.0),
              translate((-w + off, 1.4, -0.3)), emitter=AreaEmitter((12.0, 11.4, 10.0))),
    ]
    sensor = _sensor((2.0, 1.55, 2.2), (-1.3, 0.55, -0.5), 62.0, width, height, spp)
    return Scene("room", sensor, tuple(shapes))


# ---------------------------------------------------------------------------------------

BUILTIN_SCENES: dict[str, Callable[..., Scene]] = {
    "veach": veach,
    "tilted": tilted,
    "many-lights": many_lights,
    "boards": boards,
    "boards-horizon": boards_horizon,
    "room": room,
}


def builtin_scene(name: str, *, width: int | None = None, height: int | None = None,
                  spp: int | None = None) -> Scene:
    """The built-in scene `name` (see `BUILTIN_SCENES`), optionally at another resolution or
    sample count (`None` keeps the scene's default, 256 × 256 at 16 spp).

    **Raises:** `ValueError` naming the available scenes if `name` is unknown, or if an
    override is not a positive integer.
    """
    try:
        factory = BUILTIN_SCENES[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown built-in scene {name!r}; available: "
                         f"{', '.join(sorted(BUILTIN_SCENES))}") from None
    kwargs = {}
    for key, value in (("width", width), ("height", height), ("spp", spp)):
        if value is None:
            continue
        if isinstance(value, bool) or int(value) != value or int(value) < 1:
            raise ValueError(f"builtin_scene: {key} must be a positive integer, got {value!r}")
        kwargs[key] = int(value)
    return factory(**kwargs)

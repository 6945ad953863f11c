"""Interpret a parsed Mitsuba scene (`_xml.Plugin` tree) as a jaxmis `Scene`.

The rule: what jaxmis cannot render as Mitsuba 3 would raises `SceneFileError`; what it
ignores or approximates warns `SceneFileWarning`; both name `file:line`. Defaults are
Mitsuba 3's (also for 0.5 files, as Mitsuba 3 reads them).

**Sensor.** `perspective` only: `fov` + `fov_axis` (x, y, diagonal, smaller, larger) or a
35 mm `focal_length` (default `50mm`, a diagonal fov), `to_world` (no scale).
`principal_point_offset_*` ≠ 0 is an error. Film `hdrfilm` (`ldrfilm`: warning, jaxmis
outputs linear radiance): `width`/`height` (default 768×576); crop windows are errors.
`rfilter`: `box`, or `gaussian` (`stddev`, default 0.5 pixel; also without an `rfilter`, as
Mitsuba's default) by filter importance sampling (`geometry.camera`); any other warns and is
replaced by a box. Any sampler type: `sample_count` (default 4) becomes `Sensor.spp`; jaxmis
draws independent samples, so a stratified or low-discrepancy sampler (`stratified`,
`multijitter`, `orthogonal`, `ldsampler`) warns: the same expected image, the noise of
`independent` (Mitsuba's with such a sampler can be far lower at equal spp).

**Shapes.** `rectangle` (`Shape.rectangle=True`), `cube`, `disk` (a 64-segment fan), `sphere`
(`center`, `radius`, `to_world` of rotation, uniform scale and translation), `obj`/`ply`
(`filename` found by Mitsuba's resolver, see `load_scene`; without `face_normals=true` a
warning, since Mitsuba
would shade with smooth vertex normals), `flip_normals` (not on spheres). Without a BSDF:
Mitsuba's default, diffuse 0.5, or black on area lights.

**BSDFs** (`jaxmis.render.bsdf`):
- `diffuse` → `diffuse(reflectance)`; `twosided` with one nested BSDF → `two_sided(m)`.
- `roughconductor` → `rough_conductor`: `distribution` beckmann (default) or ggx, `alpha` or
  `alpha_u`/`alpha_v`, `eta`/`k` as constants or a named `material` (`CONDUCTORS`, default
  `none`, a perfect mirror), `specular_reflectance`, `sample_visible`.
- `roughplastic` → `rough_plastic`: `distribution`, `alpha`, `int_ior`/`ext_ior` (numbers or
  `IORS` names), `diffuse_reflectance`, `specular_reflectance`, `sample_visible`;
  `nonlinear=true` is an error.
- `conductor`, `plastic` (smooth, delta lobes): the renderer has no delta BSDFs; warned and
  approximated by the rough version with `alpha = MIN_ALPHA` (1e-4).
- `null` on an area light: a black diffuse BSDF (warning; differs only where a light is seen
  through another). Elsewhere, and `dielectric`/`thindielectric`/`roughdielectric`: errors (no
  transmission in the renderer). Any other BSDF, and textures as parameters: errors.

**Emitters.** `area` inside a shape, or declared anywhere with an id that shapes reference
(`radiance`), `point` (`position` or `to_world`,
`intensity`, also `<spectrum type="blackbody">`). A uniform `<spectrum value="v">` as an
emitter's colour is an equal-energy spectrum, `v * UNIFORM_SPECTRUM_RGB`, as in Mitsuba's RGB
variants. `constant`, `envmap` and
the rest: errors.

**Spectra.** Wherever a colour is read, `<spectrum value="400:0.3, 500:0.6, ...">` and
`<spectrum filename="...">` are converted to RGB as Mitsuba 3's RGB variants convert them
(`_spectra`: CIE 1931, D65-weighted for non-emission values, reflectances clamped to [0, 1]
with a warning); tested against Mitsuba's own values (`tests/test_spectra.py`).

**Integrator.** jaxmis renders direct illumination, one sample of each technique per pass
(Mitsuba's `direct` with `emitter_samples = bsdf_samples = 1`), or paths: a file's `path`
integrator (`max_depth`, `rr_depth`) is kept as `Scene.integrator`, which a render follows
unless told otherwise (`RenderConfig.integrator`); a one-line warning says where the file's
integrator differs: other sample counts (the same expected image), other types, hidden
emitters.
"""

from __future__ import annotations

import math
import os

import numpy as np

from ..geometry import mesh as M
from ..geometry import transform as T
from ..render import bsdf as B
from ..render.scene import AreaEmitter, PathIntegrator, PointLight, Scene, Sensor, Shape
from . import _spectra as S
from ._tables import CONDUCTORS, IORS
from ._xml import (
    Loc,
    ParsedFile,
    Plugin,
    Prop,
    SceneFileError,
    fail,
    not_found,
    parse_file,
    resolve,
    warn,
)

__all__ = ["load_scene"]

SUPPORTED_BSDFS = ("diffuse", "twosided", "roughconductor", "conductor", "roughplastic",
                   "plastic", "null (on area lights only)")
SUPPORTED_SHAPES = ("rectangle", "cube", "disk", "sphere", "obj", "ply")
SUPPORTED_EMITTERS = ("area (inside a shape)", "point")
#: RGB of a uniform (equal-energy) emission spectrum of value 1 in Mitsuba 3.9.1's RGB
#: variants (read with `mi.traverse` of a point light with `intensity` = spectrum 1.0).
UNIFORM_SPECTRUM_RGB = (1.2047939, 0.948291, 0.9089161)
#: Film parameters that only choose the output file format: accepted silently.
_FILM_OUTPUT_ONLY = ("file_format", "component_format", "banner", "attach_log")
#: Largest colour value and coordinate: squared distances and products of colours must stay
#: finite in the renderer's float32.
MAX_MAGNITUDE = 1e18
MIN_AREA = 1e-30  # of an emitter's triangles and spheres: 1 / area must be finite in float32
MAX_SIDE = 65536  # film width and height
GAUSSIAN_STDDEV = 0.5  # Mitsuba's gaussian filter's default, in pixels
MAX_SPP = 2**31 - 1


class _Reader:
    """Typed access to one plugin's properties; warns about those never read."""

    def __init__(self, plugin: Plugin, parsed: ParsedFile, label: str | None = None):
        self.p = plugin
        self.parsed = parsed
        self.label = label or plugin.describe()
        self.used: set[str] = set()

    @property
    def loc(self) -> Loc:
        return self.p.loc

    def what(self) -> str:
        return self.label

    def has(self, name: str) -> bool:
        return name in self.p.props

    def _get(self, name: str, kinds: tuple[str, ...], expected: str) -> Prop | None:
        prop = self.p.props.get(name)
        if prop is None:
            return None
        self.used.add(name)
        if prop.kind not in kinds:
            if prop.kind in ("object", "ref"):
                obj = self.parsed.deref(prop)
                if obj.category == "texture":
                    raise fail(prop.loc, f"{self.what()}: parameter {name!r} is a texture "
                                         f"({obj.describe()}); only constant values are "
                                         "supported")
                got = obj.describe()
            else:
                got = f"<{prop.kind}>"
            raise fail(prop.loc, f"{self.what()}: parameter {name!r} must be {expected}, "
                                 f"got {got}")
        return prop

    def float(self, name: str, default: float | None) -> float | None:
        prop = self._get(name, ("float", "integer"), "a <float>")
        return default if prop is None else float(prop.value)

    def int(self, name: str, default: int) -> int:
        prop = self._get(name, ("integer",), "an <integer>")
        return default if prop is None else int(prop.value)

    def bool(self, name: str, default: bool) -> bool:
        prop = self._get(name, ("boolean",), "a <boolean>")
        return default if prop is None else bool(prop.value)

    def string(self, name: str, default: str | None) -> str | None:
        prop = self._get(name, ("string",), "a <string>")
        return default if prop is None else prop.value

    def rgb(self, name: str, default, illuminant: bool = False,
            bounded: bool = True) -> tuple[float, float, float]:
        """A constant colour. For emitters (`illuminant`), Mitsuba's RGB variants read a
        uniform `<spectrum value="v">` as an equal-energy spectrum: `v * UNIFORM_SPECTRUM_RGB`
        (while `<float>` and `<rgb>` values are taken as RGB). Sampled spectra and (emitters
        only) `blackbody` are converted as `_spectra` says; `bounded` reflectances are clamped
        to [0, 1] there, as Mitsuba clamps them."""
        prop = self.p.props.get(name)
        if prop is not None and prop.kind in ("object", "ref"):
            obj = self.parsed.deref(prop)
            if obj.category in ("spectrum", "texture") and obj.type == "blackbody":
                self.used.add(name)
                return self._blackbody(obj, prop.loc, name, illuminant)
        prop = self._get(name, ("float", "integer", "rgb", "spectrum"),
                         "a constant (<rgb>, <float> or <spectrum>)")
        if prop is None:
            return tuple(float(c) for c in np.broadcast_to(default, (3,)))
        v = prop.value
        if prop.kind in ("float", "integer"):
            v = (float(v),) * 3
        elif isinstance(v, S.SampledSpectrum):
            bounded = bounded and not illuminant
            v, clamped = S.to_srgb(v, emission=illuminant, bounded=bounded)
            if clamped:
                warn(prop.loc, f"{self.what()}: the spectrum of {name!r} converts to an RGB "
                               f"outside [0, {1 if bounded else 'inf'}); clamped to {v}, as "
                               "Mitsuba clamps it")
        elif prop.kind == "spectrum" and illuminant:
            v = tuple(float(x * w) for x, w in zip(v, UNIFORM_SPECTRUM_RGB))
        if not all(0 <= c <= MAX_MAGNITUDE for c in v):
            raise fail(prop.loc, f"{self.what()}: {name!r} must lie in [0, {MAX_MAGNITUDE:g}] "
                                 f"per channel, got {tuple(v)}")
        return tuple(v)

    def _blackbody(self, obj: Plugin, loc: Loc, name: str, illuminant: bool):
        if not illuminant:
            raise fail(loc, f"{self.what()}: a blackbody spectrum for {name!r}: only emitters "
                            "take one")
        r = _Reader(obj, self.parsed)
        temperature = r.float("temperature", None)
        if temperature is None or not 0 < temperature <= 1e6:
            raise fail(obj.loc, f"{r.what()}: 'temperature' in kelvin, in (0, 1e6], is "
                                f"required, got {temperature}")
        r.done()
        rgb, _ = S.to_srgb(S.blackbody(temperature), emission=True, bounded=False)
        return rgb

    def point(self, name: str, default) -> np.ndarray:
        prop = self._get(name, ("point", "vector"), "a <point>")
        return np.asarray(default, float) if prop is None else np.asarray(prop.value)

    def transform(self, name: str = "to_world") -> np.ndarray:
        prop = self._get(name, ("transform",), "a <transform>")
        return np.eye(4) if prop is None else prop.value

    def prop_loc(self, name: str) -> Loc:
        return self.p.props[name].loc if name in self.p.props else self.loc

    def objects(self) -> list[tuple[Plugin, Loc]]:
        """Nested objects and references (named or not), in file order."""
        out = []
        for name, prop in self.p.props.items():
            if prop.kind in ("object", "ref"):
                self.used.add(name)
                out.append(prop)
        out += self.p.children
        out.sort(key=lambda q: q.seq)
        return [(self.parsed.deref(q), q.loc) for q in out]

    def ignore(self, *names: str):
        self.used.update(names)

    def done(self):
        for name, prop in self.p.props.items():
            if name not in self.used:
                warn(prop.loc, f"{self.what()}: parameter {name!r} is not used by jaxmis "
                               "(ignored)")


def _unsupported(obj: Plugin, loc: Loc, kind: str, supported) -> SceneFileError:
    return fail(loc, f"{obj.describe()}: {kind} plugin {obj.type!r} is not supported "
                     f"(supported: {', '.join(supported)})")


# --------------------------------------------------------------------------------------
# BSDFs
# --------------------------------------------------------------------------------------


def _ior(r: _Reader, name: str, default: float) -> float:
    prop = r.p.props.get(name)
    if prop is not None and prop.kind == "string":
        r.used.add(name)
        key = prop.value.strip().lower()
        if key not in IORS:
            raise fail(prop.loc, f"{r.what()}: unknown named IOR {prop.value!r} for {name!r} "
                                 f"(known: {', '.join(IORS)})")
        return IORS[key]
    v = r.float(name, default)
    if not 0 < v <= MAX_MAGNITUDE:
        raise fail(r.prop_loc(name), f"{r.what()}: {name!r} must lie in (0, "
                                     f"{MAX_MAGNITUDE:g}], got {v}")
    return v


def _distribution(r: _Reader) -> str:
    d = r.string("distribution", "beckmann").strip().lower()
    if d not in ("beckmann", "ggx"):
        raise fail(r.prop_loc("distribution"), f"{r.what()}: microfacet distribution {d!r} "
                   "is not supported (supported: beckmann, ggx)")
    return d


def _alpha(r: _Reader, anisotropic: bool) -> tuple[float, float]:
    if anisotropic and (r.has("alpha_u") or r.has("alpha_v")):
        if r.has("alpha"):
            raise fail(r.loc, f"{r.what()}: give either 'alpha' or 'alpha_u'/'alpha_v'")
        if not (r.has("alpha_u") and r.has("alpha_v")):
            raise fail(r.loc, f"{r.what()}: give both 'alpha_u' and 'alpha_v'")
        a = (r.float("alpha_u", None), r.float("alpha_v", None))
    else:
        a = (r.float("alpha", 0.1),) * 2
    if not all(0 < x <= MAX_MAGNITUDE for x in a):
        where = r.prop_loc("alpha_u" if r.has("alpha_u") else "alpha")
        raise fail(where, f"{r.what()}: roughness must be positive (for a smooth surface use "
                          f"'{r.p.type.removeprefix('rough')}'), got {a}")
    return a


def _conductor_ior(r: _Reader):
    ext = _ior(r, "ext_eta", 1.0) if r.has("ext_eta") else 1.0
    if r.has("material"):
        if r.has("eta") or r.has("k"):
            raise fail(r.loc, f"{r.what()}: give either 'material' or 'eta'/'k'")
        name = r.string("material", "none")
        if name not in CONDUCTORS:
            raise fail(r.prop_loc("material"), f"{r.what()}: unknown conductor material "
                       f"{name!r} (known: {', '.join(CONDUCTORS)})")
        eta, k = CONDUCTORS[name]
    else:
        if not (r.has("eta") or r.has("k")) and r.p.version < (2, 0, 0):
            warn(r.loc, f"{r.what()}: no material/eta/k: using Mitsuba 3's default (a perfect "
                        "mirror, material='none'); Mitsuba 0.5's default was 'Cu'")
        eta, k = r.rgb("eta", 0.0, bounded=False), r.rgb("k", 1.0, bounded=False)
    return tuple(e / ext for e in eta), tuple(x / ext for x in k)


def _bsdf(obj: Plugin, loc: Loc, parsed: ParsedFile, on_emitter: bool, cache: dict):
    key = (id(obj), on_emitter)
    if key not in cache:
        cache[key] = _bsdf_uncached(obj, loc, parsed, on_emitter, cache)
    return cache[key]


def _bsdf_uncached(obj: Plugin, loc: Loc, parsed: ParsedFile, on_emitter: bool, cache):
    try:
        return _material(obj, loc, parsed, on_emitter, cache)
    except SceneFileError:
        raise
    except ValueError as e:  # refused by jaxmis.render.bsdf
        raise fail(obj.loc, f"{obj.describe()}: {e}") from None


def _material(obj: Plugin, loc: Loc, parsed: ParsedFile, on_emitter: bool, cache):
    r = _Reader(obj, parsed)
    t = obj.type
    if t == "diffuse":
        m = B.diffuse(r.rgb("reflectance", 0.5))
    elif t == "twosided":
        inner = [(o, lo) for o, lo in r.objects() if o.category == "bsdf"]
        others = [(o, lo) for o, lo in r.objects() if o.category != "bsdf"]
        if others:
            raise fail(others[0][1], f"{r.what()}: unexpected {others[0][0].describe()}")
        if len(inner) != 1:
            raise fail(obj.loc, f"{r.what()}: exactly one nested BSDF is supported (the same "
                                f"on both sides), got {len(inner)}")
        sub = _bsdf(*inner[0], parsed, on_emitter, cache)
        if sub.twosided:
            raise fail(obj.loc, f"{r.what()}: nested twosided BSDFs")
        m = B.two_sided(sub)
    elif t in ("roughconductor", "conductor"):
        eta, k = _conductor_ior(r)
        spec = r.rgb("specular_reflectance", 1.0)
        if t == "roughconductor":
            au, av = _alpha(r, anisotropic=True)
            m = B.rough_conductor(distribution=_distribution(r), eta=eta, k=k, specular=spec,
                                  alpha_u=au, alpha_v=av,
                                  sample_visible=r.bool("sample_visible", True))
        else:
            warn(obj.loc, f"{r.what()}: the renderer has no delta BSDFs; the smooth conductor "
                          f"is approximated by a roughconductor with alpha={B.MIN_ALPHA} "
                          "(point lights will show a highlight Mitsuba does not)")
            m = B.rough_conductor(alpha=B.MIN_ALPHA, distribution="ggx", eta=eta, k=k,
                                  specular=spec)
    elif t in ("roughplastic", "plastic"):
        if r.bool("nonlinear", False):
            raise fail(r.prop_loc("nonlinear"), f"{r.what()}: nonlinear=true is not supported")
        kw = dict(reflectance=r.rgb("diffuse_reflectance", 0.5),
                  specular=r.rgb("specular_reflectance", 1.0),
                  int_ior=_ior(r, "int_ior", IORS["polypropylene"]),
                  ext_ior=_ior(r, "ext_ior", IORS["air"]))
        if t == "roughplastic":
            a, _ = _alpha(r, anisotropic=False)
            m = B.rough_plastic(alpha=a, distribution=_distribution(r),
                                sample_visible=r.bool("sample_visible", True), **kw)
        else:
            warn(obj.loc, f"{r.what()}: the renderer has no delta BSDFs; the smooth plastic "
                          f"is approximated by a roughplastic with alpha={B.MIN_ALPHA}")
            m = B.rough_plastic(alpha=B.MIN_ALPHA, distribution="ggx", **kw)
    elif t == "null" and on_emitter:
        warn(obj.loc, f"{r.what()}: on an area light, approximated by a black diffuse BSDF "
                      "(differs from Mitsuba only where a light is seen through this one)")
        m = B.diffuse(0.0)
    elif t == "null":
        raise fail(loc, f"{r.what()}: a null BSDF is only supported on area lights (the "
                        "renderer cannot see through surfaces)")
    elif t in ("dielectric", "thindielectric", "roughdielectric"):
        raise fail(loc, f"{r.what()}: transmissive BSDFs are not supported (the renderer has "
                        f"no refraction); supported: {', '.join(SUPPORTED_BSDFS)}")
    else:
        raise _unsupported(obj, loc, "BSDF", SUPPORTED_BSDFS)
    r.done()
    return m


# --------------------------------------------------------------------------------------
# Shapes and emitters
# --------------------------------------------------------------------------------------


def _file_has_normals(path: str) -> bool:
    with open(path, "rb") as f:
        head = f.read(1 << 20)
    if path.lower().endswith(".ply"):
        header = head.split(b"end_header")[0]
        return b" nx" in header
    return b"\nvn " in b"\n" + head


def _shape(obj: Plugin, loc: Loc, parsed: ParsedFile, index: int, cache: dict) -> Shape:
    r = _Reader(obj, parsed, label=f"shape {index} {obj.describe()}")
    t = obj.type
    name = obj.id or f"{t}_{index}"
    bsdfs, emitters = [], []
    for o, lo in r.objects():
        if o.category == "bsdf":
            bsdfs.append((o, lo))
        elif o.category == "emitter":
            emitters.append((o, lo))
        else:
            raise fail(lo, f"{r.what()}: nested {o.describe()} is not supported")
    if len(bsdfs) > 1 or len(emitters) > 1:
        raise fail(obj.loc, f"{r.what()}: at most one BSDF and one emitter per shape")
    emitter = None
    if emitters:
        e, elo = emitters[0]
        if e.type != "area":
            raise fail(elo, f"{e.describe()}: only 'area' emitters can be attached to a shape")
        er = _Reader(e, parsed, label=f"{e.describe()} of {r.what()}")
        emitter = AreaEmitter(er.rgb("radiance", 1.0, illuminant=True))
        er.done()
    if bsdfs:
        try:
            material = _bsdf(*bsdfs[0], parsed, emitter is not None, cache)
        except SceneFileError as e:
            raise SceneFileError(f"{e} (the BSDF of {r.what()})") from None
    else:  # Mitsuba's default: diffuse 0.5, black on emitters
        material = B.diffuse(0.0 if emitter is not None else 0.5)

    to_world = r.transform("to_world")
    flip = r.bool("flip_normals", False)
    mesh, sphere, is_rect = None, None, False
    try:
        if t == "sphere":
            c = r.point("center", (0.0, 0.0, 0.0))
            rad = r.float("radius", 1.0)
            if not rad > 0:
                raise fail(r.prop_loc("radius"), f"{r.what()}: radius must be > 0, got {rad}")
            m = to_world @ T.translate(c) @ T.scale(rad)
            lengths = np.linalg.norm(m[:3, :3], axis=0)
            lin = m[:3, :3] / lengths
            if np.ptp(lengths) > 1e-6 * lengths.max() or not np.allclose(
                    lin.T @ lin, np.eye(3), atol=1e-6):
                raise fail(r.prop_loc("to_world"), f"{r.what()}: to_world must be a rotation, "
                           "uniform scale and translation for a sphere")
            if flip:
                raise fail(r.prop_loc("flip_normals"), f"{r.what()}: flip_normals on a sphere "
                           "is not supported")
            sphere = (tuple(float(x) for x in m[:3, 3]), float(lengths[0]))
        elif t in ("rectangle", "cube", "disk"):
            mesh = {"rectangle": M.rectangle, "cube": M.cube, "disk": M.disk}[t](to_world)
            is_rect = t == "rectangle"
        elif t in ("obj", "ply"):
            fn = r.string("filename", None)
            if fn is None:
                raise fail(obj.loc, f"{r.what()}: missing 'filename'")
            path, looked = resolve(fn, obj.search)
            floc = r.prop_loc("filename")
            if path is None or not os.path.isfile(path):
                raise fail(floc, f"{r.what()}: " + not_found("mesh file", fn, looked))
            face_normals = r.bool("face_normals", False)
            if not face_normals:
                src = "its vertex normals" if _file_has_normals(path) else "smooth vertex normals"
                warn(r.prop_loc("face_normals"), f"{r.what()}: Mitsuba shades this mesh with "
                     f"{src}; jaxmis uses face normals (set face_normals=true to match)")
            try:
                mesh = M.load_mesh(path, to_world)
            except (OSError, ValueError) as e:
                raise fail(floc, f"{r.what()}: cannot load mesh {fn!r}: {e}") from None
        else:
            raise _unsupported(obj, loc, "shape", SUPPORTED_SHAPES)
    except ValueError as e:
        if isinstance(e, SceneFileError):
            raise
        raise fail(obj.loc, f"{r.what()}: {e}") from None
    if mesh is not None and flip:
        mesh = mesh.flipped()
    _check_geometry(r, mesh, sphere, emitter is not None, is_rect)
    r.done()
    return Shape(material=material, mesh=mesh, sphere=sphere, rectangle=is_rect,
                 emitter=emitter, name=name)


def _check_geometry(r: _Reader, mesh, sphere, emitting: bool, is_rect: bool) -> None:
    """Refuse what the renderer could not represent: coordinates beyond float32's safe range,
    and emitters without area (their sampling densities would be infinite)."""
    coords = mesh.vertices if mesh is not None else np.array([*sphere[0], sphere[1]])
    if np.abs(coords).max(initial=0.0) > MAX_MAGNITUDE:
        raise fail(r.loc, f"{r.what()}: coordinates beyond {MAX_MAGNITUDE:g} (the renderer "
                          "computes in float32)")
    if not emitting:
        return
    if mesh is None:
        if not sphere[1] ** 2 >= MIN_AREA:
            raise fail(r.loc, f"{r.what()}: an emitting sphere needs a radius of at least "
                              f"{MIN_AREA ** 0.5:g}, got {sphere[1]:g}")
        return
    v = mesh.vertices.astype(np.float32)[mesh.faces]
    e1, e2 = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]
    cross = np.linalg.norm(np.cross(e1, e2), axis=-1)  # twice the area
    sine = 1e-6 * np.linalg.norm(e1, axis=-1) * np.linalg.norm(e2, axis=-1)
    bad = ~(cross > np.maximum(sine, 2 * MIN_AREA))
    if np.any(bad):
        raise fail(r.loc, f"{r.what()}: emitter triangle {int(np.argmax(bad))} is degenerate "
                          f"(collinear, or an area below {MIN_AREA:g})")
    if is_rect:
        u, w = (mesh.vertices[k] - mesh.vertices[0] for k in (1, 3))
        if abs(u @ w) > 1e-6 * np.linalg.norm(u) * np.linalg.norm(w):
            raise fail(r.loc, f"{r.what()}: a rectangle emitter's to_world must keep its edges "
                              "perpendicular (no shear)")


def _point_light(obj: Plugin, parsed: ParsedFile) -> PointLight:
    r = _Reader(obj, parsed)
    if r.has("position") and r.has("to_world"):
        raise fail(obj.loc, f"{r.what()}: give either 'position' or 'to_world', not both")
    if r.has("to_world"):
        pos = r.transform("to_world")[:3, 3]
    else:
        pos = r.point("position", (0.0, 0.0, 0.0))
    light = PointLight(tuple(float(x) for x in pos), r.rgb("intensity", 1.0, illuminant=True),
                       source=f"{obj.loc}: {obj.describe()}")
    r.done()
    return light


# --------------------------------------------------------------------------------------
# Sensor
# --------------------------------------------------------------------------------------


def _sensor(obj: Plugin, loc: Loc, parsed: ParsedFile) -> Sensor:
    r = _Reader(obj, parsed)
    if obj.type != "perspective":
        raise _unsupported(obj, loc, "sensor", ("perspective",))
    if r.has("fov") and r.has("focal_length"):
        raise fail(obj.loc, f"{r.what()}: give either 'fov' or 'focal_length', not both")
    if r.has("fov"):
        fov = r.float("fov", None)
        fov_axis = r.string("fov_axis", "x").strip().lower()
    else:  # Mitsuba: a 35 mm-equivalent focal length (default 50mm) sets the diagonal fov
        f = r.p.props.get("focal_length")
        r.ignore("focal_length")
        s = "50mm" if f is None else str(f.value).strip()
        try:
            flen = float(s[:-2] if s.endswith("mm") else s)
        except ValueError:
            raise fail(f.loc, f"{r.what()}: cannot parse focal_length {s!r}") from None
        fov = math.degrees(2 * math.atan(math.hypot(36, 24) / (2 * flen)))
        fov_axis = "diagonal"
        if r.has("fov_axis"):
            r.ignore("fov_axis")
            warn(r.prop_loc("fov_axis"), f"{r.what()}: fov_axis is ignored with a focal length")
    if fov_axis not in ("x", "y", "diagonal", "smaller", "larger"):
        raise fail(r.prop_loc("fov_axis"), f"{r.what()}: unknown fov_axis {fov_axis!r} "
                   "(x, y, diagonal, smaller, larger)")
    if not 0 < fov < 180:
        raise fail(r.prop_loc("fov"), f"{r.what()}: fov must lie in (0, 180), got {fov}")
    for k in ("principal_point_offset_x", "principal_point_offset_y"):
        if r.float(k, 0.0) != 0.0:
            raise fail(r.prop_loc(k), f"{r.what()}: {k} is not supported")
    to_world = r.transform("to_world")
    lengths = np.linalg.norm(to_world[:3, :3], axis=0)
    if not np.allclose(lengths, 1.0, atol=1e-5):
        raise fail(r.prop_loc("to_world"), f"{r.what()}: scale factors in to_world are not "
                   f"allowed (axis lengths {lengths}), as in Mitsuba 3")
    if np.abs(to_world[:3, 3]).max() > MAX_MAGNITUDE:
        raise fail(r.prop_loc("to_world"), f"{r.what()}: position beyond {MAX_MAGNITUDE:g} "
                   "(the renderer computes in float32)")

    width, height, spp, stddev = 768, 576, 4, GAUSSIAN_STDDEV  # Mitsuba 3's defaults
    film = sampler = None
    for o, lo in r.objects():
        if o.category == "film" and film is None:
            film = (o, lo)
        elif o.category == "sampler" and sampler is None:
            sampler = (o, lo)
        else:
            raise fail(lo, f"{r.what()}: unexpected nested {o.describe()}")
    if film is not None:
        width, height, stddev = _film(*film, parsed)
    if sampler is not None:
        if sampler[0].type != "independent":
            warn(sampler[1], f"{sampler[0].describe()}: jaxmis draws independent samples (the "
                 f"same expected image; the noise of 'independent', where Mitsuba's "
                 f"{sampler[0].type!r} can be lower at equal spp)")
        sr = _Reader(sampler[0], parsed)
        spp = sr.int("sample_count", 4)
        if not 1 <= spp <= MAX_SPP:
            raise fail(sr.prop_loc("sample_count"), f"{sr.what()}: sample_count must lie in "
                                                    f"[1, {MAX_SPP}], got {spp}")
        sr.ignore("seed")  # never changes the expected image
        sr.done()
    r.done()
    return Sensor(to_world=to_world, fov=float(fov), fov_axis=fov_axis, width=width,
                  height=height, spp=spp, gaussian_stddev=stddev)


def _film(obj: Plugin, loc: Loc, parsed: ParsedFile) -> tuple[int, int, float]:
    """Width, height and the gaussian filter's stddev (0: box)."""
    r = _Reader(obj, parsed)
    if obj.type not in ("hdrfilm", "ldrfilm"):
        raise _unsupported(obj, loc, "film", ("hdrfilm", "ldrfilm"))
    if obj.type == "ldrfilm":
        warn(obj.loc, f"{r.what()}: jaxmis outputs linear radiance (no tone mapping)")
    width, height = r.int("width", 768), r.int("height", 576)
    if not (1 <= width <= MAX_SIDE and 1 <= height <= MAX_SIDE):
        raise fail(obj.loc, f"{r.what()}: bad resolution {width}x{height} (sides must lie in "
                            f"[1, {MAX_SIDE}])")
    crop = (r.int("crop_offset_x", 0), r.int("crop_offset_y", 0),
            r.int("crop_width", width), r.int("crop_height", height))
    if crop != (0, 0, width, height):
        raise fail(obj.loc, f"{r.what()}: crop windows are not supported")
    r.ignore(*_FILM_OUTPUT_ONLY)
    fmt = r.string("pixel_format", "rgb")
    if fmt.lower() not in ("rgb", "rgba"):
        warn(r.prop_loc("pixel_format"), f"{r.what()}: pixel_format {fmt!r} is ignored "
                                         "(jaxmis renders RGB)")
    filters = []
    for o, lo in r.objects():
        if o.category != "rfilter":
            raise fail(lo, f"{r.what()}: unexpected nested {o.describe()}")
        filters.append((o, lo))
    if len(filters) > 1:
        raise fail(filters[1][1], f"{r.what()}: more than one <rfilter>")
    stddev = GAUSSIAN_STDDEV  # Mitsuba's default filter: gaussian
    for o, lo in filters:
        fr = _Reader(o, parsed)
        if o.type == "box":
            stddev = 0.0
        elif o.type == "gaussian":
            stddev = fr.float("stddev", GAUSSIAN_STDDEV)
            if not 0 < stddev <= MAX_SIDE:
                raise fail(fr.prop_loc("stddev"), f"{fr.what()}: stddev must lie in (0, "
                                                  f"{MAX_SIDE}] pixels, got {stddev}")
        else:
            stddev = 0.0
            fr.ignore(*o.props)
            warn(lo, f"{o.describe()}: reconstruction filter {o.type!r} is replaced by a box "
                     "filter (jaxmis has box and gaussian)")
        fr.done()
    r.done()
    return width, height, stddev


def _integrator(obj: Plugin, parsed: ParsedFile) -> PathIntegrator | None:
    """The file's `path` integrator (honoured by a render that does not choose one), or
    None; what jaxmis's render differs in is reported: jaxmis renders one sample of each
    chosen technique per pass (per vertex with `path`)."""
    r = _Reader(obj, parsed)
    found = None
    if obj.type == "direct":
        shading = r.int("shading_samples", 1)
        counts = r.int("emitter_samples", shading), r.int("bsdf_samples", shading)
        if counts == (0, 0):
            warn(obj.loc, f"{r.what()}: with no emitter or BSDF samples Mitsuba shows only the "
                          "emitters seen directly; jaxmis renders direct illumination")
        elif counts != (1, 1):
            warn(obj.loc, f"{r.what()}: emitter_samples={counts[0]}, bsdf_samples="
                          f"{counts[1]} are not applied: jaxmis draws one sample of each "
                          "technique (--techniques) per pass (the same expected image)")
    elif obj.type == "path":
        depth, rr_depth = r.int("max_depth", -1), r.int("rr_depth", 5)
        if depth == 0 or depth < -1:
            raise fail(r.prop_loc("max_depth"), f"{r.what()}: max_depth={depth}: expected -1 "
                                                "(no limit) or a depth >= 1")
        if rr_depth < 1:
            raise fail(r.prop_loc("rr_depth"), f"{r.what()}: rr_depth={rr_depth}: expected "
                                               "a depth >= 1")
        found = PathIntegrator(depth, rr_depth)
    else:
        warn(obj.loc, f"{r.what()}: jaxmis renders direct illumination or paths ('direct' or "
                      "'path' integrator); rendering direct illumination")
    if r.bool("hide_emitters", False):
        warn(r.prop_loc("hide_emitters"), f"{r.what()}: hide_emitters is not supported "
                                          "(emitters stay visible)")
    r.ignore(*obj.props)  # the rest does not change the image
    return found


# --------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------


def load_scene(path: str | os.PathLike, *, overrides: dict | None = None) -> Scene:
    """Load a Mitsuba scene file (versions 0.x to 3.x, as Mitsuba 3 reads them) as a jaxmis `Scene`.

    **Arguments:**

    - `path`: the XML file. Relative mesh and include filenames are found as Mitsuba 3's
      file resolver finds them, in every file of the scene: in the main file's `<path>`
      folders (the latest first), then the main file's folder, then the working directory.
      (Mitsuba 3 ignores `<path>` in included files; so does jaxmis, with a warning.)
    - `overrides`: values for the file's `$name` parameters; they take precedence over its
      `<default>`s (like `mitsuba.load_file(path, name=value)`).

    **Returns:** the `Scene`, named after the file's stem.

    **Raises:** `SceneFileError` (a `ValueError`) naming `file:line` for anything that cannot
    be loaded or would render differently from Mitsuba; warns `SceneFileWarning` for
    parameters that are ignored or approximated.
    """
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # results are checked
        return _load(parse_file(path, overrides))


def _load(parsed: ParsedFile) -> Scene:
    root = parsed.root
    if root.category != "scene":
        raise fail(root.loc, f"the root element is <{root.category}>, expected <scene>")
    r = _Reader(root, parsed)
    sensor, shapes, points, integrator = None, [], [], None
    cache: dict = {}
    referenced = {id(parsed.deref(prop)) for prop in parsed.refs}
    for obj, loc in r.objects():
        cat = obj.category
        if cat == "sensor":
            if sensor is not None:
                warn(loc, f"{obj.describe()}: only the first sensor is used")
                continue
            sensor = _sensor(obj, loc, parsed)
        elif cat == "shape":
            shapes.append(_shape(obj, loc, parsed, len(shapes), cache))
        elif cat == "emitter":
            if obj.type == "point":
                points.append(_point_light(obj, parsed))
            elif obj.type == "area" and id(obj) in referenced:
                continue  # a definition, attached to the shapes that reference it
            elif obj.type == "area":
                raise fail(loc, f"{obj.describe()}: an area emitter must be nested in a shape "
                                "or referenced from one by its id")
            else:
                raise _unsupported(obj, loc, "emitter", SUPPORTED_EMITTERS)
        elif cat == "integrator":
            integrator = _integrator(obj, parsed)
        elif cat in ("bsdf", "texture"):
            if obj.id is None:  # a definition that nothing can reference
                warn(loc, f"{obj.describe()}: a top-level {cat} without an id is unused")
            continue  # a definition: interpreted where it is referenced
        else:
            raise fail(loc, f"{obj.describe()}: {cat} objects are not supported here")
    r.done()
    if sensor is None:
        raise fail(root.loc, "the scene has no <sensor>")
    if not shapes:
        raise fail(root.loc, "the scene has no shapes")
    name = os.path.splitext(os.path.basename(parsed.path))[0]
    return Scene(name=name, sensor=sensor, shapes=tuple(shapes), point_lights=tuple(points),
                 source=parsed.path, integrator=integrator)

"""pbrt-v3 scene files → a jaxmis `Scene`, for the subset the optimal-MIS paper's test scenes use.

`load_pbrt(path)` reads `LookAt`/`Transform`/`ConcatTransform`/`Translate`/`Scale`/`Rotate`/
`Identity`, `Camera "perspective"` (`fov`, on the shorter image axis), `Film "image"`
(`xresolution`, `yresolution`), `Sampler` (`pixelsamples`), `PixelFilter "box"`,
`WorldBegin`/`WorldEnd`, `AttributeBegin/End`, `TransformBegin/End`, `ReverseOrientation`,
`Include`, `Material`/`MakeNamedMaterial`/`NamedMaterial`, `Shape "trianglemesh"`/`"sphere"`/
`"plymesh"` and `AreaLightSource "diffuse"`; anything else is refused with `file:line`.

Conventions (pbrt-v3, *Physically Based Rendering*, 3rd ed.):
- The transform in effect at `Camera` maps world to camera space; pbrt's camera space is
  left-handed with +x to the image *right*, Mitsuba's (jaxmis's) has +x to the left, so the
  sensor's `to_world` is `inverse(CTM) · diag(-1, 1, 1, 1)`.
- `Transform`/`ConcatTransform` take the matrix column by column (pbrt transposes it).
- A triangle's geometric normal is `cross(p0 - p2, p1 - p2)` (= jaxmis's winding normal),
  turned towards the shading normals `N` when given, else flipped by `ReverseOrientation` or a
  handedness-swapping transform; area lights emit on that side only (`twosided` is refused).
- pbrt's BSDFs reflect on both sides: every material is `two_sided`.
- `matte`: Lambertian `Kd` (`sigma` ≠ 0, Oren-Nayar, is refused). `metal`: a Trowbridge-Reitz
  (GGX) conductor with `eta`, `k` (RGB; default copper, here Mitsuba's RGB of `Cu`),
  `roughness` or `uroughness`/`vroughness` (default 0.01), mapped to α by pbrt-v3's
  `RoughnessToAlpha` when `remaproughness` is true (the default). `plastic`: `Kd` + `Ks`
  microfacet (GGX, dielectric Fresnel 1.5, `roughness` default 0.1, remapped likewise); with
  `Kd = 0` it is exactly jaxmis's `rough_plastic` with black diffuse; otherwise pbrt adds the
  Lambertian term uncoupled, and jaxmis's (Mitsuba's) plastic couples it through the Fresnel
  transmittance: a warning says the diffuse part is approximated.
- Not matched exactly: pbrt-v3's microfacet masking is the height-correlated Smith
  `G = 1 / (1 + Λ(wo) + Λ(wi))`; jaxmis (like Mitsuba) uses the separable `G1(wo) G1(wi)`,
  which is larger by a factor that grows with roughness and at grazing angles (not measured
  here against pbrt itself; the validation renders the converted scene with Mitsuba).

The integrator: `directlighting` renders direct illumination; `path` and the optimal-MIS fork's
`opath` with `maxdepth` N (pbrt's bounces, default 5) render with jaxmis's path tracer at
Mitsuba's `max_depth` N + 1 (`Scene.integrator`; N = 1 is direct illumination, the same
image; Russian roulette as Mitsuba's, which leaves the expected image unchanged). `opath`
(also accepted as `opti_path`/`optimal_path`/...) maps `heuristic` to a strategy
and its technique counts (`BSDF`, `Li`, `SS`, `SP`, `PP`, also with their own light
selection, `uniform-Li` → `area@uniform`) to techniques where jaxmis has them
(`PbrtScene.options`, keyword arguments of `RenderConfig`); the rest is refused by name.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re

import numpy as np

from ..geometry import mesh as M
from ..geometry import transform as T
from ..render import bsdf as B
from ..render.scene import AreaEmitter, PathIntegrator, Scene, Sensor, Shape
from ._tables import CONDUCTORS
from ._xml import _NUMBER, Loc, SceneFileError, fail, warn

__all__ = ["PbrtScene", "load_pbrt", "roughness_to_alpha"]


@dataclasses.dataclass(frozen=True)
class PbrtScene:
    """The scene and the render options the file's integrator maps to (`strategy`,
    `techniques`, `light_selection`, `spp`), for `RenderConfig`."""

    scene: Scene
    options: dict


def roughness_to_alpha(roughness: float) -> float:
    """pbrt-v3's `TrowbridgeReitzDistribution::RoughnessToAlpha` (a polynomial in log r)."""
    x = math.log(max(roughness, 1e-3))
    return (1.62142 + 0.819955 * x + 0.1734 * x**2 + 0.0171201 * x**3
            + 0.000640711 * x**4)


# ------------------------------------------------------------------------ tokens

_TOKEN = re.compile(r'"([^"\n]*)"|(\[)|(\])|(#[^\n]*)|([^\s"\[\]#]+)|(\n)|[ \t\r\f\v]+')


@dataclasses.dataclass
class _Tok:
    kind: str  # "str", "[", "]", "word"
    text: str
    loc: Loc


def _tokens(path: str) -> list[_Tok]:
    with open(path, "rb") as f:
        data = f.read()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    out, line, pos = [], 1, 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None:
            raise SceneFileError(f"{path}:{line}: unterminated string")
        s, lb, rb, _comment, word, nl = m.groups()
        if nl:
            line += 1
        elif s is not None:
            out.append(_Tok("str", s, Loc(path, line)))
        elif lb:
            out.append(_Tok("[", "[", Loc(path, line)))
        elif rb:
            out.append(_Tok("]", "]", Loc(path, line)))
        elif word:
            out.append(_Tok("word", word, Loc(path, line)))
        pos = m.end()
    return out


_PARAM_TYPES = ("integer", "float", "point", "point3", "normal", "normal3", "vector",
                "vector3", "rgb", "color", "string", "bool", "spectrum", "texture",
                "point2", "vector2", "blackbody")


class _Params:
    """A directive's `"type name" value` list; warns about parameters never read."""

    def __init__(self, what: str, loc: Loc):
        self.what, self.loc = what, loc
        self.values: dict[str, tuple[str, list, Loc]] = {}
        self.used: set[str] = set()

    def get(self, name: str, types: tuple[str, ...], default=None, count: int | None = 1):
        if name not in self.values:
            return default
        self.used.add(name)
        kind, vals, loc = self.values[name]
        if kind not in types:
            raise fail(loc, f"{self.what}: parameter {name!r} must be {' or '.join(types)}, "
                            f"got {kind}")
        if count is not None and len(vals) != count:
            raise fail(loc, f"{self.what}: parameter {name!r} needs {count} value"
                            f"{'s' * (count != 1)}, got {len(vals)}")
        return vals[0] if count == 1 else vals

    def number(self, name: str, default: float) -> float:
        return float(self.get(name, ("float", "integer"), default))

    def rgb(self, name: str, default) -> tuple[float, float, float]:
        if name in self.values and self.values[name][0] in ("spectrum", "blackbody", "texture"):
            kind, _, loc = self.values[name]
            raise fail(loc, f"{self.what}: {kind} values for {name!r} are not supported "
                            "(use \"rgb\")")
        v = self.get(name, ("rgb", "color", "float"), None, count=None)
        if v is None:
            return tuple(float(c) for c in np.broadcast_to(default, 3))
        if len(v) not in (1, 3):
            raise fail(self.values[name][2], f"{self.what}: {name!r} needs 3 values")
        return tuple(float(c) for c in np.broadcast_to(v, 3))

    def loc_of(self, name: str) -> Loc:
        return self.values[name][2] if name in self.values else self.loc

    def done(self, ignored=()):
        for name, (_, _, loc) in self.values.items():
            if name not in self.used and name not in ignored:
                warn(loc, f"{self.what}: parameter {name!r} is not used by jaxmis (ignored)")


# ------------------------------------------------------------------------ the parser

@dataclasses.dataclass
class _Graphics:
    ctm: np.ndarray
    material: tuple | None  # (type, _Params)
    area_light: _Params | None
    reverse: bool


class _Reader:
    def __init__(self, main: str):
        self.base = os.path.dirname(os.path.abspath(main))
        self.state = _Graphics(np.eye(4), None, None, False)
        self.stack: list[tuple[str, _Graphics, Loc]] = []
        self.named: dict[str, tuple] = {}
        self.camera = self.film = self.sampler = self.integrator = None
        self.pixel_filter = None
        self.shapes: list[Shape] = []
        self.in_world = False
        self.including: list[str] = []

    # ---- files
    def read(self, path: str, loc: Loc | None = None):
        path = os.path.abspath(path)
        if path in self.including:
            raise fail(loc, f"Include of {path} forms a cycle")
        self.including.append(path)
        try:
            self._run(_tokens(path))
        finally:
            self.including.pop()

    def _run(self, toks: list[_Tok]):
        i = 0
        while i < len(toks):
            t = toks[i]
            if t.kind != "word" or not t.text[:1].isalpha():
                raise fail(t.loc, f"expected a directive, got {t.text!r}")
            i = self._directive(t, toks, i + 1)

    def _numbers(self, toks, i, n, directive) -> tuple[list[float], int]:
        vals = []
        bracket = i < len(toks) and toks[i].kind == "["
        if bracket:
            i += 1
        while len(vals) < n and i < len(toks) and toks[i].kind == "word":
            if not _NUMBER.fullmatch(toks[i].text):  # C's syntax: not Python's 1_000 or nan
                break
            vals.append(float(toks[i].text))
            i += 1
        if bracket:
            if i >= len(toks) or toks[i].kind != "]":
                raise fail(directive.loc, f"{directive.text}: expected {n} numbers and ']'")
            i += 1
        if len(vals) != n or not np.all(np.isfinite(vals)):
            raise fail(directive.loc, f"{directive.text}: expected {n} finite numbers")
        return vals, i

    def _params(self, toks, i, what: str, loc: Loc) -> tuple[_Params, int]:
        params = _Params(what, loc)
        while i < len(toks) and toks[i].kind == "str":
            decl = toks[i]
            parts = decl.text.split()
            if len(parts) != 2 or parts[0] not in _PARAM_TYPES:
                raise fail(decl.loc, f"{what}: bad parameter declaration {decl.text!r} "
                                     "(expected \"type name\")")
            kind, name = parts
            i += 1
            vals = []
            if i < len(toks) and toks[i].kind == "[":
                i += 1
                while i < len(toks) and toks[i].kind != "]":
                    vals.append(toks[i])
                    i += 1
                if i >= len(toks):
                    raise fail(decl.loc, f"{what}: unterminated '[' for {name!r}")
                i += 1
            elif i < len(toks) and toks[i].kind in ("str", "word"):
                vals.append(toks[i])
                i += 1
            params.values[name] = (kind, self._values(kind, vals, decl, what), decl.loc)
        return params, i

    @staticmethod
    def _values(kind, vals, decl, what):
        if kind in ("string", "texture", "spectrum") and all(v.kind == "str" for v in vals):
            return [v.text for v in vals]
        if kind == "bool":
            out = []
            for v in vals:
                if v.text not in ("true", "false"):
                    raise fail(v.loc, f"{what}: bool must be \"true\" or \"false\", got "
                                      f"{v.text!r}")
                out.append(v.text == "true")
            return out
        if not all(v.kind == "word" and _NUMBER.fullmatch(v.text) for v in vals):
            raise fail(decl.loc, f"{what}: {decl.text!r} needs numbers")
        nums = [float(v.text) for v in vals]
        if len(nums) != len(vals) or not np.all(np.isfinite(nums)):
            raise fail(decl.loc, f"{what}: {decl.text!r} needs finite numbers")
        if kind == "integer" and any(x != int(x) for x in nums):
            raise fail(decl.loc, f"{what}: {decl.text!r} needs integers")
        return nums

    # ---- directives
    def _directive(self, t: _Tok, toks, i) -> int:
        name, loc = t.text, t.loc
        st = self.state
        if name in ("Translate", "Scale"):
            v, i = self._numbers(toks, i, 3, t)
            st.ctm = st.ctm @ (T.translate(v) if name == "Translate" else T.scale(v))
        elif name == "Rotate":
            v, i = self._numbers(toks, i, 4, t)
            if np.linalg.norm(v[1:]) == 0:
                raise fail(loc, "Rotate: the axis cannot be zero")
            st.ctm = st.ctm @ T.rotate(np.array(v[1:]) / np.linalg.norm(v[1:]), v[0])
        elif name == "LookAt":
            v, i = self._numbers(toks, i, 9, t)
            try:
                st.ctm = st.ctm @ np.linalg.inv(_pbrt_look_at(*np.reshape(v, (3, 3))))
            except (ValueError, np.linalg.LinAlgError) as e:
                raise fail(loc, f"LookAt: {e}") from None
        elif name in ("Transform", "ConcatTransform"):
            v, i = self._numbers(toks, i, 16, t)
            m = np.reshape(v, (4, 4)).T
            st.ctm = m if name == "Transform" else st.ctm @ m
        elif name == "Identity":
            st.ctm = np.eye(4)
        elif name == "ReverseOrientation":
            st.reverse = not st.reverse
        elif name in ("AttributeBegin", "TransformBegin"):
            self.stack.append((name, dataclasses.replace(st, ctm=st.ctm.copy()), loc))
        elif name in ("AttributeEnd", "TransformEnd"):
            begin = name.replace("End", "Begin")
            if not self.stack or self.stack[-1][0] != begin:
                raise fail(loc, f"{name} without a matching {begin}")
            _, saved, _ = self.stack.pop()
            self.state = saved if name == "AttributeEnd" else dataclasses.replace(
                st, ctm=saved.ctm)
        elif name == "WorldBegin":
            self.in_world = True
            st.ctm = np.eye(4)
        elif name == "WorldEnd":
            if self.stack:
                raise fail(self.stack[-1][2], f"{self.stack[-1][0]} is never closed")
        elif name == "Include":
            if i >= len(toks) or toks[i].kind != "str":
                raise fail(loc, "Include: expected a quoted filename")
            fn = toks[i].text
            path = fn if os.path.isabs(fn) else os.path.join(self.base, fn)
            if not os.path.isfile(path):
                raise fail(loc, f"Include: file {fn!r} not found (looked for {path})")
            self.read(path, loc)
            i += 1
        else:
            if i >= len(toks) or toks[i].kind != "str":
                raise fail(loc, f"unknown or unsupported directive {name!r}"
                           if name not in _TYPED else f"{name}: expected a quoted type")
            kind = toks[i].text
            params, i = self._params(toks, i + 1, f'{name} "{kind}"', loc)
            self._typed(name, kind, params, loc)
        return i

    def _typed(self, name, kind, params: _Params, loc):
        st = self.state
        if name == "Camera":
            self.camera = (kind, params, loc, st.ctm.copy())
        elif name == "Film":
            self.film = (kind, params, loc)
        elif name == "Sampler":
            self.sampler = (kind, params, loc)
        elif name == "PixelFilter":
            self.pixel_filter = (kind, params, loc)
        elif name == "Integrator":
            self.integrator = (kind, params, loc)
        elif name == "Material":
            st.material = (kind, params)
        elif name == "MakeNamedMaterial":
            p = _Params(params.what, loc)
            p.values = params.values
            mtype = p.get("type", ("string",))
            if mtype is None:
                raise fail(loc, f"MakeNamedMaterial {kind!r}: missing \"string type\"")
            self.named[kind] = (mtype, p)
        elif name == "NamedMaterial":
            if kind not in self.named:
                raise fail(loc, f"NamedMaterial {kind!r} is not defined (defined: "
                                f"{', '.join(self.named) or 'none'})")
            st.material = self.named[kind]
        elif name == "AreaLightSource":
            if kind != "diffuse":
                raise fail(loc, f"AreaLightSource {kind!r} is not supported (supported: "
                                "diffuse)")
            st.area_light = params
        elif name == "Shape":
            self.shapes.append(self._shape(kind, params, loc))
        else:
            raise fail(loc, f"{name} is not supported by jaxmis's pbrt reader")

    # ---- shapes and materials
    def _shape(self, kind, p: _Params, loc) -> Shape:
        st = self.state
        index = len(self.shapes)
        emitter = self._emitter(st.area_light) if st.area_light is not None else None
        material = self._material(st.material, loc)
        name = f"{kind}_{index}"
        swaps = np.linalg.det(st.ctm[:3, :3]) < 0
        if kind == "sphere":
            r = p.number("radius", 1.0)
            for k, d in (("zmin", -r), ("zmax", r), ("phimax", 360.0)):
                if p.number(k, d) != d:
                    raise fail(p.loc_of(k), f'Shape "sphere": partial spheres ({k}) are not '
                                            "supported")
            if st.reverse:
                raise fail(loc, 'Shape "sphere": ReverseOrientation on a sphere is not '
                                "supported")
            m = st.ctm @ T.scale(r)
            lengths = np.linalg.norm(m[:3, :3], axis=0)
            if not r > 0 or np.ptp(lengths) > 1e-6 * lengths.max():
                raise fail(loc, 'Shape "sphere": needs a positive radius and a transform of '
                                "rotation, uniform scale and translation")
            p.done()
            return Shape(material=material, sphere=(tuple(float(x) for x in m[:3, 3]),
                                                    float(lengths[0])),
                         emitter=emitter, name=name)
        if kind == "trianglemesh":
            P = p.get("P", ("point", "point3"), count=None)
            idx = p.get("indices", ("integer",), count=None)
            if P is None or len(P) % 3 or not P:
                raise fail(p.loc_of("P"), 'Shape "trianglemesh": "point P" needs 3 numbers '
                                          "per vertex")
            if idx is None:
                if len(P) != 9:
                    raise fail(loc, 'Shape "trianglemesh": "integer indices" is required '
                                    "(unless P is one triangle)")
                idx = [0, 1, 2]
            if len(idx) % 3:
                raise fail(p.loc_of("indices"), 'Shape "trianglemesh": "indices" must '
                                                "come in threes")
            normals = p.get("N", ("normal", "normal3"), count=None)
            p.done(ignored=("uv", "st", "S", "faceIndices"))
            try:
                mesh = M.TriangleMesh(np.reshape(P, (-1, 3)), np.reshape(idx, (-1, 3))
                                      .astype(np.int64))
            except ValueError as e:
                raise fail(loc, f'Shape "trianglemesh": {e}') from None
        elif kind == "plymesh":
            fn = p.get("filename", ("string",))
            if fn is None:
                raise fail(loc, 'Shape "plymesh": missing "string filename"')
            path = fn if os.path.isabs(fn) else os.path.join(self.base, fn)
            if not os.path.isfile(path):
                raise fail(p.loc_of("filename"), f'Shape "plymesh": file {fn!r} not found '
                                                 f"(looked for {path})")
            try:
                mesh = M.load_mesh(path)
            except (OSError, ValueError) as e:
                raise fail(p.loc_of("filename"), f'Shape "plymesh": {e}') from None
            normals = None
            p.done()
        else:
            raise fail(loc, f"Shape {kind!r} is not supported (supported: trianglemesh, "
                            "sphere, plymesh)")
        mesh = _orient(mesh, normals, st.reverse ^ swaps)
        return Shape(material=material, mesh=mesh.transformed(st.ctm), emitter=emitter,
                     name=name)

    def _emitter(self, p: _Params) -> AreaEmitter:
        if p.get("twosided", ("bool",), False):
            raise fail(p.loc_of("twosided"), 'AreaLightSource "diffuse": two-sided lights are '
                                             "not supported")
        radiance = np.multiply(p.rgb("L", 1.0), p.rgb("scale", 1.0))
        p.done(ignored=("samples", "nsamples"))
        return AreaEmitter(tuple(float(c) for c in radiance))

    def _material(self, mat, loc):
        if mat is None:  # pbrt-v3's default material
            return B.two_sided(B.diffuse(0.5))
        kind, p = mat
        try:
            if kind == "matte":
                if p.number("sigma", 0.0) != 0:
                    raise fail(p.loc_of("sigma"), 'material "matte": sigma != 0 (Oren-Nayar) '
                                                  "is not supported")
                m = B.diffuse(p.rgb("Kd", 0.5))
            elif kind == "metal":
                eta_cu, k_cu = CONDUCTORS["Cu"]
                eta, k = p.rgb("eta", eta_cu), p.rgb("k", k_cu)
                au, av = _alphas(p, 0.01, anisotropic=True)
                m = B.rough_conductor(distribution="ggx", eta=eta, k=k, alpha_u=au, alpha_v=av)
            elif kind == "plastic":
                kd, ks = p.rgb("Kd", 0.25), p.rgb("Ks", 0.25)
                a, _ = _alphas(p, 0.1, anisotropic=False)
                if any(kd):
                    warn(p.loc, 'material "plastic": pbrt adds Kd uncoupled; jaxmis couples the '
                                "diffuse part through the Fresnel transmittance (approximated)")
                m = B.rough_plastic(distribution="ggx", alpha=a, reflectance=kd, specular=ks,
                                    int_ior=1.5, ext_ior=1.0)
            else:
                raise fail(p.loc, f"material {kind!r} is not supported (supported: matte, "
                                  "metal, plastic)")
        except ValueError as e:
            if isinstance(e, SceneFileError):
                raise
            raise fail(p.loc, f"material {kind!r}: {e}") from None
        p.done(ignored=("type", "bumpmap"))
        return B.two_sided(m)


_TYPED = ("Camera", "Film", "Sampler", "PixelFilter", "Integrator", "Material",
          "MakeNamedMaterial", "NamedMaterial", "AreaLightSource", "Shape")


def _alphas(p: _Params, default: float, anisotropic: bool) -> tuple[float, float]:
    r = p.number("roughness", default)
    u = p.number("uroughness", r) if anisotropic else r
    v = p.number("vroughness", r) if anisotropic else r
    if p.get("remaproughness", ("bool",), True):
        u, v = roughness_to_alpha(u), roughness_to_alpha(v)
    if not (u > 0 and v > 0):
        raise fail(p.loc_of("roughness"), f"{p.what}: roughness must be positive")
    return u, v


def _pbrt_look_at(eye, target, up) -> np.ndarray:
    """pbrt-v3's `LookAt` camera-to-world: x = cross(up, dir), y = cross(dir, x), z = dir."""
    d = np.asarray(target, float) - eye
    if not np.linalg.norm(d) > 0:
        raise ValueError("eye and look-at point coincide")
    d /= np.linalg.norm(d)
    right = np.cross(np.asarray(up, float) / np.linalg.norm(up), d)
    if not np.linalg.norm(right) > 0:
        raise ValueError("up is parallel to the viewing direction")
    right /= np.linalg.norm(right)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, np.cross(d, right), d, eye
    return m


def _orient(mesh: M.TriangleMesh, normals, flip: bool) -> M.TriangleMesh:
    """Winding such that each face's normal is pbrt's geometric normal (see the module)."""
    faces = mesh.faces.copy()
    if normals is not None:
        n = np.reshape(normals, (-1, 3))
        if len(n) != len(mesh.vertices):
            raise ValueError("N needs one normal per vertex")
        wrong = np.einsum("ij,ij->i", mesh.face_normals(), n[faces].sum(1)) < 0
    else:
        wrong = np.full(len(faces), flip)
    faces[wrong] = faces[wrong][:, ::-1]
    return M.TriangleMesh(mesh.vertices, faces)


# ------------------------------------------------------------------------ integrator

#: The optimal-MIS fork's `heuristic` names → jaxmis strategies.
_HEURISTICS = {"balance": "balance", "power": "power", "cutoff": "cutoff",
               "maximum": "maximum", "direct": "optimal", "progressive": "optimal-progressive"}
#: Its technique parameters → jaxmis techniques.
_TECHNIQUES = {"BSDF": "bsdf", "Li": "area", "SS": "spherical", "SP": "spherical",
               "PP": "parallel"}
_LIGHT_STRATEGIES = ("uniform", "power")
#: The optimal-MIS integrator's names: `opath` in the fork's test scenes, then older spellings.
_OPTIMAL_MIS_NAMES = ("opath", "opti_path", "optimal_path", "path_opti", "optipath", "optmis")


def _integrator_options(integrator) -> tuple[dict, PathIntegrator | None]:
    """The `RenderConfig` keywords the file's integrator maps to, and its path integrator
    (None: direct illumination)."""
    if integrator is None:  # pbrt-v3's default: "path" with maxdepth 5
        return {}, PathIntegrator(max_depth=6)
    kind, p, loc = integrator
    what = p.what
    depth = int(p.number("maxdepth", 5))
    if depth < 0:
        raise fail(p.loc_of("maxdepth"), f"{what}: maxdepth={depth}: expected a number of "
                                         "bounces >= 0")
    path = None if depth == 1 else PathIntegrator(max_depth=depth + 1)
    if kind in ("directlighting",):
        p.done(ignored=("maxdepth", "strategy"))
        return {}, None
    if kind == "path":
        p.done(ignored=("rrthreshold", "lightsamplestrategy"))
        return {}, path
    if kind not in _OPTIMAL_MIS_NAMES:
        raise fail(loc, f"Integrator {kind!r} is not supported (supported: directlighting, "
                        f"path, and the optimal-MIS path integrator {_OPTIMAL_MIS_NAMES[0]!r})")
    options = {}
    h = p.get("heuristic", ("string",), "balance")
    if h not in _HEURISTICS:
        raise fail(p.loc_of("heuristic"), f"{what}: heuristic {h!r} has no jaxmis strategy "
                   f"(mapped: {', '.join(_HEURISTICS)})")
    options["strategy"] = _HEURISTICS[h]
    strat = p.get("lightsamplestrategy", ("string",), "power")
    if strat not in _LIGHT_STRATEGIES:
        raise fail(p.loc_of("lightsamplestrategy"), f"{what}: lightsamplestrategy {strat!r} "
                   f"is not supported ({', '.join(_LIGHT_STRATEGIES)})")
    options["light_selection"] = strat
    techniques = []
    for name in list(p.values):
        base = name.split("-")[-1]
        if base not in _TECHNIQUES:
            continue
        n = int(p.get(name, ("integer",)))
        if n == 0:
            continue
        if n != 1:
            raise fail(p.loc_of(name), f"{what}: {name!r} = {n}: jaxmis draws one sample per "
                                       "technique and pass")
        technique = _TECHNIQUES[base]
        if "-" in name:  # its own light selection: jaxmis's technique@selection
            own = name.split("-")[0]
            if own not in _LIGHT_STRATEGIES or base == "BSDF":
                raise fail(p.loc_of(name), f"{what}: {name!r}: light selection {own!r} is "
                                           f"not supported ({', '.join(_LIGHT_STRATEGIES)})")
            technique = f"{technique}@{own}"
        techniques.append(technique)
    if not techniques:
        raise fail(loc, f"{what}: no sampling technique (BSDF, Li, SS, SP, PP) is enabled")
    if len(set(techniques)) != len(techniques):
        raise fail(loc, f"{what}: techniques {techniques} map to the same jaxmis technique twice")
    options["techniques"] = tuple(techniques)
    if not p.get("conservative", ("bool",), True):
        raise fail(p.loc_of("conservative"), f"{what}: conservative=false (skipping zero "
                                             "samples) is not supported")
    p.done(ignored=("maxdepth", "pixelbounds"))
    return options, path


# ------------------------------------------------------------------------ entry point

def load_pbrt(path: str | os.PathLike) -> PbrtScene:
    """Load a pbrt-v3 scene file (the subset above) as a jaxmis `Scene` and render options.

    **Raises:** `SceneFileError` naming `file:line`; warns `SceneFileWarning` where a
    parameter is ignored or approximated.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"scene file not found: {path}")
    r = _Reader(path)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        r.read(path)
    top = Loc(os.path.abspath(path), 1)
    if r.camera is None:
        raise fail(top, "the scene has no Camera")
    kind, cp, cloc, ctm = r.camera
    if kind != "perspective":
        raise fail(cloc, f"Camera {kind!r} is not supported (supported: perspective)")
    fov = cp.number("fov", 90.0)
    for k in ("lensradius", "screenwindow", "frameaspectratio"):
        if k in cp.values and (k != "lensradius" or cp.number(k, 0.0) != 0):
            raise fail(cp.loc_of(k), f'Camera "perspective": {k!r} is not supported')
    cp.done(ignored=("focaldistance", "lensradius", "shutteropen", "shutterclose"))
    try:
        to_world = np.linalg.inv(ctm) @ np.diag([-1.0, 1.0, 1.0, 1.0])
    except np.linalg.LinAlgError:
        raise fail(cloc, "Camera: the transform is singular") from None
    width, height = 1280, 720
    if r.film is not None:
        fkind, fp, floc = r.film
        if fkind != "image":
            raise fail(floc, f"Film {fkind!r} is not supported (supported: image)")
        width = int(fp.number("xresolution", 1280))
        height = int(fp.number("yresolution", 720))
        if "cropwindow" in fp.values:
            raise fail(fp.loc_of("cropwindow"), 'Film "image": cropwindow is not supported')
        fp.done(ignored=("filename", "diagonal", "scale", "maxsampleluminance"))
    spp = 16
    if r.sampler is not None:
        spp = int(r.sampler[1].number("pixelsamples", 16))
        r.sampler[1].done()
    if r.pixel_filter is not None:
        kind, fp, floc = r.pixel_filter
        if kind != "box" or fp.number("xwidth", 0.5) != 0.5 or fp.number("ywidth", 0.5) != 0.5:
            warn(floc, f"PixelFilter {kind!r}: replaced by pbrt's default box filter")
        fp.done(ignored=tuple(fp.values))
    options, path_integrator = _integrator_options(r.integrator)
    options["spp"] = spp
    if not r.shapes:
        raise fail(top, "the scene has no shapes")
    try:
        sensor = Sensor(to_world=to_world, fov=float(fov), fov_axis="smaller", width=width,
                        height=height, spp=spp)
    except ValueError as e:
        raise fail(cloc, f"Camera: {e}") from None
    name = os.path.splitext(os.path.basename(path))[0]
    return PbrtScene(Scene(name=name, sensor=sensor, shapes=tuple(r.shapes),
                           source=os.path.abspath(path), integrator=path_integrator), options)

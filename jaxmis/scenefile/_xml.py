"""Mitsuba scene XML → a tree of `Plugin`s with typed, located properties.

This layer knows Mitsuba's XML *syntax* (property tags, transforms, `<default>`/`$name`
substitution, `<include>`, `<ref>`, `<alias>`, `<path>`, version upgrades) but nothing about
what a plugin means; `_load.py` interprets the tree. Every element keeps its file and line
(expat's `CurrentLineNumber`), so every message can name `file:line`.

Differences from Mitsuba 3's own parser, all in the lenient direction:
- camelCase property names (`toWorld`, `sampleCount`, `intIOR`) are converted to snake_case
  in files of *any* version (Mitsuba converts only in files older than 2.0), and `diffuse`'s
  `diffuse_reflectance` is renamed `reflectance` (Mitsuba: files < 2.0 only).
- `<lookAt>` is accepted as `<lookat>`.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import re
import warnings
import xml.parsers.expat
from typing import Any

import numpy as np

from ..geometry import transform as T
from ._spectra import SampledSpectrum

__all__ = ["Loc", "Plugin", "Prop", "SceneFileError", "SceneFileWarning", "parse_file",
           "to_snake_case"]


class SceneFileError(ValueError):
    """A scene file that cannot be loaded (or rendered as Mitsuba would); names file:line."""


class SceneFileWarning(UserWarning):
    """Something in a scene file is ignored or approximated; names file:line."""


@dataclasses.dataclass(frozen=True)
class Loc:
    file: str
    line: int

    def __str__(self) -> str:
        return f"{self.file}:{self.line}"


def fail(loc: Loc, msg: str) -> SceneFileError:
    return SceneFileError(f"{loc}: {msg}")


def warn(loc: Loc, msg: str) -> None:
    warnings.warn(f"{loc}: {msg}", SceneFileWarning, stacklevel=3)


# --------------------------------------------------------------------------------------
# Raw elements (expat, with line numbers)
# --------------------------------------------------------------------------------------


@dataclasses.dataclass
class _El:
    tag: str
    attrs: dict[str, str]
    line: int
    children: list[_El] = dataclasses.field(default_factory=list)


def _read_xml(path: str) -> _El:
    parser = xml.parsers.expat.ParserCreate()
    stack: list[_El] = []
    root: list[_El] = []

    def start(tag, attrs):
        el = _El(tag, dict(attrs), parser.CurrentLineNumber)
        (stack[-1].children if stack else root).append(el)
        stack.append(el)

    def end(tag):
        stack.pop()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    try:
        with open(path, "rb") as f:
            parser.ParseFile(f)
    except xml.parsers.expat.ExpatError as e:
        raise SceneFileError(f"{path}:{e.lineno}: malformed XML: "
                             f"{xml.parsers.expat.errors.messages[e.code]}") from None
    return root[0]


# --------------------------------------------------------------------------------------
# The plugin tree
# --------------------------------------------------------------------------------------

#: XML tags that create objects, and the category each belongs to.
OBJECT_TAGS = ("scene", "sensor", "film", "sampler", "rfilter", "shape", "bsdf", "emitter",
               "texture", "integrator", "medium", "phase", "volume", "field")
_PROPERTY_TAGS = ("float", "integer", "boolean", "string", "rgb", "spectrum", "point",
                  "vector", "transform")


_SEQ = itertools.count()


@dataclasses.dataclass
class Prop:
    """One property: `kind` is a property tag (`float`, `rgb`, ..., `transform`), `"ref"`
    (`value` is the referenced id) or `"object"` (`value` is a `Plugin`)."""

    kind: str
    value: Any
    loc: Loc
    seq: int = dataclasses.field(default_factory=lambda: next(_SEQ), compare=False)


@dataclasses.dataclass(eq=False)
class Plugin:
    """One object element: `<bsdf type="diffuse" id="...">` and what it contains."""

    category: str  # the tag: "shape", "bsdf", ...
    type: str  # the type attribute ("scene" for the root)
    id: str | None
    loc: Loc
    version: tuple[int, ...]
    props: dict[str, Prop] = dataclasses.field(default_factory=dict)
    children: list[Prop] = dataclasses.field(default_factory=list)  # unnamed objects/refs
    #: The folders filenames are resolved against (`resolve`): one list shared by the file.
    search: list[str] = dataclasses.field(default_factory=list, repr=False)

    def describe(self) -> str:
        ident = "" if self.id is None else f" id='{self.id}'"
        return f"<{self.category} type='{self.type}'{ident}>"


def to_snake_case(name: str) -> str:
    """Mitsuba's camelCase → snake_case rule (`toWorld` → `to_world`, `intIOR` → `int_ior`)."""
    out = []
    i = 0
    while i < len(name):
        c = name[i]
        if i > 0 and name[i - 1].islower() and c.isupper():
            out.append("_" + c.lower())
            while i + 1 < len(name) and name[i + 1].isupper():
                i += 1
                out.append(name[i].lower())
        else:
            out.append(c)
        i += 1
    return "".join(out)


_VERSION = re.compile(r"^\s*(\d+)(?:\.(\d+))?(?:\.(\d+))?\s*$")


def _parse_version(s: str, loc: Loc) -> tuple[int, int, int]:
    m = _VERSION.match(s)
    if not m:
        raise fail(loc, f"invalid scene version {s!r}")
    v = tuple(int(g or 0) for g in m.groups())
    if not v < (4, 0, 0):  # Mitsuba 3 reads every older version as it reads 0.5 files
        raise fail(loc, f"scene version {s!r} is not supported (accepted: up to 3.x)")
    return v


#: A decimal number as Mitsuba writes them (no `_` separators, no hex, no inf/nan).
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)
_INTEGER = re.compile(r"\s*[+-]?\d+\s*", re.ASCII)
_NON_FINITE = re.compile(r"[+-]?(?:inf|infinity|nan)", re.IGNORECASE)


def _floats(s: str, loc: Loc, what: str, count: int | None = None) -> list[float]:
    tokens = s.replace(",", " ").split()
    if not tokens:
        raise fail(loc, f"{what}: expected {count or 'one or more'} number"
                        f"{'s' * (count != 1)}, got an empty value {s!r}")
    for t in tokens:
        if _NON_FINITE.fullmatch(t):
            raise fail(loc, f"{what}: non-finite value in {s!r}")
        if not _NUMBER.fullmatch(t):
            raise fail(loc, f"{what}: could not parse number {t!r} in {s!r}")
    vals = [float(t) for t in tokens]
    if count is not None and len(vals) != count:
        raise fail(loc, f"{what}: expected {count} number{'s' * (count > 1)}, got {s!r}")
    if not all(np.isfinite(vals)):
        raise fail(loc, f"{what}: non-finite value in {s!r}")
    return vals


def _integer(s: str, loc: Loc, what: str) -> int:
    if not _INTEGER.fullmatch(s):
        raise fail(loc, f"{what}: could not parse integer {s!r}")
    return int(s)


def resolve(filename: str, search: list[str]) -> tuple[str | None, list[str]]:
    """Mitsuba 3's file resolver: an absolute `filename` as is, else the first of
    `search/filename` that exists. Returns `(path or None, the paths looked at)`."""
    if os.path.isabs(filename):
        return (filename if os.path.exists(filename) else None), [filename]
    looked = [os.path.join(d, filename) for d in search]
    return next((p for p in looked if os.path.exists(p)), None), looked


def not_found(what: str, filename: str, looked: list[str]) -> str:
    return f"{what} {filename!r} not found (looked for {', '.join(looked)})"


class _Parser:
    def __init__(self, params: dict[str, str]):
        # name -> [value, used]
        self.params = {k: [v, False] for k, v in params.items()}
        self.ids: dict[str, Plugin] = {}
        self.refs: list[Prop] = []
        self.including: list[str] = []  # the files being parsed, outermost first
        # Mitsuba 3's resolver: the main file's <path> entries (the latest first), the main
        # file's folder, the working directory. Includes and meshes anywhere use it.
        self.search: list[str] = []

    # ---- substitution ----------------------------------------------------------------

    def subst(self, attrs: dict[str, str], loc: Loc) -> dict[str, str]:
        out = {}
        keys = sorted(self.params, key=len, reverse=True)
        for a, value in attrs.items():
            if "$" in value:
                for k in keys:
                    pat = re.compile(r"(?<!\\)\$" + re.escape(k))
                    if pat.search(value):
                        self.params[k][1] = True
                        value = pat.sub(lambda _m, k=k: self.params[k][0], value)
                m = re.search(r"(?<!\\)\$(\w*)", value)
                if m:
                    raise fail(loc, f"undefined parameter ${m.group(1)} in attribute {a}="
                                    f"{attrs[a]!r} (define it with <default> or overrides)")
                value = value.replace("\\$", "$")
            out[a] = value
        return out

    # ---- files -----------------------------------------------------------------------

    def parse_file(self, path: str, include_loc: Loc | None = None):
        path = os.path.abspath(path)
        if include_loc is None:
            self.search[:] = dict.fromkeys([os.path.dirname(path), os.getcwd()])
        if path in self.including:
            raise fail(include_loc, f"<include> of {path} forms a cycle")
        self.including.append(path)
        try:
            return self._parse_root(path)
        finally:
            self.including.pop()

    def _parse_root(self, path: str):
        root = _read_xml(path)
        loc = Loc(path, root.line)
        if root.tag not in OBJECT_TAGS:
            raise fail(loc, f"root element <{root.tag}> is not a Mitsuba object")
        attrs = self.subst(root.attrs, loc)
        if "version" not in attrs:
            raise fail(loc, f"missing version attribute in root element <{root.tag}>")
        version = _parse_version(attrs["version"], loc)
        return self._object(root, attrs, loc, version, is_root=True)

    def _spectrum_file(self, filename: str, loc: Loc, what: str) -> SampledSpectrum:
        """A spectrum file (Mitsuba's `.spd`): a `wavelength value` pair per line, `#`
        comments and blank lines ignored."""
        path, looked = resolve(filename, self.search)
        if path is None or not os.path.isfile(path):
            raise fail(loc, f"{what}: " + not_found("spectrum file", filename, looked))
        with open(path, "rb") as f:
            lines = f.read().decode("utf-8", errors="replace").splitlines()
        tokens = []
        for i, line in enumerate(lines, 1):
            fields = line.split("#")[0].split()
            if not fields:
                continue
            if len(fields) != 2:
                raise fail(Loc(path, i), f"spectrum file (read by {what} at {loc}): expected "
                                         f"'wavelength value', got {line.strip()!r}")
            tokens.append(":".join(fields))
        return _spectrum_pairs(tokens, Loc(path, 1), f"spectrum file (read by {what} at {loc})")

    # ---- elements --------------------------------------------------------------------

    def _object(self, el: _El, attrs, loc, version, is_root=False) -> Plugin:
        allowed = {"type", "id", "name"} | ({"version"} if is_root else set())
        _check_attrs(el, attrs, loc, allowed, required=() if el.tag == "scene" else ("type",))
        node = Plugin(el.tag, attrs.get("type", el.tag), attrs.get("id"), loc, version,
                      search=self.search)
        if node.id is not None:
            if node.id in self.ids:
                raise fail(loc, f"duplicate id {node.id!r} (first defined at "
                                f"{self.ids[node.id].loc})")
            self.ids[node.id] = node
        for child in el.children:
            self._child(node, child, version)
        if node.category == "bsdf" and node.type == "diffuse" and \
                "diffuse_reflectance" in node.props and "reflectance" not in node.props:
            node.props["reflectance"] = node.props.pop("diffuse_reflectance")
        return node

    def _add(self, node: Plugin, name: str | None, prop: Prop):
        if name is None:
            node.children.append(prop)
            return
        if name in node.props:
            raise fail(prop.loc, f"property {name!r} of {node.describe()} is specified twice "
                                 f"(also at {node.props[name].loc})")
        node.props[name] = prop

    def _child(self, node: Plugin, el: _El, version):
        loc = Loc(node.loc.file, el.line)
        attrs = self.subst(el.attrs, loc)
        tag = el.tag
        raw_name = attrs.get("name")
        name = None if raw_name is None else to_snake_case(raw_name)

        if tag == "spectrum" and "type" in attrs:
            tag = "texture"  # a spectrum plugin
        if tag in OBJECT_TAGS:
            if tag == "scene":
                raise fail(loc, "<scene> can only be the root element")
            child = self._object(el, attrs, loc, version)
            self._add(node, name, Prop("object", child, loc))
            return
        if tag in ("default",):
            _check_attrs(el, attrs, loc, {"name", "value"}, ("name", "value"))
            if not attrs["name"]:
                raise fail(loc, "<default>: name must be non-empty")
            self.params.setdefault(attrs["name"], [attrs["value"], True])
            return
        if tag == "include":
            _check_attrs(el, attrs, loc, {"filename", "name"}, ("filename",))
            path, looked = resolve(attrs["filename"], self.search)
            if path is None or not os.path.isfile(path):
                raise fail(loc, "<include>: " + not_found("file", attrs["filename"], looked))
            inc = self.parse_file(path, include_loc=loc)
            if inc.category == "scene":
                for k, p in inc.props.items():
                    self._add(node, k, p)
                node.children.extend(inc.children)
            else:
                self._add(node, name, Prop("object", inc, loc))
            return
        if tag == "ref":
            _check_attrs(el, attrs, loc, {"id", "name"}, ("id",))
            prop = Prop("ref", attrs["id"], loc)
            self.refs.append(prop)
            self._add(node, name, prop)
            return
        if tag == "alias":
            _check_attrs(el, attrs, loc, {"id", "as"}, ("id", "as"))
            if attrs["id"] not in self.ids:
                raise fail(loc, f"<alias>: source id {attrs['id']!r} not found")
            if attrs["as"] in self.ids:
                raise fail(loc, f"<alias>: id {attrs['as']!r} already exists")
            self.ids[attrs["as"]] = self.ids[attrs["id"]]
            return
        if tag == "path":
            _check_attrs(el, attrs, loc, {"value"}, ("value",))
            if len(self.including) > 1:
                warn(loc, "<path> in an included file is ignored, as Mitsuba 3 ignores it (put "
                          "it in the main scene file)")
                return
            p, looked = resolve(attrs["value"], self.search)
            if p is None or not os.path.isdir(p):
                raise fail(loc, "<path>: " + not_found("folder", attrs["value"], looked))
            self.search.insert(0, os.path.abspath(p))
            return
        if tag in ("lookat", "lookAt", "translate", "rotate", "scale", "matrix"):
            raise fail(loc, f"<{tag}> can only appear inside a <transform>")
        if tag not in _PROPERTY_TAGS:
            extra = (" (Mitsuba 0.5's <srgb>/<blackbody> are not supported by Mitsuba 3 "
                     "either: use <rgb>)") if tag in ("srgb", "blackbody") else ""
            raise fail(loc, f"unsupported XML element <{tag}> in {node.describe()}{extra}")
        if name is None:
            raise fail(loc, f"<{tag}> needs a name attribute")
        if tag != "transform":
            for c in el.children:
                raise fail(Loc(loc.file, c.line), f"<{c.tag}> cannot occur inside <{tag}>")
        self._add(node, name, Prop(tag, self._value(tag, el, attrs, loc, name), loc))

    def _value(self, tag: str, el: _El, attrs, loc: Loc, name: str):
        what = f"<{tag} name='{name}'>"
        if tag == "float":
            _check_attrs(el, attrs, loc, {"name", "value"}, ("name", "value"))
            return _floats(attrs["value"], loc, what, count=1)[0]
        if tag == "integer":
            _check_attrs(el, attrs, loc, {"name", "value"}, ("name", "value"))
            return _integer(attrs["value"], loc, what)
        if tag == "boolean":
            _check_attrs(el, attrs, loc, {"name", "value"}, ("name", "value"))
            v = attrs["value"].strip().lower()
            if v not in ("true", "false"):
                raise fail(loc, f"{what}: boolean must be 'true' or 'false', "
                                f"got {attrs['value']!r}")
            return v == "true"
        if tag == "string":
            _check_attrs(el, attrs, loc, {"name", "value"}, ("name", "value"))
            return attrs["value"]
        if tag == "rgb":
            _check_attrs(el, attrs, loc, {"name", "value"}, ("name", "value"))
            v = _floats(attrs["value"], loc, what)
            if len(v) not in (1, 3):
                raise fail(loc, f"{what}: needs 1 or 3 values, got {len(v)}")
            return tuple(v * 3 if len(v) == 1 else v)
        if tag == "spectrum":
            _check_attrs(el, attrs, loc, {"name", "value", "filename"}, ("name",))
            if ("filename" in attrs) == ("value" in attrs):
                raise fail(loc, f"{what}: give either 'value' or 'filename'")
            if "filename" in attrs:
                return self._spectrum_file(attrs["filename"], loc, what)
            if ":" in attrs["value"]:
                return _spectrum_pairs(attrs["value"].replace(",", " ").split(), loc, what)
            return (_floats(attrs["value"], loc, what, count=1)[0],) * 3
        if tag in ("point", "vector"):
            return _xyz(el, attrs, loc, what, 0.0, {"name"}, required=True)
        if tag == "transform":
            _check_attrs(el, attrs, loc, {"name"}, ("name",))
            m = np.eye(4)
            for c in el.children:
                cloc = Loc(loc.file, c.line)
                m = _transform_op(c, self.subst(c.attrs, cloc), cloc) @ m
            if not np.all(np.isfinite(m)):
                raise fail(loc, f"{what}: the composed transform overflows")
            return m
        raise AssertionError(tag)


def _spectrum_pairs(tokens: list[str], loc: Loc, what: str) -> SampledSpectrum:
    """`wavelength:value` tokens, as Mitsuba reads them (no spaces around the colon)."""
    pairs = []
    for t in tokens:
        parts = t.split(":")
        if len(parts) != 2 or not all(_NUMBER.fullmatch(x) for x in parts):
            raise fail(loc, f"{what}: invalid spectrum entry {t!r} (expected "
                            "wavelength:value pairs, e.g. 400:0.5, 700:0.8)")
        pairs.append((float(parts[0]), float(parts[1])))
    if pairs and not np.all(np.isfinite(pairs)):
        raise fail(loc, f"{what}: non-finite value in the spectrum")
    wavelengths, values = (tuple(c) for c in zip(*pairs)) if pairs else ((), ())
    try:
        return SampledSpectrum(wavelengths, values)
    except ValueError as e:
        raise fail(loc, f"{what}: {e}") from None


def _check_attrs(el: _El, attrs, loc: Loc, allowed, required=()):
    for a in attrs:
        if a not in allowed:
            raise fail(loc, f"unexpected attribute {a!r} in <{el.tag}> "
                            f"(allowed: {', '.join(sorted(allowed))})")
    for a in required:
        if a not in attrs:
            raise fail(loc, f"missing required attribute {a!r} in <{el.tag}>")


def _xyz(el, attrs, loc, what, default, extra_allowed, required=False) -> np.ndarray:
    attrs = dict(attrs)
    if "value" in attrs:
        if any(c in attrs for c in "xyz"):
            raise fail(loc, f"{what}: cannot mix 'value' and 'x'/'y'/'z'")
        v = _floats(attrs.pop("value"), loc, what)
        if len(v) not in (1, 3):
            raise fail(loc, f"{what}: 'value' needs 1 or 3 numbers, got {len(v)}")
        attrs.update(zip("xyz", [str(x) for x in (v * 3 if len(v) == 1 else v)]))
    _check_attrs(el, attrs, loc, set("xyz") | extra_allowed,
                 ("x", "y", "z") if required else ())
    out = []
    for c in "xyz":
        out.append(_floats(attrs[c], loc, f"{what} {c}", count=1)[0] if c in attrs else default)
    return np.array(out, dtype=np.float64)


def _coordinate_up(d: np.ndarray) -> np.ndarray:
    """First tangent of Mitsuba's `coordinate_system(d)` (its up vector for lookat up=0)."""
    sign = 1.0 if d[2] >= 0 else -1.0
    a = -1.0 / (sign + d[2])
    b = d[0] * d[1] * a
    return np.array([1.0 + sign * d[0] * d[0] * a, sign * b, -sign * d[0]])


def _transform_op(el: _El, attrs, loc: Loc) -> np.ndarray:
    tag = "lookat" if el.tag == "lookAt" else el.tag
    what = f"<{el.tag}>"
    try:
        if tag == "translate":
            return T.translate(_xyz(el, attrs, loc, what, 0.0, set()))
        if tag == "scale":
            return T.scale(_xyz(el, attrs, loc, what, 1.0, set()))
        if tag == "rotate":
            rest = {k: v for k, v in attrs.items() if k != "angle"}
            if "angle" not in attrs:
                raise fail(loc, "<rotate>: missing required attribute 'angle'")
            axis = _xyz(el, rest, loc, what, 0.0, set())
            angle = _floats(attrs["angle"], loc, f"{what} angle", count=1)
            n = np.linalg.norm(axis)
            if n == 0:
                raise fail(loc, "<rotate>: rotation axis cannot be zero")
            if abs(n - 1.0) > 1e-6:
                warn(loc, f"<rotate>: axis {axis.tolist()} is not unit length; jaxmis "
                          "normalises it (Mitsuba 3 uses it as given, which also scales)")
            return T.rotate(axis, angle[0])
        if tag == "lookat":
            _check_attrs(el, attrs, loc, {"origin", "target", "up"}, ("origin", "target"))
            o, t = (np.array(_floats(attrs[k], loc, f"{what} {k}")) for k in ("origin", "target"))
            u = np.array(_floats(attrs["up"], loc, f"{what} up")) if "up" in attrs else np.zeros(3)
            for k, v in (("origin", o), ("target", t), ("up", u)):
                if v.shape != (3,):
                    raise fail(loc, f"<lookat>: {k} needs 3 numbers, got {v.size}")
            if np.all(u == 0) and np.any(t != o):
                u = _coordinate_up((t - o) / np.linalg.norm(t - o))
            return T.look_at(o, t, u)
        if tag == "matrix":
            _check_attrs(el, attrs, loc, {"value"}, ("value",))
            v = _floats(attrs["value"], loc, what)
            if len(v) == 9:
                m = np.eye(4)
                m[:3, :3] = np.reshape(v, (3, 3))
                v = m
            elif len(v) != 16:
                raise fail(loc, f"<matrix>: needs 9 or 16 values, got {len(v)}")
            return T.matrix(v)
    except SceneFileError:
        raise
    except ValueError as e:
        raise fail(loc, f"invalid {what}: {e}") from None
    raise fail(loc, f"unexpected <{el.tag}> inside <transform> (allowed: translate, rotate, "
                    "scale, lookat, matrix)")


@dataclasses.dataclass
class ParsedFile:
    root: Plugin
    ids: dict[str, Plugin]
    path: str
    refs: list[Prop] = dataclasses.field(default_factory=list)  # every <ref>, in file order

    def deref(self, prop: Prop) -> Plugin:
        """The plugin a `ref` or `object` property stands for."""
        if prop.kind == "object":
            return prop.value
        return self.ids[prop.value]


def parse_file(path, overrides: dict | None = None) -> ParsedFile:
    """Parse a Mitsuba scene file into a `Plugin` tree.

    `overrides` maps parameter names to values; they take precedence over `<default>`s.
    An override the file never uses gives a `SceneFileWarning`.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"scene file not found: {path}")
    params = {}
    for k, v in (overrides or {}).items():
        params[str(k)] = str(v).lower() if isinstance(v, bool) else str(v)
    p = _Parser(params)
    try:
        root = p.parse_file(path)
    except RecursionError:
        raise SceneFileError(f"{path}: elements or includes nested too deeply") from None
    for ref in p.refs:
        if ref.value not in p.ids:
            known = ", ".join(sorted(p.ids)) or "none"
            raise fail(ref.loc, f"<ref id={ref.value!r}>: no object with this id "
                                f"(defined ids: {known})")
    unused = [k for k, (v, used) in p.params.items() if not used]
    if unused:
        warnings.warn(f"{path}: overrides not used by the file: {', '.join(unused)}",
                      SceneFileWarning, stacklevel=2)
    return ParsedFile(root, p.ids, os.path.abspath(path), p.refs)

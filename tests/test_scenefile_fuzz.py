"""Property-based tests of the scene-file forms `tests/test_fuzz.py` does not reach: every
numeric attribute form with well-formed numbers written in the ways files write them (the
value read equals the number written) or with malformed ones (a `SceneFileError` that starts
with `file:line: <tag`), and mesh files in the encodings, byte-order marks and line endings
exporters write (the mesh read equals the mesh written) or undecodable (a `ValueError` naming
the file). Derandomized, with fixed example counts."""

import pathlib
import tempfile
import warnings

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxmis.geometry import mesh as M
from jaxmis.mitsuba import SceneFileError, SceneFileWarning, parse_file

FUZZ = settings(derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow])

# ------------------------------------------------------------------ numeric attributes

#: (element inside a shape, the property it sets, how many numbers `{v}` takes, tag)
FORMS = [
    ('<float name="p" value="{v}"/>', "p", 1, "<float"),
    ('<rgb name="p" value="{v}"/>', "p", 3, "<rgb"),
    ('<spectrum name="p" value="{v}"/>', "p", 1, "<spectrum"),
    ('<point name="p" value="{v}"/>', "p", 3, "<point"),
    ('<vector name="p" x="{v}" y="0" z="0"/>', "p", 1, "<vector"),
    ('<transform name="p"><translate value="{v}"/></transform>', "p", 3, "<translate"),
    ('<transform name="p"><scale y="{v}"/></transform>', "p", 1, "<scale"),
    ('<transform name="p"><rotate z="1" angle="{v}"/></transform>', "p", 1, "<rotate"),
    ('<transform name="p"><matrix value="{v} 0 0 0 1"/></transform>', "p", 12, "<matrix"),
]

#: Malformed number texts, and texts Python's float() takes but Mitsuba does not.
BAD = ["", " ", ",", ", ,", "1_000", "0x1p3", "nan", "inf", "-infinity", "1e999", "1..2",
       "1e", "e1", "--1", "+-1", "1 2 3 4", "\u0663", "\u00a0", "1,2;3", "١٢", "1f", "0b1"]

#: Non-zero (a zero scale is refused), in a range where every format keeps it non-zero.
finite = st.floats(1e-3, 1e6).flatmap(lambda x: st.sampled_from([x, -x]))


@st.composite
def written_numbers(draw, count, values=finite):
    """`count` numbers as a file writes them: formats and separators vary. Returns the text
    and the values Python reads back from each token (the expected value)."""
    tokens = []
    for x in draw(st.lists(values, min_size=count, max_size=count)):
        style = draw(st.sampled_from(["repr", "e", "g", "plus", "dot", "int"]))
        text = {"repr": repr(x), "e": f"{x:.6e}", "g": f"{x:g}",
                "plus": f"+{x}" if x >= 0 else repr(x), "int": str(int(x)) if abs(x) >= 1 else repr(x),
                "dot": f"{x:.3f}".replace("0.", ".", 1) if 0 < x < 1 else f"{x:.3f}"}[style]
        tokens.append(text)
    seps = [draw(st.sampled_from([" ", ",", ", ", " ,", "\t", "  "])) for _ in tokens[1:]]
    text = tokens[0] + "".join(s + t for s, t in zip(seps, tokens[1:]))
    pad = draw(st.sampled_from(["", " ", "\t"]))
    return pad + text + pad, [float(t) for t in tokens]


def _parse(text: str):
    with tempfile.TemporaryDirectory() as folder:
        path = pathlib.Path(folder) / "scene.xml"
        path.write_text(text)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SceneFileWarning)
            try:
                return path, parse_file(path), None
            except SceneFileError as error:
                return path, None, error


def _scene(element: str) -> str:
    return f'<scene version="3.0.0">\n<shape type="cube">\n{element}\n</shape>\n</scene>\n'


def _expected(form: str, values: list[float]):
    if "<translate" in form:
        return np.array([[1, 0, 0, values[0]], [0, 1, 0, values[1]], [0, 0, 1, values[2]],
                         [0, 0, 0, 1]])
    if "<matrix" in form:
        return np.vstack([np.reshape(values, (3, 4)), [0, 0, 0, 1]])
    if "<scale" in form:
        return np.diag([1, values[0], 1, 1])
    if "<rotate" in form:
        c, s = np.cos(np.radians(values[0])), np.sin(np.radians(values[0]))
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    if "<vector" in form:
        return np.array([values[0], 0, 0])
    if "<spectrum" in form:
        return (values[0],) * 3
    return values[0] if len(values) == 1 else np.array(values)


@settings(FUZZ, max_examples=300)
@given(st.sampled_from(FORMS), st.data())
def test_well_formed_numbers_read_as_written(form, data):
    element, name, count, _ = form
    text, values = data.draw(written_numbers(count))
    _, parsed, error = _parse(_scene(element.replace("{v}", text)))
    assert error is None, (text, error)
    got = parsed.root.children[0].value.props[name].value
    np.testing.assert_allclose(np.asarray(got, float), _expected(element, values),
                               rtol=1e-12, atol=1e-12)


@settings(FUZZ, max_examples=300)
@given(st.sampled_from(FORMS), st.sampled_from(BAD), st.sampled_from(["1 1 ", "1, 1, ", "1,1,"]))
def test_malformed_numbers_name_file_line_and_tag(form, bad, good):
    element, _, count, tag = form
    text = bad if count == 1 else good + bad  # after two good numbers, where 3 are expected
    path, parsed, error = _parse(_scene(element.replace("{v}", text)))
    assert parsed is None, (element, text)
    assert str(error).startswith(f"{path}:3: {tag}"), error


# ------------------------------------------------------------------ mesh encodings

ENCODINGS = ["utf-8", "utf-8-sig", "utf-16", "latin-1", "cp1252"]
NEWLINES = ["\n", "\r\n", "\r"]
comments = st.text(st.characters(codec="latin-1", exclude_characters="\r\n\x00"), max_size=12)


@st.composite
def meshes(draw):
    """A small mesh: vertices on a grid of exactly representable values, random faces."""
    n = draw(st.integers(3, 7))
    vertices = np.array(draw(st.lists(st.tuples(*[st.integers(-64, 64)] * 3), min_size=n,
                                      max_size=n)), float) / 8
    faces = draw(st.lists(st.permutations(range(n)).map(lambda p: p[:3]), min_size=1,
                          max_size=5))
    return vertices, np.array(faces)


def _obj_text(vertices, faces, comment, ascii_only):
    if ascii_only:
        comment = comment.encode("ascii", "replace").decode()
    lines = [f"# {comment}"] + [f"v {x:g} {y:g} {z:g}" for x, y, z in vertices]
    lines += [f"# {comment}"] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    return lines


@settings(FUZZ, max_examples=80)
@given(meshes(), st.sampled_from(ENCODINGS), st.sampled_from(NEWLINES), comments,
       st.sampled_from(["obj", "ply"]))
def test_mesh_files_in_exporters_encodings_load(mesh, encoding, newline, comment, ext):
    vertices, faces = mesh
    if encoding == "cp1252":  # cp1252 leaves some bytes undefined; keep what it can write
        comment = comment.encode("cp1252", "replace").decode("cp1252")
    if ext == "obj":
        lines = _obj_text(vertices, faces, comment, ascii_only=False)
        data = newline.join(lines + [""]).encode(encoding)
    else:
        if encoding == "utf-16":  # a PLY header is ASCII-compatible (the body may be binary)
            encoding = "utf-8-sig"
        newline = "\n" if newline == "\r" else newline  # PLY: LF or CR LF
        header = ["ply", "format ascii 1.0", f"comment {comment}", f"element vertex "
                  f"{len(vertices)}", "property float x", "property float y", "property float z",
                  f"element face {len(faces)}", "property list uchar int vertex_indices",
                  "end_header"]
        body = [f"{x:g} {y:g} {z:g}" for x, y, z in vertices] + [f"3 {a} {b} {c}"
                                                                  for a, b, c in faces]
        data = newline.join(header + body + [""]).encode(encoding)
    with tempfile.TemporaryDirectory() as folder:
        path = pathlib.Path(folder) / f"m.{ext}"
        path.write_bytes(data)
        got = M.load_mesh(path)
    # the triangles written (trimesh's OBJ reader drops vertices no face uses)
    np.testing.assert_array_equal(got.vertices[got.faces], vertices[faces])


@settings(FUZZ, max_examples=60)
@given(meshes(), st.integers(0, 10**6), st.sampled_from(["nul", "cut-utf16"]))
def test_undecodable_mesh_files_are_refused_naming_the_file(mesh, where, how):
    lines = _obj_text(*mesh, "x", ascii_only=True)
    data = "\n".join(lines).encode("utf-8")
    if how == "nul":
        k = where % (len(data) + 1)
        data = data[:k] + b"\x00" + data[k:]
    else:
        data = b"\xff\xfe" + "\n".join(lines).encode("utf-16-le")[:-1]
    with tempfile.TemporaryDirectory() as folder:
        path = pathlib.Path(folder) / "m.obj"
        path.write_bytes(data)
        try:
            M.load_mesh(path)
        except ValueError as error:
            assert str(error).startswith(f"{path}: "), error
        else:
            raise AssertionError(f"{how} at {where} loaded")


# ------------------------------------------------------------------ pbrt-v3 numbers

#: (a pbrt line with `{v}`, how many numbers it takes and their range, what to read back)
PBRT_FORMS = [
    ("Translate {v}", 3, finite, lambda s: s.shapes[0].sphere[0]),
    ('Shape "sphere" "float radius" [ {v} ]', 1, st.floats(1e-3, 1e6),
     lambda s: s.shapes[0].sphere[1]),
    ('Material "matte" "rgb Kd" [ {v} ]', 3, st.floats(1e-3, 1),
     lambda s: s.shapes[0].material.reflectance),
]


def _pbrt(line: str):
    from jaxmis.scenefile.pbrt import load_pbrt

    shape = "" if line.startswith("Shape") else 'Shape "sphere" "float radius" [ 1 ]\n'
    with tempfile.TemporaryDirectory() as folder:
        path = pathlib.Path(folder) / "scene.pbrt"
        path.write_text(f'Camera "perspective"\nWorldBegin\n{line}\n{shape}WorldEnd\n')
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SceneFileWarning)
            try:
                return path, load_pbrt(path).scene, None
            except SceneFileError as error:
                return path, None, error


@settings(FUZZ, max_examples=60)
@given(st.sampled_from(PBRT_FORMS), st.data())
def test_pbrt_numbers_read_as_written(form, data):
    line, count, values, read = form
    text, expected = data.draw(written_numbers(count, values))
    text = text.replace(",", " ")  # pbrt separates by white space only
    _, scene, error = _pbrt(line.replace("{v}", text))
    assert error is None, (text, error)
    np.testing.assert_allclose(np.asarray(read(scene), float), expected, rtol=1e-12)


@settings(FUZZ, max_examples=60)
@given(st.sampled_from(PBRT_FORMS), st.sampled_from(BAD))
def test_pbrt_malformed_numbers_name_file_line(form, bad):
    """Python's float() takes 1_000, non-ASCII digits, inf and nan; pbrt (C) does not."""
    line, count, _, _ = form
    text = " ".join(["1"] * (count - 1) + [bad.replace(",", " ; ")])
    path, scene, error = _pbrt(line.replace("{v}", text))
    assert scene is None, (line, text)
    assert str(error).startswith(f"{path}:3: "), error

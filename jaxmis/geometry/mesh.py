"""Triangle meshes for scene building (numpy), with Mitsuba 3's built-in shapes.

The geometric normal of face `(i, j, k)` is `normalize(cross(v_j - v_i, v_k - v_i))`
(counter-clockwise winding, as in Mitsuba and Embree).
"""

from __future__ import annotations

import dataclasses
import io
import os

import numpy as np
from jaxtyping import Float, Int

from .transform import identity, matrix, transform_points

__all__ = ["TriangleMesh", "cube", "disk", "load_mesh", "merge", "rectangle"]


@dataclasses.dataclass(frozen=True)
class TriangleMesh:
    """An indexed triangle mesh.

    **Arguments:**

    - `vertices`: `[V, 3]` positions, stored as float64.
    - `faces`: `[F, 3]` vertex indices, stored as int32. `F = 0` (an empty mesh) is allowed.

    **Raises:** `ValueError` on wrong shapes, non-finite vertices or out-of-range indices.
    """

    vertices: Float[np.ndarray, "V 3"]
    faces: Int[np.ndarray, "F 3"]

    def __post_init__(self):
        v = np.array(self.vertices, dtype=np.float64)
        f = np.asarray(self.faces)
        v = v.reshape(0, 3) if v.size == 0 else v
        f = f.reshape(0, 3) if f.size == 0 else f
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"vertices must have shape [V, 3], got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"faces must have shape [F, 3], got {f.shape}")
        if f.size and not np.issubdtype(f.dtype, np.integer):
            raise ValueError(f"faces must be integers, got dtype {f.dtype}")
        if not np.all(np.isfinite(v)):
            raise ValueError("vertices contain non-finite values")
        if f.size and (f.min() < 0 or f.max() >= len(v)):
            raise ValueError(f"face indices must lie in [0, {len(v)}), got [{f.min()}, {f.max()}]")
        v.setflags(write=False)
        f = f.astype(np.int32)
        f.setflags(write=False)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)

    @property
    def num_faces(self) -> int:
        return len(self.faces)

    def _cross(self) -> Float[np.ndarray, "F 3"]:
        p0, p1, p2 = (self.vertices[self.faces[:, i]] for i in range(3))
        return np.cross(p1 - p0, p2 - p0)

    def face_areas(self) -> Float[np.ndarray, " F"]:
        """Per-face areas."""
        return 0.5 * np.linalg.norm(self._cross(), axis=-1)

    def area(self) -> float:
        """Total surface area."""
        return float(self.face_areas().sum())

    def face_normals(self) -> Float[np.ndarray, "F 3"]:
        """Unit geometric normals (zero for degenerate faces)."""
        c = self._cross()
        n = np.linalg.norm(c, axis=-1, keepdims=True)
        return np.divide(c, n, out=np.zeros_like(c), where=n > 0)

    def transformed(self, to_world) -> TriangleMesh:
        """Vertices mapped by the affine `to_world`; faces (and so winding) unchanged."""
        return TriangleMesh(transform_points(matrix(to_world), self.vertices), self.faces)

    def flipped(self) -> TriangleMesh:
        """The same surface with reversed winding (normals negated)."""
        return TriangleMesh(self.vertices, self.faces[:, ::-1])


def _analytic(mesh: TriangleMesh, to_world) -> TriangleMesh:
    # Mitsuba's analytic rectangle and disk take their normal as to_world applied to a normal
    # (inverse transpose); moving the vertices negates that when det < 0, so flip back.
    # (Mitsuba's rectangle *intersection* reports the winding normal instead: under a mirroring
    # to_world its ray hits and its position samples disagree; we follow the samples.)
    m = identity() if to_world is None else matrix(to_world)
    out = mesh.transformed(m)
    return out.flipped() if np.linalg.det(m[:3, :3]) < 0 else out


def rectangle(to_world=None) -> TriangleMesh:
    """Mitsuba's `rectangle`: $[-1, 1]^2$ in the plane $z = 0$, normal $+z$, then `to_world`."""
    v = [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]
    return _analytic(TriangleMesh(v, [[0, 1, 2], [0, 2, 3]]), to_world)


def disk(to_world=None, segments: int = 64) -> TriangleMesh:
    """Mitsuba's `disk`: the unit disk in $z = 0$, normal $+z$, then `to_world`.

    Triangulated as a fan of `segments` triangles inscribed in the circle, so its area is
    $\\frac{n}{2}\\sin(2\\pi/n)$ rather than $\\pi$ (0.16% less for `n = 64`).
    """
    if segments < 3:
        raise ValueError(f"disk needs at least 3 segments, got {segments}")
    phi = 2 * np.pi * np.arange(segments) / segments
    v = np.concatenate([[[0.0, 0.0, 0.0]], np.stack([np.cos(phi), np.sin(phi), 0 * phi], -1)])
    i = np.arange(segments)
    f = np.stack([np.zeros_like(i), 1 + i, 1 + (i + 1) % segments], -1)
    return _analytic(TriangleMesh(v, f), to_world)


def cube(to_world=None) -> TriangleMesh:
    """Mitsuba's `cube`: $[-1, 1]^3$ with outward normals, vertices mapped by `to_world`.

    Like Mitsuba's (a mesh), a mirroring `to_world` turns the normals inward.
    """
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
    # vertex index = 4*(x>0) + 2*(y>0) + (z>0); two counter-clockwise triangles per side.
    quads = [
        [0, 1, 3, 2],  # -x
        [4, 6, 7, 5],  # +x
        [0, 4, 5, 1],  # -y
        [2, 3, 7, 6],  # +y
        [0, 2, 6, 4],  # -z
        [1, 5, 7, 3],  # +z
    ]
    f = [t for a, b, c, d in quads for t in ([a, b, c], [a, c, d])]
    m = TriangleMesh(v, f)
    return m if to_world is None else m.transformed(to_world)


_BOMS = ((b"\xef\xbb\xbf", "utf-8"), (b"\xff\xfe", "utf-16-le"), (b"\xfe\xff", "utf-16-be"))


def _decode_text(data: bytes, path: str) -> str:
    """Text as exporters write it: a UTF-8 or UTF-16 byte-order mark is honoured, then UTF-8,
    else Latin-1 (OBJ and PLY headers are ASCII; Mitsuba reads them as bytes, so comments in
    any ASCII-compatible encoding do not matter). NUL bytes outside UTF-16 are refused."""
    for bom, codec in _BOMS:
        if data.startswith(bom):
            try:
                return data[len(bom):].decode(codec)
            except UnicodeDecodeError as e:
                raise ValueError(f"{path}: invalid {codec} text after its byte-order mark "
                                 f"(byte {e.start + len(bom)})") from None
    nul = data.find(b"\0")
    if nul >= 0:
        raise ValueError(f"{path}: not a text file (NUL byte at offset {nul}; UTF-16 without "
                         "a byte-order mark, or a binary file?)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def _mesh_source(path: str, ext: str) -> io.BytesIO:
    """The file's bytes with the text parts re-encoded as plain UTF-8 (no byte-order mark),
    which is what trimesh's readers expect."""
    with open(path, "rb") as f:
        data = f.read()
    if ext == ".obj":  # any line ending: CR LF, LF or CR alone
        text = _decode_text(data, path).replace("\r\n", "\n").replace("\r", "\n")
        return io.BytesIO(text.encode("utf-8"))
    head, sep, body = data.partition(b"end_header")  # PLY: a text header, then any body
    if not sep:
        raise ValueError(f"{path}: not a PLY file (no end_header)")
    return io.BytesIO(_decode_text(head, path).encode("utf-8") + sep + body)


def load_mesh(path: str | os.PathLike, to_world=None) -> TriangleMesh:
    """Load a triangle mesh from a `.obj` or `.ply` file (via trimesh), then apply `to_world`.

    Polygons are triangulated; vertices are kept as stored (no merging or reordering). Text
    (OBJ files, PLY headers) may be UTF-8, UTF-16 with a byte-order mark, or in an 8-bit
    encoding (read as Latin-1), with any line endings.

    **Raises:** `FileNotFoundError` if the file is missing, `ValueError` (naming the file) if it
    has another extension, cannot be decoded or parsed, or contains no triangles.
    """
    import trimesh

    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".obj", ".ply"):
        raise ValueError(f"{path}: unsupported mesh format {ext!r} (use .obj or .ply)")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"mesh file not found: {path}")
    source = _mesh_source(path, ext)
    try:
        tm = trimesh.load(source, file_type=ext[1:], force="mesh", process=False,
                          resolver=trimesh.resolvers.FilePathResolver(path))
        mesh = TriangleMesh(np.asarray(tm.vertices), np.asarray(tm.faces))
    except Exception as e:  # trimesh raises many kinds of errors on malformed files
        raise ValueError(f"{path}: cannot read mesh ({type(e).__name__}: {e})") from e
    if mesh.num_faces == 0:
        raise ValueError(f"{path}: mesh has no triangles")
    return mesh if to_world is None else mesh.transformed(to_world)


def merge(meshes) -> tuple[TriangleMesh, Int[np.ndarray, " F"]]:
    """Concatenate meshes into one.

    **Returns:** `(mesh, source)` where `source[f]` (int32) is the index in `meshes` of the mesh
    that face `f` came from. Faces keep their order.
    """
    meshes = list(meshes)
    if not meshes:
        return TriangleMesh(np.zeros((0, 3)), np.zeros((0, 3), np.int32)), np.zeros(0, np.int32)
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    v = np.concatenate([m.vertices for m in meshes])
    f = np.concatenate([m.faces.astype(np.int64) + o for m, o in zip(meshes, offsets)])
    src = np.repeat(np.arange(len(meshes), dtype=np.int32), [m.num_faces for m in meshes])
    return TriangleMesh(v, f), src

"""4×4 affine transforms with Mitsuba 3 conventions (numpy, float64).

A transform is a `(4, 4)` float64 matrix acting on column vectors, $p' = M p$. Angles are in
degrees. Like a Mitsuba XML `<transform>` block, [`compose`][] applies its arguments in order:
`compose(A, B)` means "A, then B", i.e. `B @ A`.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

__all__ = [
    "compose",
    "identity",
    "look_at",
    "matrix",
    "rotate",
    "scale",
    "transform_normals",
    "transform_points",
    "transform_vectors",
    "translate",
]

Matrix4 = Float[np.ndarray, "4 4"]


def _vec3(v, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers, got {v!r}")
    return a


def identity() -> Matrix4:
    """The identity transform."""
    return np.eye(4)


def translate(v) -> Matrix4:
    """Translation by the 3-vector `v`."""
    m = np.eye(4)
    m[:3, 3] = _vec3(v, "translate")
    return m


def scale(s) -> Matrix4:
    """Scaling by a scalar or a per-axis 3-vector (must be non-zero)."""
    a = np.asarray(s, dtype=np.float64)
    a = np.full(3, float(a)) if a.ndim == 0 else _vec3(a, "scale")
    if not np.all(np.isfinite(a)) or np.any(a == 0):
        raise ValueError(f"scale must be finite and non-zero, got {s!r}")
    return np.diag([*a, 1.0])


def rotate(axis, angle: float) -> Matrix4:
    """Right-handed rotation by `angle` degrees about `axis` (Mitsuba's `Transform4f.rotate`).

    The axis is normalised first; Mitsuba uses it as given, which agrees for a unit axis.
    """
    a = _vec3(axis, "rotation axis")
    norm = np.linalg.norm(a)
    if norm == 0:
        raise ValueError("rotation axis must be non-zero")
    x, y, z = a / norm
    th = np.deg2rad(float(angle))
    s, c = np.sin(th), np.cos(th)
    k = 1.0 - c
    m = np.eye(4)
    m[:3, :3] = [
        [x * x * k + c, x * y * k - z * s, x * z * k + y * s],
        [y * x * k + z * s, y * y * k + c, y * z * k - x * s],
        [z * x * k - y * s, z * y * k + x * s, z * z * k + c],
    ]
    return m


def look_at(origin, target, up) -> Matrix4:
    """Mitsuba's `look_at`: local +z looks from `origin` toward `target`, +y is up, +x is left.

    Columns are `[left, new_up, dir, origin]` with `dir = normalize(target - origin)`,
    `left = normalize(cross(up, dir))`, `new_up = cross(dir, left)`.
    """
    o, t, u = _vec3(origin, "origin"), _vec3(target, "target"), _vec3(up, "up")
    d = t - o
    if np.linalg.norm(d) == 0:
        raise ValueError("look_at: origin and target coincide")
    d = d / np.linalg.norm(d)
    left = np.cross(u, d)
    if np.linalg.norm(left) < 1e-12 * max(np.linalg.norm(u), 1e-300):
        raise ValueError("look_at: up is parallel to the viewing direction")
    left = left / np.linalg.norm(left)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = left, np.cross(d, left), d, o
    return m


def matrix(values) -> Matrix4:
    """A transform from 16 row-major values (Mitsuba's `<matrix value="...">`) or a 4×4 array.

    **Raises:** `ValueError` if a value is non-finite, the last row is not `[0, 0, 0, 1]`
    (not affine) or the linear part is singular.
    """
    m = np.asarray(values, dtype=np.float64)
    if m.size != 16:
        raise ValueError(f"matrix needs 16 values, got {m.size}")
    m = m.reshape(4, 4)
    if not np.all(np.isfinite(m)):
        raise ValueError(f"matrix has non-finite entries: {m.tolist()}")
    if not np.array_equal(m[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError(f"matrix is not affine (last row {m[3]} != [0 0 0 1])")
    lin = m[:3, :3]
    if abs(np.linalg.det(lin)) <= 1e-12 * max(np.abs(lin).max(), 1e-300) ** 3:
        raise ValueError(f"matrix is singular: {m.tolist()}")
    return m.copy()


def compose(*transforms) -> Matrix4:
    """Chain transforms in application order: `compose(A, B, C) = C @ B @ A`."""
    m = np.eye(4)
    for t in transforms:
        m = matrix(t) @ m
    return m


def transform_points(m: Matrix4, p: Float[np.ndarray, "*batch 3"]) -> Float[np.ndarray, "*batch 3"]:
    """Apply `m` to points (with translation)."""
    m = np.asarray(m, dtype=np.float64)
    return np.asarray(p, dtype=np.float64) @ m[:3, :3].T + m[:3, 3]


def transform_vectors(
    m: Matrix4, v: Float[np.ndarray, "*batch 3"]
) -> Float[np.ndarray, "*batch 3"]:
    """Apply the linear part of `m` to vectors (no translation, no normalisation)."""
    return np.asarray(v, dtype=np.float64) @ np.asarray(m, dtype=np.float64)[:3, :3].T


def transform_normals(
    m: Matrix4, n: Float[np.ndarray, "*batch 3"]
) -> Float[np.ndarray, "*batch 3"]:
    """Apply the inverse transpose of the linear part of `m` to normals (not renormalised)."""
    inv = np.linalg.inv(np.asarray(m, dtype=np.float64)[:3, :3])
    return np.asarray(n, dtype=np.float64) @ inv

"""Ray tracing with Embree (the library embreex ships, in 16-ray packets: `_packets`) for
triangles plus numpy for analytic spheres.

This is the non-differentiable half of the renderer: it finds *which* primitive each ray hits;
[`jaxmis.geometry.hits`][] recomputes the hit differentiably.

Conventions: rays are `origins + t * dirs` with `[N, 3]` arrays (any float dtype; Embree
sees float32, spheres are intersected in float64); directions need not be unit and `t` is in
units of their length. Embree's `tnear` is 0, so rays leaving a surface must start from
[`RayTracer.offset_origin`][].
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numpy as np
from jaxtyping import Bool, Float, Int

from ._packets import TriangleScene
from .mesh import TriangleMesh
from .sphere import Spheres, spheres_closest_hit

__all__ = ["CrossingTracer", "Hits", "RayTracer"]

#: Origin offset as a fraction of the largest absolute scene coordinate.
RELATIVE_EPSILON = 1e-4


class Hits(NamedTuple):
    """Closest hits: `t` float64 `[N]` (`inf` on a miss) and global `prim` int32 `[N]`
    (triangles `0..F-1`, spheres `F..F+S-1`, `-1` on a miss)."""

    t: Float[np.ndarray, " N"]
    prim: Int[np.ndarray, " N"]


class RayTracer:
    """Closest-hit and occlusion queries on one triangle mesh plus spheres.

    **Arguments:**

    - `mesh`: the (merged) triangle mesh; may be empty or `None`.
    - `spheres`: analytic spheres or `None`.
    - `threads`: worker threads (default: the CPUs available). Embree releases the GIL.
    - `chunk_size`: rays per task handed to a thread.
    - `robust`: Embree's robust mode (`RTC_SCENE_FLAG_ROBUST`: no traversal optimizations
      that lower the arithmetic accuracy). Off, as in Mitsuba 3: closest hits and
      occlusion rays on the validation scenes are 20% faster, renders 7%.

    The scene is immutable: build a new tracer when the geometry changes.
    """

    def __init__(
        self,
        mesh: TriangleMesh | None = None,
        spheres: Spheres | None = None,
        *,
        threads: int | None = None,
        chunk_size: int = 1 << 16,
        robust: bool = False,
    ):
        self.mesh = mesh if mesh is not None else TriangleMesh(np.zeros((0, 3)), np.zeros((0, 3)))
        self.spheres = spheres if spheres is not None else Spheres(np.zeros((0, 3)), np.zeros(0))
        self.threads = threads or len(os.sched_getaffinity(0))
        self.chunk_size = int(chunk_size)
        self.num_triangles, self.num_spheres = self.mesh.num_faces, len(self.spheres)
        self._face_normals = self.mesh.face_normals()
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        self._scene = None
        if self.num_triangles:
            self._scene = TriangleScene(self.mesh.vertices, self.mesh.faces, robust=robust)
        # largest absolute coordinate on any surface: sets the float32 error scale
        coords = np.concatenate(
            [
                np.abs(self.mesh.vertices[self.mesh.faces.ravel()]).ravel(),
                (np.abs(self.spheres.centers) + self.spheres.radii[:, None]).ravel(),
            ]
        )
        extent = float(coords.max()) if coords.size else 0.0
        #: Distance by which [`offset_origin`][] moves a point off its surface.
        self.epsilon = RELATIVE_EPSILON * (extent if extent > 0 else 1.0)

    # -- queries -------------------------------------------------------------------------

    def _map(self, fn, n: int) -> None:
        starts = range(0, n, self.chunk_size)
        if self._pool is None or n <= self.chunk_size:
            for s in starts:
                fn(slice(s, min(s + self.chunk_size, n)))
            return
        list(self._pool.map(lambda s: fn(slice(s, min(s + self.chunk_size, n))), starts))

    @staticmethod
    def _rays(origins, dirs):
        o, d = np.asarray(origins), np.asarray(dirs)
        if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
            raise ValueError(f"origins and dirs must both be [N, 3], got {o.shape}, {d.shape}")
        return o, d

    def closest_hit(
        self, origins: Float[np.ndarray, "N 3"], dirs: Float[np.ndarray, "N 3"]
    ) -> Hits:
        """The nearest hit with `t > 0` for each ray."""
        o, d = self._rays(origins, dirs)
        t = np.full(len(o), np.inf)
        prim = np.full(len(o), -1, np.int32)

        def work(sl):
            if self._scene is not None:
                hit_t = np.empty(sl.stop - sl.start, np.float32)
                self._scene.closest(np.ascontiguousarray(o[sl], np.float32),
                                    np.ascontiguousarray(d[sl], np.float32), prim[sl], hit_t)
                t[sl] = hit_t
            if self.num_spheres:
                ts, ks = spheres_closest_hit(self.spheres, o[sl], d[sl])
                closer = ts < t[sl]
                t[sl] = np.where(closer, ts, t[sl])
                prim[sl] = np.where(closer, ks + self.num_triangles, prim[sl])

        self._map(work, len(o))
        return Hits(t, prim)

    def occluded(
        self,
        origins: Float[np.ndarray, "N 3"],
        dirs: Float[np.ndarray, "N 3"],
        tmax: Float[np.ndarray, " N"] | float = np.inf,
    ) -> Bool[np.ndarray, " N"]:
        """Whether anything is hit with `0 < t < tmax` (`tmax` scalar or `[N]`)."""
        o, d = self._rays(origins, dirs)
        tmax = np.broadcast_to(np.asarray(tmax, np.float64), (len(o),))
        out = np.zeros(len(o), bool)

        def work(sl):
            if self._scene is not None:
                far = np.minimum(tmax[sl], np.finfo(np.float32).max).astype(np.float32)
                self._scene.occluded(np.ascontiguousarray(o[sl], np.float32),
                                     np.ascontiguousarray(d[sl], np.float32), far, out[sl])
            if self.num_spheres:
                out[sl] |= spheres_closest_hit(self.spheres, o[sl], d[sl], tmax[sl])[1] >= 0

        self._map(work, len(o))
        return out

    def triangle_hits(
        self, origins: Float[np.ndarray, "N 3"], dirs: Float[np.ndarray, "N 3"], *,
        with_t: bool = True,
    ) -> tuple[Int[np.ndarray, " N"], Float[np.ndarray, " N"] | None]:
        """Closest triangle hits only (spheres are the caller's, e.g. inside a kernel):
        `(prim, t)`, float32 `t` (`inf` on a miss) only if `with_t`. Arrays are used as given
        when float32 and C-contiguous (read-only is fine), else converted."""
        o, d = (np.ascontiguousarray(a, np.float32) for a in self._rays(origins, dirs))
        prim = np.full(len(o), -1, np.int32)
        t = np.full(len(o), np.inf, np.float32) if with_t else None
        if self._scene is None:
            return prim, t

        def work(sl):
            self._scene.closest(o[sl], d[sl], prim[sl], t[sl] if with_t else None)

        self._map(work, len(o))
        return prim, t

    def triangles_occluded(
        self, origins: Float[np.ndarray, "N 3"], dirs: Float[np.ndarray, "N 3"],
        tmax: Float[np.ndarray, " N"],
    ) -> Bool[np.ndarray, " N"]:
        """Occlusion by triangles only, `0 < t < tmax`; arrays as in `triangle_hits`."""
        o, d = (np.ascontiguousarray(a, np.float32) for a in self._rays(origins, dirs))
        far = np.minimum(np.asarray(tmax, np.float32), np.finfo(np.float32).max)
        out = np.zeros(len(o), bool)
        if self._scene is None:
            return out

        def work(sl):
            self._scene.occluded(o[sl], d[sl], far[sl], out[sl])

        self._map(work, len(o))
        return out

    # -- surfaces and self-intersection -----------------------------------------------------

    def normals(
        self, prim: Int[np.ndarray, " N"], points: Float[np.ndarray, "N 3"]
    ) -> Float[np.ndarray, "N 3"]:
        """Unit geometric normals at `points` on primitives `prim` (zero where `prim == -1`)."""
        prim = np.asarray(prim)
        n = np.zeros((len(prim), 3))
        tri = (prim >= 0) & (prim < self.num_triangles)
        n[tri] = self._face_normals[prim[tri]]
        sph = prim >= self.num_triangles
        k = prim[sph] - self.num_triangles
        n[sph] = (
            np.asarray(points, np.float64)[sph] - self.spheres.centers[k]
        ) / self.spheres.radii[k, None]
        return n

    def offset_origin(
        self, p: Float[np.ndarray, "N 3"], n: Float[np.ndarray, "N 3"], d: Float[np.ndarray, "N 3"]
    ) -> Float[np.ndarray, "N 3"]:
        """Move surface points `p` by `epsilon` along their geometric normal `n`, to the side
        that direction `d` leaves toward, so a ray from there does not hit its own surface."""
        p, n, d = (np.asarray(a, np.float64) for a in (p, n, d))
        length = np.linalg.norm(n, axis=-1, keepdims=True)
        unit = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
        side = np.where(np.sum(unit * d, axis=-1, keepdims=True) < 0, -1.0, 1.0)
        return p + (side * self.epsilon) * unit

    def visible(
        self,
        p: Float[np.ndarray, "N 3"],
        n_p: Float[np.ndarray, "N 3"],
        q: Float[np.ndarray, "N 3"],
        n_q: Float[np.ndarray, "N 3"],
    ) -> Bool[np.ndarray, " N"]:
        """Mutual visibility of surface points `p` and `q` (normals `n_p`, `n_q`).

        Both ends are offset off their surfaces toward each other and the shadow ray runs
        between the offset points (`tmax = 1`), so neither surface blocks it.
        """
        p, q = np.asarray(p, np.float64), np.asarray(q, np.float64)
        a = self.offset_origin(p, n_p, q - p)
        b = self.offset_origin(q, n_q, p - q)
        return ~self.occluded(a, b - a, 1.0)


class CrossingTracer:
    """Which groups of triangles (e.g. the lights of a scene's emitting triangles) each ray
    crosses, all of them, not only the nearest: an Embree scene of those triangles only,
    queried repeatedly along each ray (`_packets.TriangleScene.crossed_groups`).

    **Arguments:**

    - `vertices` `[V, 3]`, `faces` `[F, 3]`: the triangles; `group` `[F]` int: each one's group.
    - `max_hits`: groups recorded per ray (`M`).
    - `threads`, `chunk_size`: as for `RayTracer`.

    Traversal is in float32: within its rounding of an edge a ray may be given a triangle
    that an exact test rejects (harmless where the caller tests exactly, as the crossing
    densities do) or lose one that it accepts. Triangles that overlap in one plane are hit
    at the same `t`: only one of them is found (see `crossed_groups`).
    """

    def __init__(self, vertices, faces, group, *, max_hits: int = 8,
                 threads: int | None = None, chunk_size: int = 1 << 16):
        self.group = np.ascontiguousarray(group, np.int32)
        self.max_hits = int(max_hits)
        self._scene = TriangleScene(vertices, faces)
        self._tracer = RayTracer(threads=threads, chunk_size=chunk_size)  # its thread pool

    def groups(self, origins: Float[np.ndarray, "N 3"], dirs: Float[np.ndarray, "N 3"]
               ) -> tuple[Int[np.ndarray, "N M"], Int[np.ndarray, " N"]]:
        """`(ids, count)`: per ray the distinct groups crossed at `t > 0`, nearest first
        (`[N, max_hits]`, -1 padded), and how many (`max_hits + 1`: more, some missing)."""
        o, d = (np.ascontiguousarray(a, np.float32)
                for a in RayTracer._rays(origins, dirs))
        ids = np.empty((len(o), self.max_hits), np.int32)
        count = np.empty(len(o), np.int32)

        def work(sl):
            self._scene.crossed_groups(o[sl], d[sl], self.group, ids[sl], count[sl])

        self._tracer._map(work, len(o))
        return ids, count

"""Embree's 16-ray packet queries, called from numba loops (no Python per packet).

embreex wraps only Embree's single-ray calls; its own Embree library (the one its wheel ships)
also has `rtcIntersect16` / `rtcOccluded16`. This module builds a triangle scene with that
library through ctypes and traces rays 16 at a time from a numba loop that releases the GIL.
Measured against embreex's `run` on the validation scenes' 256x256 camera rays, one thread:
closest hits 1.8-2.0x (19.5 -> 38 Mrays/s on box_area_v3), occlusion 3-4x (37 -> 113), and
2-4x on the same rays shuffled (incoherent).

Ray packet layout (Embree 4 `RTCRayHit16`, 64-byte aligned, floats in lanes of 16): the ray's
org_x, org_y, org_z, tnear, dir_x, dir_y, dir_z, time, tfar, mask, id, flags, then the hit's
Ng_x, Ng_y, Ng_z, u, v, primID, geomID, instID, instPrimID.
"""

from __future__ import annotations

import ctypes
import glob
import os

import embreex
import numpy as np
from numba import njit

_LANES = 16
_TNEAR, _TIME, _TFAR, _MASK, _ID, _FLAGS = 3, 7, 8, 9, 10, 11  # ray fields (lane blocks)
_PRIM, _GEOM = 17, 18  # hit fields
_FIELDS = 21  # ray and hit fields, with instID and instPrimID
_INVALID = np.uint32(0xFFFFFFFF)
_ROBUST = 1 << 2  # RTC_SCENE_FLAG_ROBUST
_GEOMETRY_TRIANGLE, _BUFFER_INDEX, _BUFFER_VERTEX = 0, 0, 1
_FORMAT_UINT3, _FORMAT_FLOAT3 = 0x5003, 0x9003


def _library() -> ctypes.CDLL:
    """Embree as shipped in the embreex wheel (Linux `embreex.libs`, macOS `.dylibs`)."""
    here = os.path.dirname(embreex.__file__)
    found = [p for pattern in ("../embreex.libs/libembree4*", ".dylibs/libembree4*",
                               "libembree4*", "../embreex.libs/embree4*.dll", "embree4*.dll")
             for p in glob.glob(os.path.join(here, pattern))]
    if not found:
        raise ImportError(f"the Embree library of embreex was not found next to {here}")
    return ctypes.CDLL(found[0])


_lib = _library()
_vp = ctypes.c_void_p
for _name, _res, _args in (
        ("rtcNewDevice", _vp, [ctypes.c_char_p]), ("rtcReleaseDevice", None, [_vp]),
        ("rtcGetDeviceError", ctypes.c_int, [_vp]), ("rtcNewScene", _vp, [_vp]),
        ("rtcSetSceneFlags", None, [_vp, ctypes.c_int]), ("rtcCommitScene", None, [_vp]),
        ("rtcReleaseScene", None, [_vp]), ("rtcNewGeometry", _vp, [_vp, ctypes.c_int]),
        ("rtcSetNewGeometryBuffer", _vp, [_vp, ctypes.c_int, ctypes.c_uint, ctypes.c_int,
                                          ctypes.c_size_t, ctypes.c_size_t]),
        ("rtcCommitGeometry", None, [_vp]), ("rtcAttachGeometry", ctypes.c_uint, [_vp, _vp]),
        ("rtcReleaseGeometry", None, [_vp])):
    getattr(_lib, _name).restype, getattr(_lib, _name).argtypes = _res, _args
_query = ctypes.CFUNCTYPE(None, _vp, _vp, _vp, _vp)  # (valid, scene, packet, arguments)
_intersect16 = _query(ctypes.cast(_lib.rtcIntersect16, _vp).value)
_occluded16 = _query(ctypes.cast(_lib.rtcOccluded16, _vp).value)


class TriangleScene:
    """An Embree scene of one triangle mesh (`vertices` `[V, 3]`, `faces` `[F, 3]`)."""

    def __init__(self, vertices, faces, *, robust: bool = False):
        self._device = _lib.rtcNewDevice(None)
        self.pointer = _lib.rtcNewScene(self._device)
        if robust:
            _lib.rtcSetSceneFlags(self.pointer, _ROBUST)
        geometry = _lib.rtcNewGeometry(self._device, _GEOMETRY_TRIANGLE)
        for kind, fmt, data in ((_BUFFER_VERTEX, _FORMAT_FLOAT3, np.ascontiguousarray(
                vertices, np.float32)), (_BUFFER_INDEX, _FORMAT_UINT3,
                                         np.ascontiguousarray(faces, np.uint32))):
            target = _lib.rtcSetNewGeometryBuffer(geometry, kind, 0, fmt, 12, len(data))
            ctypes.memmove(target, data.ctypes.data, data.nbytes)  # `data` is alive here
        _lib.rtcCommitGeometry(geometry)
        _lib.rtcAttachGeometry(self.pointer, geometry)
        _lib.rtcReleaseGeometry(geometry)
        _lib.rtcCommitScene(self.pointer)
        if (error := _lib.rtcGetDeviceError(self._device)) != 0:
            raise RuntimeError(f"Embree could not build the scene (RTCError {error})")

    def __del__(self):
        if getattr(self, "pointer", None):
            _lib.rtcReleaseScene(self.pointer)
            _lib.rtcReleaseDevice(self._device)

    def closest(self, o, d, prim, t=None):
        """Closest hits of rays `o + t d` (float32 `[N, 3]`) into `prim` (int32 `[N]`, -1 on a
        miss) and, if given, `t` (float32, inf on a miss)."""
        _closest(_intersect16, self.pointer, o, d, prim, t if t is not None else
                 np.empty(0, np.float32))

    def occluded(self, o, d, tmax, out):
        """Whether anything is hit with `0 < t < tmax` (float32 `[N]`), into `out` (bool)."""
        _occluded(_occluded16, self.pointer, o, d, tmax, out)

    def crossed_groups(self, o, d, group, ids, count):
        """Every distinct `group[prim]` (int32 `[F]`) that the rays `o + t d`, `t > 0`, cross,
        nearest first, into `ids` (int32 `[N, M]`, -1 padded), and into `count` (int32 `[N]`)
        how many were found, `M + 1` where there may be more than `M` (some are missing).

        Repeated closest hits, each query starting just past the last hit (`tnear` advanced by
        2^-20 of `t`), until a lane misses: a crossing within that distance behind another is
        skipped, as are hits of a group already found (a rectangle's second triangle)."""
        _crossed_groups(_intersect16, self.pointer, o, d, group, ids, count)


@njit(nogil=True, cache=True)
def _packet():
    """A zeroed packet (`[fields, 16]` float32, 64-byte aligned) and its valid mask."""
    raw = np.zeros((_FIELDS + 1) * _LANES, np.float32)
    start = (-raw.ctypes.data % 64) // 4
    return raw[start:start + _FIELDS * _LANES].reshape(_FIELDS, _LANES), np.zeros(_LANES,
                                                                                np.int32)


@njit(nogil=True, cache=True)
def _load(packet, valid, o, d, tfar, start, n):
    """Rays `start ..` into the packet (lanes past `n` invalid, holding ray `start`)."""
    bits = packet.view(np.uint32)
    for j in range(_LANES):
        i = start + j if start + j < n else start
        valid[j] = -1 if start + j < n else 0
        packet[0, j], packet[1, j], packet[2, j] = o[i, 0], o[i, 1], o[i, 2]
        packet[4, j], packet[5, j], packet[6, j] = d[i, 0], d[i, 1], d[i, 2]
        packet[_TNEAR, j] = packet[_TIME, j] = 0.0
        packet[_TFAR, j] = tfar[i] if tfar.shape[0] else np.inf
        bits[_MASK, j], bits[_ID, j], bits[_FLAGS, j] = _INVALID, 0, 0
        bits[_GEOM, j] = _INVALID


@njit(nogil=True, cache=True)
def _closest(query, scene, o, d, prim, t):
    packet, valid = _packet()
    bits = packet.view(np.uint32)
    n, none = o.shape[0], np.empty(0, np.float32)
    for start in range(0, n, _LANES):
        _load(packet, valid, o, d, none, start, n)
        query(valid.ctypes.data, scene, packet.ctypes.data, 0)
        for j in range(min(_LANES, n - start)):
            hit = bits[_GEOM, j] != _INVALID
            prim[start + j] = bits[_PRIM, j] if hit else -1
            if t.shape[0]:
                t[start + j] = packet[_TFAR, j] if hit else np.inf


@njit(nogil=True, cache=True)
def _occluded(query, scene, o, d, tmax, out):
    packet, valid = _packet()
    n = o.shape[0]
    for start in range(0, n, _LANES):
        _load(packet, valid, o, d, tmax, start, n)
        query(valid.ctypes.data, scene, packet.ctypes.data, 0)
        for j in range(min(_LANES, n - start)):
            out[start + j] = packet[_TFAR, j] == -np.inf  # Embree's mark of a blocked ray


_ADVANCE = np.float32(1.0 + 2.0 ** -20)  # tnear past a hit, relative to its t
_TINY = np.float32(1e-30)  # tnear past a hit at t = 0


@njit(nogil=True, cache=True)
def _crossed_groups(query, scene, o, d, group, ids, count):
    packet, valid = _packet()
    bits = packet.view(np.uint32)
    n, m = ids.shape
    none = np.empty(0, np.float32)
    ids[:] = -1
    count[:] = 0
    for start in range(0, n, _LANES):
        _load(packet, valid, o, d, none, start, n)
        lanes = min(_LANES, n - start)
        # each query finds a new triangle further along: at most all of them
        for _ in range(group.shape[0] + 1):
            query(valid.ctypes.data, scene, packet.ctypes.data, 0)
            active = False
            for j in range(lanes):
                if valid[j] == 0:
                    continue
                if bits[_GEOM, j] == _INVALID:
                    valid[j] = 0
                    continue
                i = start + j
                g = group[bits[_PRIM, j]]
                new = True
                for k in range(min(count[i], m)):
                    new = new and ids[i, k] != g
                if new:
                    if count[i] < m:
                        ids[i, count[i]] = g
                    count[i] += 1
                if count[i] > m:  # overflow: known, stop this ray
                    valid[j] = 0
                    continue
                t = packet[_TFAR, j]
                packet[_TNEAR, j] = t * _ADVANCE + _TINY
                packet[_TFAR, j] = np.inf
                bits[_GEOM, j] = _INVALID
                active = True
            if not active:
                break

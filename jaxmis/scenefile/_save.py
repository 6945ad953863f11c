"""Write a jaxmis `Scene` as a Mitsuba 3 scene file, so that Mitsuba can render it too."""

from __future__ import annotations

import dataclasses
import os
from xml.sax.saxutils import quoteattr

import numpy as np

from ..render import bsdf as B
from ..render.scene import Scene, Shape

__all__ = ["save_scene", "write_ply"]

_DIST_NAMES = {B.BECKMANN: "beckmann", B.GGX: "ggx"}


def _num(x) -> str:
    return repr(float(x))


def _nums(v) -> str:
    return " ".join(_num(x) for x in np.ravel(v))


def write_ply(path: str, vertices, faces) -> None:
    """A binary little-endian PLY with double-precision vertices and int32 triangles."""
    v = np.ascontiguousarray(vertices, dtype="<f8")
    f = np.asarray(faces, dtype="<i4")
    rec = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rec["n"] = 3
    rec["i"] = f
    header = (f"ply\nformat binary_little_endian 1.0\ncomment written by jaxmis\n"
              f"element vertex {len(v)}\nproperty double x\nproperty double y\n"
              f"property double z\nelement face {len(f)}\n"
              f"property list uchar int vertex_indices\nend_header\n")
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(v.tobytes())
        fh.write(rec.tobytes())


def _bsdf_xml(m: B.Material, ident: str | None, indent: str) -> list[str]:
    idattr = "" if ident is None else f" id={quoteattr(ident)}"
    if m.twosided:
        inner = _bsdf_xml(dataclasses.replace(m, twosided=False), None, indent + "    ")
        return [f'{indent}<bsdf type="twosided"{idattr}>', *inner, f"{indent}</bsdf>"]
    p = indent + "    "
    if m.kind == B.LAMBERTIAN:
        body = [f'{p}<rgb name="reflectance" value="{_nums(m.reflectance)}"/>']
        t = "diffuse"
    elif m.kind == B.CONDUCTOR:
        t = "roughconductor"
        body = [f'{p}<string name="distribution" value="{_DIST_NAMES[m.distribution]}"/>']
        if m.alpha_u == m.alpha_v:
            body.append(f'{p}<float name="alpha" value="{_num(m.alpha_u)}"/>')
        else:
            body += [f'{p}<float name="alpha_u" value="{_num(m.alpha_u)}"/>',
                     f'{p}<float name="alpha_v" value="{_num(m.alpha_v)}"/>']
        body += [f'{p}<rgb name="eta" value="{_nums(m.eta)}"/>',
                 f'{p}<rgb name="k" value="{_nums(m.k)}"/>',
                 f'{p}<rgb name="specular_reflectance" value="{_nums(m.specular)}"/>',
                 f'{p}<boolean name="sample_visible" value="{str(m.sample_visible).lower()}"/>']
    elif m.kind == B.PLASTIC:
        t = "roughplastic"
        body = [f'{p}<string name="distribution" value="{_DIST_NAMES[m.distribution]}"/>',
                f'{p}<float name="alpha" value="{_num(m.alpha_u)}"/>',
                f'{p}<float name="int_ior" value="{_num(m.int_ior)}"/>',
                f'{p}<float name="ext_ior" value="{_num(m.ext_ior)}"/>',
                f'{p}<rgb name="diffuse_reflectance" value="{_nums(m.reflectance)}"/>',
                f'{p}<rgb name="specular_reflectance" value="{_nums(m.specular)}"/>',
                f'{p}<boolean name="sample_visible" value="{str(m.sample_visible).lower()}"/>']
    else:
        raise ValueError(f"save_scene: unknown material kind {m.kind}")
    return [f'{indent}<bsdf type="{t}"{idattr}>', *body, f"{indent}</bsdf>"]


def _transform(m, indent: str) -> list[str]:
    return [f'{indent}<transform name="to_world">',
            f'{indent}    <matrix value="{_nums(m)}"/>',
            f"{indent}</transform>"]


def _rectangle_to_world(shape: Shape) -> np.ndarray:
    """The `to_world` of Mitsuba's rectangle that has these vertices and this normal."""
    v = shape.mesh.vertices
    m = np.eye(4)
    m[:3, 0] = (v[1] - v[0]) / 2
    m[:3, 1] = (v[3] - v[0]) / 2
    m[:3, 2] = shape.mesh.face_normals()[0]
    m[:3, 3] = (v[0] + v[2]) / 2
    return m


def _rfilter(stddev: float) -> list[str]:
    if stddev == 0:
        return ['            <rfilter type="box"/>']
    return ['            <rfilter type="gaussian">',
            f'                <float name="stddev" value="{_num(stddev)}"/>',
            "            </rfilter>"]


def _integrator(path) -> list[str]:
    if path is None:
        return ['    <integrator type="direct"/>']
    return ['    <integrator type="path">',
            f'        <integer name="max_depth" value="{int(path.max_depth)}"/>',
            f'        <integer name="rr_depth" value="{int(path.rr_depth)}"/>',
            "    </integrator>"]


def save_scene(scene: Scene, path: str | os.PathLike) -> None:
    """Write `scene` as a Mitsuba 3 XML file (version 3.0.0, snake_case).

    Spheres and rectangles (`Shape.rectangle`) are written as Mitsuba's analytic shapes; other
    meshes as binary PLY files in `meshes/` beside the XML file (with `face_normals=true`, as
    jaxmis shades with face normals). Materials are written once each, with ids, and
    referenced. The sensor gets the scene's reconstruction filter and the sample count as its
    `independent` sampler's `sample_count`; the integrator is the scene's `path`
    (`Scene.integrator`: `max_depth`, `rr_depth`), else `direct`.
    `load_scene(path)` gives back the same geometry, materials, lights, camera and integrator.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    stem = os.path.splitext(os.path.basename(path))[0]
    s = scene.sensor
    out = ['<?xml version="1.0" encoding="utf-8"?>',
           f"<!-- jaxmis scene {scene.name!r}, written by jaxmis.mitsuba.save_scene -->",
           '<scene version="3.0.0">',
           *_integrator(scene.integrator),
           "",
           '    <sensor type="perspective">',
           f'        <float name="fov" value="{_num(s.fov)}"/>',
           f'        <string name="fov_axis" value="{s.fov_axis}"/>',
           *_transform(s.to_world, "        "),
           '        <sampler type="independent">',
           f'            <integer name="sample_count" value="{int(s.spp)}"/>',
           "        </sampler>",
           '        <film type="hdrfilm">',
           f'            <integer name="width" value="{int(s.width)}"/>',
           f'            <integer name="height" value="{int(s.height)}"/>',
           *_rfilter(s.gaussian_stddev),
           "        </film>",
           "    </sensor>",
           ""]
    materials: list[B.Material] = []
    for sh in scene.shapes:
        if sh.material not in materials:
            materials.append(sh.material)
    for i, m in enumerate(materials):
        out += _bsdf_xml(m, f"mat_{i}", "    ")
    out.append("")

    used_ids = {f"mat_{i}" for i in range(len(materials))}
    mesh_dir = os.path.join(folder, "meshes")
    for i, sh in enumerate(scene.shapes):
        ident = sh.name or f"shape_{i}"
        while ident in used_ids:
            ident = f"{ident}_{i}"
        used_ids.add(ident)
        p = "        "
        if sh.sphere is not None:
            (c, r) = sh.sphere
            head = '    <shape type="sphere"'
            body = [f'{p}<point name="center" value="{_nums(c)}"/>',
                    f'{p}<float name="radius" value="{_num(r)}"/>']
        elif sh.rectangle:
            head = '    <shape type="rectangle"'
            body = _transform(_rectangle_to_world(sh), p)
        else:
            os.makedirs(mesh_dir, exist_ok=True)
            fname = f"{stem}_{i}.ply"
            write_ply(os.path.join(mesh_dir, fname), sh.mesh.vertices, sh.mesh.faces)
            head = '    <shape type="ply"'
            body = [f'{p}<string name="filename" value="meshes/{fname}"/>',
                    f'{p}<boolean name="face_normals" value="true"/>']
        body.append(f'{p}<ref id="mat_{materials.index(sh.material)}"/>')
        if sh.emitter is not None:
            body += [f'{p}<emitter type="area">',
                     f'{p}    <rgb name="radiance" value="{_nums(sh.emitter.radiance)}"/>',
                     f"{p}</emitter>"]
        out += [f"{head} id={quoteattr(ident)}>", *body, "    </shape>"]
    for light in scene.point_lights:
        out += ['    <emitter type="point">',
                f'        <point name="position" value="{_nums(light.position)}"/>',
                f'        <rgb name="intensity" value="{_nums(light.intensity)}"/>',
                "    </emitter>"]
    out.append("</scene>")
    with open(path, "w", encoding="utf-8") as f:
        f.write("\n".join(out) + "\n")

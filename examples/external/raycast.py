#!/usr/bin/env python3
"""A small numpy ray caster: an external renderer for ``validate run --renderer-cmd``.

    validate run SCENES --renderer-cmd 'python examples/external/raycast.py {scene} {out}'
    validate run SCENES --renderer-cmd 'python examples/external/raycast.py --pfm {scene} {out}'

It reads one pass document (docs/scene-json.md, schema ``rt_validate.pass`` version 1), casts
the k x k camera rays of every pixel against the objects' triangles (world space, float64),
shades the hit points with the lecture's model (DESIGN.md) and writes the box-averaged linear
RGB to ``{out}`` as an EXR, or with ``--pfm`` as a PFM written with ``struct`` alone, as a
renderer without an EXR library would (``write_pfm``). It knows nothing of the suite: numpy
and OpenEXR only.

Supported: meshes of up to MAX_TRIANGLES triangles (planes, cubes), point / spot /
directional / ambient passes, Phong and Blinn-Phong, two-sided materials. Anything else (a
sphere's thousands of triangles, textures, environments) makes it exit with status 3 and a
reason on stderr: the suite reports such a scene "not applicable".
"""

from __future__ import annotations

import json
import math
import struct
import sys

import numpy as np

MAX_TRIANGLES = 64
EDGE_EPS = 1e-9  # barycentric slack at triangle edges: far above float64 round-off (~1e-16)
NOT_SUPPORTED = 3
PFM_BYTE_ORDER = "<"  # struct's: "<" little-endian (scale -1, as pbrt and Mitsuba write), ">" big


def unsupported(why: str) -> None:
    print(f"raycast.py: not supported: {why}", file=sys.stderr)
    sys.exit(NOT_SUPPORTED)


def camera_rays(doc: dict) -> tuple[np.ndarray, np.ndarray]:
    """(origin (3,), unit directions (kH, kW, 3)) of every sample, row 0 = top."""
    film, cam = doc["film"], doc["camera"]
    w, h, k = film["width"], film["height"], film["ssaa"]
    x = (np.arange(w * k) + 0.5) / (w * k)  # sample (a, b) of pixel (i, j): (i + (a+.5)/k) / W
    y = (np.arange(h * k) + 0.5) / (h * k)
    f, right, up = (np.array(cam[key]) for key in ("forward_world", "right_world",
                                                  "up_ortho_world"))
    d = (f[None, None, :]
         + (2 * x[None, :, None] - 1) * cam["tan_half_fov_x"] * right[None, None, :]
         + (1 - 2 * y[:, None, None]) * cam["tan_half_fov_y"] * up[None, None, :])
    return np.array(cam["position_world"]), d / np.linalg.norm(d, axis=-1, keepdims=True)


def intersect(origin: np.ndarray, dirs: np.ndarray, doc: dict
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Nearest hit per ray: (t, object index or -1, world point, interpolated unit normal)."""
    shape = dirs.shape[:2]
    d = dirs.reshape(-1, 3)
    best_t = np.full(len(d), np.inf)
    best_obj = np.full(len(d), -1)
    normal = np.zeros_like(d)
    near, far = doc["camera"]["near"], doc["camera"]["far"]
    f = np.array(doc["camera"]["forward_world"])
    for obj in doc["objects"]:
        mesh = obj["mesh"]
        tris = np.array(mesh["triangles"])
        if len(tris) > MAX_TRIANGLES:
            unsupported(f"{obj['key']} has {len(tris)} triangles (at most {MAX_TRIANGLES})")
        world = np.array(obj["world_from_object"])
        nmat = np.array(obj["world_normal_from_object"])
        p = np.array(mesh["positions"]) @ world[:3, :3].T + world[:3, 3]
        n = np.array(mesh["normals"]) @ nmat.T
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        for a, b, c in tris:  # Moller-Trumbore, all rays at once
            e1, e2 = p[b] - p[a], p[c] - p[a]
            pv = np.cross(d, e2)
            det = pv @ e1
            ok = np.abs(det) > 1e-300
            inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
            s = origin - p[a]
            u = (pv @ s) * inv
            qv = np.cross(s, e1)
            v = (d @ qv) * inv
            t = (qv @ e2) * inv
            depth = t * (d @ f)  # near / far clip planes are perpendicular to the view axis
            # a ray through a shared edge must hit one of its triangles: accept barycentrics
            # within EDGE_EPS of the edge (both neighbours then claim it; the nearer t wins)
            hit = ok & (u >= -EDGE_EPS) & (v >= -EDGE_EPS) & (u + v <= 1 + EDGE_EPS) \
                & (depth > near) & (depth < far) & (t < best_t)
            best_t[hit], best_obj[hit] = t[hit], obj["index"]
            interp = (1 - u - v)[:, None] * n[a] + u[:, None] * n[b] + v[:, None] * n[c]
            normal[hit] = interp[hit]
    normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-300)
    point = origin + d * np.where(np.isfinite(best_t), best_t, 0.0)[:, None]
    return (best_t.reshape(shape), best_obj.reshape(shape), point.reshape(*shape, 3),
            normal.reshape(*shape, 3))


def shade(doc: dict, origin: np.ndarray, obj: np.ndarray, p: np.ndarray, n: np.ndarray
          ) -> np.ndarray:
    """(kH, kW, 3) radiance of this pass at every sample (DESIGN.md's model)."""
    out = np.zeros(p.shape)
    v = origin - p
    v /= np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-300)
    by_index = {o["index"]: o for o in doc["objects"]}
    for index, o in by_index.items():
        m = doc["materials"][o["material"]]
        sel = obj == index
        if not sel.any():
            continue
        nn, vv, pp = n[sel], v[sel], p[sel]
        nv = np.einsum("ij,ij->i", nn, vv)
        if m["two_sided"]:
            nn = np.where(nv[:, None] < 0, -nn, nn)
            nv = np.abs(nv)
        value = np.zeros(pp.shape)
        if doc["ambient_radiance"] is not None:
            value += np.array(m["ka"]) * np.array(doc["ambient_radiance"])
        for light in doc["lights"]:
            value += light_term(light, m, pp, nn, vv)
        out[sel] = np.where(nv[:, None] > 0, value, 0.0)  # nothing where n.v <= 0
    return out


def light_term(light: dict, m: dict, p: np.ndarray, n: np.ndarray, v: np.ndarray
               ) -> np.ndarray:
    if light["type"] == "directional":
        to_light = np.broadcast_to(np.array(light["to_light_world"]), p.shape)
        e = np.broadcast_to(np.array(light["irradiance"]), p.shape)
    else:
        d = np.array(light["position_world"]) - p
        r2 = np.einsum("ij,ij->i", d, d)
        to_light = d / np.sqrt(r2)[:, None]
        e = np.array(light["intensity"])[None, :] / r2[:, None]
        if light["type"] == "spot":
            axis = np.array(light["axis_world"])
            theta = np.arccos(np.clip(-(to_light @ axis), -1.0, 1.0))
            cutoff = math.radians(light["cutoff_angle_deg"])
            beam = math.radians(light["beam_width_deg"])
            if cutoff > beam:
                falloff = np.clip((cutoff - theta) / (cutoff - beam), 0.0, 1.0)
            else:
                falloff = (theta < cutoff).astype(np.float64)
            e = e * falloff[:, None]
    cos = np.einsum("ij,ij->i", n, to_light)
    f_cos = np.array(m["kd"])[None, :] / math.pi * cos[:, None]
    if any(c > 0 for c in m["ks"]):
        if m["model"] == "blinn-phong":
            h = to_light + v
            h /= np.maximum(np.linalg.norm(h, axis=-1, keepdims=True), 1e-300)
            x = np.maximum(np.einsum("ij,ij->i", n, h), 0.0)
        else:
            r = 2.0 * cos[:, None] * n - to_light
            x = np.maximum(np.einsum("ij,ij->i", r, v), 0.0)
        lobe = np.ones_like(x) if m["shininess"] == 0 else x ** m["shininess"]
        f_cos = f_cos + np.array(m["ks"])[None, :] * m["specular_norm"] * lobe[:, None]
    return np.where(cos[:, None] > 0, f_cos * e, 0.0)


def write_exr(path: str, rgb: np.ndarray) -> None:
    import OpenEXR

    channels = {c: np.ascontiguousarray(rgb[..., i], np.float32) for i, c in enumerate("RGB")}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, channels) as f:
        f.write(path)


def write_pfm(path: str, rgb: np.ndarray) -> None:
    """A PFM with nothing but ``struct``: the header "PF", width height, and the scale, whose
    sign is the byte order (-1 little-endian, 1 big-endian; its magnitude 1: no exposure),
    each on a line; then float32 R, G, B per pixel, the rows from the BOTTOM of the image up."""
    h, w, _ = rgb.shape
    rows = rgb.astype(np.float32).tolist()
    scale = -1.0 if PFM_BYTE_ORDER == "<" else 1.0
    with open(path, "wb") as f:
        f.write(b"PF\n%d %d\n%g\n" % (w, h, scale))
        for row in reversed(rows):  # bottom row first
            f.write(struct.pack(f"{PFM_BYTE_ORDER}{3 * w}f", *(c for px in row for c in px)))


def main(scene_json: str, out: str, pfm: bool = False) -> None:
    with open(scene_json) as f:
        doc = json.load(f)
    if doc.get("schema") != "rt_validate.pass" or doc.get("version") != 1:
        unsupported(f"schema {doc.get('schema')!r} version {doc.get('version')!r}")
    kind = doc["pass"]["kind"]
    if kind not in ("delta", "ambient"):
        unsupported(f"pass kind {kind!r} (no environments)")
    for name, m in doc["materials"].items():
        for key in ("diffuse_map", "normal_map", "bump_map"):
            if m[key] is not None:
                unsupported(f"materials.{name}.{key} (no textures)")
    origin, dirs = camera_rays(doc)
    _, obj, p, n = intersect(origin, dirs, doc)
    radiance = shade(doc, origin, obj, p, n)
    k, h, w = doc["film"]["ssaa"], doc["film"]["height"], doc["film"]["width"]
    (write_pfm if pfm else write_exr)(out, radiance.reshape(h, k, w, k, 3).mean(axis=(1, 3)))


if __name__ == "__main__":
    args = sys.argv[1:]
    pfm = args[:1] == ["--pfm"]
    if len(args) - pfm != 2:
        sys.exit("usage: raycast.py [--pfm] PASS.json OUT")
    main(args[pfm], args[pfm + 1], pfm=pfm)

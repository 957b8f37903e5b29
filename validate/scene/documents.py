"""One resolved pass of a scene as a JSON document, for renderers outside this suite
(``validate run --renderer-cmd``). The schema, with its version, is docs/scene-json.md.

Everything is resolved: world matrices (row-major 4x4, ``world_from_object``), the normal
matrix, lights in world space with only the ones this pass includes, the material's
coefficients (``specular_norm`` included), the camera with its film mapping, object-space
meshes (positions, normals, uvs, triangles), absolute asset paths. Units: metres, degrees
where a key ends in ``_deg``, radians in ``_rad``, W/sr, W/m^2, linear RGB.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from validate.scene import shapes
from validate.scene.lights import LIGHT_TYPES
from validate.scene.model import Material, Scene
from validate.scene.passes import PassSpec

SCHEMA = "rt_validate.pass"
SCHEMA_VERSION = 1


def _vec(x: Any) -> list[float]:
    return [float(c) for c in np.asarray(x, np.float64).ravel()]


def _matrix(m: np.ndarray) -> list[list[float]]:
    return [[float(c) for c in row] for row in np.asarray(m, np.float64)]


def _camera(scene: Scene) -> dict[str, Any]:
    cam, w, h = scene.camera, scene.render.width, scene.render.height
    f = np.subtract(cam.target, cam.position).astype(np.float64)
    f /= np.linalg.norm(f)
    right = np.cross(f, np.asarray(cam.up, np.float64))
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    tan_x = math.tan(math.radians(cam.fov) / 2.0)
    return {
        "position_world": _vec(cam.position), "target_world": _vec(cam.target),
        "up_world": _vec(cam.up), "fov_x_deg": float(cam.fov),
        "near": float(cam.near), "far": float(cam.far),
        "forward_world": _vec(f), "right_world": _vec(right), "up_ortho_world": _vec(up),
        "tan_half_fov_x": tan_x, "tan_half_fov_y": tan_x * h / w,
        "film_mapping": "film point (x, y) in [0,1]^2, (0,0) top-left, looks along forward + "
                        "(2x-1) tan_half_fov_x right + (1-2y) tan_half_fov_y up_ortho",
    }


def _light(light: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"type": light.type, "key": light.key}
    if light.type == "point":
        out.update(position_world=_vec(light.position), intensity=_vec(light.intensity))
    elif light.type == "spot":
        axis = np.subtract(light.target, light.position).astype(np.float64)
        out.update(position_world=_vec(light.position),
                   axis_world=_vec(axis / np.linalg.norm(axis)),
                   intensity=_vec(light.intensity),
                   cutoff_angle_deg=float(light.cutoff_angle),
                   beam_width_deg=float(light.beam_width))
    elif light.type == "directional":
        d = np.asarray(light.direction, np.float64)
        out.update(direction_world=_vec(d), to_light_world=_vec(-d / np.linalg.norm(d)),
                   irradiance=_vec(light.irradiance))
    return out


def _material(m: Material) -> dict[str, Any]:
    path = lambda p: str(p.resolve()) if p is not None else None  # noqa: E731
    return {
        "model": m.model, "ka": _vec(m.ka), "kd": _vec(m.kd), "ks": _vec(m.ks),
        "shininess": float(m.shininess), "normalized": m.normalized,
        "specular_norm": m.specular_norm, "kr": _vec(m.kr), "two_sided": m.two_sided,
        "diffuse_map": path(m.diffuse_map), "normal_map": path(m.normal_map),
        "bump_map": path(m.bump_map), "bump_scale": float(m.bump_scale),
        "texture_filter": m.texture_filter, "texture_wrap": m.texture_wrap,
    }


def pass_document(scene: Scene, spec: PassSpec) -> dict[str, Any]:
    """The JSON document of model pass ``spec`` of ``scene`` (docs/scene-json.md)."""
    if spec.info.role != "model":
        raise ValueError(f"{spec.name} is not a model pass")
    lights = ([_light(scene.lights[spec.light_index])]
              if spec.kind == "delta" and spec.light_index is not None else [])
    ambient = (_vec(scene.ambient_radiance) if spec.kind == "ambient" else None)
    objects = []
    for obj in scene.objects:
        mesh = shapes.object_mesh(obj)
        world = shapes.world_from_object(obj)
        objects.append({
            "index": obj.index, "key": obj.key, "shape": obj.shape, "material": obj.material,
            "world_from_object": _matrix(world),
            "world_normal_from_object": _matrix(shapes.normal_matrix(world)),
            "uv_scale": _vec(obj.uv_scale),
            # what the reference renders: the mesh below, or (a sphere's "analytic") the
            # exact sphere of `radius` at the object-space origin (docs/scene-json.md)
            "reference_geometry": "analytic" if obj.analytic_reference else "mesh",
            "radius": float(obj.radius) if obj.shape == "sphere" else None,
            "mesh": {"positions": [_vec(p) for p in mesh.positions],
                     "normals": [_vec(n) for n in mesh.normals],
                     "uvs": [_vec(t) for t in mesh.uvs],
                     "triangles": [[int(i) for i in t] for t in mesh.indices]},
        })
    env = scene.environment
    return {
        "schema": SCHEMA,
        "version": SCHEMA_VERSION,
        "scene": {"name": scene.name, "file": str(scene.file)},
        "pass": {"name": spec.name, "kind": spec.kind, "light_index": spec.light_index},
        "terms": {"lights": spec.kind == "delta", "ambient": spec.kind == "ambient",
                  "reflection": spec.kind == "reflection",
                  "background": spec.kind == "background"},
        "film": {"width": scene.render.width, "height": scene.render.height,
                 "ssaa": scene.render.ssaa,
                 "samples": "k x k per pixel: sample (a, b) of pixel (i, j) at film x = "
                            "(i + (a + 0.5) / k) / width, y = (j + (b + 0.5) / k) / height; "
                            "the pixel is their mean (box filter)"},
        "camera": _camera(scene),
        "lights": lights,
        "ambient_radiance": ambient,
        "materials": {o.material: _material(scene.material_of(o)) for o in scene.objects},
        "objects": objects,
        "environment": None if env is None else {
            "map": str(env.map.resolve()) if env.map is not None else None,
            "faces": [str(p.resolve()) for p in env.faces] if env.faces else None,
            "scale": float(env.scale)},
        "delta_light_types": [n for n, t in LIGHT_TYPES.items() if t.delta],
    }

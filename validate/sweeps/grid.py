"""The grid of a sweep: every point's scene (the scene file's TOML document with the point's
values written in, validated again by ``validate.scene.loader.parse_scene``) and its reference
scene; which scene fields only the raster reads, so that a reference is rendered once."""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from validate.errors import SceneError
from validate.scene import keys
from validate.scene.model import Scene
from validate.sweeps.spec import SweepSpec, fmt_value, read_scene

# Fields of the scene model that only the raster reads (DESIGN.md: the reference always shades
# per sample, renders an analytic sphere's exact surface, reads the lat-long environment rather
# than the raster's cube map, and has no framebuffer format or texture-upload path). A reference
# whose scenes differ only in these is rendered once; tests/test_sweeps.py renders pairs that
# differ in them and checks the reference images are identical.

RASTER_ONLY_OBJECT = ("shading",)
RASTER_ONLY_ANALYTIC_SPHERE = ("segments", "rings")
RASTER_ONLY_MATERIAL = ("texture_mode", "tangent_frame", "bump_derivative")
RASTER_ONLY_ENVIRONMENT = ("cube_size", "mipmaps")
RASTER_ONLY_RENDER = ("framebuffer",)


# -- definitions ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Point:
    index: int
    values: dict[str, Any]  # axis name -> the axis' value at this point
    assignments: dict[str, Any]  # every concrete key written at this point
    scene: Scene
    reference_scene: Scene
    floor_scene: Scene | None = None

    @property
    def label(self) -> str:
        return " ".join(f"{k}={fmt_value(v)}" for k, v in self.values.items())


def points(spec: SweepSpec) -> list[Point]:
    """Every point of the grid as validated scenes (all built before anything renders)."""
    from validate.scene.loader import parse_scene

    doc, text = read_scene(spec.scene_path)
    file = str(spec.scene_path)
    base = keys.with_values(doc, spec.set_values, file)
    out: list[Point] = []
    for index, combo in enumerate(itertools.product(*(range(len(a.steps)) for a in spec.axes))):
        values: dict[str, Any] = {}
        assignments: dict[str, Any] = {}
        for axis, j in zip(spec.axes, combo, strict=True):
            values[axis.name] = axis.steps[j][0]
            assignments.update(zip(axis.keys, axis.steps[j], strict=True))
        label = " ".join(f"{k}={fmt_value(v)}" for k, v in assignments.items())
        header = f"# sweep {spec.name}, point {index}: {label}\n"
        try:
            point_doc = keys.with_values(base, assignments, file)
            scene = parse_scene(point_doc, file, spec.scene_path.parent, header + text)
            ref_doc = keys.with_values(point_doc, spec.converged, file)
            reference = parse_scene(ref_doc, file, spec.scene_path.parent, text)
            floor = (parse_scene(keys.with_values(point_doc, spec.floor, file), file,
                                 spec.scene_path.parent, text) if spec.floor else None)
        except SceneError as err:
            raise SceneError(err.file, err.key, f"{err.message} (sweep {spec.name}, point "
                                                f"{label})") from None
        out.append(Point(index, values, assignments, scene, reference, floor))
    return out


def reference_fingerprint(scene: Scene, *, stochastic: bool = False) -> str:
    """What the reference of ``scene`` depends on, as a string: the scene model without the
    raster-only fields, names, descriptions, expectations and (unless ``stochastic``) the
    stochastic passes' sample count and seed."""
    def without(record: Any, names: Sequence[str]) -> tuple[Any, ...]:
        return tuple((f.name, getattr(record, f.name)) for f in dataclasses.fields(record)
                     if f.name not in names)

    objects = []
    for obj in scene.objects:
        names = list(RASTER_ONLY_OBJECT)
        if obj.analytic_reference:
            names += RASTER_ONLY_ANALYTIC_SPHERE
        objects.append(without(obj, names))
    materials = [without(v, RASTER_ONLY_MATERIAL) for _, v in sorted(scene.materials.items())]
    env = (without(scene.environment, RASTER_ONLY_ENVIRONMENT)
           if scene.environment is not None else None)
    parts: list[Any] = [without(scene.render, RASTER_ONLY_RENDER), scene.camera, scene.lights,
                        materials, objects, env]
    if stochastic:
        parts.append(scene.reference)
    return repr(parts)


def specular_only(scene: Scene) -> Scene:
    """The scene with every material's kd and ka zeroed: its model passes are the specular term."""
    materials = {k: dataclasses.replace(v, kd=(0.0, 0.0, 0.0), ka=(0.0, 0.0, 0.0))
                 for k, v in scene.materials.items()}
    return dataclasses.replace(scene, materials=materials)


# -- results ---------------------------------------------------------------------------------
def per_pixel(scene: Scene) -> Scene:
    """The scene with every object shaded per pixel (``phong``): the same geometry, the model
    evaluated per sample, so its interior mask (which excludes samples near the model's
    discontinuities and at grazing views) is the same for every shading mode of a point."""
    objects = tuple(dataclasses.replace(o, shading="phong") for o in scene.objects)
    return dataclasses.replace(scene, objects=objects)

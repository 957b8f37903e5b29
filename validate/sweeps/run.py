"""Sweeps: speed against error over a grid of scene settings (``validate sweep``).

A sweep takes one scene file and varies some of its keys (``validate.scene_keys``): every point of
the grid is the scene's TOML document with those values written in, validated again by
``validate.scene_loader.parse_scene`` (the frozen ``Scene`` records are never mutated). For every
point it measures

- the error against a CONVERGED reference: the point's scene with the sweep's ``converged``
  settings applied to the reference side only (e.g. ``render.ssaa = 16`` when the raster's ssaa
  varies), rendered once per distinct reference (``reference_fingerprint``: when only
  raster-side keys vary, once for the whole sweep);
- what it cost: the raster's median frame time after warm-up (draw + ``ctx.finish()``; GPU
  timer queries beside it where the driver has them), the reference's render time, the
  process's peak memory while the point ran and the raster's GPU bytes;
- DESIGN.md's metrics over the interior mask and, on request, over the highlight (pixels whose
  reference specular term is at least ``HIGHLIGHT_FRACTION`` of its maximum) and the rest.

``target = "raster"`` (the default) measures the raster frame against the reference's sum of model
passes. ``target = "<stochastic pass>"`` (``ambient_occlusion``) measures the reference's own
convergence: that pass rendered at the point's ``reference.spp`` against the same pass rendered
with the ``converged`` settings (more samples, another seed); the cost is then the reference time.

Sweep definition files (``reference_scenes/sweeps/*.toml``, docs/sweeps.md) and the command line
(``--vary KEY=V1,V2 --with KEY=W1,W2 --set KEY=V --converged KEY=V``) build the same ``SweepSpec``.
Outputs (``validate.sweep_outputs``): DIR/sweeps/<name>/sweep.json, sweep.csv and PNG plots.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from validate import devices
from validate.errors import ComparisonError, SceneError, SweepError
from validate.judge import metrics as m
from validate.memory import PeakMemory
from validate.scene import keys
from validate.scene.model import Scene
from validate.scene.passes import PassSpec, deviation_passes, model_passes
from validate.sweeps import tradeoffs

SCHEMA_VERSION = 1
HIGHLIGHT_FRACTION = 1e-2  # highlight: reference specular >= this fraction of its maximum
REGIONS = ("interior", "highlight", "elsewhere")
STOCHASTIC_PASSES = ("ambient_occlusion",)
DEFAULT_ERROR_TARGET = 1e-2  # rel_mae the cost-at-target summary looks for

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
class Axis:
    """One swept dimension: ``keys`` (concrete dotted keys) take ``steps[j]`` together.

    name  : the key as written (a bare key names every table that sets it)
    keys  : dotted keys, the axis' own first, then those varied in lockstep (``with``)
    steps : one tuple of values per step, aligned with ``keys``
    """

    name: str
    keys: tuple[str, ...]
    steps: tuple[tuple[Any, ...], ...]
    with_names: tuple[str, ...] = ()

    def label(self, j: int) -> str:
        return f"{self.name}={fmt_value(self.steps[j][0])}"


@dataclass(frozen=True)
class Analysis:
    """What the summary computes: log-log fits of each ``fit_metrics`` against the axis ``x``,
    one series per value of the axis ``group``, and the cost of reaching ``error_target``
    (rel_mae over the interior). ``fit_min_x`` adds a fit over x >= it (the asymptotic regime)."""

    x: str | None = None
    group: str | None = None
    error_target: float = DEFAULT_ERROR_TARGET
    fit_metrics: tuple[str, ...] = ("rel_mae",)
    fit_min_x: float | None = None


@dataclass(frozen=True)
class SweepSpec:
    name: str
    file: str  # where the sweep was defined (a sweep file, or "command line")
    scene_path: Path
    axes: tuple[Axis, ...]
    description: str = ""
    set_values: dict[str, Any] = field(default_factory=dict)  # every point and the reference
    converged: dict[str, Any] = field(default_factory=dict)  # the reference only
    # a coarser reference (overrides like ``converged``): its distance to the converged one is
    # reported as the reference floor, the error the converged reference itself may still have
    floor: dict[str, Any] = field(default_factory=dict)
    target: str = "raster"
    frames: int = 10
    warmup: int = 3
    regions: tuple[str, ...] = ("interior",)
    analysis: Analysis = field(default_factory=Analysis)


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


def fmt_value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, bool):
        return str(v).lower()
    return str(v)


def is_sweep_file(data: dict[str, Any]) -> bool:
    """A TOML document is a sweep definition when it has ``vary`` (scenes never do)."""
    return "vary" in data


def load_sweep(path: str | Path) -> SweepSpec:
    """Read a sweep definition file (docs/sweeps.md). Errors name the file and the key."""
    from validate.scene.loader import _Context, _Table

    path = Path(path)
    file = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SweepError(file, "", "sweep file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise SweepError(file, "", f"cannot read sweep file: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise SweepError(file, "", f"TOML syntax error: {err}") from None
    ctx = _Context(file, path.parent)
    root = _Table(ctx, data, "")
    try:
        name = root.string("name", path.stem)
        description = root.string("description", "")
        scene_rel = root.string("scene")
        target = root.string("target", "raster")
        frames = root.integer("frames", 10, lo=1, hi=1000)
        warmup = root.integer("warmup", 3, lo=0, hi=1000)
        regions = root.strings("regions", ("interior",))
        set_values = _key_table(root, "set")
        converged = _key_table(root, "converged")
        floor = _key_table(root, "floor")
        axes_raw = root.raw("vary")
        if not isinstance(axes_raw, list) or not axes_raw:
            raise root.error("vary", "must be a non-empty array of tables ([[vary]])")
        axes_def: list[tuple[str, list[Any], list[tuple[str, list[Any]]]]] = []
        for i, item in enumerate(axes_raw):
            t = _Table(ctx, item, f"vary[{i}]")
            key = t.string("key")
            values = t.raw("values")
            if not isinstance(values, list) or not values:
                raise t.error("values", "must be a non-empty list")
            with_t = _key_table(t, "with")
            lockstep = []
            for wkey, wvalues in with_t.items():
                if not isinstance(wvalues, list) or len(wvalues) != len(values):
                    raise t.error(f"with.{wkey}" if keys.is_bare(wkey) else f'with."{wkey}"',
                                  f"must be a list of {len(values)} values (one per value of "
                                  f"{key})")
                lockstep.append((wkey, wvalues))
            t.finish()
            axes_def.append((key, values, lockstep))
        analysis = _analysis(_Table(ctx, root.raw("analysis", {}), "analysis"))
        root.finish()
    except SceneError as err:
        raise SweepError(err.file, err.key, err.message) from None
    scene_path = (path.parent / scene_rel).resolve()
    if not scene_path.is_file():
        raise SweepError(file, "scene", f"scene file not found: {scene_rel!r} "
                                        f"(looked for {scene_path})")
    return make_spec(name=name, file=file, scene_path=scene_path, axes=axes_def,
                     description=description, set_values=set_values, converged=converged,
                     floor=floor, target=target, frames=frames, warmup=warmup,
                     regions=tuple(regions), analysis=analysis)


def _key_table(table: Any, name: str) -> dict[str, Any]:
    raw = table.raw(name, {})
    if not isinstance(raw, dict):
        raise table.error(name, "must be a table of KEY = value")
    out: dict[str, Any] = {}
    for k, v in raw.items():
        try:
            keys.parse_key(k)
        except ValueError as err:
            raise table.error(f"{name}.{k}", str(err)) from None
        out[k] = v
    return out


def _analysis(t: Any) -> Analysis:
    x = t.string("x", None) if t.has("x") else None
    group = t.string("group", None) if t.has("group") else None
    t.used.update({"x", "group"})
    target = t.number("error_target", DEFAULT_ERROR_TARGET, check=lambda v: v > 0, rule="> 0")
    metrics = t.strings("fit_metrics", ("rel_mae",))
    fit_min = t.number("fit_min_x", None) if t.has("fit_min_x") else None
    t.used.add("fit_min_x")
    t.finish()
    return Analysis(x, group, target, tuple(metrics), fit_min)


def make_spec(*, name: str, file: str, scene_path: Path,
              axes: Sequence[tuple[str, Sequence[Any], Sequence[tuple[str, Sequence[Any]]]]],
              description: str = "", set_values: dict[str, Any] | None = None,
              converged: dict[str, Any] | None = None, floor: dict[str, Any] | None = None,
              target: str = "raster",
              frames: int = 10, warmup: int = 3, regions: Sequence[str] = ("interior",),
              analysis: Analysis | None = None) -> SweepSpec:
    """Resolve keys against the scene document and check the definition (``SweepError``)."""
    doc, _ = _read_scene(scene_path)
    set_values = _resolve_assignments(doc, dict(set_values or {}), file, "set")
    doc = keys.with_values(doc, set_values, str(scene_path))
    converged = _resolve_assignments(doc, dict(converged or {}), file, "converged")
    floor = _resolve_assignments(doc, dict(floor or {}), file, "floor")
    if floor and target != "raster":
        raise SweepError(file, "floor", "only a raster sweep renders a floor reference")
    resolved: list[Axis] = []
    seen: dict[str, str] = {}
    for i, (key, values, lockstep) in enumerate(axes):
        where = f"vary[{i}]"
        axis_keys = _resolve_key(doc, key, file, where)
        columns: list[list[Any]] = [list(values)] * len(axis_keys)
        with_names = []
        for wkey, wvalues in lockstep:
            if len(wvalues) != len(values):
                raise SweepError(file, f"{where}.with", f"{wkey} has {len(wvalues)} values, "
                                                        f"{key} has {len(values)}")
            for k in _resolve_key(doc, wkey, file, f"{where}.with"):
                axis_keys.append(k)
                columns.append(list(wvalues))
            with_names.append(wkey)
        for k in axis_keys:
            if k in seen:
                raise SweepError(file, where, f"{k} is already varied by {seen[k]}")
            seen[k] = where
        if len({repr(v) for v in values}) != len(values):
            raise SweepError(file, f"{where}.values", f"repeated values in {list(values)}")
        steps = tuple(tuple(col[j] for col in columns) for j in range(len(values)))
        resolved.append(Axis(key, tuple(axis_keys), steps, tuple(with_names)))
    if not resolved:
        raise SweepError(file, "vary", "nothing to vary")
    if frames < 1 or warmup < 0:
        raise SweepError(file, "frames", f"frames must be >= 1 and warmup >= 0, got {frames} "
                                         f"and {warmup}")
    bad = [r for r in regions if r not in REGIONS]
    if bad:
        raise SweepError(file, "regions", f"unknown region {bad[0]!r} (regions: "
                                          f"{', '.join(REGIONS)})")
    if target != "raster" and target not in STOCHASTIC_PASSES:
        raise SweepError(file, "target", f"must be 'raster' or a stochastic pass "
                                         f"({', '.join(STOCHASTIC_PASSES)}), got {target!r}")
    if target != "raster" and set(regions) - {"interior"}:
        raise SweepError(file, "regions", "a reference-convergence sweep measures the interior "
                                          "only")
    analysis = analysis or default_analysis(resolved)
    names = {a.name for a in resolved}
    for label, value in (("analysis.x", analysis.x), ("analysis.group", analysis.group)):
        if value is not None and value not in names:
            raise SweepError(file, label, f"{value!r} is not a varied key (varied: "
                                          f"{', '.join(sorted(names))})")
    return SweepSpec(name=name, file=file, scene_path=scene_path, axes=tuple(resolved),
                     description=description, set_values=set_values, converged=converged,
                     floor=floor, target=target, frames=frames, warmup=warmup,
                     regions=tuple(regions), analysis=analysis)


def default_analysis(axes: Sequence[Axis]) -> Analysis:
    """x: the last axis whose values are all numbers; group: the other axis when there are two."""
    numeric = [a for a in axes if all(isinstance(s[0], int | float) and not isinstance(s[0], bool)
                                      for s in a.steps)]
    x = numeric[-1].name if numeric else None
    others = [a.name for a in axes if a.name != x]
    return Analysis(x=x, group=others[0] if len(others) == 1 else None)


def _resolve_key(doc: dict[str, Any], key: str, file: str, where: str) -> list[str]:
    try:
        keys.parse_key(key)
    except ValueError as err:
        raise SweepError(file, where, str(err)) from None
    if not keys.is_bare(key):
        return [key]
    found = keys.find_bare(doc, key)
    if not found:
        raise SweepError(file, where, f"no table of the scene sets {key!r}; name the table "
                                      f"with a dotted key such as objects[0].{key}")
    return found


def _resolve_assignments(doc: dict[str, Any], values: dict[str, Any], file: str,
                         where: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in values.items():
        for concrete in _resolve_key(doc, k, file, f"{where}.{k}"):
            out[concrete] = v
    return out


def _read_scene(path: Path) -> tuple[dict[str, Any], str]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneError(str(path), "", "scene file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise SceneError(str(path), "", f"cannot read scene file: {err}") from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as err:
        raise SceneError(str(path), "", f"TOML syntax error: {err}") from None


# -- the grid --------------------------------------------------------------------------------
def points(spec: SweepSpec) -> list[Point]:
    """Every point of the grid as validated scenes (all built before anything renders)."""
    from validate.scene.loader import parse_scene

    doc, text = _read_scene(spec.scene_path)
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
        if obj.shape == "sphere" and obj.reference_geometry == "analytic":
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
@dataclass
class PointResult:
    point: Point
    triangles: int
    raster_ms: float | None  # median frame (draw + finish) after warm-up (raster target)
    raster: dict[str, Any]  # frame times, GPU timer, compile, first frame, GPU bytes
    measured_s: float | None  # the measured pass's render time (reference-convergence target)
    measured_spp: int | None  # its samples per pixel
    reference_s: float  # render time of the converged reference this point is compared with
    reference_reused: bool  # that reference was rendered for an earlier point (or cached)
    reference_spp: int  # its samples per pixel
    metrics: dict[str, m.Metrics]  # region -> metrics (interior: DESIGN.md's; others: subsets)
    peak_rss_bytes: int | None
    memory_note: str = ""
    floor: m.Metrics | None = None  # the floor reference against the converged one (interior)

    @property
    def cost(self) -> float:
        """Raster ms per frame (raster target) or measured pass seconds (reference target)."""
        value = self.raster_ms if self.measured_s is None else self.measured_s
        return float("nan") if value is None else float(value)

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.point.index,
            "label": self.point.label,
            "values": self.point.values,
            "assignments": self.point.assignments,
            "triangles": self.triangles,
            "raster_ms": self.raster_ms,
            "raster": self.raster,
            "measured_s": self.measured_s,
            "measured_spp": self.measured_spp,
            "reference_s": self.reference_s,
            "reference_reused": self.reference_reused,
            "reference_spp": self.reference_spp,
            "peak_rss_bytes": self.peak_rss_bytes,
            "memory_note": self.memory_note or None,
            "metrics": {r: mm.to_dict() for r, mm in self.metrics.items()},
            "reference_floor": self.floor.to_dict() if self.floor is not None else None,
        }


@dataclass
class SweepResult:
    spec: SweepSpec
    points: list[PointResult]
    references: list[dict[str, Any]]  # every distinct reference rendered (fingerprints, times)
    provenance: dict[str, Any]
    wall_s: float
    analysis: dict[str, Any] = field(default_factory=dict)

    @property
    def cost_name(self) -> str:
        return "raster_ms" if self.spec.target == "raster" else "measured_s"

    def costs(self) -> list[float]:
        return [p.cost for p in self.points]

    def errors(self, metric: str = "rel_mae", region: str = "interior") -> list[float]:
        out = []
        for p in self.points:
            mm = p.metrics.get(region)
            out.append(float(getattr(mm, metric)) if mm is not None and mm.pixels else math.nan)
        return out


def region_metrics(test: np.ndarray, ref: np.ndarray, interior: np.ndarray,
                   region: np.ndarray) -> m.Metrics:
    """DESIGN.md's metrics restricted to ``region`` (a subset of ``interior``) with the relative
    error's floor tau * P taken over the whole interior, so region means add up to the interior's
    (pixel-weighted)."""
    rel, peak = m.relative_error(test, ref, interior)
    full = m.compute(test, ref, region)
    sel = region[..., None] & ~np.isnan(rel)
    sel = np.broadcast_to(sel, rel.shape)
    if not sel.any():
        return dataclasses.replace(full, rel_mae=0.0, max_rel=0.0, peak=peak)
    masked = np.where(sel, rel, -1.0)
    y, x, c = np.unravel_index(int(np.argmax(masked)), rel.shape)
    return dataclasses.replace(
        full, rel_mae=float(rel[sel].mean()), max_rel=float(masked[y, x, c]),
        max_rel_pixel=(int(x), int(y)),
        max_rel_values=(float(ref[y, x, c]), float(test[y, x, c])), peak=peak)


class _References:
    """Converged references by fingerprint, rendered through a ``ReferenceSource``."""

    def __init__(self, source: Any) -> None:
        self.source = source
        self.images: dict[str, tuple[np.ndarray, float, dict[str, Any]]] = {}
        self.log: list[dict[str, Any]] = []

    def model_sum(self, scene: Scene, why: str) -> tuple[np.ndarray, float, bool, dict[str, Any]]:
        """(sum of the model passes, seconds, reused, meta) of ``scene``."""
        fp = "model:" + reference_fingerprint(scene)
        if fp in self.images:
            rgb, seconds, meta = self.images[fp]
            return rgb, seconds, True, meta
        total = np.zeros((scene.render.height, scene.render.width, 3), np.float64)
        seconds, meta, cached_all, spp = 0.0, {}, True, 0
        for spec in model_passes(scene):
            ref, cached = self.source.get(scene, spec)
            total += ref.rgb
            seconds += 0.0 if cached else ref.time_s
            cached_all &= cached
            meta, spp = dict(ref.meta), ref.spp
        rgb = total.astype(np.float32)
        self.images[fp] = (rgb, seconds, meta)
        self.log.append({"kind": why, "time_s": seconds, "cached": cached_all, "spp": spp,
                         "ssaa": scene.render.ssaa})
        return rgb, seconds, False, meta

    def stochastic(self, scene: Scene, spec: PassSpec) -> tuple[np.ndarray, float, bool, dict[str, Any]]:
        fp = f"{spec.name}:" + reference_fingerprint(scene, stochastic=True)
        if fp in self.images:
            rgb, seconds, meta = self.images[fp]
            return rgb, seconds, True, meta
        ref, cached = self.source.get(scene, spec, spp=scene.reference.spp)
        self.images[fp] = (ref.rgb, 0.0 if cached else ref.time_s, dict(ref.meta))
        self.log.append({"kind": f"converged {spec.name}", "time_s": ref.time_s,
                         "cached": cached, "spp": ref.spp, "seed": ref.seed})
        return ref.rgb, 0.0 if cached else ref.time_s, False, dict(ref.meta)


class _CoverageCache:
    """A ``ReferenceSource`` for ``validate.runner.agreed_interior`` that renders Mitsuba's
    coverage pass once per reference fingerprint (it depends on geometry, camera and ssaa)."""

    def __init__(self, source: Any, log: list[dict[str, Any]]) -> None:
        self.source = source
        self.images: dict[str, Any] = {}
        self.log = log

    def get(self, scene: Scene, spec: PassSpec, *, spp: int | None = None) -> tuple[Any, bool]:
        fp = f"{spec.name}:" + reference_fingerprint(scene)
        if fp not in self.images:
            image, cached = self.source.get(scene, spec, spp=spp)
            self.images[fp] = image
            self.log.append({"kind": f"{spec.name} (interior mask)", "time_s": image.time_s,
                             "cached": cached, "spp": image.spp, "ssaa": scene.render.ssaa})
            return image, False
        return self.images[fp], True


def per_pixel(scene: Scene) -> Scene:
    """The scene with every object shaded per pixel (``phong``): the same geometry, the model
    evaluated per sample, so its interior mask (which excludes samples near the model's
    discontinuities and at grazing views) is the same for every shading mode of a point."""
    objects = tuple(dataclasses.replace(o, shading="phong") for o in scene.objects)
    return dataclasses.replace(scene, objects=objects)


def _interior(point: Point, image: Any, coverage: _CoverageCache) -> np.ndarray:
    """DESIGN.md's interior as ``validate run`` uses it (both renderers agree on every sample's
    object and side, no raster sample near a discontinuity), taken from the per-pixel render of
    the point's geometry so that all shading modes are measured on the same pixels."""
    import rt_shading
    from validate.runner import agreed_interior

    if any(o.shading != "phong" for o in point.scene.objects):
        image = rt_shading.render(per_pixel(point.scene))
    counts: dict[str, int] = {}
    return agreed_interior(point.scene, image, coverage, counts)


def _raster_fields(image: Any) -> dict[str, Any]:
    t = image.timing
    return {
        "frame_ms": list(t.frame_ms),
        "gpu_ms_median": float(np.median(t.gpu_ms)) if t.gpu_ms else None,
        "first_frame_ms": t.first_frame_ms,
        "compile_ms": t.compile_ms,
        "gpu_bytes": image.meta.get("gpu_bytes"),
        "shading": image.meta.get("shading"),
        "ssaa": image.meta.get("ssaa"),
    }


def run_sweep(spec: SweepSpec, *, variant: str | None = None, references: Any = None,
              progress: Callable[[int, int, Point], None] | None = None) -> SweepResult:
    """Render and measure every point of ``spec`` (see the module docstring)."""
    import rt_shading
    from validate.reference.mitsuba.adapter import render_pass
    from validate.runner import DirectReferences

    start = time.perf_counter()
    grid = points(spec)  # every scene validated before anything renders
    refs = _References(references or DirectReferences(variant))
    coverage = _CoverageCache(refs.source, refs.log)
    results: list[PointResult] = []
    raster_meta: dict[str, Any] = {}
    reference_meta: dict[str, Any] = {}
    warmed = False
    for n, point in enumerate(grid):
        if progress:
            progress(n, len(grid), point)
        with PeakMemory() as memory:
            if spec.target == "raster":
                image = rt_shading.render(point.scene, rt_shading.RenderOptions(
                    timing_frames=spec.frames, warmup_frames=spec.warmup))
                ref, ref_s, reused, meta = refs.model_sum(point.reference_scene, "converged")
                test, ref_spp = image.rgb, point.reference_scene.render.ssaa ** 2
                raster_ms: float | None = image.timing.median_ms
                raster_fields = _raster_fields(image)
                measured_s: float | None = None
                measured_spp: int | None = None
            else:
                image = rt_shading.render(point.scene)  # the interior mask
                pass_spec = _stochastic_pass(point.scene, spec.target)
                if not warmed:  # JIT-compile the pass's kernels outside the measurement
                    render_pass(point.scene, pass_spec, variant=variant, spp=1)
                    warmed = True
                measured, measured_s = _timed_pass(point.scene, pass_spec, variant)
                ref, ref_s, reused, meta = refs.stochastic(point.reference_scene, pass_spec)
                ref_spp = point.reference_scene.reference.spp
                test, measured_spp = measured.rgb, measured.spp
                raster_ms, raster_fields = None, {}
            ref = downsample_to(ref, test.shape, spec.name)
            interior = _interior(point, image, coverage)
            metrics = {"interior": m.compute(test, ref, interior)}
            floor = None
            if point.floor_scene is not None:
                floor_rgb, _, _, _ = refs.model_sum(point.floor_scene, "floor")
                floor = m.compute(downsample_to(floor_rgb, test.shape, spec.name), ref,
                                  interior)
            if set(spec.regions) & {"highlight", "elsewhere"}:
                spec_rgb, _, _, _ = refs.model_sum(specular_only(point.reference_scene),
                                                   "specular (highlight mask)")
                level = downsample_to(spec_rgb, test.shape, spec.name).max(axis=-1)
                peak = float(level[interior].max()) if interior.any() else 0.0
                highlight = interior & (level >= HIGHLIGHT_FRACTION * peak) & (peak > 0)
                if "highlight" in spec.regions:
                    metrics["highlight"] = region_metrics(test, ref, interior, highlight)
                if "elsewhere" in spec.regions:
                    metrics["elsewhere"] = region_metrics(test, ref, interior,
                                                          interior & ~highlight)
        raster_meta = raster_meta or dict(image.meta)
        reference_meta = reference_meta or dict(meta)
        results.append(PointResult(
            point=point, triangles=int(str(image.meta.get("triangles", 0))), raster_ms=raster_ms,
            raster=raster_fields, measured_s=measured_s, measured_spp=measured_spp,
            reference_s=ref_s, reference_reused=reused, reference_spp=ref_spp,
            metrics=metrics, peak_rss_bytes=memory.peak_bytes,
            memory_note=memory.reason, floor=floor))
    provenance: dict[str, Any] = {
        "raster": devices.raster_device(raster_meta),
        "reference": devices.reference_device(reference_meta),
    }
    provenance["line"] = devices.describe(provenance["raster"], provenance["reference"])
    result = SweepResult(spec, results, refs.log, provenance, time.perf_counter() - start)
    result.analysis = analyse(result)
    return result


PASS_REPEAT_S = 0.3  # repeat a measured pass while its renders took less than this in total
PASS_REPEATS = 5


def _timed_pass(scene: Scene, spec: PassSpec, variant: str | None) -> tuple[Any, float]:
    """(the pass's image, the median of its render times). Cheap renders are repeated (up to
    ``PASS_REPEATS`` while their total is under ``PASS_REPEAT_S``) so a scheduling hiccup of the
    machine does not become the point's cost; the seed is the same, so is the image."""
    from validate.reference.mitsuba.adapter import render_pass

    first = render_pass(scene, spec, variant=variant)
    times = [first.time_s]
    while len(times) < PASS_REPEATS and sum(times) < PASS_REPEAT_S:
        times.append(render_pass(scene, spec, variant=variant).time_s)
    return first, float(np.median(times))


def downsample_to(image: np.ndarray, shape: tuple[int, ...], name: str) -> np.ndarray:
    """A reference rendered at f times the resolution, box-averaged by f x f to ``shape``. With
    the ordered sample grid, f times the resolution at ssaa k IS ssaa f * k at the original one
    (the sample positions coincide), which lets a converged reference exceed the format's ssaa
    limit. (H, W, 3) float32 in and out."""
    if image.shape == tuple(shape):
        return image
    h, w = shape[:2]
    fy, fx = image.shape[0] // h, image.shape[1] // w
    if fy != fx or fy < 1 or image.shape[0] != fy * h or image.shape[1] != fx * w:
        raise ComparisonError(f"sweep {name}: the reference is {image.shape[1]}x{image.shape[0]}"
                              f", the test {w}x{h}: converged settings may change the resolution "
                              "only by an integer factor")
    out = image.astype(np.float64).reshape(h, fy, w, fx, -1).mean(axis=(1, 3))
    return out.astype(np.float32)


def _stochastic_pass(scene: Scene, name: str) -> PassSpec:
    for spec in deviation_passes(scene):
        if spec.name == name:
            return spec
    raise SweepError(scene.file, "", f"the scene has no {name} pass (it needs an ambient light)")


@dataclass
class SweepFailure:
    """A sweep of ``validate run`` that raised: reported, and the run fails."""

    name: str
    file: str
    error: str


def discover(paths: Sequence[str | Path]) -> list[Path]:
    """The default sweeps of scene folders: ``DIR/sweeps/*.toml`` for every folder in ``paths``
    (files name scenes, not sweeps), sorted."""
    out: list[Path] = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            out.extend(sorted(q for q in (p / "sweeps").glob("*.toml") if q.is_file()))
    return out


ERROR_METRIC = "rel_mae"  # the error axis of every plot and of the Pareto front


# -- analysis ------------------------------------------------------------------------------
def series(result: SweepResult) -> dict[str, list[int]]:
    """Point indices per series: the points that share every axis value except ``analysis.x``,
    ordered by x (one series, ``all``, when only x varies)."""
    x = result.spec.analysis.x
    out: dict[str, list[int]] = {}
    for i, p in enumerate(result.points):
        label = " ".join(f"{k}={fmt_value(v)}" for k, v in p.point.values.items() if k != x)
        out.setdefault(label or "all", []).append(i)
    if x is not None:
        for idx in out.values():
            idx.sort(key=lambda i: float(result.points[i].point.values[x]))
    return out


def x_values(result: SweepResult, idx: list[int]) -> list[float]:
    x = result.spec.analysis.x
    if x is None:
        return []
    return [float(result.points[i].point.values[x]) for i in idx]


def analyse(result: SweepResult) -> dict[str, Any]:
    """Pareto front, log-log fits per series / region / metric, and the cost of the error target."""
    spec, analysis = result.spec, result.spec.analysis
    costs = result.costs()
    errors = result.errors(ERROR_METRIC)
    out: dict[str, Any] = {
        "error_metric": ERROR_METRIC,
        "cost": result.cost_name,
        "pareto": tradeoffs.pareto_front(costs, errors),
        "x": analysis.x,
        "group": analysis.group,
        "error_target": analysis.error_target,
        "fits": {},
        "targets": {},
    }
    for label, idx in series(result).items():
        xs = x_values(result, idx)
        if xs:
            fits: dict[str, Any] = {}
            for region in spec.regions:
                for metric in analysis.fit_metrics:
                    ys = [result.errors(metric, region)[i] for i in idx]
                    entry = {"all": _fit_dict(tradeoffs.loglog_fit(xs, ys))}
                    if analysis.fit_min_x is not None:
                        entry["asymptotic"] = _fit_dict(
                            tradeoffs.loglog_fit(xs, ys, analysis.fit_min_x))
                    fits.setdefault(region, {})[metric] = entry
            out["fits"][label] = fits
        target_costs: dict[str, list[float]] = {}
        if xs:
            target_costs[analysis.x or "x"] = xs
        if spec.target == "raster":
            target_costs["triangles"] = [float(result.points[i].triangles) for i in idx]
        target_costs[result.cost_name] = [costs[i] for i in idx]
        targets = {}
        for region in spec.regions:
            ys = [result.errors(ERROR_METRIC, region)[i] for i in idx]
            reached = tradeoffs.cost_at_target(ys, target_costs, analysis.error_target)
            for k in ("index", "best_index"):
                if reached.get(k) is not None:
                    reached[k] = idx[int(reached[k])]
            if not reached["reached"] and xs:
                fit = out["fits"].get(label, {}).get(region, {}).get(ERROR_METRIC, {})
                line = fit.get("asymptotic") or fit.get("all")
                if line and line["slope"] < 0:
                    reached["extrapolated_x"] = 10.0 ** (
                        (math.log10(analysis.error_target) - line["intercept"]) / line["slope"])
                    reached["extrapolated_from"] = ("asymptotic" if fit.get("asymptotic")
                                                    else "all") + " fit"
            floors = floor_values(result)
            if floors and analysis.error_target < max(floors):
                # the converged reference itself may be off by about the floor: an error below
                # it is not measurable against this reference
                reached["below_reference_floor"] = True
            targets[region] = reached
        out["targets"][label] = targets
    return out


def _fit_dict(fit: tradeoffs.Fit | None) -> dict[str, float] | None:
    return fit.to_dict() if fit is not None else None


# -- files ---------------------------------------------------------------------------------


def floor_values(result: SweepResult, metric: str = ERROR_METRIC) -> list[float]:
    """Distinct interior ``metric`` of the floor reference against the converged one."""
    return sorted({float(getattr(p.floor, metric)) for p in result.points if p.floor is not None})

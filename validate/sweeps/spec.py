"""What a sweep is: its axes, settings, converged reference and analysis (``SweepSpec``),
read from a sweep definition file (docs/sweeps.md) or built from the command line."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from validate.errors import SceneError, SweepError
from validate.scene import keys
from validate.scene.model import ReferenceOptions
from validate.scene.passes import STOCHASTIC_KINDS

SCHEMA_VERSION = 1
REGIONS = ("interior", "highlight", "elsewhere")
STOCHASTIC_PASSES = STOCHASTIC_KINDS  # the targets whose own convergence a sweep measures
DEFAULT_ERROR_TARGET = 1e-2  # rel_mae the cost-at-target summary looks for
FIT_METRICS = ("rel_mae", "rmse", "max_rel")  # the errors analysis.fit_metrics may name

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
    from validate.scene.tables import Context, Table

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
    ctx = Context(file, path.parent)
    root = Table(ctx, data, "")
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
            t = Table(ctx, item, f"vary[{i}]")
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
        analysis = _analysis(Table(ctx, root.raw("analysis", {}), "analysis"))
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
    doc, _ = read_scene(scene_path)
    set_values = resolve_assignments(doc, dict(set_values or {}), file, "set")
    doc = keys.with_values(doc, set_values, str(scene_path))
    converged = resolve_assignments(doc, dict(converged or {}), file, "converged")
    floor = resolve_assignments(doc, dict(floor or {}), file, "floor")
    if floor and target != "raster":
        raise SweepError(file, "floor", "only a raster sweep renders a floor reference")
    resolved: list[Axis] = []
    seen: dict[str, str] = {}
    aliases: dict[str, str] = {}  # the one dotted key a bare vary[i].key resolved to -> that key
    for i, (key, values, lockstep) in enumerate(axes):
        where = f"vary[{i}]"
        axis_keys = resolve_key(doc, key, file, where)
        if len(axis_keys) == 1 and axis_keys[0] != key:
            aliases[axis_keys[0]] = key
        columns: list[list[Any]] = [list(values)] * len(axis_keys)
        with_names = []
        for wkey, wvalues in lockstep:
            if len(wvalues) != len(values):
                raise SweepError(file, f"{where}.with", f"{wkey} has {len(wvalues)} values, "
                                                        f"{key} has {len(values)}")
            for k in resolve_key(doc, wkey, file, f"{where}.with"):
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
    if target != "raster":
        _check_independent_seed(doc, converged, resolved, file)
    analysis = analysis or default_analysis(resolved)
    if not (math.isfinite(analysis.error_target) and analysis.error_target > 0):
        raise SweepError(file, "analysis.error_target", f"must be a finite number > 0, got "
                                                        f"{analysis.error_target!r}")
    bad = [f for f in analysis.fit_metrics if f not in FIT_METRICS]
    if bad:
        raise SweepError(file, "analysis.fit_metrics", f"unknown metric {bad[0]!r} (fitted "
                                                       f"metrics: {', '.join(FIT_METRICS)})")
    names = {a.name for a in resolved}
    # An axis is named as its vary[i].key was written; a bare key ("segments") that resolved to
    # one dotted key may be named by either form in analysis.x / group ("objects[0].segments")
    picked: dict[str, str | None] = {}
    for label, value in (("analysis.x", analysis.x), ("analysis.group", analysis.group)):
        if value is not None and value not in names and value in aliases:
            value = aliases[value]
        if value is not None and value not in names:
            raise SweepError(file, label, f"{value!r} is not a varied key (varied: "
                                          f"{', '.join(sorted(names))})")
        picked[label] = value
    analysis = dataclasses.replace(analysis, x=picked["analysis.x"],
                                   group=picked["analysis.group"])
    return SweepSpec(name=name, file=file, scene_path=scene_path, axes=tuple(resolved),
                     description=description, set_values=set_values, converged=converged,
                     floor=floor, target=target, frames=frames, warmup=warmup,
                     regions=tuple(regions), analysis=analysis)


def _check_independent_seed(doc: dict[str, Any], converged: dict[str, Any],
                            axes: Sequence[Axis], file: str) -> None:
    """A stochastic pass is measured against the same pass rendered with the ``converged``
    values: with the points' own ``reference.seed`` the two share their samples (without
    ``converged`` they are the same image, every error 0), so the converged reference must
    use another seed than every point."""
    table = doc.get("reference")
    seed = table.get("seed", ReferenceOptions.seed) if isinstance(table, dict) else 0
    seeds = [seed]
    for axis in axes:
        if "reference.seed" in axis.keys:
            j = axis.keys.index("reference.seed")
            seeds = [step[j] for step in axis.steps]
    theirs = converged.get("reference.seed", seed)
    if theirs in seeds:
        raise SweepError(file, "converged", f"reference.seed {theirs!r} is also a point's seed: "
                                            "the converged reference must be rendered with "
                                            "another seed (set converged reference.seed), or "
                                            "it shares the points' samples")


def default_analysis(axes: Sequence[Axis]) -> Analysis:
    """x: the last axis whose values are all numbers; group: the other axis when there are two."""
    numeric = [a for a in axes if all(isinstance(s[0], int | float) and not isinstance(s[0], bool)
                                      for s in a.steps)]
    x = numeric[-1].name if numeric else None
    others = [a.name for a in axes if a.name != x]
    return Analysis(x=x, group=others[0] if len(others) == 1 else None)


def discover(paths: Sequence[str | Path]) -> list[Path]:
    """The default sweeps of scene folders: ``DIR/sweeps/*.toml`` for every folder in ``paths``
    (files name scenes, not sweeps), sorted."""
    out: list[Path] = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            out.extend(sorted(q for q in (p / "sweeps").glob("*.toml")
                              if q.is_file() and not q.name.startswith(".")))  # as scene_files
    return out


def resolve_key(doc: dict[str, Any], key: str, file: str, where: str) -> list[str]:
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


def resolve_assignments(doc: dict[str, Any], values: dict[str, Any], file: str,
                         where: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in values.items():
        for concrete in resolve_key(doc, k, file, f"{where}.{k}"):
            out[concrete] = v
    return out


def read_scene(path: Path) -> tuple[dict[str, Any], str]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneError(str(path), "", "scene file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise SceneError(str(path), "", f"cannot read scene file: {err}") from None
    text = text.removeprefix("\ufeff")  # a UTF-8 byte-order mark, as validate.scene.loader
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as err:
        raise SceneError(str(path), "", f"TOML syntax error: {err}") from None


# -- the grid --------------------------------------------------------------------------------


# -- the command line --------------------------------------------------------------------
@dataclass(frozen=True)
class CommandLine:
    """``validate sweep``'s arguments (None: not given)."""

    file: Path
    axes: tuple[tuple[str, str], ...] = ()  # ("vary" | "with", "KEY=V1,V2") in command-line order
    set: tuple[str, ...] = ()
    converged: tuple[str, ...] = ()
    target: str | None = None
    regions: str = "interior"
    x: str | None = None
    group: str | None = None
    error_target: float | None = None
    frames: int | None = None
    warmup: int | None = None
    name: str | None = None


def _assignments(texts: Sequence[str], option: str) -> dict[str, Any]:
    out = {}
    for text in texts:
        try:
            key, values = keys.parse_assignment(text)
        except ValueError as err:
            raise SweepError("command line", option, str(err)) from None
        if len(values) != 1:
            raise SweepError("command line", option, f"{key}: give one value, got {len(values)}")
        out[key] = values[0]
    return out


def spec_from_command_line(args: CommandLine) -> SweepSpec:
    """The sweep ``validate sweep`` asks for: a sweep file (with timing overrides), or a scene
    file with ``--vary``/``--with`` axes, ``--set`` and ``--converged`` values."""

    path = args.file
    if args.frames is not None and args.frames < 1:
        raise SweepError("command line", "--frames", f"must be >= 1, got {args.frames}")
    if args.warmup is not None and args.warmup < 0:
        raise SweepError("command line", "--warmup", f"must be >= 0, got {args.warmup}")
    if args.error_target is not None and not (math.isfinite(args.error_target)
                                              and args.error_target > 0):
        raise SweepError("command line", "--error-target", f"must be a finite number > 0, "
                                                           f"got {args.error_target:g}")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        data = {}  # the scene loader reports it with the file's name
    cli_axes = list(args.axes)
    if is_sweep_file(data):
        if cli_axes or args.set or args.converged:
            raise SweepError(str(path), "", "is a sweep definition: --vary, --with, --set and "
                                            "--converged apply to scene files only")
        spec = load_sweep(path)
        timing = {k: v for k, v in (("frames", args.frames), ("warmup", args.warmup))
                  if v is not None}
        return dataclasses.replace(spec, **timing) if timing else spec
    if not cli_axes:
        raise SweepError(str(path), "", "nothing to vary: give --vary KEY=V1,V2,...")
    axes: list = []  # type: ignore[type-arg]
    for kind, text in cli_axes:
        try:
            key, values = keys.parse_assignment(text)
        except ValueError as err:
            raise SweepError("command line", f"--{kind}", str(err)) from None
        if kind == "vary":
            axes.append((key, values, []))
        elif not axes:
            raise SweepError("command line", "--with", "must follow the --vary it goes with")
        else:
            axes[-1][2].append((key, values))
    varied = [a[0] for a in axes]
    target = args.target or ("ambient_occlusion" if all(k.startswith("reference.") or k == "spp"
                                                        for k in varied) else "raster")
    converged = _assignments(args.converged, "--converged")
    if target != "raster":
        top = max((v for a in axes for v in a[1] if isinstance(v, int)), default=256)
        converged.setdefault("reference.spp", min(1 << 16, 16 * top))
        converged.setdefault("reference.seed", 1 + int(data.get("reference", {}).get("seed", 0))
                             if isinstance(data.get("reference"), dict) else 1)
    analysis = None
    if args.x or args.group or args.error_target is not None:
        default = default_analysis([Axis(k, (k,), tuple((v,) for v in vals))
                                           for k, vals, _ in axes])
        analysis = Analysis(x=args.x or default.x, group=args.group or default.group,
                            error_target=(DEFAULT_ERROR_TARGET if args.error_target is None
                                          else args.error_target))
    name = args.name or "-".join([path.stem, *(k.split(".")[-1] for k in varied)])
    return make_spec(
        name=name, file="command line", scene_path=path.resolve(), axes=axes,
        set_values=_assignments(args.set, "--set"), converged=converged, target=target,
        frames=10 if args.frames is None else args.frames,
        warmup=3 if args.warmup is None else args.warmup,
        regions=tuple(r.strip() for r in args.regions.split(",")), analysis=analysis)

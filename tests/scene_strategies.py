"""Hypothesis strategies for scene files (tests/test_scene_properties.py) and the pieces they
need: a TOML writer for scene documents, the assets generated scenes refer to, and a client for
the render worker process (tests/render_worker.py).

``documents()`` draws scene documents in the shape of scene format v1 with values anywhere in
their valid ranges (and at their edges: shininess 0 and 1e6, tiny and mirroring scales, lights
on surfaces, 1 x 1 images), so most are accepted; ``mutated_texts()`` breaks valid ones: keys
deleted, values replaced by values of any type (NaN, inf, 1e300, strings, tables), unknown
keys, asset paths that leave the folder or name broken files, and text-level damage.
"""

from __future__ import annotations

import json
import math
import os
import re
import select
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parent.parent

# -- TOML writer -------------------------------------------------------------------------
_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else _string(k)


def _string(s: str) -> str:
    """A TOML basic string: quotes, backslashes and control characters escaped, the rest as
    is (a lone surrogate stays: the file is then not UTF-8, which the loader must report)."""
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"no TOML for {v!r}")


def _is_array_of_tables(v: Any) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def _emit(prefix: str, table: dict[str, Any], lines: list[str]) -> None:
    for k, v in table.items():
        if not isinstance(v, dict) and not _is_array_of_tables(v):
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in table.items():
        name = prefix + _key(k)
        if isinstance(v, dict):
            lines.append(f"\n[{name}]")
            _emit(name + ".", v, lines)
        elif _is_array_of_tables(v):
            for item in v:
                lines.append(f"\n[[{name}]]")
                _emit(name + ".", item, lines)


def to_toml(doc: dict[str, Any]) -> str:
    """A scene document (nested dicts and lists of TOML values) as TOML text."""
    lines: list[str] = []
    _emit("", doc, lines)
    return "\n".join(lines) + "\n"


# -- assets ------------------------------------------------------------------------------
GOOD_TEXTURES = ("tex.png", "tex.exr")
NORMAL_MAPS = ("normal.png",)
BUMP_MAPS = ("height.png",)
MESHES = ("tri.obj", "degenerate_patch.obj", "uv_degenerate_quad.obj")
BAD_ASSETS = ("broken.png", "missing.png", "adir", "../outside.png", "/etc/hostname",
              "broken.obj", "sub/../tex.png", "link_out.png")


def write_assets(folder: Path) -> None:
    """The files generated scenes name, good and bad, in ``folder`` (which must be empty)."""
    from validate.scene import imageio

    rng = np.random.default_rng(3)
    imageio.write_png(folder / "tex.png", rng.integers(0, 256, (4, 5, 3), dtype=np.uint8))
    imageio.write_exr(folder / "tex.exr", rng.uniform(0, 2, (3, 4, 3)).astype(np.float32))
    normals = np.full((4, 4, 3), (128, 128, 255), np.uint8)
    normals[0, 0] = (255, 0, 128)  # strongly tilted
    normals[1, 2] = (128, 128, 128)  # nearly zero
    imageio.write_png(folder / "normal.png", normals)
    imageio.write_png(folder / "height.png", rng.integers(0, 256, (5, 4, 1), dtype=np.uint8)[..., 0])
    imageio.write_exr(folder / "env.exr", rng.uniform(0, 1, (4, 8, 3)).astype(np.float32))
    (folder / "tri.obj").write_text(
        "v -1 0 -1\nv 1 0 -1\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 0.5 1\nvn 0 1 0\n"
        "f 1/1/1 3/3/1 2/2/1\n")
    source = ROOT / "reference_scenes" / "meshes" / "degenerate_patch.obj"
    (folder / "degenerate_patch.obj").write_text(source.read_text())
    source = ROOT / "reference_scenes" / "meshes" / "uv_degenerate_quad.obj"
    (folder / "uv_degenerate_quad.obj").write_text(source.read_text())
    (folder / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    (folder / "broken.obj").write_text("v 0 0 0\nf 1/1/1 2/2/2 3/3/3\n")
    (folder / "adir").mkdir()
    (folder / "sub").mkdir()
    (folder.parent / "outside.png").write_bytes((folder / "tex.png").read_bytes())
    (folder / "link_out.png").symlink_to(folder.parent / "outside.png")


# -- documents ---------------------------------------------------------------------------
def _floats(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


coord = st.one_of(_floats(-4.0, 4.0), st.sampled_from([0.0, 0.5, -0.5, 1.0, 2.0]))
vec3 = st.lists(coord, min_size=3, max_size=3)
# a non-zero offset: targets differ from positions (equal ones are left to the mutations)
offset = vec3.map(lambda v: v if any(v) else [0.0, 0.0, -1.0])


def _plus(a: list[float], b: list[float]) -> list[float]:
    return [x + y for x, y in zip(a, b, strict=True)]
colour = st.one_of(_floats(0.0, 2.0), st.lists(_floats(0.0, 2.0), min_size=3, max_size=3),
                   st.sampled_from([0.0, 1.0]))
power = st.one_of(_floats(0.0, 100.0), st.sampled_from([0.0, 1.0, 1e8, 1e15]))
shininess = st.one_of(st.sampled_from([0.0, 1.0, 1e3, 1e4, 1e6]), _floats(0.0, 300.0))
scale = st.one_of(
    st.sampled_from([1.0, 2.0, 1e-3, -1.0]),
    st.lists(st.one_of(_floats(0.01, 3.0), st.sampled_from([1e-3, -1.0, 1e3])),
             min_size=3, max_size=3))


def _optional(draw: st.DrawFn, table: dict[str, Any], key: str,
              strategy: st.SearchStrategy[Any]) -> None:
    if draw(st.booleans()):
        table[key] = draw(strategy)


@st.composite
def lights(draw: st.DrawFn) -> dict[str, Any]:
    kind = draw(st.sampled_from(["point", "spot", "directional", "ambient"]))
    light: dict[str, Any] = {"type": kind}
    if kind in ("point", "spot"):
        light["position"] = draw(vec3)
        light["intensity"] = draw(power)
    if kind == "spot":
        light["target"] = _plus(light["position"], draw(offset))
        cutoff = draw(st.one_of(_floats(0.5, 90.0), st.just(90.0)))
        light["cutoff_angle"] = cutoff
        if draw(st.booleans()):
            light["beam_width"] = draw(st.one_of(_floats(0.1, 1.0).map(lambda f: f * cutoff),
                                                 st.just(cutoff)))
    if kind == "directional":
        light["direction"] = draw(vec3)
        light["irradiance"] = draw(power)
    if kind == "ambient":
        light["radiance"] = draw(colour)
    return light


@st.composite
def materials(draw: st.DrawFn) -> dict[str, Any]:
    m: dict[str, Any] = {}
    _optional(draw, m, "model", st.sampled_from(["phong", "blinn-phong"]))
    for key in ("ka", "kd", "ks"):
        _optional(draw, m, key, colour)
    _optional(draw, m, "shininess", shininess)
    _optional(draw, m, "normalized", st.booleans())
    _optional(draw, m, "two_sided", st.booleans())
    if draw(st.integers(0, 3)) == 0:
        m["diffuse_map"] = draw(st.sampled_from(GOOD_TEXTURES))
    maps = draw(st.integers(0, 7))
    if maps == 0:
        m["normal_map"] = draw(st.sampled_from(NORMAL_MAPS))
        _optional(draw, m, "tangent_frame", st.sampled_from(["mitsuba", "vertex"]))
    elif maps == 1:
        m["bump_map"] = draw(st.sampled_from(BUMP_MAPS))
        _optional(draw, m, "bump_scale", st.one_of(_floats(-2.0, 2.0), st.just(0.0)))
        _optional(draw, m, "bump_derivative", st.sampled_from(["exact", "finite_difference"]))
    if any(k in m for k in ("diffuse_map", "normal_map", "bump_map")):
        _optional(draw, m, "texture_filter",
                  st.sampled_from(["nearest", "bilinear", "trilinear", "anisotropic"]))
        _optional(draw, m, "texture_wrap", st.sampled_from(["repeat", "mirror", "clamp"]))
        _optional(draw, m, "texture_mode", st.sampled_from(["exact", "native"]))
    if draw(st.integers(0, 7)) == 0:
        m["kr"] = draw(colour)
    return m


@st.composite
def objects(draw: st.DrawFn, names: list[str]) -> dict[str, Any]:
    shape = draw(st.sampled_from(["plane", "sphere", "cube", "mesh"]))
    obj: dict[str, Any] = {"shape": shape, "material": draw(st.sampled_from(names))}
    _optional(draw, obj, "position", vec3)
    _optional(draw, obj, "rotation", st.lists(_floats(-180.0, 180.0), min_size=3, max_size=3))
    _optional(draw, obj, "scale", scale)
    _optional(draw, obj, "shading", st.sampled_from(["flat", "gouraud", "phong"]))
    _optional(draw, obj, "uv_scale", st.lists(st.sampled_from([1.0, 2.0, -1.0, 0.5, 1e3]),
                                              min_size=2, max_size=2))
    if shape == "sphere":
        _optional(draw, obj, "radius", st.one_of(_floats(0.01, 2.0), st.just(1e-3)))
        _optional(draw, obj, "segments", st.integers(3, 16))
        _optional(draw, obj, "rings", st.integers(2, 8))
        _optional(draw, obj, "reference_geometry", st.sampled_from(["mesh", "analytic"]))
    if shape == "mesh":
        obj["path"] = draw(st.sampled_from(MESHES))
    return obj


@st.composite
def documents(draw: st.DrawFn) -> dict[str, Any]:
    """A scene document: valid in shape, values anywhere in (and at the edges of) range."""
    doc: dict[str, Any] = {}
    _optional(draw, doc, "description",
              st.text(st.characters(exclude_categories=["Cs"]), max_size=8))
    doc["render"] = {"width": draw(st.integers(1, 6)), "height": draw(st.integers(1, 6))}
    _optional(draw, doc["render"], "ssaa", st.integers(1, 3))
    _optional(draw, doc["render"], "framebuffer", st.sampled_from(["f32", "f16"]))
    position = draw(vec3)
    camera: dict[str, Any] = {"position": position, "target": _plus(position, draw(offset))}
    _optional(draw, camera, "up", vec3)
    _optional(draw, camera, "fov", st.one_of(_floats(1.0, 170.0), st.sampled_from([1e-3, 179.0])))
    if draw(st.booleans()):
        camera["near"] = draw(st.sampled_from([1e-6, 1e-3, 0.01, 0.5]))
        camera["far"] = draw(st.sampled_from([1.0, 10.0, 100.0, 1e6]))
    doc["camera"] = camera
    names = draw(st.lists(st.sampled_from(["a", "b", "gold"]), min_size=1, max_size=2,
                          unique=True))
    doc["materials"] = {name: draw(materials()) for name in names}
    light_list = draw(st.lists(lights(), max_size=3))
    if light_list:
        doc["lights"] = light_list
    doc["objects"] = draw(st.lists(objects(names), min_size=1, max_size=3))
    # Vertex-lit shading cannot use per-pixel maps or reflection (the loader refuses the
    # combination with a clear error: tests/test_bad_input.py). Keep it in one document of ten,
    # so that most generated scenes get past the loader and exercise the renderers.
    for obj in doc["objects"]:
        mat = doc["materials"][obj["material"]]
        per_pixel = any(k in mat for k in ("normal_map", "bump_map", "kr"))
        if per_pixel and obj.get("shading", "phong") != "phong" and draw(st.integers(0, 9)):
            obj["shading"] = "phong"
    if draw(st.integers(0, 9)) == 0:
        doc["environment"] = {"map": "env.exr"}
    if draw(st.integers(0, 9)) == 0:
        doc["expect"] = {"shadow": draw(st.sampled_from(["absent", "present", "ignore"]))}
    return doc


# -- mutations ---------------------------------------------------------------------------
NASTY = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, -1.0, 1e300, -1e300, 5e-324,
                     1e16, 2**63 - 1, -(2**63), 2**80, 0, 1, -1, True, False, "", "nan",
                     "phong", [], [1], [1, 2], [0, 0, 0], [math.nan, 0, 0], [1e300, 1, 1],
                     [[1, 2, 3]], {}, {"x": 1}, [{"x": 1}]]),
    st.floats(),
    st.integers(),
    st.text(max_size=6),
    st.lists(st.floats(), max_size=4),
)


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key path (dict keys and list indices) below ``node``."""
    out: list[tuple[Any, ...]] = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append((*prefix, k))
            out.extend(_paths(v, (*prefix, k)))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.append((*prefix, i))
            out.extend(_paths(v, (*prefix, i)))
    return out


def _parent(doc: Any, path: tuple[Any, ...]) -> Any:
    node = doc
    for step in path[:-1]:
        node = node[step]
    return node


def _tables(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix] if isinstance(node, dict) else []
    if isinstance(node, dict):
        for k, v in node.items():
            out.extend(_tables(v, (*prefix, k)))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.extend(_tables(v, (*prefix, i)))
    return out


@st.composite
def mutated_texts(draw: st.DrawFn) -> str:
    """A valid document with 1 to 3 mutations, sometimes damaged as text too."""
    doc = draw(documents())
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["delete", "replace", "replace", "unknown", "asset"]))
        paths = _paths(doc)
        if kind == "delete" and paths:
            path = draw(st.sampled_from(paths))
            parent = _parent(doc, path)
            del parent[path[-1]]
        elif kind == "replace" and paths:
            path = draw(st.sampled_from(paths))
            _parent(doc, path)[path[-1]] = draw(NASTY)
        elif kind == "unknown":
            table = draw(st.sampled_from(_tables(doc)))
            node = doc
            for step in table:
                node = node[step]
            node[draw(st.one_of(st.sampled_from(["colour", "radius", "path", "shape", "type"]),
                                st.text(min_size=1, max_size=5)))] = draw(NASTY)
        elif kind == "asset":
            asset = draw(st.sampled_from(BAD_ASSETS + GOOD_TEXTURES + NORMAL_MAPS + BUMP_MAPS
                                         + MESHES))
            where = draw(st.sampled_from(["diffuse_map", "normal_map", "bump_map", "path"]))
            if where == "path":
                objs = doc.get("objects")
                objs = [o for o in objs if isinstance(o, dict)] if isinstance(objs, list) else []
                target = draw(st.sampled_from(objs)) if objs else doc
            else:
                table = doc.get("materials")
                mats = ([m for m in table.values() if isinstance(m, dict)]
                        if isinstance(table, dict) else [])
                target = draw(st.sampled_from(mats)) if mats else doc
            if isinstance(target, dict):
                target[where] = asset
    text = to_toml(doc)
    damage = draw(st.integers(0, 11))  # a quarter of the texts are damaged as text
    if damage == 1 and text:
        text = text[: draw(st.integers(0, len(text) - 1))]  # truncated file
    elif damage == 2:
        at = draw(st.integers(0, len(text)))
        text = text[:at] + draw(st.characters()) + text[at:]  # one stray character
    elif damage == 3:
        lines = text.splitlines()
        if lines:
            i = draw(st.integers(0, len(lines) - 1))
            lines.insert(i, lines[i])  # a duplicated line (often a duplicate key)
            text = "\n".join(lines)
    return text


# -- the render worker ---------------------------------------------------------------------
class WorkerCrashed(Exception):
    pass


class RenderWorker:
    """A ``python -m tests.render_worker`` process; restarted after a crash."""

    def __init__(self, log: Path, timeout_s: float = 300.0) -> None:
        self.log = log
        self.timeout_s = timeout_s
        self.process: subprocess.Popen[str] | None = None
        self.crashes = 0
        self._log_file: Any = None

    def _start(self) -> subprocess.Popen[str]:
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        if self._log_file is None:
            self._log_file = self.log.open("a")
        process = subprocess.Popen(
            [sys.executable, "-m", "tests.render_worker"], cwd=ROOT, env=env, text=True,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log_file)
        ready = self._read(process)
        if ready != {"ready": True}:
            raise WorkerCrashed(f"render worker did not start: {ready}")
        return process

    def _read(self, process: subprocess.Popen[str]) -> dict[str, Any]:
        assert process.stdout is not None
        ready, _, _ = select.select([process.stdout], [], [], self.timeout_s)
        line = process.stdout.readline() if ready else ""
        if not line:
            process.kill()
            code = process.wait()
            for pipe in (process.stdin, process.stdout):
                if pipe is not None:
                    pipe.close()
            self.crashes += 1
            raise WorkerCrashed(f"render worker died (exit status {code}; log {self.log})"
                                if ready else f"render worker hung for {self.timeout_s} s")
        return json.loads(line)

    def render(self, path: Path) -> dict[str, Any]:
        if self.process is None or self.process.poll() is not None:
            self.process = self._start()
        assert self.process.stdin is not None
        try:
            self.process.stdin.write(json.dumps({"path": str(path)}) + "\n")
            self.process.stdin.flush()
        except BrokenPipeError:
            self.process = None
            self.crashes += 1
            raise WorkerCrashed("render worker died before the request") from None
        try:
            return self._read(self.process)
        except WorkerCrashed:
            self.process = None
            raise

    def close(self) -> None:
        process, self.process = self.process, None
        if process is not None:
            if process.poll() is None:
                assert process.stdin is not None
                process.stdin.close()
                try:
                    process.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()
            for pipe in (process.stdin, process.stdout):
                if pipe is not None and not pipe.closed:
                    pipe.close()
        if self._log_file is not None:
            self._log_file.close()
            self._log_file = None

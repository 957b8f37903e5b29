"""Dotted keys into a parsed scene document (the dict ``tomllib`` returns), for sweeps.

A key names one value the way the loader's error messages do: ``render.ssaa``,
``objects[0].segments``, ``materials.gold.texture_filter``, ``lights[1].position``. Setting a key
creates missing tables (``reference.spp`` on a scene without ``[reference]``) but never array
elements: ``objects[3]`` must exist. A bare key (``segments``: no dot, no index) names every table
of the document that sets it (``find_bare``). Values are written into a COPY of the document,
which is then validated by ``validate.scene.loader.parse_scene`` like any scene file, so a value
the format does not accept is an error naming the file and the key.

``parse_value`` reads one command-line value as a TOML value (``8``, ``0.5``, ``true``,
``[0, 1, 4]``, ``"text"``); a bare word (``gouraud``) is a string.
"""

from __future__ import annotations

import copy
import re
import tomllib
from typing import Any

from validate.scene.errors import SceneError

_PART = re.compile(r"([A-Za-z_][A-Za-z0-9_-]*)((?:\[\d+\])*)")
_INDEX = re.compile(r"\[(\d+)\]")
_BARE_WORD = re.compile(r"^[A-Za-z_][A-Za-z0-9_.+-]*$")

Path_ = tuple[str | int, ...]


def parse_key(key: str) -> Path_:
    """``objects[0].segments`` -> ("objects", 0, "segments"). Raises ``ValueError``."""
    if not key or key.strip() != key:
        raise ValueError(f"bad key {key!r}")
    out: list[str | int] = []
    for part in key.split("."):
        m = _PART.fullmatch(part)
        if m is None:
            raise ValueError(f"bad key {key!r}: {part!r} is not a name with optional [index]")
        out.append(m.group(1))
        out.extend(int(i) for i in _INDEX.findall(m.group(2)))
    return tuple(out)


def format_key(path: Path_) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


def is_bare(key: str) -> bool:
    return "." not in key and "[" not in key


def find_bare(doc: dict[str, Any], name: str) -> list[str]:
    """Dotted keys of every table in ``doc`` (nested tables and arrays of tables included) that
    sets ``name``, in document order."""
    found: list[str] = []

    def is_table(v: Any) -> bool:
        return isinstance(v, dict) or (isinstance(v, list) and any(isinstance(x, dict) for x in v))

    def walk(node: Any, path: Path_) -> None:
        if isinstance(node, dict):
            if name in node and not is_table(node[name]):
                found.append(format_key((*path, name)))
            for k, v in node.items():
                walk(v, (*path, k))
        elif isinstance(node, list):
            for i, v in enumerate(node):
                if isinstance(v, dict):
                    walk(v, (*path, i))

    walk(doc, ())
    return found


def get_key(doc: dict[str, Any], key: str, file: str = "") -> Any:
    """The value at ``key`` (``SceneError`` naming the key if it is not there)."""
    node: Any = doc
    path = parse_key(key)
    for i, p in enumerate(path):
        where = format_key(path[: i + 1])
        if isinstance(p, int):
            if not isinstance(node, list) or p >= len(node):
                raise SceneError(file, where, "no such array element")
        elif not isinstance(node, dict) or p not in node:
            raise SceneError(file, where, "not set in the scene")
        node = node[p]
    return node


def set_key(doc: dict[str, Any], key: str, value: Any, file: str = "") -> None:
    """Write ``value`` at ``key`` in ``doc`` (in place; callers pass a copy)."""
    path = parse_key(key)
    node: Any = doc
    for i, p in enumerate(path[:-1]):
        where = format_key(path[: i + 1])
        nxt = path[i + 1]
        if isinstance(p, int):
            if not isinstance(node, list):
                raise SceneError(file, format_key(path[:i]), "is not an array of tables")
            if p >= len(node):
                raise SceneError(file, where, f"no such element (the array has {len(node)})")
            node = node[p]
            continue
        if not isinstance(node, dict):
            raise SceneError(file, format_key(path[:i]), "is not a table")
        if p not in node:
            if isinstance(nxt, int):
                raise SceneError(file, where, "no such array of tables in the scene")
            node[p] = {}
        node = node[p]
    last = path[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise SceneError(file, key, "no such array element")
        node[last] = value
    else:
        if not isinstance(node, dict):
            raise SceneError(file, format_key(path[:-1]), "is not a table")
        node[last] = value


def with_values(doc: dict[str, Any], values: dict[str, Any], file: str = "") -> dict[str, Any]:
    """A deep copy of ``doc`` with every ``key: value`` of ``values`` set."""
    out = copy.deepcopy(doc)
    for key, value in values.items():
        set_key(out, key, copy.deepcopy(value), file)
    return out


def parse_value(text: str) -> Any:
    """One value from the command line: a TOML value, or a bare word as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        if _BARE_WORD.match(text):
            return text
        raise ValueError(f"cannot read {text!r} as a value (quote strings: '\"text\"')") from None


def split_values(text: str) -> list[str]:
    """Split ``V1,V2,...`` at the commas outside brackets and quotes."""
    out: list[str] = []
    depth, quote, start = 0, "", 0
    for i, c in enumerate(text):
        if quote:
            if c == quote:
                quote = ""
        elif c in "\"'":
            quote = c
        elif c in "[{":
            depth += 1
        elif c in "]}":
            depth -= 1
        elif c == "," and depth == 0:
            out.append(text[start:i].strip())
            start = i + 1
    out.append(text[start:].strip())
    if any(not v for v in out):
        raise ValueError(f"empty value in {text!r}")
    return out


def parse_assignment(text: str) -> tuple[str, list[Any]]:
    """``KEY=V1,V2,...`` -> (KEY, [values]). Raises ``ValueError``."""
    key, sep, rhs = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ValueError(f"expected KEY=V1,V2,..., got {text!r}")
    parse_key(key)
    return key, [parse_value(v) for v in split_values(rhs.strip())]

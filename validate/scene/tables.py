"""Reading checked TOML: typed getters over one table that record which keys were read, so
that a key nobody read is an error at its file and key (pbrt's "unused parameter"). Every
problem is a ``SceneError`` naming the file and the dotted key. The scene loader
(``validate.scene.loader``) and the sweep definitions (``validate.sweeps.spec``) read through it.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from validate.scene import assets
from validate.scene.errors import AssetError, SceneError
from validate.scene.model import MAX_COLOR, MAX_LENGTH, Vec3

MISSING: Any = object()


def fmt(value: Any) -> str:
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e16:
        return str(int(value))  # 64.0 as 64; 1e300 stays 1e+300, not its 301 digits
    if isinstance(value, str):
        return repr(value)
    return str(value)


class Context:
    """Where we are: the file's display name and its folder (assets must stay inside it)."""

    def __init__(self, file: str, folder: Path | None) -> None:
        self.file = file
        self.folder = folder

    def error(self, key: str, message: str) -> SceneError:
        return SceneError(self.file, key, message)


class Table:
    """One TOML table being read: typed getters that record which keys were consumed."""

    def __init__(self, ctx: Context, data: Any, key: str) -> None:
        if not isinstance(data, dict):
            raise ctx.error(key, f"must be a table, got {type_name(data)}")
        self.ctx = ctx
        self.data: dict[str, Any] = data
        self.key = key
        self.used: set[str] = set()

    def sub(self, name: str) -> str:
        return f"{self.key}.{name}" if self.key else name

    def has(self, name: str) -> bool:
        return name in self.data

    def raw(self, name: str, default: Any = MISSING) -> Any:
        self.used.add(name)
        if name not in self.data:
            if default is MISSING:
                raise self.ctx.error(self.sub(name), "is required")
            return default
        return self.data[name]

    def error(self, name: str, message: str) -> SceneError:
        return self.ctx.error(self.sub(name), message)

    # -- typed getters ---------------------------------------------------------------------
    def number(
        self,
        name: str,
        default: Any = MISSING,
        *,
        check: Callable[[float], bool] | None = None,
        rule: str = "",
        limit: float = MAX_LENGTH,
    ) -> float:
        value = self.raw(name, default)
        if value is default and default is not MISSING:
            return float(value)
        value = as_number(value)
        if value is None:
            raise self.error(name, f"must be a number, got {type_name(self.data[name])}")
        if not math.isfinite(value):
            raise self.error(name, f"must be finite, got {fmt(value)}")
        if abs(value) > limit:
            raise self.error(name, beyond(value, limit))
        if check is not None and not check(value):
            raise self.error(name, f"must be {rule}, got {fmt(value)}")
        return value

    def integer(self, name: str, default: Any = MISSING, *, lo: int, hi: int) -> int:
        value = self.raw(name, default)
        if value is default and default is not MISSING:
            return int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, f"must be an integer, got {type_name(value)}")
        if not lo <= value <= hi:
            raise self.error(name, f"must be in [{lo}, {hi}], got {value}")
        return value

    def boolean(self, name: str, default: Any = MISSING) -> bool:
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise self.error(name, f"must be true or false, got {type_name(value)}")
        return value

    def string(self, name: str, default: Any = MISSING) -> str:
        value = self.raw(name, default)
        if not isinstance(value, str):
            raise self.error(name, f"must be a string, got {type_name(value)}")
        return value

    def choice(self, name: str, options: Iterable[str], default: Any = MISSING) -> Any:
        options = tuple(options)
        value = self.raw(name, default)
        if not isinstance(value, str) or value not in options:
            allowed = ", ".join(repr(o) for o in options)
            raise self.error(name, f"must be one of {allowed}, got {fmt(value)}")
        return value

    def strings(self, name: str, default: Any = MISSING) -> tuple[str, ...]:
        value = self.raw(name, default)
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
            raise self.error(name, f"must be a list of strings, got {type_name(value)}")
        return tuple(value)

    def vector(self, name: str, default: Any = MISSING, *, n: int = 3,
               limit: float = MAX_LENGTH) -> tuple[float, ...]:
        value = self.raw(name, default)
        if value is default and default is not MISSING:
            return tuple(float(v) for v in value)
        numbers = [as_number(v) for v in value] if isinstance(value, list) else None
        if numbers is None or len(numbers) != n or any(v is None for v in numbers):
            raise self.error(name, f"must be a list of {n} numbers, got {fmt_value(value)}")
        floats = [float(v) for v in numbers if v is not None]
        if not all(math.isfinite(v) for v in floats):
            raise self.error(name, f"must be finite, got {fmt_value(value)}")
        if any(abs(v) > limit for v in floats):
            raise self.error(name, beyond(max(floats, key=abs), limit))
        return tuple(floats)

    def vec3(self, name: str, default: Any = MISSING) -> Vec3:
        x, y, z = self.vector(name, default, n=3)
        return (x, y, z)

    def direction(self, name: str, default: Any = MISSING) -> Vec3:
        v = self.vec3(name, default)
        if math.sqrt(sum(c * c for c in v)) < 1e-12:
            raise self.error(name, f"must be a non-zero vector, got {fmt_value(list(v))}")
        return v

    def color(self, name: str, default: Any = MISSING) -> tuple[float, float, float]:
        value = self.raw(name, default)
        if value is default and default is not MISSING:
            return default
        number = as_number(value)
        if number is not None:
            rgb = (number, number, number)
        else:
            numbers = [as_number(v) for v in value] if isinstance(value, list) else None
            if numbers is None or len(numbers) != 3 or any(v is None for v in numbers):
                raise self.error(
                    name, f"must be a number or a list [r, g, b], got {fmt_value(value)}"
                )
            rgb = tuple(float(v) for v in numbers if v is not None)  # type: ignore[assignment]
        if not all(math.isfinite(c) for c in rgb):
            raise self.error(name, f"must be finite, got {fmt_value(value)}")
        if any(c < 0.0 for c in rgb):
            raise self.error(name, f"must be >= 0, got {fmt_value(value)}")
        if any(c > MAX_COLOR for c in rgb):
            raise self.error(name, beyond(max(rgb), MAX_COLOR))
        return (float(rgb[0]), float(rgb[1]), float(rgb[2]))

    def asset(self, name: str, check: Callable[[Path], object]) -> Path | None:
        if name not in self.data:
            self.used.add(name)
            return None
        value = self.string(name)
        return resolve_asset(self.ctx, self.sub(name), value, check)

    def finish(self, allowed: set[str] | None = None) -> None:
        """Reject keys nobody read (or, with ``allowed``, keys outside that set)."""
        known = self.used if allowed is None else allowed
        for name in self.data:
            if name not in known:
                raise self.error(name, "unknown key")


def beyond(value: float, limit: float) -> str:
    return (f"must be within +-{limit:g} (the documented float32-safe limit), "
            f"got {fmt(value)}")


def type_name(value: Any) -> str:
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, int | float):
        return f"number {fmt(value)}"
    if isinstance(value, str):
        return f"string {value!r}"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def fmt_value(value: Any) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(fmt(v) for v in value) + "]"
    return fmt(value) if not isinstance(value, dict) else "a table"


def as_number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        return float(value)
    except OverflowError:  # a TOML integer beyond float range (tomllib has no 64-bit cap)
        return math.inf if value > 0 else -math.inf


def resolve_asset(ctx: Context, key: str, value: str, check: Callable[[Path], object]) -> Path:
    """An asset path relative to the scene file that must stay inside the scene's folder."""
    if ctx.folder is None:
        raise ctx.error(key, "assets need a scene file on disk to be relative to")
    if value == "":
        raise ctx.error(key, "must not be empty")
    if os.path.isabs(value) or re.match(r"^[A-Za-z]:[\\/]", value):
        raise ctx.error(key, f"must be relative to the scene file, got absolute path {value!r}")
    folder = ctx.folder.resolve()
    candidate = folder / value
    resolved = candidate.resolve()
    if not resolved.is_relative_to(folder):
        how = "through a symlink" if ".." not in Path(value).parts else "with '..'"
        raise ctx.error(key, f"{value!r} leaves the scene's folder {how}")
    if not resolved.exists():
        raise AssetError(ctx.file, key, f"file not found: {value!r} (looked for {candidate})")
    if not resolved.is_file():
        raise AssetError(ctx.file, key, f"not a file: {value!r}")
    try:
        check(resolved)
    except assets.AssetDecodeError as err:
        raise AssetError(ctx.file, key, f"{value!r}: {err}") from None
    return resolved

"""Splitting a run across machines: ``validate run --shard K/N`` (docs/ci.md).

A shard is one of N deterministic, disjoint parts of the run's scenes and sweeps: the names are
sorted and dealt round-robin, so the name at sorted position i goes to shard ``i % N + 1``. The
split depends on the names alone (not on the file order, the machine or the time), so N machines
that each run one shard of the same checkout cover every scene and every sweep exactly once, and
``validate merge`` (``validate.report.merge``) puts their run folders back together.

Scenes and sweeps are dealt separately (each list from shard 1 on), so every shard gets its share
of both. A shard may be empty when N exceeds the count.

Every shard records a digest of each scene and sweep of the whole run (``input_digests``: the
scene file's text and what it renders, its assets by content; a sweep's file and its scene's), so
that the merge can tell shards run on other scene files under the same names (another checkout,
another scene folder) from the shards of one run.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from validate.errors import ValidateError

__all__ = ["Shard", "ShardError", "input_digests", "parse_shard"]


class ShardError(ValidateError):
    """A malformed ``--shard`` value, or run folders that do not make up one sharded run."""


@dataclass(frozen=True)
class Shard:
    """Shard ``index`` of ``count`` (1-based: 1 <= index <= count)."""

    index: int
    count: int

    def __str__(self) -> str:
        return f"{self.index}/{self.count}"

    def owns(self, name: str, names: Sequence[str]) -> bool:
        """Whether the item called ``name`` (one of ``names``, the run's whole list) is ours."""
        return sorted(names).index(name) % self.count == self.index - 1

    def select(self, names: Sequence[str]) -> list[int]:
        """Positions (into ``names``, in their order) of this shard's items."""
        rank = {n: i for i, n in enumerate(sorted(names))}
        return [i for i, n in enumerate(names) if rank[n] % self.count == self.index - 1]


def parse_shard(text: str) -> Shard:
    """``"K/N"`` -> ``Shard(K, N)``; ``ShardError`` unless 1 <= K <= N."""
    parts = text.split("/")
    try:
        if len(parts) != 2:
            raise ValueError
        index, count = int(parts[0]), int(parts[1])
    except ValueError:
        raise ShardError(f"--shard: expected K/N (e.g. 1/4), got {text!r}") from None
    if count < 1 or not 1 <= index <= count:
        raise ShardError(f"--shard: expected 1 <= K <= N, got {text!r}")
    return Shard(index, count)


def _text(text: str) -> str:
    return text.replace("\r\n", "\n")  # a checkout's line endings do not change a scene


def scene_digest(scene: Any) -> str:
    """SHA-256 of what a scene is: its file's text (which also holds how it is judged) and the
    resolved scene with its assets by content (``validate.reference.cache.canonical``), the same
    on every machine whatever the folder it was loaded from."""
    from validate.reference.cache import canonical

    material = {"text": _text(scene.source_text), "scene": canonical(scene)}
    return hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()


def sweep_digest(spec: Any) -> str:
    """SHA-256 of a sweep file's text and of its scene file's."""
    h = hashlib.sha256()
    for path in (Path(spec.file), Path(spec.scene_path)):
        h.update(_text(path.read_text()).encode() if path.is_file() else b"")
        h.update(b"\0")
    return h.hexdigest()


def input_digests(scenes: Sequence[Any], sweeps: Sequence[Any]) -> dict[str, dict[str, str]]:
    """The shard record's ``inputs``: name -> digest of every scene and sweep of the run."""
    return {"scenes": {s.name: scene_digest(s) for s in scenes},
            "sweeps": {s.name: sweep_digest(s) for s in sweeps}}

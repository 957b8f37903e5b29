"""Splitting a run across machines: ``validate run --shard K/N`` (docs/ci.md).

A shard is one of N deterministic, disjoint parts of the run's scenes and sweeps: the names are
sorted and dealt round-robin, so the name at sorted position i goes to shard ``i % N + 1``. The
split depends on the names alone (not on the file order, the machine or the time), so N machines
that each run one shard of the same checkout cover every scene and every sweep exactly once, and
``validate merge`` (``validate.report.merge``) puts their run folders back together.

Scenes and sweeps are dealt separately (each list from shard 1 on), so every shard gets its share
of both. A shard may be empty when N exceeds the count.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from validate.errors import ValidateError

__all__ = ["Shard", "ShardError", "parse_shard"]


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

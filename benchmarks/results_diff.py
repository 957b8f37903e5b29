"""Two results.json files, field by field, apart from what measures time or names the run: the
check that a faster run (parallel scenes, cached models) changed no verdict and no metric.

    .venv/bin/python benchmarks/results_diff.py A/results.json B/results.json
    .venv/bin/python benchmarks/results_diff.py RUN_A RUN_B   (also sweeps/*/sweep.json)

Prints every differing field (path, value in A, value in B) and exits 1 if there is one, 0 if
none. Ignored: timings (raster frame times, reference seconds, wall seconds, measured seconds,
cache waits: every key ending in _ms or _s), the code digest of baseline records, the
run's provenance (time, host, command line), the cache folder's path, hit counts and whether
a pass came from it (``cached``: a cold run against a warm one), a sweep point's peak memory
(``peak_rss_bytes``: the process's, which differs between one process and a worker), and
what sweeps derive from their timings (cost, Pareto front, cost at target).
Floats compare exactly: a deterministic pipeline gives the same bits.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

# keys whose values are timings or describe the run rather than its results
# (besides every key ending in _ms or _s: milliseconds and seconds)
TIMING_KEYS = {"frame_ms", "gpu_ms_median", "created", "command", "host", "times_s",
               "measured", "jobs", "cached", "peak_rss_bytes"}
# fields that name the code rather than measure it (a baseline record's code digest)
CODE_PATHS = ("fingerprint.code",)
# top-level sections that are about the run, not its results
RUN_SECTIONS = {"provenance", "cache"}
# a sweep's analysis ranks points by their measured cost: it varies with the machine's load
SWEEP_TIMED = {"pareto", "targets", "cost_s", "raster_ms_p", "memory"}


def diff(a: Any, b: Any, path: str = "", out: list[tuple[str, Any, Any]] | None = None,
         in_sweeps: bool = False) -> list[tuple[str, Any, Any]]:
    out = [] if out is None else out
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            sub = f"{path}.{key}" if path else key
            if (key in TIMING_KEYS or key.endswith(("_ms", "_s"))
                    or (not path and key in RUN_SECTIONS) or sub.endswith(CODE_PATHS)):
                continue
            if in_sweeps and key in SWEEP_TIMED:
                continue
            if key not in a or key not in b:
                out.append((sub, a.get(key, "<absent>"), b.get(key, "<absent>")))
                continue
            diff(a[key], b[key], sub, out, in_sweeps or (not path and key == "sweeps"))
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append((f"{path}[len]", len(a), len(b)))
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            diff(x, y, f"{path}[{i}]", out, in_sweeps)
    elif a != b:
        out.append((path, a, b))
    return out


def _documents(target: Path) -> dict[str, Any]:
    """results.json, and for a run folder each sweep's sweep.json too, by relative name."""
    if target.is_file():
        return {"results.json": json.loads(target.read_text())}
    docs = {"results.json": json.loads((target / "results.json").read_text())}
    for path in sorted(target.glob("sweeps/*/sweep.json")):
        docs[path.relative_to(target).as_posix()] = json.loads(path.read_text())
    return docs


def main() -> int:
    if len(sys.argv) != 3:
        print(__doc__)
        return 2
    a, b = (_documents(Path(p)) for p in sys.argv[1:])
    found: list[tuple[str, Any, Any]] = []
    for name in sorted(set(a) | set(b)):
        if name not in a or name not in b:
            found.append((name, "<present>" if name in a else "<absent>",
                          "<present>" if name in b else "<absent>"))
            continue
        sweep = name != "results.json"
        found += [(f"{name}:{path}", x, y)
                  for path, x, y in diff(a[name], b[name], in_sweeps=sweep)]
    for path, x, y in found:
        print(f"{path}: {str(x)[:120]!s} != {str(y)[:120]!s}")
    results = a["results.json"]
    print(f"{len(found)} differing fields ({len(results.get('scenes', []))} scenes, "
          f"{len(results.get('sweeps', []))} sweeps, {len(a) - 1} sweep files)")
    return 1 if found else 0


if __name__ == "__main__":
    raise SystemExit(main())

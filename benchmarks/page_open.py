"""Open every scene of a run folder's report in headless Chromium: the time and the JS heap.

    .venv/bin/python benchmarks/page_open.py DIR [--repeats 1] [--chromium /usr/bin/chromium]

DIR is a run folder (``validate run --out DIR``). The page is opened from ``file://`` as a user
would; then every scene's viewer is loaded, one after another, as scrolling through the whole
page would (``window.rtReport.load(id)``: its view data read, decoded and painted).

Printed: the folder's size (and its view data's), the time from navigation to the page's
``data-report-ready``, the time to load every viewer after that (the sum is "open every scene"),
and the JS heap with every viewer open, after a forced garbage collection: V8's used heap plus the
ArrayBuffers' backing stores (typed arrays: where the decoded images live; CDP's
``Runtime.getHeapUsage``, ``usedSize + backingStorageSize``). Driven like the browser tests (tests/conftest.py): Debian's chromium
through Playwright, never a downloaded browser. Times on a shared machine are noisy.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

CHROMIUM = os.environ.get("VALIDATE_CHROMIUM", "/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]


def folder_bytes(folder: Path, pattern: str = "*") -> int:
    return sum(p.stat().st_size for p in folder.rglob(pattern) if p.is_file())


def open_once(browser: object, folder: Path) -> dict[str, float]:
    context = browser.new_context(viewport={"width": 1400, "height": 900})  # type: ignore[attr-defined]
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    cdp = context.new_cdp_session(page)
    cdp.send("Performance.enable")
    t0 = time.perf_counter()
    page.goto((folder / "index.html").resolve().as_uri())
    page.locator("html[data-report-ready='1']").wait_for(state="attached")
    t1 = time.perf_counter()
    ids = page.evaluate("() => Object.keys(window.rtReport.viewers)")
    for view_id in ids:  # scroll to each scene in turn and wait for its viewer, as a reader
        loc = page.locator(f'.viewer[data-view-id="{view_id}"]')
        loc.scroll_into_view_if_needed()
        page.evaluate("id => window.rtReport.load(id).then(() => true)", view_id)
    t2 = time.perf_counter()
    states = page.evaluate(
        "() => Object.values(window.rtReport.viewers).map(v => v.root.dataset.state)")
    usage = cdp.send("Runtime.getHeapUsage")
    live = usage["usedSize"] + usage.get("backingStorageSize", 0)
    cdp.send("HeapProfiler.enable")
    cdp.send("HeapProfiler.collectGarbage")
    metrics = {m["name"]: m["value"] for m in cdp.send("Performance.getMetrics")["metrics"]}
    usage = cdp.send("Runtime.getHeapUsage")
    after_gc = usage["usedSize"] + usage.get("backingStorageSize", 0)
    buffers = usage.get("backingStorageSize", 0)
    context.close()
    if errors or any(s != "ready" for s in states):
        raise SystemExit(f"page errors {errors[:3]}, viewer states {sorted(set(states))}")
    return {"viewers": len(ids), "ready_s": t1 - t0, "viewers_s": t2 - t1, "total_s": t2 - t0,
            "heap_mb": metrics["JSHeapUsedSize"] / 1e6, "heap_live_mb": live / 1e6,
            "heap_gc_mb": after_gc / 1e6, "buffers_mb": buffers / 1e6}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--chromium", default=CHROMIUM)
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    folder = args.folder
    print(f"{folder}: {folder_bytes(folder) / 1e6:.1f} MB "
          f"(view data {folder_bytes(folder, 'view.js') / 1e6:.1f} MB, "
          f"EXR {folder_bytes(folder, '*.exr') / 1e6:.1f} MB, "
          f"index.html {(folder / 'index.html').stat().st_size / 1e6:.2f} MB)")
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=args.chromium, args=ARGS, headless=True)
        runs = [open_once(browser, folder) for _ in range(args.repeats)]
        browser.close()
    for r in runs:
        print(f"{r['viewers']} viewers: page ready {r['ready_s']:.2f} s, every viewer loaded "
              f"{r['viewers_s']:.2f} s more, total {r['total_s']:.2f} s; "
              f"JS heap {r['heap_gc_mb']:.1f} MB after GC (V8 heap {r['heap_mb']:.1f} MB + "
              f"ArrayBuffers {r['buffers_mb']:.1f} MB; before the GC {r['heap_live_mb']:.1f} MB)")
    if len(runs) > 1:
        totals = [r["total_s"] for r in runs]
        print(f"total s: min {min(totals):.2f}, median {statistics.median(totals):.2f}, "
              f"max {max(totals):.2f}")


if __name__ == "__main__":
    main()

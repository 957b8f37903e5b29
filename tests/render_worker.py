"""A render process for the property tests: loads scene files and renders them with BOTH
renderers, so that a crash of GL or Mitsuba (LLVM aborts, segfaults) kills this process and
not pytest, and the test can report it with the scene that caused it.

Protocol: one JSON request per line on stdin, ``{"path": "..."}``; one JSON reply per line on
stdout. Run as ``python -m tests.render_worker`` from the repository root. The reply:
- ``{"ok": false, "error": "SceneError", "file": ..., "key": ..., "message": ...}`` when the
  loader rejected the file, or ``"error": "<Type>: <message>"`` for any other exception;
- ``{"ok": true, ...}`` with counts of non-finite values in the raster image and in the sum of
  Mitsuba's model passes, how many of Mitsuba's non-finite pixels the raster did NOT flag
  (neither interior nor background would be wrong: they must all be edge pixels), and the
  raster's NaN-guard count.
Nothing else is written to stdout (library output goes to stderr).
"""

from __future__ import annotations

import json
import os
import sys
import traceback


def _reply(out, data: dict[str, object]) -> None:  # type: ignore[no-untyped-def]
    out.write(json.dumps(data) + "\n")
    out.flush()


def handle(path: str) -> dict[str, object]:
    import numpy as np

    import rt_shading
    from validate.errors import SceneError
    from validate.reference.mitsuba.adapter import render_pass
    from validate.scene.loader import load_scene
    from validate.scene.passes import model_passes

    try:
        scene = load_scene(path)
    except SceneError as err:
        return {"ok": False, "error": "SceneError", "file": err.file, "key": err.key,
                "message": err.message, "text": str(err)}
    raster = rt_shading.render(scene)
    total = np.zeros((scene.render.height, scene.render.width, 3))
    for spec in model_passes(scene):
        total += render_pass(scene, spec).rgb.astype(np.float64)
    bad_reference = ~np.isfinite(total).all(axis=-1)
    unflagged = bad_reference & (raster.interior | raster.background)
    return {
        "ok": True,
        "raster_nonfinite": int(np.count_nonzero(~np.isfinite(raster.rgb))),
        "raster_nan_replaced": int(raster.meta.get("nan_replaced_samples", 0)),
        "mitsuba_nonfinite_pixels": int(bad_reference.sum()),
        "mitsuba_nonfinite_unflagged": int(unflagged.sum()),
        "raster_negative": int(np.count_nonzero(raster.rgb < 0)),
        "interior": int(raster.interior.sum()),
        "pixels": int(scene.render.width * scene.render.height),
    }


def main() -> None:
    out = sys.stdout
    sys.stdout = sys.stderr  # keep the protocol channel clean
    from validate.reference.mitsuba import variants

    variants.activate(os.environ.get("RT_WORKER_VARIANT") or None)
    _reply(out, {"ready": True})
    for line in sys.stdin:
        request = json.loads(line)
        try:
            reply = handle(request["path"])
        except Exception as err:  # reported to the test, which fails with the scene
            reply = {"ok": False, "error": f"{type(err).__name__}: {err}",
                     "traceback": traceback.format_exc(limit=8)}
        _reply(out, reply)


if __name__ == "__main__":
    main()

"""Synthetic run folders for the report's tests: small images with known values, written with
the library's own writers (``results.write_image_set``, ``jsonio.dumps``), so the report is
tested on exactly the files ``validate run`` writes, without rendering anything.

Images are W x H = 48 x 32 (not square, so a transposition shows). The reference is a
gradient, R = (x + 0.5) / W, G = (y + 0.5) / H, B = 0.25 (linear); each scene's raster is
derived from it as the scene says.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from validate.jsonio import dumps
from validate.judge import metrics
from validate.report import page as report
from validate.report import results

W, H = 48, 32
XSS_NAME = "<script>alert(1)</script>"


def reference_image() -> np.ndarray:
    """(H, W, 3) float32 linear gradient."""
    y, x = np.mgrid[0:H, 0:W]
    rgb = np.stack([(x + 0.5) / W, (y + 0.5) / H, np.full(x.shape, 0.25)], axis=-1)
    return rgb.astype(np.float32)


def interior_mask() -> np.ndarray:
    """(H, W) bool: everything but the first column (a silhouette)."""
    mask = np.ones((H, W), bool)
    mask[:, 0] = False
    return mask


@dataclass
class Synthetic:
    name: str
    raster: Callable[[np.ndarray], np.ndarray]  # reference -> raster
    passed: bool
    tags: list[str] = field(default_factory=list)
    raster_ms: float | None = 1.0
    reference_s: float | None = 1.0
    with_reference: bool = True
    with_raster: bool = True
    extra: dict[str, Any] = field(default_factory=dict)


def default_scenes() -> list[Synthetic]:
    def blue(ref: np.ndarray) -> np.ndarray:  # B = 0.75 instead of 0.25: clearly different
        out = ref.copy()
        out[..., 2] = 0.75
        return out

    return [
        Synthetic("alpha", blue, False, ["spot"], 2.0, 0.5),
        Synthetic("beta", lambda r: (r * np.float32(1 + 2e-7)).astype(np.float32), True,
                  ["point"], 0.5, 4.0, extra={"regression": {"status": "unchanged"}}),
        Synthetic(XSS_NAME, lambda r: (r * np.float32(1.001)).astype(np.float32), True,
                  ["<b>bold</b>"], 1.0, 2.0),
        Synthetic("gamma", lambda r: r, False, ["broken"], None, 0.0, with_reference=False,
                  extra={"status": "too_noisy",
                         "too_noisy": ["ambient_occlusion: the reference is too noisy <spp>"]}),
    ]


def _toml(s: Synthetic) -> str:
    return (f'name = "{s.name}"\ndescription = "synthetic <i>scene</i> & friends"\n'
            f"tags = {s.tags!r}\n\n[render]\nwidth = {W}\nheight = {H}\n")


def regression(folder: Path) -> dict[str, Any]:
    """A real ``validate.judge.baselines`` comparison: alpha regressed (pass -> fail), beta unchanged,
    and a baseline scene that this run lacks."""
    from validate.judge import baselines

    def rec(name: str, status: str, value: float) -> dict[str, Any]:
        fp = baselines.fp_margin(value, True, 1)
        return {"file": str(folder / f"{name}.toml"), "status": status, "exact": True,
                "metrics": {k: {"value": value, "sd": 0.0, "fp": fp, "spread": None,
                                "margin": fp, "use": None}
                            for k in baselines.METRICS}}

    path = folder / "baseline.json"
    for name in ("alpha", "beta", "omega"):
        (folder / f"{name}.toml").parent.mkdir(parents=True, exist_ok=True)
        (folder / f"{name}.toml").write_text("")
    base = baselines.build({"alpha": rec("alpha", "pass", 1e-7), "beta": rec("beta", "pass", 2e-7),
                            "omega": rec("omega", "pass", 1e-7)}, path, {})
    (folder / "omega.toml").unlink()
    return baselines.compare(base, path, {"alpha": rec("alpha", "fail", 0.667),
                                          "beta": rec("beta", "pass", 2e-7)})


def make_run(folder: Path, scenes: list[Synthetic] | None = None,
             extra_run_keys: dict[str, Any] | None = None) -> Path:
    """Write a run folder (results.json + images) and its report; returns the folder."""
    scenes = default_scenes() if scenes is None else scenes
    ref = reference_image()
    interior = interior_mask()
    entries = []
    for i, s in enumerate(scenes):
        raster = s.raster(ref)
        sub = folder / "scenes" / f"s{i}"
        deviations = {"shadow[0]": ref * np.float32(0.5)} if s.with_reference else {}
        images: dict[str, str] = {}
        flip = None
        if s.with_raster:
            images, flip = results.write_image_set(sub, raster, interior,
                                                   ref if s.with_reference else None, deviations)
        entry: dict[str, Any] = {
            "name": s.name, "file": f"/scenes/{s.name}.toml", "status":
            "pass" if s.passed else "fail", "too_noisy": [], "description":
            f"synthetic <i>scene</i> {s.name} & friends", "tags": s.tags, "passed": s.passed,
            "reasons": [] if s.passed else [f"{s.name}: rel_mae too large <b>"],
            "error": None if s.with_reference else "RuntimeError: <no reference>",
            "tolerance": {"rel_mae": 2e-5, "max_rel": 1e-4, "why": "exact <scene>",
                          "source": "default"},
            "metrics": None, "silhouette": None, "passes": {}, "deviations": {},
            "raster_ms": s.raster_ms, "reference_s": s.reference_s, "cached": False,
            "images": images, "expect_note": "", "source_text": _toml(s), "flip": flip,
            "raster": {"frame_ms": [1.0, 1.1], "resolution": [W, H], "ssaa": 1,
                       "triangles": 2, "gl_renderer": "llvmpipe (synthetic)"}
            if s.with_raster else None,
        }
        if s.with_reference:
            mt = metrics.compute(raster, ref, interior)
            entry["metrics"] = mt.to_dict()
            entry["max_rel_excess"] = 0.0
            entry["pixel_counts"] = {"interior": int(interior.sum()),
                                     "silhouette": int((~interior).sum())}
            entry["silhouette"] = metrics.compute(raster, ref, ~interior).to_dict()
            entry["passes"] = {
                "light[0]": {"kind": "delta", "metrics": mt.to_dict(), "reference_s": 0.2,
                             "cached": False, "spp": 4, "seed": 0, "stochastic": False},
                # a pass kind this report has never heard of, with a key of its own
                "reflection": {"kind": "cube_reflection", "metrics": mt.to_dict(),
                               "reference_s": 0.3, "cached": True, "spp": 4, "seed": 0,
                               "stochastic": False, "cube_size": 128},
            }
            dev = metrics.compute(deviations["shadow[0]"], ref, interior)
            entry["deviations"] = {
                "shadow[0]": {"model_pass": "light[0]", "expectation": "present",
                              "fraction_over_1pct": 0.97, "mean_signed_rel": -0.5, "ok": True,
                              "reason": "", "metrics": dev.to_dict(),
                              "variance_model": "none"},
            }
            entry["reference"] = {"variant": "llvm_ad_rgb", "passes_s": {"light[0]": 0.2},
                                  "spp": {"light[0]": 4}, "seed": 0}
        entry.update(s.extra)  # last: a scene's extra keys replace the defaults above
        entries.append(entry)
    data: dict[str, Any] = {
        "schema": results.SCHEMA_VERSION,
        "summary": {"scenes": len(scenes), "passed": sum(s.passed for s in scenes),
                    "failed": sum(not s.passed for s in scenes)},
        "provenance": {"created": "2026-01-01T00:00:00+00:00", "host": "test",
                       "command": "validate run <synthetic>", "versions": {"python": "3"},
                       "gl": {"gl_renderer": "llvmpipe (synthetic)"},
                       "mitsuba": {"variant": "llvm_ad_rgb"}},
        "scenes": entries,
        **(extra_run_keys or {}),
    }
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "results.json").write_text(dumps(data))
    report.write_report(folder)
    return folder

"""``results.json`` and the run folder (images + JSON + report), written atomically.

The whole folder is built beside the destination and swapped in at the end, so a failed or
killed run leaves the previous report intact. JSON has no NaN or Infinity: such numbers are
written as null with a ``<key>_nonfinite`` reason beside them.

Contract (DESIGN.md; extend, never rename): ``{"scenes": [{"name", "passed", "metrics":
{"rel_mae", "max_rel", "rmse", "psnr", ...}, "raster_ms", "reference_s", ...}], ...}``.
``"sweeps"``: one entry per sweep (``validate.sweeps.outputs.write_sweep``), files under
sweeps/<name>/ (docs/architecture.md).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import os
import platform
import shutil
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from validate.devices import package_versions
from validate.jsonio import dumps, json_safe
from validate.judge import baselines
from validate.judge import tolerances as compare
from validate.report.workers import in_pool
from validate.runner import RunSettings, SceneResult, run_verdict
from validate.scene import imageio
from validate.scene.energy import energy_warnings

SCHEMA_VERSION = 1
# the pytest plugin's reports of users' shaders, one run folder each, in its report folder
SHADER_REPORTS = "shaders"

__all__ = ["SCHEMA_VERSION", "SHADER_REPORTS", "RunFolder", "dumps", "json_safe", "replace_folder",
           "run_summary", "scene_entry", "shader_reports_only", "write_image_set", "write_run",
           "write_scene_files", "write_scene_images"]


def provenance(results: list[SceneResult], settings: RunSettings) -> dict[str, Any]:
    gl: dict[str, Any] = {}
    ref: dict[str, Any] = {}
    for r in results:
        if r.raster is not None and not gl:
            gl = {k: r.raster.meta[k] for k in ("gl_vendor", "gl_renderer", "gl_version")
                  if k in r.raster.meta}
        if r.reference_meta and not ref:
            ref = {k: r.reference_meta[k] for k in ("variant", "llvm_version", "reference_target")
                   if k in r.reference_meta}
    return {
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "host": platform.node(),
        "platform": platform.platform(),
        "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
        "versions": package_versions(),
        "gl": gl,
        "mitsuba": ref,
        "settings": {
            "variant_requested": settings.variant,
            "timing_frames": settings.timing_frames,
            "warmup_frames": settings.warmup_frames,
            "reference_spp_override": settings.reference_spp,
            # the LLVM target asked for (--reference-target; the one in force, which a machine
            # without AVX2 cannot pin, is provenance.mitsuba.reference_target)
            "reference_target_requested": _requested_target(),
        },
    }


def _requested_target() -> str:
    from validate.reference.mitsuba import targets

    return targets.requested_target()


def scene_entry(r: SceneResult, images: dict[str, str],
                flip: dict[str, Any] | None = None) -> dict[str, Any]:
    """The results.json record of one scene (``flip``: see ``write_image_set``)."""
    s = r.scene
    entry: dict[str, Any] = {
        "name": s.name,
        "file": s.file,
        "description": s.description,
        "tags": list(s.tags),
        "passed": r.passed,
        "status": r.status,
        "reasons": list(r.verdict.reasons),
        "too_noisy": list(r.verdict.too_noisy),
        "error": r.error or None,
        "not_applicable": r.not_applicable or None,
        "diagnosis": list(r.diagnosis),
        "tolerance": r.tolerance.to_dict() if r.tolerance else None,
        "metrics": r.metrics.to_dict() if r.metrics else None,
        "silhouette": r.silhouette.to_dict() if r.silhouette else None,
        "background": r.background.to_dict() if r.background else None,
        "background_tolerance": (compare.background_tolerance(s).to_dict()  # type: ignore[union-attr]
                                 if r.background and compare.background_tolerance(s) else None),
        "environment": r.environment,
        "max_rel_excess": r.max_rel_excess,
        "rel_mae_excess": r.rel_mae_excess,
        "pixel_counts": dict(r.mask_counts),
        "passes": {name: p.to_dict() for name, p in r.passes.items()},
        "deviations": {name: d.to_dict() for name, d in r.deviations.items()},
        "raster_ms": r.raster.timing.median_ms if r.raster is not None else None,
        "reference_s": r.reference_s,
        "reference_render_s": r.reference_render_s,
        "cached": r.cached,
        "images": images,
        "expect_note": s.expect.note,
        "source_text": s.source_text,
        "flip": flip,
        "noise": r.noise.to_dict() if r.noise is not None else None,
        "baseline_record": baselines.record(r),
        "warnings": energy_warnings(s),
    }
    judgement = r.judgement
    use = r.bound_use
    entry.update({
        # the three-way verdict (pass, warn, fail; validate.judge.bounds) and why
        "verdict": judgement.verdict,
        "verdict_why": judgement.why,
        "class": judgement.scene_class,
        "judged_fraction": r.judged.to_dict() if r.judged is not None else None,
        "edges": r.edges.to_dict() if r.edges is not None else None,
        "error_model": r.model,
        "bound_use": use.to_dict() if use is not None else None,
        "bound_basis": {"derivation": s.expect.derivation or None,
                        "measured": (dataclasses.asdict(s.expect.measured)
                                     if s.expect.measured is not None else None)},
    })
    if r.raster is not None:
        t = r.raster.timing
        entry["raster"] = {
            "frame_ms": t.frame_ms,
            "gpu_ms_median": float(np.median(t.gpu_ms)) if t.gpu_ms else None,
            "first_frame_ms": t.first_frame_ms,
            "compile_ms": t.compile_ms,
            "readback_ms": t.readback_ms,
            "triangles": r.raster.meta.get("triangles"),
            "resolution": [s.render.width, s.render.height],
            "ssaa": s.render.ssaa,
            "gl_renderer": r.raster.meta.get("gl_renderer"),
            # mesh files: format, normals read or computed (how), uvs, ignored statements
            "meshes": r.raster.meta.get("meshes", []),
            "intersection_samples": r.raster.meta.get("intersection_samples"),
        }
    if r.passes:
        entry["reference"] = {
            "variant": r.reference_meta.get("variant"),
            "passes_s": {n: (0.0 if p.cached else p.reference.time_s) for n, p in r.passes.items()},
            "spp": {n: p.reference.spp for n, p in r.passes.items()},
            "seed": s.reference.seed,
        }
    return entry


def _safe_dirname(name: str, taken: set[str]) -> str:
    base = "".join(c if c.isalnum() or c in "-_." else "_" for c in name).strip("._") or "scene"
    out, i = base, 2
    # compared case-folded: "Sphere" and "sphere" are one folder on macOS's and Windows' disks
    while out.casefold() in taken:
        out, i = f"{base}-{i}", i + 1
    taken.add(out.casefold())
    return out


EXR_SETS = ("none", "main", "all")  # main: raster.exr, reference.exr; all: + deviations, flip.exr
# what a run folder may ask for per scene: an EXR_SETS member, or "failed" ("main" for a scene
# that did not pass, "none" for one that did: validate run's default, issue 14)
SCENE_EXRS = (*EXR_SETS, "failed")


def write_image_set(folder: Path, raster_rgb: np.ndarray, interior: np.ndarray,
                    reference_rgb: np.ndarray | None = None,
                    deviation_images: dict[str, np.ndarray] | None = None,
                    exrs: str = "main"
                    ) -> tuple[dict[str, str], dict[str, Any] | None]:
    """Write one scene's images and its viewer data (``view.js``, validate.report.viewdata)
    into ``folder`` (a ``scenes/<name>`` folder of the run).

    raster_rgb, reference_rgb : (H, W, 3) float32 linear radiance, row 0 = top
    interior                  : (H, W) bool interior mask (DESIGN.md), stored in both EXRs
    deviation_images          : pass name -> (H, W, 3) linear image (shadowed passes, ...)
    exrs                      : "main" (default): raster.exr and reference.exr, the float32
                                images of record; "all": also each deviation image and the
                                FLIP map (flip.exr); "none": no EXR (the folder then holds the
                                images only as view.js's half floats and the 8-bit PNGs). The
                                page reads no EXR: it shows view.js.
    Returns (images: key -> path relative to the run folder, the results.json ``flip`` record:
    LDR-FLIP of the sRGB display images at exposure 0, mean over the interior, or None where
    there is no reference; ``{"mean": null, "note": why}`` where FLIP is undefined).
    """
    from validate.errors import ComparisonError, ReportError
    from validate.judge import falsecolor, perceptual
    from validate.report import viewdata

    if exrs not in EXR_SETS:
        raise ReportError(f"exrs: {exrs!r}, expected one of {EXR_SETS}")
    rel = f"scenes/{folder.name}"
    out: dict[str, str] = {}
    folder.mkdir(parents=True, exist_ok=True)
    mask = np.asarray(interior, bool)
    mask_f = mask.astype(np.float32)
    if exrs != "none":
        imageio.write_exr(folder / "raster.exr", raster_rgb, {"interior": mask_f})
        out["raster_exr"] = f"{rel}/raster.exr"
    imageio.write_png(folder / "raster.png", imageio.to_srgb8(raster_rgb))
    out["raster_png"] = f"{rel}/raster.png"
    flip: dict[str, Any] | None = None
    flip_map = None
    if reference_rgb is not None:
        if exrs != "none":
            imageio.write_exr(folder / "reference.exr", reference_rgb, {"interior": mask_f})
            out["reference_exr"] = f"{rel}/reference.exr"
        imageio.write_png(folder / "reference.png", imageio.to_srgb8(reference_rgb))
        out["reference_png"] = f"{rel}/reference.png"
        imageio.write_png(folder / "error.png",
                          falsecolor.relative_error_image(raster_rgb, reference_rgb, mask))
        out["error_png"] = f"{rel}/error.png"
        try:
            # memoised by content: a warm run's images are byte-identical to the last run's
            result = perceptual.flip(imageio.linear_to_srgb(reference_rgb),
                                     imageio.linear_to_srgb(raster_rgb), "LDR", mask=mask,
                                     memoise=True)
        except ComparisonError as err:
            flip = {"dynamic_range": "LDR", "mean": None, "note": str(err)}
        else:
            flip = result.to_dict()
            flip["space"] = "sRGB display images at exposure 0; mean over the interior mask"
            flip_map = result.map
            if exrs == "all":
                imageio.write_exr_channels(folder / "flip.exr", {"Y": result.map})
                out["flip_exr"] = f"{rel}/flip.exr"
            imageio.write_png(folder / "flip.png",
                              falsecolor.colorize(result.map, falsecolor.flip_scale()))
            out["flip_png"] = f"{rel}/flip.png"
    for name, img in (deviation_images or {}).items() if exrs == "all" else ():
        stem = _safe_dirname(name, set())
        imageio.write_exr(folder / f"{stem}.exr", img)
        out[f"{name}_exr"] = f"{rel}/{stem}.exr"
    viewdata.write_view(folder, raster_rgb, mask, reference_rgb, deviation_images, flip_map)
    out["view_js"] = f"{rel}/{viewdata.VIEW_DATA_FILE}"
    return out, flip


def write_scene_files(folder: Path, r: SceneResult, exrs: str = "main"
                      ) -> tuple[dict[str, str], dict[str, Any] | None]:
    """EXR + display PNGs (+ FLIP map) + view data of one scene into ``folder``:
    ``write_image_set``; ``exrs`` one of ``SCENE_EXRS``."""
    if r.raster is None:
        return {}, None
    if exrs == "failed":
        exrs = "none" if r.verdict.status == "pass" else "main"
    interior = r.interior if r.interior is not None else r.raster.interior
    return write_image_set(folder, r.raster.rgb, interior, r.reference_rgb, r.deviation_images,
                           exrs)


def write_scene_images(folder: Path, r: SceneResult) -> dict[str, str]:
    """The images of one scene into ``folder``; returns paths relative to its parent's parent
    (the run folder). ``write_scene_files`` also returns the results.json ``flip`` record."""
    return write_scene_files(folder, r)[0]


class RunFolder:
    """A run folder being built: the staging folder beside ``out_dir`` (hidden, removed on any
    error), each scene's folder name fixed up front (unique, in run order), then results.json,
    the summary and index.html, and the swap into place (``finish``).

    The scenes' and the sweeps' files go in as each item finishes (``write_scene``,
    ``write_sweep``), so ``validate run --jobs N`` has every worker write its own item's files
    into the staging folder (the object is sent to the workers); the bytes are those the parent
    would write. Used as a context manager, an exception (or a run that never calls ``finish``)
    leaves no trace: the previous ``out_dir`` stays as it was.
    """

    def __init__(self, out_dir: str | os.PathLike[str], scene_names: Sequence[str],
                 exrs: str = "main") -> None:
        self.out_dir = Path(out_dir)
        check_replaceable(self.out_dir)
        self._made_parent = not self.out_dir.parent.exists()
        self.out_dir.parent.mkdir(parents=True, exist_ok=True)
        remove_abandoned(self.out_dir)
        self.staging = Path(tempfile.mkdtemp(prefix=owned_prefix(self.out_dir.name),
                                             dir=self.out_dir.parent))
        self.done = False
        try:  # (an interrupt from here on removes the staging folder)
            self.exrs = exrs
            taken: set[str] = set()
            self.scene_dirs = [_safe_dirname(name, taken) for name in scene_names]
            os.chmod(self.staging, imageio.default_mode(directory=True))
        except BaseException:
            self.discard()
            raise

    def scene_folder(self, index: int) -> Path:
        return self.staging / "scenes" / self.scene_dirs[index]

    def write_scene(self, index: int, r: SceneResult
                    ) -> tuple[dict[str, str], dict[str, Any] | None]:
        """Scene ``index``'s files (``write_scene_files``) into its folder: (images, flip)."""
        return write_scene_files(self.scene_folder(index), r, self.exrs)

    def write_sweep(self, s: Any) -> dict[str, Any]:
        """A sweep's files (a ``SweepResult``) and its results.json entry (a ``SweepFailure``:
        name, file and error only)."""
        return _write_sweeps(self.staging, [s])[0]

    def clear_scene(self, index: int) -> None:
        """Remove what a scene's folder holds (a worker died while writing it)."""
        shutil.rmtree(self.scene_folder(index), ignore_errors=True)

    def clear_sweep(self, name: str) -> None:
        from validate.sweeps.outputs import safe_name

        shutil.rmtree(self.staging / "sweeps" / safe_name(name), ignore_errors=True)

    def finish(self, results: list[SceneResult], settings: RunSettings,
               extra: dict[str, Any] | None = None, sweeps: Sequence[Any] = (),
               scene_files: Sequence[tuple[dict[str, str], dict[str, Any] | None]] | None = None,
               sweep_entries: Sequence[dict[str, Any] | None] | None = None) -> Path:
        """results.json, index.html, the swap into place; returns out_dir/results.json.

        ``scene_files``: each scene's (images, flip) as ``write_scene`` returned them, in order;
        None: the scenes' files are written now (in ``WRITE_WORKERS`` threads). ``sweep_entries``:
        each sweep's entry as ``write_sweep`` returned it (None: written now)."""
        from validate.report import page as report

        try:
            if scene_files is None:
                # every scene's EXRs, PNGs and FLIP map in a worker pool (each its own folder)
                scene_files = in_pool(lambda ir: self.write_scene(*ir), list(enumerate(results)))
            entries = [scene_entry(r, images, flip)
                       for r, (images, flip) in zip(results, scene_files, strict=True)]
            given = list(sweep_entries) if sweep_entries is not None else [None] * len(sweeps)
            sweep_out = [e if e is not None else self.write_sweep(s)
                         for s, e in zip(sweeps, given, strict=True)]
            data = {
                "schema": SCHEMA_VERSION,
                "summary": run_summary(results, (extra or {}).get("regression"), sweep_out,
                                       len((extra or {}).get("scene_errors") or [])),
                "provenance": provenance(results, settings),
                "scenes": entries,
                "sweeps": sweep_out,
                **(extra or {}),
            }
            (self.staging / "results.json").write_text(dumps(data))
            report.write_report(self.staging, self.out_dir.resolve() / "results.json")
            _swap_in(self.staging, self.out_dir)
            self.done = True
        except BaseException:
            self.discard()
            raise
        return self.out_dir / "results.json"

    def discard(self) -> None:
        """Remove the staging folder (and the destination's parent if this made it, empty)."""
        if self.done:
            return
        shutil.rmtree(self.staging, ignore_errors=True)
        if self._made_parent:
            try:
                self.out_dir.parent.rmdir()
            except OSError:
                pass

    def __enter__(self) -> RunFolder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.discard()  # nothing once finished; else the run failed or stopped: no trace


def write_run(out_dir: str | os.PathLike[str], results: list[SceneResult],
              settings: RunSettings, extra: dict[str, Any] | None = None,
              sweeps: Sequence[Any] = (), exrs: str = "main") -> Path:
    """Write results.json, images, the sweeps (``SweepResult`` or ``SweepFailure``; files in
    sweeps/<name>/) and index.html into ``out_dir``, replacing it atomically (``RunFolder``).

    ``extra``: further top-level keys of results.json (``regression``, ``cache``). ``exrs``: which
    EXRs each scene gets (``write_image_set``). The report is
    rendered from the staged folder alone (results.json and the files it names, plus any
    ``sweeps/*/sweep.json``), so ``validate report DIR`` can re-render it later.
    """
    with RunFolder(out_dir, [r.scene.name for r in results], exrs) as folder:
        return folder.finish(results, settings, extra, sweeps)


def run_summary(results: Sequence[Any], regression: dict[str, Any] | None,
                sweep_entries: Sequence[dict[str, Any]], scene_errors: int = 0) -> dict[str, Any]:
    """results.json's ``summary``: the verdict and exit status (``runner.run_verdict``) and the
    counts. ``results``: ``SceneResult``s, or any records with their ``status``, ``passed`` and
    ``error`` (``validate merge`` passes its shards' scene entries this way, so a merged run
    is summed up by the same function as a whole one)."""
    regression = regression or {}
    regressed = int((regression.get("summary") or {}).get("regressed", 0))
    sweeps_failed = sum(e.get("error") is not None for e in sweep_entries)
    verdict, exit_code = run_verdict(results, regressed, sweeps_failed, scene_errors)
    return {
        "verdict": verdict,
        "exit_code": exit_code,
        "regressed": regressed,
        "regressions": [s["name"] for s in regression.get("scenes", [])
                        if s.get("status") == "regressed"],
        "scenes": len(results),
        "passed": sum(bool(r.passed) for r in results),
        "failed": sum(r.status == "fail" for r in results),
        "too_noisy": sum(r.status == "too_noisy" for r in results),
        "not_applicable": sum(r.status == "not_applicable" for r in results),
        "sweeps": len(sweep_entries),
        "sweeps_failed": sweeps_failed,
    }


def _write_sweeps(folder: Path, sweeps: Sequence[Any]) -> list[dict[str, Any]]:
    """Each sweep's files into folder/sweeps/<name>/ and its results.json entry (a failed sweep:
    name, file and error only)."""
    from validate.sweeps.outputs import write_sweep
    from validate.sweeps.results import SweepFailure

    out = []
    for s in sweeps:
        if isinstance(s, SweepFailure):
            out.append({"name": s.name, "file": s.file, "error": s.error, "plots": {}})
        else:
            out.append(write_sweep(s, folder))
    return out


def _host_prefix(name: str) -> str:
    """``.NAME.HOST-``: the start of the hidden folders this machine's runs make beside the run
    folder ``name`` (the host too: a run folder may sit on a disk that several machines share,
    and a process id means something only on its own machine)."""
    return f".{name}.{platform.node().replace('.', '_') or 'host'}-"


def owned_prefix(name: str, pid: int | None = None) -> str:
    """The start of a hidden folder that process ``pid`` (default: this one) makes beside the
    run folder ``name``: ``.NAME.HOST-PID.``."""
    return f"{_host_prefix(name)}{os.getpid() if pid is None else pid}."


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True  # exists (another user's), or cannot tell: keep its folder
    return True


def check_replaceable(out_dir: str | os.PathLike[str]) -> None:
    """Refuse an output folder whose replacement would delete what is not a run folder: an
    existing file, a folder that is neither empty nor holds a results.json (``--out ~/thesis``
    deleted the thesis), or the working directory or a folder above it (``--out .``: a
    traceback after every render, and the shell left in a deleted folder)."""
    from validate.errors import ValidateError

    target = Path(out_dir)
    resolved = target.resolve()
    cwd = Path.cwd().resolve()
    if resolved == cwd or resolved in cwd.parents:
        raise ValidateError(f"--out {target}: is the working directory or holds it; the run "
                            "folder replaces --out whole: name a folder of its own")
    if target.is_symlink() or (target.exists() and not target.is_dir()):
        raise ValidateError(f"--out {target}: exists and is not a folder; the run folder "
                            "replaces --out whole: name a folder of its own")
    if (target.is_dir() and not (target / "results.json").is_file() and any(target.iterdir())
            and not shader_reports_only(target)):
        raise ValidateError(f"--out {target}: a folder that is not a run folder (no "
                            "results.json) and not empty; the run folder replaces --out whole, "
                            "which would delete its files: name a new or empty folder, or a "
                            "previous run's")


def shader_reports_only(folder: Path) -> bool:
    """Whether ``folder`` holds nothing but ``shaders/`` with run folders in it: what the
    pytest plugin's ``--rt-report`` leaves after a session that checked users' shaders alone
    (``DIR/shaders/<name>/``, no rt_shading report of its own). It is replaced as a run folder
    is: everything in it is a run folder."""
    try:
        entries = list(folder.iterdir())
        if [e.name for e in entries] != [SHADER_REPORTS]:
            return False
        reports = entries[0]
        if reports.is_symlink() or not reports.is_dir():
            return False
        return all(e.is_dir() and not e.is_symlink() and (e / "results.json").is_file()
                   for e in reports.iterdir())
    except OSError:
        return False


def replace_folder(out_dir: str | os.PathLike[str], fill: Callable[[Path], None]) -> Path:
    """Build a folder with ``fill(staging)`` in a staging folder beside ``out_dir`` and swap it
    in (``out_dir`` must be replaceable: ``check_replaceable``); on any error, or an interrupt,
    the staging folder is removed and ``out_dir`` stays as it was. (``RunFolder`` does this for
    a run folder; this is for a folder of run folders: the pytest plugin's shader reports.)"""
    target = Path(out_dir)
    check_replaceable(target)
    made_parent = not target.parent.exists()
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_abandoned(target)
    staging = Path(tempfile.mkdtemp(prefix=owned_prefix(target.name), dir=target.parent))
    try:
        os.chmod(staging, imageio.default_mode(directory=True))
        fill(staging)
        _swap_in(staging, target)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        if made_parent:
            try:
                target.parent.rmdir()
            except OSError:
                pass
        raise
    return target


def remove_abandoned(out_dir: Path) -> list[Path]:
    """Remove the staging and old folders beside ``out_dir`` that a run on THIS machine left
    when it was killed (SIGKILL, out of memory: no ``discard`` ran): ``.NAME.HOST-PID.*``
    whose process no longer exists. Folders of live processes and of other hosts are kept
    (a run on another machine may be writing its own). Returns what was removed."""
    host_prefix = _host_prefix(out_dir.name)
    removed = []
    try:
        entries = list(out_dir.parent.iterdir())
    except OSError:
        return removed
    for entry in entries:
        rest = entry.name[len(host_prefix):] if entry.name.startswith(host_prefix) else ""
        pid_text, dot, _ = rest.partition(".")  # "PID.": what owned_prefix makes
        if not (pid_text.isdigit() and dot and entry.is_dir() and not entry.is_symlink()):
            continue
        pid = int(pid_text)
        if pid != os.getpid() and not _pid_alive(pid):
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
    return removed


def _swap_in(staging: Path, target: Path) -> None:
    """Replace ``target`` by ``staging`` (two renames; the old folder is removed afterwards)."""
    old = None
    if target.exists():
        old = target.with_name(f"{owned_prefix(target.name)}old")
        os.replace(target, old)
    os.replace(staging, target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)

"""A run's scenes and sweeps in worker processes (``validate run --jobs N``).

Each worker is a fresh process (``spawn``: nothing of the parent's GL context or Dr.Jit state is
inherited) with its own headless GL context and its own handle on the reference cache (the
cache's atomic writes and per-key locks already serve several processes). llvmpipe gets the
worker's share of the CPUs as rasteriser threads (``LP_NUM_THREADS``, unless set), and so does
OpenMP (``OMP_NUM_THREADS``: FLIP): N workers with one thread per CPU each would put N threads
on every CPU. ``RunJobs`` hands the
scenes and the sweeps to the workers at once and gives the results back in the order they were
given, so a run's results.json is the same whatever the number of workers: every scene's
images come from the same deterministic renders, only its timings differ (scenes that run side
by side share the cores; use ``--jobs 1`` for timings to quote).

Given a run folder being built (``validate.report.results.RunFolder``), each worker writes its
own scene's files (EXRs, PNGs, FLIP, view.js) and its own sweep's files into the folder's
staging area as soon as the item is done, so the writing overlaps the rendering across the
workers; the parent gets back each item's results.json data (``files``, ``sweep_entries``) and
the scene's result without its images (``without_images``), and writes only results.json and the
page. The folder names are fixed by the parent before anything runs, and the files are written
by the same code as in one process, so the folder is the same whatever the number of workers.

What stays as in one process:
- a scene's errors become its failed result inside ``run_scene``; a renderer-under-test error
  (``UserShaderError``, ``ExternalRendererError``) ends the run, raised again here;
- a sweep that raises becomes a ``SweepFailure`` with the same text as in one process;
- a worker that dies (a driver crash) fails only the scene or sweep it was running: the work not
  yet done is retried one item at a time in fresh workers, so the crash is named by its item
  (whatever the dead worker had written of that item's files is removed first);
- an error that ends the run waits for the workers' items in flight, so that the run folder's
  staging area can be removed with nothing writing into it;
- the reference cache's hit / render / corrupt counts and messages of every worker are added to
  the parent's ``ReferenceCache`` (results.json's ``cache``).

``jobs=1`` runs everything in the calling process, lazily, in order: the serial path (each
scene's files written right after the scene, so its images need not be kept).
"""

from __future__ import annotations

import copy
import dataclasses
import os
import pickle
import traceback
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

import numpy as np

from validate.errors import ValidateError
from validate.runner import RunSettings, SceneResult, run_scene
from validate.scene.model import Scene

__all__ = ["JOBS_VAR", "RunJobs", "SweepOutcome", "default_jobs", "parse_jobs",
           "without_images"]


JOBS_VAR = "VALIDATE_JOBS"  # the default of --jobs: a number, or "auto"


def parse_jobs(text: str) -> int | None:
    """A number of workers (>= 1), or None for "auto"; else ``ValidateError``."""
    if text.strip() == "auto":
        return None
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise ValidateError(f"{text!r}: a number of workers (1 or more), or auto")
    return value


def default_jobs(settings: RunSettings) -> int:
    """``--jobs auto``: ``$VALIDATE_JOBS`` when set, else one worker per CPU, except for an
    external renderer command, which may not be safe to run twice at once (it gets one, as
    before)."""
    from validate.renderers import ExternalCommand

    env = os.environ.get(JOBS_VAR, "").strip()
    try:
        chosen = parse_jobs(env) if env else None
    except ValidateError as err:  # name where it came from: a variable set long ago
        raise ValidateError(f"${JOBS_VAR}: {err} (unset it, or give --jobs)") from None
    if chosen is not None:
        return chosen
    if isinstance(settings.renderer, ExternalCommand):
        return 1
    return max(1, os.cpu_count() or 1)


@dataclass
class SweepOutcome:
    """A sweep's ``SweepResult``, or why it failed (``error``; ``bug``: not a ValidateError,
    the text then carries the traceback); ``entry``: its results.json entry once its files are
    written into the run folder."""

    result: Any = None
    error: str = ""
    bug: bool = False
    entry: dict[str, Any] | None = None


Files = tuple[dict[str, str], "dict[str, Any] | None"]  # a scene's (images, flip)


def without_images(r: SceneResult) -> SceneResult:
    """``r`` without its images and masks (the raster's, each pass's and reference's arrays):
    what is still read once the scene's files are written (its results.json entry, its
    baseline record, the console line)."""

    def drop(obj: Any) -> Any:
        if obj is None:
            return None
        out = copy.copy(obj)
        for f in dataclasses.fields(out):
            if isinstance(getattr(out, f.name), np.ndarray):
                setattr(out, f.name, None)
        return out

    light = drop(r)
    light.deviation_images = {}
    light.raster = drop(r.raster)
    light.passes = {}
    for name, p in r.passes.items():
        q = drop(p)
        q.reference = drop(p.reference)
        light.passes[name] = q
    return light


def _scene_files(folder: Any, index: int, result: SceneResult) -> tuple[SceneResult, Files]:
    """Scene ``index``'s files into ``folder`` (a ``RunFolder``), and the result, lightened."""
    files = folder.write_scene(index, result)
    return without_images(result), files


def _sweep_files(folder: Any, outcome: SweepOutcome) -> SweepOutcome:
    if folder is not None and outcome.result is not None and not outcome.error:
        outcome.entry = folder.write_sweep(outcome.result)
    return outcome


# -- in a worker ------------------------------------------------------------------------------
_worker: dict[str, Any] = {}


PARENT_POLL_S = 1.0  # how often a worker checks that the parent is alive


def exit_with_parent(poll_s: float = PARENT_POLL_S) -> None:
    """End this worker when the process that started it is gone. A parent killed without
    shutting the pool down (SIGTERM, SIGKILL, the OOM killer) leaves its workers blocked for
    ever on the call queue, whose write end each of them holds too (no EOF ever comes)."""
    import threading
    import time

    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="validate-parent-watch", daemon=True).start()


def _init_worker(settings: RunSettings, references: Any, cube_root: Any,
                 raster_threads: int, folder: Any = None, probe_record: Any = None) -> None:
    from rt_shading import cubecache
    from validate.reference.mitsuba import variants

    # the raster's cube-face cache (and the error models beside it) as the parent has it
    exit_with_parent()
    cubecache.configure(None if cube_root is None else cube_root.parent)
    if probe_record is not None:  # the variant probe's verdict where the parent keeps it
        variants.configure_record(probe_record)
    # llvmpipe starts one rasteriser thread per CPU in every process: N workers share the CPUs
    # (before the worker's GL context exists; a value the user set is kept)
    os.environ.setdefault("LP_NUM_THREADS", str(raster_threads))
    # the same for OpenMP (FLIP, flip-evaluator, as the worker writes its scene's files):
    # idle OpenMP threads spin, and N workers' spinning threads would take each other's CPUs
    os.environ.setdefault("OMP_NUM_THREADS", str(raster_threads))
    _worker.update(settings=settings, references=references, folder=folder)


def _stats_of(references: Any) -> tuple[dict[str, Any], int]:
    stats = getattr(references, "stats", None)
    return ((stats.to_dict() if stats is not None else {}),
            len(getattr(references, "messages", [])))


def _delta(references: Any, before: tuple[dict[str, Any], int]) -> dict[str, Any]:
    after, n = _stats_of(references)
    return {"stats": {k: v - before[0].get(k, 0) for k, v in after.items()},
            "messages": list(getattr(references, "messages", [])[before[1]:n])}


def _scene_job(scene: Scene, index: int) -> tuple[Any, dict[str, Any]]:
    references = _worker["references"]
    before = _stats_of(references)
    result: Any = run_scene(scene, _worker["settings"], references)
    folder = _worker["folder"]
    if folder is not None:
        result = _scene_files(folder, index, result)
    return result, _delta(references, before)


def sweep_outcome(spec: Any, variant: str | None, references: Any, retime: bool
                  ) -> SweepOutcome:
    from validate import sweeps

    try:
        return SweepOutcome(sweeps.run_sweep(spec, variant=variant, references=references,
                                             retime=retime))
    except ValidateError as err:
        return SweepOutcome(error=str(err))
    except Exception as err:  # a bug: reported, the run goes on
        return SweepOutcome(error=f"{type(err).__name__}: {err}\n{traceback.format_exc(limit=6)}",
                            bug=True)


def _sweep_job(spec: Any, retime: bool) -> tuple[SweepOutcome, dict[str, Any]]:
    references = _worker["references"]
    before = _stats_of(references)
    outcome = sweep_outcome(spec, _worker["settings"].variant, references, retime)
    return _sweep_files(_worker["folder"], outcome), _delta(references, before)


# -- in the parent ----------------------------------------------------------------------------
class RunJobs:
    """The scenes and sweeps of one run, given to ``jobs`` worker processes at once (see the
    module docstring); ``scenes()`` and ``sweeps()`` yield the results in order.

    ``folder``: a ``validate.report.results.RunFolder`` whose scene folders are those of
    ``scenes``, in order; each scene's and sweep's files are then written into it as the item
    finishes, the scenes come back without their images (``without_images``), and ``files``
    and ``sweep_entries`` gather, in order, what ``RunFolder.finish`` takes."""

    def __init__(self, scenes: Sequence[Scene], sweep_specs: Sequence[Any],
                 settings: RunSettings, references: Any, *, jobs: int = 1,
                 retime: bool = False, folder: Any = None) -> None:
        self.scene_list = list(scenes)
        self.sweep_list = list(sweep_specs)
        self.settings, self.references, self.retime = settings, references, retime
        self.folder = folder
        self.files: list[Files] = []
        self.sweep_entries: list[dict[str, Any] | None] = []
        work = len(self.scene_list) + len(self.sweep_list)
        self.jobs = max(1, min(jobs, work))
        if self.jobs > 1 and not _picklable((settings, references, folder)):
            self.jobs = 1  # e.g. a reference source with a custom render function (tests)
        self._pool: ProcessPoolExecutor | None = None
        self._scene_futures: list[Future[Any]] = []
        self._sweep_futures: list[Future[Any]] = []
        if self.jobs > 1:
            self._start()

    def _new_pool(self, workers: int) -> ProcessPoolExecutor:
        import multiprocessing

        from rt_shading import cubecache
        from validate.reference.mitsuba import variants

        return ProcessPoolExecutor(
            max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker,
            initargs=(self.settings, self.references, cubecache.root(),
                      max(1, (os.cpu_count() or 1) // workers), self.folder,
                      variants.record_folder()))

    def _start(self) -> None:
        self._pool = self._new_pool(self.jobs)
        # sweeps first: each is long, the scenes then fill the workers around them
        self._sweep_futures = [self._pool.submit(_sweep_job, s, self.retime)
                               for s in self.sweep_list]
        self._scene_futures = [self._pool.submit(_scene_job, s, i)
                               for i, s in enumerate(self.scene_list)]

    def _merge(self, delta: dict[str, Any]) -> None:
        stats = getattr(self.references, "stats", None)
        if stats is not None:
            for k, v in delta["stats"].items():
                setattr(stats, k, getattr(stats, k) + v)
        messages = getattr(self.references, "messages", None)
        if messages is not None:
            messages.extend(delta["messages"])

    def _collect(self, future: Future[Any], clear: Any, job: Any, *args: Any) -> Any:
        """The result of ``future``; where its worker died, the item run again alone in a
        fresh worker (None if that one dies too). ``clear()`` removes what a dead worker had
        written of the item's files: once the broken pool's workers are all gone."""
        try:
            value, delta = future.result()
        except BrokenProcessPool:
            if self._pool is not None:
                self._pool.shutdown(wait=True)  # broken: its workers are stopped and joined
            clear()
            with self._new_pool(1) as alone:
                retry = alone.submit(job, *args)
                try:
                    value, delta = retry.result()
                except BrokenProcessPool:
                    value = None
            if value is None:
                clear()
                return None
        self._merge(delta)
        return value

    def _clear_scene(self, index: int) -> Any:
        return lambda: self.folder is not None and self.folder.clear_scene(index)

    def _clear_sweep(self, name: str) -> Any:
        return lambda: self.folder is not None and self.folder.clear_sweep(name)

    def scenes(self) -> Iterator[SceneResult]:
        for i, scene in enumerate(self.scene_list):
            if self.jobs == 1:
                value: Any = run_scene(scene, self.settings, self.references)
                if self.folder is not None:
                    value = _scene_files(self.folder, i, value)
            else:
                value = self._collect(self._scene_futures[i], self._clear_scene(i),
                                      _scene_job, scene, i)
                if value is None:
                    value = _crashed(scene)
                    if self.folder is not None:
                        value = (value, ({}, None))
            if self.folder is not None:
                value, files = value
                self.files.append(files)
            yield value

    def sweeps(self) -> Iterator[SweepOutcome]:
        for i, spec in enumerate(self.sweep_list):
            if self.jobs == 1:
                outcome = _sweep_files(self.folder, sweep_outcome(
                    spec, self.settings.variant, self.references, self.retime))
            else:
                outcome = self._collect(self._sweep_futures[i], self._clear_sweep(spec.name),
                                        _sweep_job, spec,
                                        self.retime)
                if outcome is None:
                    outcome = SweepOutcome(
                        error="the worker process running this sweep died (a crash in the GL "
                              "driver or Mitsuba); run it with --jobs 1 to see the crash",
                        bug=True)
            self.sweep_entries.append(outcome.entry)
            yield outcome
        self.close()  # everything is in: the workers wind down while the caller writes

    def close(self, wait: bool = False) -> None:
        """Cancel what has not started and let the workers exit, without waiting for them
        (the interpreter joins them at exit) unless ``wait``: then the items in flight
        finish first (nothing writes into the run folder afterwards)."""
        if self._pool is not None:
            self._pool.shutdown(wait=wait, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> RunJobs:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(wait=exc_type is not None and self.folder is not None)


def _crashed(scene: Scene) -> SceneResult:
    from validate.judge import tolerances as compare

    result = SceneResult(scene=scene, verdict=compare.Verdict(),
                         tolerance=compare.scene_tolerance(scene))
    result.error = ("the worker process rendering this scene died (a crash in the GL driver or "
                    "Mitsuba); run it with --jobs 1 to see the crash")
    result.verdict.fail(f"internal error: {result.error}")
    return result


def _picklable(value: object) -> bool:
    try:
        pickle.dumps(value)
    except Exception:
        return False
    return True

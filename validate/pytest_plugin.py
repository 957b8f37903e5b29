"""A pytest plugin for users' own scenes (entry point ``pytest11``: ``rt_validate``).

The ``rt_validate`` fixture renders a scene file with rt_shading, compares it against its Mitsuba
reference from the reference cache (``validate.reference.cache``; rendered and stored on a miss), judges it
exactly as ``validate run`` does, writes the images, and fails the test with the metrics, the
reasons and the image folder::

    def test_my_scene(rt_validate):
        result = rt_validate("scenes/my_scene.toml")   # fails the test unless the scene passes
        assert result.metrics.rel_mae < 1e-5            # and returns the SceneResult

A relative scene path is resolved against the folder of the test file that asks for it (as
pytest-mpl resolves its baseline folder), never against the working directory, so the test
passes from any folder pytest is started in.

A failure's message is at most five lines (verdict; metrics against the tolerance; the first
reason, with how many more; the image folder; the report) and shows no frames of the suite: a
scene file that does not load fails with its ``file: key: message`` alone.

    def test_my_shader(rt_validate):                     # your own GLSL (docs/own-shaders.md)
        rt_validate("scenes/my_scene.toml", shader="shaders/phong.frag")

``shader=`` (and ``vertex=``) judge a user's shader per pass, exactly as ``validate run
--shader``; a failure lists the diagnosis (validate.judge.diagnosis), a scene the shader does
not declare the features of is skipped (``pytest.skip``: not applicable), and a shader that
does not compile fails the test with the driver's log (file:line). A shader's checks are
never compared with a baseline nor accepted into one (``--rt-accept``): the baselines hold
rt_shading's own metrics.

Options: ``--rt-update-refs`` (re-render the references this session uses, replacing the cache
entries; nothing else ever rewrites one), ``--rt-variant`` (the Mitsuba variant),
``--rt-cache-dir`` (default: $VALIDATE_CACHE_DIR, else the user's cache directory),
``--rt-out`` (where images go; default: each test's ``tmp_path``), ``--rt-reference-spp``,
``--rt-report DIR`` (at the end of the session: the run folder of every scene checked with
rt_shading, results.json, images and the HTML report ``validate run`` writes, with the
comparison against the baselines; and for each user's shader checked (fragment and vertex
file), its own run folder ``DIR/shaders/<name>/`` as ``validate run --shader`` writes it,
results.json's ``renderer``, diagnosis and images, no baseline comparison; ``<name>`` is the
fragment's stem, ``+`` the vertex shader's, ``-2`` ... for another shader of that name. The
rt_shading report lists them (results.json ``shader_reports``: each one's verdict, counts
and page), a failing shader check points to its shader's report, and the summary names each
report written. DIR is replaced whole, built beside it first; a session of shader checks
alone leaves ``DIR/shaders/`` only, which the next session replaces as a run folder),
``--rt-accept`` (accept the metrics of every scene checked into its baseline;
pytest-mpl's ``--mpl-generate-path``), ``--rt-baseline FILE`` (one baseline for every scene).

A scene's baseline is the nearest ``baseline.json`` in its own folder or a folder above it, up
to pytest's rootdir (a scene outside the rootdir: its own folder's), so that it is the same
file whatever else the session, or its xdist worker, checks (``-k``, ``-n``). ``--rt-accept``
updates an existing baseline in place and puts the checked scenes that have none into
``baseline.json`` in the deepest folder holding them (the file the rule then finds for each).
Every session compares each scene with its baseline where that exists: a regressed scene (or a
baseline that does not load) is named in the summary with its file and fails the session, exit
status 1, as ``validate run`` exits 1. The report's results.json has one ``regression`` block:
the counts added up, the scenes of every baseline, each entry naming its file
(``baseline``), and per file its counts (``baselines``); its accept commands name the file.

Under pytest-xdist every worker opens the same cache (its per-entry
locks make concurrent workers render each reference once) and writes its own report folder,
``DIR/<worker id>`` (its shaders' reports in ``DIR/<worker id>/shaders/``: the checks that
worker ran); ``--rt-accept`` is refused there (one writer per baseline: a usage error,
pytest's exit status 4, before any test runs).

Energy-violating materials (``validate.scene.energy``) are listed in the terminal summary.

Loading the plugin imports neither Mitsuba nor moderngl; the fixture does, when used.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

_CACHE = pytest.StashKey[Any]()
_RESULTS = pytest.StashKey[list[Any]]()
_NOTES = pytest.StashKey[list[str]]()
_FROM_WORKERS = pytest.StashKey[list[dict[str, Any]]]()  # the xdist controller's: their summaries
_FAILED = pytest.StashKey[bool]()  # this process failed the session (baseline, regression)
_SHADERS = pytest.StashKey[dict[tuple[str, str | None], "ShaderChecks"]]()  # users' shaders
REPORT_PAGE = "index.html"
MAX_MESSAGE_LINES = 5


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("rt-validate", "rt_shading scenes against cached Mitsuba references")
    group.addoption("--rt-update-refs", action="store_true", default=False,
                    help="re-render the Mitsuba references the tests use, replacing the "
                         "cached entries")
    group.addoption("--rt-variant", default=None, metavar="VARIANT",
                    help="Mitsuba variant of the references (default: llvm_ad_rgb if usable, "
                         "else scalar_rgb)")
    group.addoption("--rt-cache-dir", default=None, metavar="DIR",
                    help="reference cache folder (default: $VALIDATE_CACHE_DIR, else the "
                         "user's cache directory)")
    group.addoption("--rt-out", default=None, metavar="DIR",
                    help="folder for the images of each checked scene (default: the test's "
                         "tmp_path)")
    group.addoption("--rt-reference-spp", type=int, default=None, metavar="N",
                    help="samples per pixel of stochastic reference passes")
    group.addoption("--rt-report", default=None, metavar="DIR",
                    help="write the HTML report (and results.json) of every scene checked "
                         "into DIR at the end of the session")
    group.addoption("--rt-accept", action="store_true", default=False,
                    help="accept the metrics of every scene checked into its baseline")
    group.addoption("--rt-baseline", default=None, metavar="FILE",
                    help="one baseline file for every scene (default: each scene's nearest "
                         "baseline.json in its folder or above, up to the rootdir)")


@dataclass
class ShaderChecks:
    """The checks of one user's shader (fragment, vertex) in this process: its report's folder
    name under ``DIR/shaders/`` (fixed at its first check, so that a failure can point to it),
    its renderer and its results by scene name (the last check of a scene wins)."""

    name: str
    renderer: Any
    results: dict[str, Any] = field(default_factory=dict)

    def describe(self) -> str:
        shader = self.renderer.shader
        vertex = f" + {Path(shader.vertex_path).name}" if shader.vertex_path else ""
        return f"shader {Path(shader.fragment_path).name}{vertex}"


def pytest_configure(config: pytest.Config) -> None:
    config.stash[_RESULTS] = []
    config.stash[_SHADERS] = {}
    if config.getoption("rt_accept") and _distributed(config):
        # the workers hold the results and the controller writes nothing: refused here, or
        # the baseline would silently stay as it was (the workers' notes never reach the user)
        raise pytest.UsageError("--rt-accept needs a run without pytest-xdist's -n/--dist (one "
                                "process writes the baseline); run the accepting session "
                                "with -n 0")


def _distributed(config: pytest.Config) -> bool:
    """Whether this session hands its tests to pytest-xdist workers (its controller), or is
    one of those workers."""
    if hasattr(config, "workerinput"):
        return True
    option = config.option
    return bool(getattr(option, "numprocesses", None) or getattr(option, "tx", None)
                or getattr(option, "dist", "no") != "no")


def _cache(config: pytest.Config) -> Any:
    cache = config.stash.get(_CACHE, None)
    if cache is None:
        from validate.reference.cache import ReferenceCache

        cache = ReferenceCache.open(config.getoption("rt_cache_dir"),
                                    variant=config.getoption("rt_variant"),
                                    update=config.getoption("rt_update_refs"))
        config.stash[_CACHE] = cache
    return cache


def _folder_name(nodeid: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", nodeid).strip("._") or "test"


def report_dir(config: pytest.Config) -> Path | None:
    """Where this process writes its report (``--rt-report``, per xdist worker a sub-folder)."""
    root = config.getoption("rt_report")
    if not root:
        return None
    worker = getattr(config, "workerinput", {}).get("workerid")
    return Path(root).resolve() / worker if worker else Path(root).resolve()


def shader_report_dir(report: Path, name: str) -> Path:
    """Where the report of the user's shader named ``name`` goes in the report folder
    ``report`` (``report_dir``): ``report/shaders/<name>``."""
    from validate.report.results import SHADER_REPORTS

    return report / SHADER_REPORTS / name


def _shader_checks(config: pytest.Config, renderer: Any) -> ShaderChecks:
    """This process's record of the shader ``renderer`` draws (one per fragment and vertex
    file), made at its first check with a folder name of its own: the fragment's stem
    (``+`` the vertex shader's), ``-2`` ... where another shader has that name."""
    shader = renderer.shader
    key = (str(Path(shader.fragment_path).resolve()),
           str(Path(shader.vertex_path).resolve()) if shader.vertex_path else None)
    checks = config.stash[_SHADERS]
    if key not in checks:
        stem = Path(shader.fragment_path).stem
        if shader.vertex_path:
            stem += "+" + Path(shader.vertex_path).stem
        base = re.sub(r"[^A-Za-z0-9_.+-]+", "_", stem).strip("._") or "shader"
        taken = {c.name.casefold() for c in checks.values()}
        name, i = base, 2
        while name.casefold() in taken:  # case-folded: one folder on macOS's and Windows' disks
            name, i = f"{base}-{i}", i + 1
        checks[key] = ShaderChecks(name, renderer)
    return checks[key]


def resolve_scene_path(scene_file: str | Path, test_file: Path) -> Path:
    """``scene_file`` as given when absolute, else relative to the test file's folder."""
    path = Path(scene_file)
    return path if path.is_absolute() else Path(test_file).parent / path


def failure_message(result: Any, images_folder: Path | None,
                    report: Path | None = None) -> str:
    """What a failed check shows, in at most ``MAX_MESSAGE_LINES`` lines: verdict, metrics
    against the tolerance, the first reason (and how many more), the images, the report that
    holds the check (``report``: its folder; a user's shader's check is in that shader's own
    report, ``shader_report_dir``)."""
    scene = result.scene
    status = {"fail": "FAILED", "too_noisy": "TOO NOISY TO DECIDE"}.get(result.status,
                                                                         result.status)
    lines = [f"rt_validate: {scene.file} ({scene.name}) {status}"]
    m, tol = result.metrics, result.tolerance
    if m is not None:
        bounds = (f" (tolerance rel_mae <= {tol.rel_mae:.3g}, max_rel <= {tol.max_rel:.3g})"
                  if tol is not None else " (no tolerance: approximate scene without bounds)")
        lines.append(f"  interior: rel_mae {m.rel_mae:.3g}, max_rel {m.max_rel:.3g} at pixel "
                     f"{m.max_rel_pixel}, psnr {m.psnr:.4g} dB over {m.pixels} pixels{bounds}")
    reasons = [*result.verdict.reasons, *result.verdict.too_noisy]
    if result.error and not reasons:
        reasons = [f"error: {result.error}"]
    if reasons:
        first = reasons[0].splitlines()[0] if reasons[0] else ""
        more = f" (and {len(reasons) - 1} more)" if len(reasons) > 1 else ""
        lines.append(f"  - {first}{more}")
    findings = getattr(result, "diagnosis", [])
    if findings:  # the most likely bug, from the images (validate.judge.diagnosis)
        lines[-1] += f"; likely: {findings[0]['summary']}"
    if images_folder is not None:
        lines.append(f"  images: {images_folder}")
    if report is not None:
        lines.append(f"  report: {report / REPORT_PAGE} (written at the end of the session)")
    return "\n".join(lines[:MAX_MESSAGE_LINES])


@pytest.fixture
def rt_validate(request: pytest.FixtureRequest, tmp_path: Path) -> Callable[..., Any]:
    """``rt_validate(scene_file, shader=None, vertex=None) -> SceneResult``: fails the test
    unless the scene passes (with ``shader``: the user's GLSL in place of rt_shading's). A
    relative ``scene_file`` (and ``shader`` / ``vertex``) is taken from the test file's folder."""
    config = request.config

    def check(scene_file: str | Path, shader: str | Path | None = None,
              vertex: str | Path | None = None) -> Any:
        from validate.errors import ValidateError
        from validate.report import results as results_io
        from validate.runner import RunSettings, run_scene
        from validate.scene.loader import load_scene

        here = Path(request.path)
        path = resolve_scene_path(scene_file, here)
        # fail outside the except blocks, so pytest shows no chained exception
        problem = ""
        try:
            scene = load_scene(path)
        except ValidateError as err:  # the file's own message, no frames of the suite
            problem = f"rt_validate: {err}"
        if problem:
            pytest.fail(problem, pytrace=False)
        renderer = None
        if shader is not None:
            from rt_shading.user_shaders import UserShaderError, check_compiles, load_user_shader
            from validate.renderers import UserShaderRaster

            try:
                user = load_user_shader(resolve_scene_path(shader, here),
                                        resolve_scene_path(vertex, here) if vertex else None)
                check_compiles(user)
            except UserShaderError as err:
                problem = f"rt_validate: {err}"
            if problem:
                pytest.fail(problem, pytrace=False)
            renderer = UserShaderRaster(shader=user)
        elif vertex is not None:
            raise TypeError("rt_validate: vertex= needs shader=")
        settings = RunSettings(variant=config.getoption("rt_variant"), timing_frames=0,
                               reference_spp=config.getoption("rt_reference_spp"),
                               renderer=renderer)
        try:
            result = run_scene(scene, settings, _cache(config))
        except ValidateError as err:  # a Mitsuba variant that is not available, a shader pass
            problem = f"rt_validate: {scene.file}: {err}"
        if problem:
            pytest.fail(problem, pytrace=False)
        report = report_dir(config)
        if renderer is None:  # the baseline and the report hold rt_shading's own results
            config.stash[_RESULTS].append(result)
        elif report is not None:  # a user's shader: a report of its own (as `validate run
            checks = _shader_checks(config, renderer)  # --shader` writes it), no baseline
            checks.results[scene.name] = result  # not applicable too, as validate run lists it
            report = shader_report_dir(report, checks.name)  # (the last check of a scene wins)
        if result.status == "not_applicable":
            pytest.skip(f"rt_validate: not applicable: {result.not_applicable}")
        root = config.getoption("rt_out")
        base = (Path(root) / _folder_name(request.node.nodeid)) if root else tmp_path
        folder = base / "scenes" / _folder_name(scene.name)
        results_io.write_scene_images(folder, result)
        if result.status != "pass":
            pytest.fail(failure_message(result, folder, report), pytrace=False)
        return result

    return check


def _scene_results(config: pytest.Config) -> list[Any]:
    """The session's results, one per scene name (the last check of a scene wins)."""
    by_name = {r.scene.name: r for r in config.stash.get(_RESULTS, [])}
    return list(by_name.values())


def _baseline_groups(config: pytest.Config, results: list[Any]) -> dict[Path, list[Any]]:
    """Baseline file -> the results compared with it. ``--rt-baseline FILE``: that one for
    all; else each scene's nearest ``baseline.json`` at or above its folder, up to the rootdir
    (``validate.judge.baselines.assign``): the same file whatever else this session (or this
    xdist worker) checks, so that ``-k`` and ``-n`` never change what a scene is held to."""
    from validate.judge import baselines

    given = config.getoption("rt_baseline")
    if given:
        return {Path(given).resolve(): list(results)}
    by_file: dict[Path, list[Any]] = {}
    for r in results:
        by_file.setdefault(Path(r.scene.file), []).append(r)
    return {path: [r for f in files for r in by_file[f]]
            for path, files in baselines.assign(list(by_file), config.rootpath).items()}


def _fail_session(session: pytest.Session) -> None:
    """Make the session's exit status TESTS_FAILED (unless something worse already set it),
    and remember that this process did, for the xdist controller (``_summary``)."""
    session.config.stash[_FAILED] = True
    if session.exitstatus == pytest.ExitCode.OK:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    config = session.config
    results = _scene_results(config)
    folder = report_dir(config)
    notes: list[str] = []
    accept = config.getoption("rt_accept")
    parts: list[tuple[dict[str, Any], dict[str, Any]]] = []
    # the baselines are checked whenever they exist (as `validate run` does), not only when a
    # report is asked for: an accepted baseline that a plain `pytest` never reads guards nothing
    for path, group in _baseline_groups(config, results).items():
        if not (folder is not None or accept or path.exists()):
            continue  # scenes with no baseline, and nothing asks for one
        from validate.judge import baselines

        records = {r.scene.name: baselines.record(r) for r in group}
        # a baseline that does not load is said (and fails the session), never a traceback
        # that also loses the report
        try:
            previous, problem = baselines.load(path), None
        except baselines.BaselineError as err:
            previous, problem = None, err
            if not (accept and baselines.older_format(path)):
                notes.append(f"error: {err}")
                _fail_session(session)
        regression = baselines.compare(previous, path, records)
        if problem is not None:
            regression["note"] = str(problem)
        elif previous is None:
            regression["note"] = f"no baseline at {path} (--rt-accept writes it)"
        parts.append((regression, records))
        regressed = [e["name"] for e in regression["scenes"] if e["status"] == "regressed"]
        if regressed and not accept:  # as `validate run`: exit 1
            notes.append(f"{len(regressed)} scene(s) regressed against {path}: "
                         f"{', '.join(regressed)} (accept them with --rt-accept)")
            _fail_session(session)
        if accept:
            if hasattr(config, "workerinput"):
                notes.append("--rt-accept is ignored in an xdist worker (run without -n)")
            elif problem is None or baselines.older_format(path):  # an older one is replaced
                baselines.write(path, baselines.build(records, path, {}, previous))
                notes.append(f"accepted {len(records)} scene(s) into {path}")
    shaders = [c for c in config.stash.get(_SHADERS, {}).values() if c.results]
    if folder is not None and (results or shaders):
        from validate.errors import ValidateError
        from validate.judge import baselines

        extra = {"regression": baselines.merge_comparisons(parts)} if parts else {}
        try:
            written = _write_reports(config, folder, results, extra, shaders)
        except ValidateError as err:  # a folder it must not replace: said, no traceback
            notes.append(f"error: --rt-report: the report was not written: {err}")
            _fail_session(session)
        else:
            notes += written
    if any(summary.get("failed") for summary in config.stash.get(_FROM_WORKERS, [])):
        # the xdist controller: a worker's baseline error or regression fails the session
        if session.exitstatus == pytest.ExitCode.OK:
            session.exitstatus = pytest.ExitCode.TESTS_FAILED
    config.stash[_NOTES] = notes
    if hasattr(config, "workeroutput"):  # an xdist worker's terminal is not shown: tell the
        config.workeroutput["rt_validate"] = _summary(config)  # controller (plain types)


def _write_reports(config: pytest.Config, folder: Path, results: list[Any],
                   extra: dict[str, Any], shaders: list[ShaderChecks]) -> list[str]:
    """Write this process's report folder, replacing ``folder`` whole (built beside it and
    swapped in: a failure leaves the previous one as it was): rt_shading's own checks as
    ``validate run`` writes them (results.json naming the shaders' reports in
    ``shader_reports``), and each user's shader's checks in ``shaders/<name>/`` as
    ``validate run --shader`` writes them (results.json's ``renderer``, no baseline). A session
    of shader checks alone leaves ``shaders/`` only, which the next session replaces as a run
    folder (``results.shader_reports_only``). Returns the summary's lines, one per report."""
    from validate.report import results as results_io
    from validate.runner import RunSettings

    def settings(renderer: Any = None) -> Any:
        return RunSettings(variant=config.getoption("rt_variant"), timing_frames=0,
                           reference_spp=config.getoption("rt_reference_spp"),
                           renderer=renderer)

    lines: list[str] = []
    index: list[dict[str, Any]] = []

    def write_shaders(into: Path) -> None:
        for checks in shaders:
            found = list(checks.results.values())
            out = shader_report_dir(into, checks.name)
            results_io.write_run(out, found, settings(checks.renderer),
                                 {"renderer": checks.renderer.describe()})
            summary = results_io.run_summary(found, None, [])
            page = shader_report_dir(folder, checks.name) / REPORT_PAGE
            index.append({**checks.renderer.describe(), "name": checks.name,
                          "report": page.relative_to(folder).as_posix(),
                          **{k: summary.get(k) for k in ("verdict", "scenes", "passed",
                                                         "failed", "too_noisy",
                                                         "not_applicable")}})
            lines.append(f"report of {checks.describe()}, {len(found)} scene(s), "
                         f"{str(summary.get('verdict', '?')).upper().replace('_', ' ')}: "
                         f"{page}")

    if results:
        with results_io.RunFolder(folder, [r.scene.name for r in results]) as run:
            write_shaders(run.staging)
            run.finish(results, settings(), {**extra, "shader_reports": index} if index
                       else extra)
        lines.insert(0, f"report of {len(results)} scene(s): {folder / REPORT_PAGE}")
    else:
        results_io.replace_folder(folder, write_shaders)
    return lines


def _summary(config: pytest.Config) -> dict[str, Any]:
    """This process's part of the summary: its lines (warnings, notes, cache messages) and its
    reference cache's counts, kept apart so that the xdist controller can add workers' up."""
    from validate.scene.energy import energy_warnings

    lines = [f"warning: {warning}"
             for r in _scene_results(config) for warning in energy_warnings(r.scene)]
    lines += config.stash.get(_NOTES, [])
    cache = config.stash.get(_CACHE, None)
    counts = None
    if cache is not None:
        lines += cache.messages
        counts = {"folder": str(cache.folder), "rendered": cache.stats.rendered,
                  "hits": cache.stats.hits, "corrupt": cache.stats.corrupt}
    return {"lines": lines, "cache": counts, "failed": config.stash.get(_FAILED, False)}


@pytest.hookimpl(optionalhook=True)  # pytest-xdist's hook: absent without it
def pytest_testnodedown(node: Any, error: Any) -> None:
    """In the xdist controller: keep what a finished worker summarised (pytest_sessionfinish)."""
    summary = getattr(node, "workeroutput", {}).get("rt_validate")
    if summary is not None:
        node.config.stash.setdefault(_FROM_WORKERS, []).append(summary)


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: pytest.Config
                            ) -> None:
    """The plugin's warnings, notes and cache statistics, in a section of their own (so that
    they never read as part of the last failure's report); under xdist the controller shows
    its workers' (each line once, the cache counts added up per folder)."""
    lines: list[str] = []
    totals: dict[str, list[int]] = {}
    for summary in [_summary(config), *config.stash.get(_FROM_WORKERS, [])]:
        lines += [line for line in summary["lines"] if line not in lines]
        if summary["cache"] is not None:
            c = summary["cache"]
            total = totals.setdefault(c["folder"], [0, 0, 0])
            for i, name in enumerate(("rendered", "hits", "corrupt")):
                total[i] += c[name]
    lines = [f"rt_validate: {line}" for line in lines]
    lines += [f"rt_validate: reference cache {folder}: {rendered} rendered, {hits} cached, "
              f"{corrupt} corrupt replaced" for folder, (rendered, hits, corrupt) in totals.items()]
    if lines:
        terminalreporter.section("rt_validate")
        for line in lines:
            terminalreporter.write_line(line)

"""A pytest plugin for users' own scenes (entry point ``pytest11``: ``rt_validate``).

The ``rt_validate`` fixture renders a scene file with rt_shading, compares it against its Mitsuba
reference from the reference cache (``validate.reference.cache``; rendered and stored on a miss), judges it
exactly as ``validate run`` does, writes the images, and fails the test with the metrics, the
reasons and the image paths::

    def test_my_scene(rt_validate):
        result = rt_validate("scenes/my_scene.toml")   # fails the test unless the scene passes
        assert result.metrics.rel_mae < 1e-5            # and returns the SceneResult

    def test_my_shader(rt_validate):                     # your own GLSL (docs/own-shaders.md)
        rt_validate("scenes/my_scene.toml", shader="shaders/phong.frag")

``shader=`` (and ``vertex=``) judge a user's shader per pass, exactly as ``validate run
--shader``; a failure lists the diagnosis (validate.judge.diagnosis), a scene the shader does
not declare the features of is skipped (``pytest.skip``: not applicable), and a shader that
does not compile fails the test with the driver's log (file:line).

Options: ``--rt-update-refs`` (re-render the references this session uses, replacing the cache
entries; nothing else ever rewrites one), ``--rt-variant`` (the Mitsuba variant),
``--rt-cache-dir`` (default: $VALIDATE_CACHE_DIR, else the user's cache directory),
``--rt-out`` (where images go; default: each test's ``tmp_path``), ``--rt-reference-spp``.
Under pytest-xdist every worker opens the same cache; its per-entry locks make concurrent
workers render each reference once.

Loading the plugin imports neither Mitsuba nor moderngl; the fixture does, when used.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

_CACHE = pytest.StashKey[Any]()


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


def failure_message(result: Any, images: dict[str, Path]) -> str:
    """What a failed check shows: verdict, metrics against the tolerance, reasons, images."""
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
    for reason in result.verdict.reasons:
        lines.append(f"  - {reason}")
    for reason in result.verdict.too_noisy:
        lines.append(f"  - {reason}")
    for finding in getattr(result, "diagnosis", [])[:3]:
        lines.append(f"  diagnosis: {finding['summary']}")
    if result.error:
        lines.append(f"  error: {result.error.splitlines()[0]}")
    if images:
        lines.append("  images:")
        lines.extend(f"    {name}: {path}" for name, path in sorted(images.items()))
    return "\n".join(lines)


@pytest.fixture
def rt_validate(request: pytest.FixtureRequest, tmp_path: Path) -> Callable[..., Any]:
    """``rt_validate(scene_file, shader=None, vertex=None) -> SceneResult``: fails the test
    unless the scene passes (with ``shader``: the user's GLSL in place of rt_shading's)."""
    config = request.config

    def check(scene_file: str | Path, shader: str | Path | None = None,
              vertex: str | Path | None = None) -> Any:
        from validate.report import results as results_io
        from validate.runner import RunSettings, run_scene
        from validate.scene.loader import load_scene

        scene = load_scene(scene_file)
        renderer = None
        if shader is not None:
            from rt_shading.user_shaders import UserShaderError, check_compiles, load_user_shader
            from validate.renderers import UserShaderRaster

            try:
                user = load_user_shader(shader, vertex)
                check_compiles(user)
            except UserShaderError as err:
                pytest.fail(f"rt_validate: {err}", pytrace=False)
            renderer = UserShaderRaster(shader=user)
        elif vertex is not None:
            raise TypeError("rt_validate: vertex= needs shader=")
        settings = RunSettings(variant=config.getoption("rt_variant"), timing_frames=0,
                               reference_spp=config.getoption("rt_reference_spp"),
                               renderer=renderer)
        try:
            result = run_scene(scene, settings, _cache(config))
        except Exception as err:  # the shader under test failed (e.g. a pass's defines)
            from validate.errors import ValidateError

            if isinstance(err, ValidateError):
                pytest.fail(f"rt_validate: {err}", pytrace=False)
            raise
        if result.status == "not_applicable":
            pytest.skip(f"rt_validate: not applicable: {result.not_applicable}")
        root = config.getoption("rt_out")
        base = (Path(root) / _folder_name(request.node.nodeid)) if root else tmp_path
        folder = base / "scenes" / _folder_name(scene.name)
        written = results_io.write_scene_images(folder, result)
        images = {name: base / rel for name, rel in written.items()}
        if result.status != "pass":
            pytest.fail(failure_message(result, images), pytrace=False)
        return result

    return check


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: pytest.Config
                            ) -> None:
    cache = config.stash.get(_CACHE, None)
    if cache is None:
        return
    s = cache.stats
    terminalreporter.write_line(
        f"rt_validate: reference cache {cache.folder}: {s.rendered} rendered, {s.hits} cached, "
        f"{s.corrupt} corrupt replaced")
    for message in cache.messages:
        terminalreporter.write_line(f"rt_validate: {message}")

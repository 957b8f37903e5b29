"""Shared fixtures: one GL context and one Mitsuba variant for the whole session, scene helpers.

GL and Mitsuba are required, never skipped: a GL test that CI does not run is no test.
"""

from __future__ import annotations

import os
import textwrap
from collections.abc import Callable
from pathlib import Path

import pytest

from validate.scene.loader import load_scene
from validate.scene.model import Scene

pytest_plugins = ["pytester"]  # tests of the rt_validate plugin run pytest inside pytest

ROOT = Path(__file__).resolve().parent.parent
REFERENCE_SCENES = ROOT / "reference_scenes"
CONFORMANCE = Path(__file__).resolve().parent / "conformance"


@pytest.fixture(scope="session", autouse=True)
def fresh_cache_dir(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """Every test session gets an empty cache folder ($VALIDATE_CACHE_DIR: references and the
    variant probe), so no test reads or writes the user's cache."""
    mp = pytest.MonkeyPatch()
    folder = tmp_path_factory.mktemp("validate-cache")
    mp.setenv("VALIDATE_CACHE_DIR", str(folder))
    yield folder
    mp.undo()


@pytest.fixture(scope="session", autouse=True)
def serial_runs():  # type: ignore[no-untyped-def]
    """``validate run`` inside the tests runs its scenes in the test's own process
    ($VALIDATE_JOBS=1): pytest-xdist already keeps every CPU busy, and monkeypatches reach only
    this process. tests/test_jobs.py asks for workers with --jobs."""
    mp = pytest.MonkeyPatch()
    mp.setenv("VALIDATE_JOBS", "1")
    yield
    mp.undo()


@pytest.fixture(scope="session")
def gl_context():  # type: ignore[no-untyped-def]
    from rt_shading.context import get_context

    return get_context()


@pytest.fixture(scope="session")
def mitsuba_variant() -> str:
    from validate.reference.mitsuba import variants

    return variants.activate().variant


@pytest.fixture
def make_scene(tmp_path: Path) -> Callable[..., Scene]:
    """Write TOML text (dedented) to a file in tmp_path and load it."""
    counter = {"n": 0}

    def _make(text: str, name: str | None = None) -> Scene:
        counter["n"] += 1
        path = tmp_path / (name or f"scene{counter['n']}.toml")
        path.write_text(textwrap.dedent(text))
        return load_scene(path)

    return _make


def reference_scene_files() -> list[Path]:
    return sorted(REFERENCE_SCENES.glob("*.toml"))


# -- the report's browser tests: Debian's chromium driven by Playwright (never downloaded) ----
CHROMIUM = os.environ.get("VALIDATE_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
ARTIFACTS = ROOT / "test-artifacts"


@pytest.fixture(scope="session")
def browser():  # type: ignore[no-untyped-def]
    """One headless Chromium for the session (tools/setup.sh installs Debian's package)."""
    from playwright.sync_api import sync_playwright

    if not Path(CHROMIUM).is_file():
        pytest.fail(f"no Chromium at {CHROMIUM}: run tools/setup.sh (Debian package 'chromium') "
                    "or set VALIDATE_CHROMIUM to a Chromium executable")
    playwright = sync_playwright().start()
    try:
        chromium = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS,
                                              headless=True)
    except Exception:
        playwright.stop()
        raise
    yield chromium
    chromium.close()
    playwright.stop()

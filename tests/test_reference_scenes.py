"""One regression test per reference scene: rt_shading against the Mitsuba reference, judged by
the scene's tolerance and its expected deviations (validate.judge.tolerances)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import reference_scene_files
from validate.runner import RunSettings, run_scene
from validate.scene.loader import load_scene

FILES = reference_scene_files()


def test_there_are_enough_reference_scenes() -> None:
    assert len(FILES) >= 10


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_reference_scene(path: Path, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    scene = load_scene(path)
    result = run_scene(scene, RunSettings(timing_frames=0))
    m = result.metrics
    summary = (f"rel_mae {m.rel_mae:.3g}, max_rel {m.max_rel:.3g} at {m.max_rel_pixel}"
               if m else result.error)
    assert result.passed, f"{scene.name}: {summary}; " + "; ".join(result.verdict.reasons)


def test_reference_scene_tags_have_one_spelling() -> None:
    """Tags are lower-case words joined by hyphens (ambient-occlusion, never
    ambient_occlusion), so that a filter by tag finds every scene it should."""
    import re

    bad = {path.name: [t for t in load_scene(path).tags
                       if not re.fullmatch(r"[a-z0-9]+(-[a-z0-9]+)*", t)]
           for path in reference_scene_files()}
    assert {name: tags for name, tags in bad.items() if tags} == {}

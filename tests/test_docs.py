"""The documentation names what exists: every repository path and every dotted ``validate.`` /
``rt_shading.`` name in README.md and docs/*.md resolves, and docs/own-shaders.md's table of
findings is exactly the diagnosis's ``BUGS`` (a renamed module or finding must take its page
along)."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

from validate.judge.diagnosis_common import BUGS

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

# a repository path as the pages write it: validate/judge/bounds.py, reference_scenes/sweeps/
_PATH = re.compile(r"(?<![\w/.-])((?:validate|rt_shading|tools|benchmarks|tests|examples|"
                   r"reference_scenes|docs|\.ci)/[\w./*-]*[\w*])")
# a dotted name of the two packages: validate.judge.tolerances.scene_tolerance
_DOTTED = re.compile(r"\b((?:validate|rt_shading)(?:\.[A-Za-z_]\w*)+)")
_FILE_SUFFIXES = {"py", "toml", "json", "md", "glsl", "frag", "vert", "exr", "png"}


def _resolves(name: str) -> bool:
    parts = name.split(".")
    while parts[-1] in _FILE_SUFFIXES:  # validate/scene/loader.py written with dots
        parts = parts[:-1]
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_paths_the_page_names_exist(page: Path) -> None:
    missing = sorted({m.group(1).rstrip(".") for m in _PATH.finditer(page.read_text())
                      if not list(ROOT.glob(m.group(1).rstrip(".")))})
    assert not missing, f"{page.name} names paths that do not exist: {missing}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_dotted_names_the_page_gives_resolve(page: Path) -> None:
    names = sorted({m.group(1).rstrip(".") for m in _DOTTED.finditer(page.read_text())})
    missing = [n for n in names if not _resolves(n)]
    assert not missing, f"{page.name} names modules or attributes that do not exist: {missing}"


def test_own_shaders_lists_every_finding() -> None:
    text = (ROOT / "docs" / "own-shaders.md").read_text()
    table = set(re.findall(r"^\|.*\| `([a-z0-9_]+)` \|$", text, re.MULTILINE))
    assert table == set(BUGS), (f"in BUGS, not in the table: {sorted(set(BUGS) - table)}; "
                                f"in the table, not in BUGS: {sorted(table - set(BUGS))}")

"""The GL driver workaround of rt_shading.context (issue 11): Mesa 22.3 llvmpipe at 128-bit
vectors with AVX2 code aborts the process drawing some normal-mapped programs; the context then
holds llvmpipe's CPU capabilities to AVX, keeping the width the user asked for.

The rule is tested as a pure function of the environment, the machine and the CPU's flags. The
draw that aborted is rendered in a subprocess at 128-bit vectors: it must exit cleanly on every
machine (on one without the bug, or without AVX2, it simply draws).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rt_shading.context import CPU_CAPS_VARIABLE, llvmpipe_workaround

AVX2 = {"sse4_1", "avx", "avx2", "fma"}


def test_128_bit_vectors_with_avx2_are_held_to_avx() -> None:
    assert llvmpipe_workaround({"LP_NATIVE_VECTOR_WIDTH": "128"}, "x86_64", AVX2) == {
        CPU_CAPS_VARIABLE: "avx"}
    assert llvmpipe_workaround({"LP_NATIVE_VECTOR_WIDTH": "128"}, "AMD64", AVX2 | {"avx512f"}) == {
        CPU_CAPS_VARIABLE: "avx"}


@pytest.mark.parametrize(("environ", "machine", "flags"), [
    ({}, "x86_64", AVX2),                                                  # llvmpipe's own width
    ({"LP_NATIVE_VECTOR_WIDTH": "256"}, "x86_64", AVX2),
    ({"LP_NATIVE_VECTOR_WIDTH": "128", CPU_CAPS_VARIABLE: "sse4.1"}, "x86_64", AVX2),  # the user's
    ({"LP_NATIVE_VECTOR_WIDTH": "128"}, "x86_64", {"sse4_1", "avx"}),       # no AVX2 code arises
    ({"LP_NATIVE_VECTOR_WIDTH": "128"}, "aarch64", {"asimd"}),              # not x86
])
def test_nothing_changes_elsewhere(environ: dict[str, str], machine: str, flags: set[str]) -> None:
    assert llvmpipe_workaround(environ, machine, flags) == {}


SCENE = """\
[camera]
position = [0.0, -3.0, 0.0]
target = [0.0, 1.0, 0.0]
up = [0.0, 0.0, 1.0]
[render]
width = 16
height = 16
[materials.mirror]
normal_map = "normal.png"
kr = 1.0
[[objects]]
shape = "sphere"
material = "mirror"
[environment]
map = "env.exr"
"""

RENDER = """\
import sys
import numpy as np
import rt_shading
from rt_shading.context import gl_info
from validate.scene.loader import load_scene
image = rt_shading.render(load_scene(sys.argv[1]), rt_shading.RenderOptions())
print(gl_info()["gl_renderer"])
print("finite", bool(np.isfinite(image.rgb).all()))
"""


def test_the_draw_that_aborted_renders_at_128_bit_vectors(tmp_path: Path, gl_context) -> None:  # type: ignore[no-untyped-def]
    from validate.scene import imageio

    normals = np.full((4, 4, 3), (128, 128, 255), np.uint8)
    normals[0, 0] = (255, 0, 128)
    imageio.write_png(tmp_path / "normal.png", normals)
    rng = np.random.default_rng(3)
    imageio.write_exr(tmp_path / "env.exr", rng.uniform(0, 1, (4, 8, 3)).astype(np.float32))
    (tmp_path / "scene.toml").write_text(SCENE)
    env = {k: v for k, v in os.environ.items() if k != CPU_CAPS_VARIABLE}
    env["LP_NATIVE_VECTOR_WIDTH"] = "128"
    proc = subprocess.run([sys.executable, "-c", RENDER, str(tmp_path / "scene.toml")], env=env,
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "finite True" in proc.stdout
    if "llvmpipe" in proc.stdout:
        assert "128 bits" in proc.stdout   # the width asked for is kept

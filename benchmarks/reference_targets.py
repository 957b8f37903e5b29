"""How much the reference's numeric target moves its images: before and after pinning.

Renders the model passes of a few scenes in subprocesses, each for one Dr.Jit LLVM target:
- ``native`` and ``other-width``: the host's own target at its own and at the other vector width
  (8 vs 16 lanes: what an AVX2 and an AVX-512 host did before pinning);
- ``portable`` twice, once in a process whose Dr.Jit was first set to the other width (as
  ../shared/tools/other-machine does at start-up): pinning must win, and the two must agree.
Prints rel_mae / max_rel (DESIGN.md's metrics over pixels where both are non-zero) and the
number of differing values for each pair.

    .venv/bin/python benchmarks/reference_targets.py [SCENE ...]
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = ("point_sphere_falloff", "lecture_materials", "spot_plane_cone", "env_mirror_sphere")
_RENDER = r"""
import sys
import numpy as np
from validate.reference.mitsuba.adapter import render_pass
from validate.scene.loader import load_scene
from validate.scene.passes import model_passes
scene = load_scene(sys.argv[1])
total = sum(render_pass(scene, p).rgb.astype(np.float64) for p in model_passes(scene))
np.save(sys.argv[2], np.asarray(total, np.float32))
"""
_PRESET_WIDTH = r"""
import ctypes, glob, os
import drjit
lib = ctypes.CDLL(glob.glob(os.path.join(os.path.dirname(drjit.__file__), "libdrjit-core.*"))[0])
lib._Z19jit_llvm_target_cpuv.restype = ctypes.c_char_p
lib._Z24jit_llvm_target_featuresv.restype = ctypes.c_char_p
lib._Z21jit_llvm_vector_widthv.restype = ctypes.c_uint32
w = lib._Z21jit_llvm_vector_widthv()
lib._Z19jit_llvm_set_targetPKcS0_j(lib._Z19jit_llvm_target_cpuv(),
                                   lib._Z24jit_llvm_target_featuresv(), 8 if w >= 16 else 16)
"""


def render(scene: Path, target: str, out: Path, preset_other_width: bool = False) -> np.ndarray:
    env = dict(os.environ, VALIDATE_REFERENCE_TARGET=target)
    code = (_PRESET_WIDTH if preset_other_width else "") + _RENDER
    subprocess.run([sys.executable, "-c", code, str(scene), str(out)], check=True, env=env,
                   cwd=ROOT)
    return np.load(out)


def difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float, int]:
    peak = float(max(a.max(), b.max()))
    mask = (np.abs(a) > 1e-3 * peak) & (np.abs(b) > 1e-3 * peak)
    rel = np.abs(a - b)[mask] / np.maximum(np.abs(b[mask]), 1e-3 * peak)
    return (float(rel.mean()) if rel.size else 0.0, float(rel.max()) if rel.size else 0.0,
            int((a != b).sum()))


def main() -> None:
    names = sys.argv[1:] or DEFAULT
    tmp = Path(tempfile.mkdtemp(prefix="reference-targets-"))
    print(f"{'scene':<26} {'pair':<42} {'rel_mae':>10} {'max_rel':>10} {'values differ':>14}")
    for name in names:
        scene = ROOT / "reference_scenes" / f"{name}.toml"
        native = render(scene, "native", tmp / f"{name}.native.npy")
        other = render(scene, "other-width", tmp / f"{name}.other.npy")
        pinned = render(scene, "portable", tmp / f"{name}.portable.npy")
        pinned_after_preset = render(scene, "portable", tmp / f"{name}.portable2.npy", True)
        for label, a, b in (("native vs other width (unpinned)", native, other),
                            ("portable vs portable after other width", pinned,
                             pinned_after_preset),
                            ("portable vs native", pinned, native)):
            mae, mx, n = difference(a, b)
            print(f"{name:<26} {label:<42} {mae:10.3g} {mx:10.3g} {n:14d}")


if __name__ == "__main__":
    main()

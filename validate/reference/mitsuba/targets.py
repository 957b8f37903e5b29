"""The numeric target of the reference: which LLVM CPU, features and vector width Dr.Jit compiles
Mitsuba's kernels for.

Dr.Jit picks its LLVM target from the host CPU (8 lanes on AVX2, 16 on AVX-512), and float32
round-off follows the target: a lit sphere rendered at 16 and at 8 lanes differs by rel_mae ~2e-7
and max_rel ~2e-5 (benchmarks/reference_targets.py). So that the verdict is a property of the code
and the scene, not of the machine, reference passes are rendered for ONE documented portable
target by default:

- x86-64: CPU ``x86-64-v3`` (AVX2, FMA, BMI1/2, F16C, LZCNT, MOVBE; the level every x86-64 CPU
  since Haswell / Excavator has), every other feature the host's LLVM lists disabled (no AVX-512),
  8 lanes. Hosts without AVX2 cannot run it and keep their native target, with a warning.
- other architectures (ARM: 4 lanes): no portable target is defined; the native one is used,
  with a warning, and the provenance says so. The tolerances carry the difference.

``native`` (``--reference-target native``) opts out; ``other-width`` renders another machine's
round-off on this one (an AVX-512 host's 16 lanes where this host has AVX-512, else the portable
target at 4 lanes): the portability check and the baseline's measured spread use it. The target in force is part of every
reference's provenance and of its cache key. What pinning cannot reach: Embree picks its own
ISA at run time (Mitsuba creates the Embree device with only a thread count), so ray-triangle hit
points may still differ in their last bits between an AVX-512 and an AVX2 host.

Dr.Jit's C API ``jit_llvm_set_target`` is not in its Python bindings; it is reached through the
core library's exported symbols (ctypes). Where that fails the target stays native, with a
warning and a note in the provenance.
"""

from __future__ import annotations

import ctypes
import dataclasses
import glob
import os
import platform
import warnings
from dataclasses import dataclass
from typing import Any, Literal

TargetName = Literal["portable", "native", "other-width"]
# "other-width": the native CPU at the other vector width (16 lanes where the native target has
# 8, else 8): another machine's round-off, for the portability check and baseline spreads
TARGET_NAMES: tuple[TargetName, ...] = ("portable", "native", "other-width")
ENV_VAR = "VALIDATE_REFERENCE_TARGET"  # carries the choice into probe subprocesses

PORTABLE_X86_CPU = "x86-64-v3"
PORTABLE_X86_WIDTH = 8
# The x86-64-v3 micro-architecture level (x86-64 psABI), in LLVM's feature names
X86_64_V3_FEATURES = frozenset({
    "64bit", "cmov", "cx8", "fxsr", "mmx", "sse", "sse2",  # v1
    "cx16", "sahf", "popcnt", "sse3", "sse4.1", "sse4.2", "ssse3", "crc32",  # v2
    "avx", "avx2", "bmi", "bmi2", "f16c", "fma", "lzcnt", "movbe", "xsave",  # v3
})
_REQUIRED = frozenset({"avx", "avx2", "bmi", "bmi2", "f16c", "fma", "lzcnt", "movbe"})
_NATIVE_CPU, _NATIVE_FEATURES = "", ""  # the host's own target, read before pinning


@dataclass(frozen=True)
class Target:
    """The LLVM target reference kernels are compiled for."""

    requested: TargetName
    cpu: str
    features: str
    vector_width: int
    pinned: bool  # True: the portable target is in force
    note: str = ""  # why the requested target is not the one in force ("" when it is)

    @property
    def label(self) -> str:
        """``cpu/width`` (``native:cpu/width`` when not pinned): the cache key's and the
        provenance's short name."""
        return f"{self.cpu}/{self.vector_width}" if self.pinned else \
            f"native:{self.cpu}/{self.vector_width}"

    def to_dict(self) -> dict[str, Any]:
        return {"requested": self.requested, "label": self.label, "cpu": self.cpu,
                "vector_width": self.vector_width, "pinned": self.pinned, "note": self.note,
                "machine": platform.machine()}


def requested_target() -> TargetName:
    """The target asked for: ``$VALIDATE_REFERENCE_TARGET``, else portable."""
    value = os.environ.get(ENV_VAR, "portable")
    return value if value in TARGET_NAMES else "portable"  # type: ignore[return-value]


def request(name: TargetName) -> None:
    """Choose the target for this process and the subprocesses it starts (the CLI calls this
    once, before anything renders)."""
    if name not in TARGET_NAMES:
        raise ValueError(f"reference target must be one of {', '.join(TARGET_NAMES)}, got {name!r}")
    os.environ[ENV_VAR] = name


class _Core:
    """Dr.Jit core's target functions (C++ symbols of libdrjit-core)."""

    def __init__(self) -> None:
        import drjit

        path = glob.glob(os.path.join(os.path.dirname(drjit.__file__), "libdrjit-core.*"))
        if not path:
            raise OSError("libdrjit-core not found next to the drjit package")
        lib = ctypes.CDLL(path[0])
        self.cpu = lib._Z19jit_llvm_target_cpuv
        self.cpu.restype = ctypes.c_char_p
        self.features = lib._Z24jit_llvm_target_featuresv
        self.features.restype = ctypes.c_char_p
        self.width = lib._Z21jit_llvm_vector_widthv
        self.width.restype = ctypes.c_uint32
        self.set = lib._Z19jit_llvm_set_targetPKcS0_j
        self.set.argtypes = (ctypes.c_char_p, ctypes.c_char_p, ctypes.c_uint32)
        self.set.restype = None

    def current(self) -> tuple[str, str, int]:
        return ((self.cpu() or b"").decode(), (self.features() or b"").decode(),
                int(self.width()))


def portable_features(host_features: str) -> str:
    """LLVM's feature string of x86-64-v3: each feature the host's LLVM lists is enabled if it
    belongs to the level, disabled otherwise (features it does not list follow the CPU name)."""
    out = []
    for token in host_features.split(","):
        name = token.strip().lstrip("+-")
        if name:
            out.append(("+" if name in X86_64_V3_FEATURES else "-") + name)
    return ",".join(out)


def apply(name: TargetName | None = None) -> Target:
    """Put target ``name`` (None: ``requested_target()``) in force for Dr.Jit's LLVM backend and
    say which target is in force. Call before any kernel compiles."""
    name = name or requested_target()
    if name == "other-width":
        return _other_width(apply("portable"))
    try:
        core = _Core()
        cpu, features, width = core.current()
    except (OSError, AttributeError) as err:
        note = f"cannot reach Dr.Jit's jit_llvm_set_target ({err}); the native target is used"
        if name == "portable":
            warnings.warn(f"reference target: {note}", RuntimeWarning, stacklevel=2)
        return Target(name, "unknown", "", 0, False, note if name == "portable" else "")
    if name == "native":
        return Target(name, cpu, features, width, False)
    machine = platform.machine().lower()
    if machine not in ("x86_64", "amd64"):
        note = (f"no portable reference target is defined for {machine}; the native target "
                f"{cpu}/{width} is used, and its round-off differs from x86-64-v3's")
        warnings.warn(f"reference target: {note}", RuntimeWarning, stacklevel=2)
        return Target(name, cpu, features, width, False, note)
    global _NATIVE_CPU, _NATIVE_FEATURES
    _NATIVE_CPU, _NATIVE_FEATURES = cpu, features  # for other-width
    enabled = {t[1:] for t in features.split(",") if t.startswith("+")}
    missing = sorted(_REQUIRED - enabled)
    if missing:
        note = (f"this CPU lacks {', '.join(missing)} of x86-64-v3; the native target "
                f"{cpu}/{width} is used")
        warnings.warn(f"reference target: {note}", RuntimeWarning, stacklevel=2)
        return Target(name, cpu, features, width, False, note)
    pinned_features = portable_features(features)
    core.set(PORTABLE_X86_CPU.encode(), pinned_features.encode(), PORTABLE_X86_WIDTH)
    cpu_now, _, width_now = core.current()
    if (cpu_now, width_now) != (PORTABLE_X86_CPU, PORTABLE_X86_WIDTH):
        note = f"Dr.Jit kept {cpu_now}/{width_now} after jit_llvm_set_target"
        warnings.warn(f"reference target: {note}", RuntimeWarning, stacklevel=2)
        return Target(name, cpu_now, features, width_now, False, note)
    return Target(name, PORTABLE_X86_CPU, pinned_features, PORTABLE_X86_WIDTH, True)


def _other_width(base: Target) -> Target:
    """Another machine's round-off, on this one: where the host has AVX-512, its native CPU at 16
    lanes (what an AVX-512 host computes; the portable target is what an AVX2 host computes);
    elsewhere the portable target at 4 lanes (NEON's width). (x86-64-v3 at 16 lanes is not an
    option: LLVM 19 aborts splitting some of Dr.Jit's 512-bit operations into AVX2 halves.)"""
    if not base.vector_width:
        return dataclasses.replace(base, requested="other-width")
    core = _Core()
    if base.pinned and any(t == "+avx512f" for t in _NATIVE_FEATURES.split(",")):
        cpu, features, width = _NATIVE_CPU, _NATIVE_FEATURES, 16
    else:
        cpu, features, width = base.cpu, base.features, 4
    core.set(cpu.encode(), features.encode(), width)
    cpu_now, _, width_now = core.current()
    note = "" if width_now == width else f"Dr.Jit kept {width_now} lanes"
    return Target("other-width", cpu_now, features, width_now, False, note)

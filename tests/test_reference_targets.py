"""The reference's numeric target (validate.reference.mitsuba.targets), what its cache key and
provenance carry, and Mitsuba's log routing."""

from __future__ import annotations

import json
import logging
import platform
import subprocess
import sys

import pytest

from tests.conftest import REFERENCE_SCENES
from validate.reference import cache
from validate.reference.mitsuba import moments, targets

X86 = platform.machine().lower() in ("x86_64", "amd64")


def _in_subprocess(code: str, **env: str) -> str:
    import os

    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, env=dict(os.environ, **env), timeout=300)
    return proc.stdout.strip().splitlines()[-1]


def test_portable_features_are_x86_64_v3_and_nothing_else() -> None:
    host = "+avx2,+avx512f,+fma,-xop,+sse4.2,+avx512vl,+aes,+bmi2"
    out = targets.portable_features(host).split(",")
    assert out == ["+avx2", "-avx512f", "+fma", "-xop", "+sse4.2", "-avx512vl", "-aes", "+bmi2"]


def test_unknown_target_names_are_refused() -> None:
    with pytest.raises(ValueError, match="portable, native, other-width"):
        targets.request("fast")  # type: ignore[arg-type]


@pytest.mark.skipif(not X86, reason="the portable target is defined for x86-64")
def test_references_compile_for_the_portable_target(mitsuba_variant: str) -> None:
    # In a fresh process whose Dr.Jit first chose the OTHER width (as a 16-lane host would),
    # choosing the variant pins x86-64-v3 at 8 lanes before anything compiles
    code = (
        "import ctypes, glob, os, json\n"
        "import drjit\n"
        "lib = ctypes.CDLL(glob.glob(os.path.join(os.path.dirname(drjit.__file__), "
        "'libdrjit-core.*'))[0])\n"
        "lib._Z19jit_llvm_target_cpuv.restype = ctypes.c_char_p\n"
        "lib._Z24jit_llvm_target_featuresv.restype = ctypes.c_char_p\n"
        "lib._Z21jit_llvm_vector_widthv.restype = ctypes.c_uint32\n"
        "lib._Z19jit_llvm_set_targetPKcS0_j(lib._Z19jit_llvm_target_cpuv(), "
        "lib._Z24jit_llvm_target_featuresv(), 16)\n"
        "from validate.reference.mitsuba import variants\n"
        "choice = variants.activate()\n"
        "print(json.dumps([lib._Z19jit_llvm_target_cpuv().decode(), "
        "int(lib._Z21jit_llvm_vector_widthv()), choice.target_label]))\n")
    cpu, width, label = json.loads(_in_subprocess(code, VALIDATE_REFERENCE_TARGET="portable"))
    if mitsuba_variant.startswith("llvm"):
        assert (cpu, width, label) == ("x86-64-v3", 8, "x86-64-v3/8")
    native = json.loads(_in_subprocess(code, VALIDATE_REFERENCE_TARGET="native"))
    if mitsuba_variant.startswith("llvm"):
        assert native[2].startswith("native:") and native[1] == 16  # left as it was


def test_the_target_is_part_of_the_cache_key(make_scene) -> None:  # type: ignore[no-untyped-def]
    scene = make_scene("""
        [camera]
        position = [0, 1, 3]
        target = [0, 0, 0]
        [[lights]]
        type = "point"
        position = [0, 2, 0]
        intensity = 1
        [materials.m]
        [[objects]]
        shape = "plane"
        material = "m"
        """)
    from validate.scene.passes import model_passes

    spec = model_passes(scene)[0]
    a = cache.make_key(scene, spec, None, "llvm_ad_rgb", "19.1.7", "x86-64-v3/8")
    b = cache.make_key(scene, spec, None, "llvm_ad_rgb", "19.1.7", "native:icelake-server/16")
    assert a.digest != b.digest and a.material["target"] == "x86-64-v3/8"


def test_every_module_the_reference_imports_is_in_its_cache_key() -> None:
    # REFERENCE_CODE names modules by import name: a module the adapter depends on but the key
    # does not hash would let a changed reference be served from the cache
    # (every pass kind of a scene with an environment, a normal map and ambient light, small)
    code = ("import sys, json, dataclasses\n"
            "from validate.reference.mitsuba.adapter import render_pass\n"
            "from validate.scene.loader import load_scene\n"
            "from validate.scene.passes import COVERAGE, deviation_passes, model_passes\n"
            f"s = load_scene({str(REFERENCE_SCENES / 'env_normalmap_mirror.toml')!r})\n"
            "s = dataclasses.replace(s, render=dataclasses.replace(s.render, width=8, height=8))\n"
            "for p in [COVERAGE, *model_passes(s), *deviation_passes(s)]:\n"
            "    render_pass(s, p, spp=4)\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.startswith('validate'))))")
    loaded = json.loads(_in_subprocess(code))
    covered = cache.REFERENCE_CODE + cache.NOT_REFERENCE_CODE
    packages = {"validate", "validate.reference"}  # faces: no code of their own
    missing = [m for m in loaded if m not in packages
               and not any(m == c or m.startswith(c + ".") for c in covered)]
    assert not missing, f"modules the reference imports but its cache key omits: {missing}"
    hashed = {rel for rel, _ in cache.reference_code_files()}
    assert "reference/mitsuba/adapter.py" in hashed and "scene/shapes.py" in hashed


def test_stochastic_halves_ask_for_counts_the_sampler_takes() -> None:
    # the stratified sampler rounds to squares: ask for the square, and report what was taken
    assert moments.accepted_sample_count("stratified", 128) == 144
    assert moments.accepted_sample_count("stratified", 144) == 144
    assert moments.accepted_sample_count("stratified", 1) == 1
    assert moments.accepted_sample_count("independent", 128) == 128


def test_mitsuba_log_goes_through_logging_without_colour(caplog, mitsuba_variant: str) -> None:  # type: ignore[no-untyped-def]
    from validate.reference.mitsuba import variants

    variants.activate(mitsuba_variant)
    import mitsuba as mi

    with caplog.at_level(logging.WARNING, logger="validate.reference.mitsuba.variants"):
        mi.Log(mi.LogLevel.Warn, "a warning from Mitsuba")
    texts = [r.getMessage() for r in caplog.records]
    assert any("a warning from Mitsuba" in t for t in texts), texts
    assert not any("\x1b[" in t for t in texts)

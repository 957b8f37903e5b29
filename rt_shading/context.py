"""The headless OpenGL context: one per process, created on first use (EGL, OpenGL 3.3 core).

``get_context()`` raises ``GLUnavailableError`` with a hint instead of crashing when there is no
EGL / Mesa on the machine. ``gl_info()`` is the provenance every timing carries.

One driver workaround is applied before the context exists (``llvmpipe_workaround``): Mesa
22.3's llvmpipe, asked for 128-bit vectors (``LP_NATIVE_VECTOR_WIDTH=128``) on an x86 CPU with
AVX2, corrupts its heap ("double free or corruption") while drawing some of the normal-mapped
programs; held to AVX code at that width it draws them (docs/numerical-notes.md).
"""

from __future__ import annotations

import os
import platform
import re
import threading
from pathlib import Path

import moderngl

from rt_shading.errors import GLUnavailableError

_lock = threading.Lock()
_context: moderngl.Context | None = None
_workaround: dict[str, str] = {}

# Mesa's documented setting that clears the CPU capabilities above a level before llvmpipe
# generates code (docs.mesa3d.org/envvars.html); a value set by the user is always kept.
CPU_CAPS_VARIABLE = "GALLIUM_OVERRIDE_CPU_CAPS"


def _cpu_flags() -> set[str]:
    try:
        text = Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace")
    except OSError:
        return set()
    match = re.search(r"^flags\s*:(.*)$", text, re.MULTILINE)
    return set(match.group(1).split()) if match else set()


def llvmpipe_workaround(environ: dict[str, str] | os._Environ[str], machine: str,
                        cpu_flags: set[str]) -> dict[str, str]:
    """The environment settings the context needs on this machine, and why ({} for none).

    Mesa 22.3 llvmpipe at 128-bit vectors with AVX2 (or AVX-512) code aborts the process in
    ``glDrawElements`` for some normal-mapped programs (measured: a sphere with a normal map and
    a reflection, no light; the same program draws at 256 bits, and at 128 bits with
    ``GALLIUM_OVERRIDE_CPU_CAPS=avx`` or ``sse4.1``). 128 bits is what llvmpipe picks on CPUs
    without AVX, where AVX2 code does not arise; on a CPU with AVX2 it is chosen on purpose
    (``LP_NATIVE_VECTOR_WIDTH``), and there the capabilities are held to AVX so the width stays
    as asked. Nothing is changed when the user sets the capabilities themselves.
    """
    if environ.get("LP_NATIVE_VECTOR_WIDTH", "").strip() != "128" or CPU_CAPS_VARIABLE in environ:
        return {}
    if machine.lower() not in ("x86_64", "amd64", "i386", "i686") or "avx2" not in cpu_flags:
        return {}
    return {CPU_CAPS_VARIABLE: "avx"}


def get_context() -> moderngl.Context:
    """The process's standalone moderngl context (backend from RT_SHADING_GL_BACKEND, default egl)."""
    global _context
    with _lock:
        if _context is None:
            backend = os.environ.get("RT_SHADING_GL_BACKEND", "egl")
            _workaround.update(llvmpipe_workaround(os.environ, platform.machine(), _cpu_flags()))
            os.environ.update(_workaround)  # read by Mesa when the driver loads, just below
            try:
                _context = moderngl.create_standalone_context(require=330, backend=backend)
            except Exception as err:  # moderngl/glcontext raise plain Exceptions
                raise GLUnavailableError(
                    f"cannot create a headless OpenGL 3.3 context with backend {backend!r}: "
                    f"{err}. On Debian install libegl1 and libgl1-mesa-dri (Mesa llvmpipe "
                    "renders without a GPU or display)."
                ) from None
        return _context


def gl_info() -> dict[str, str]:
    """GL vendor, renderer and version strings of the context (timing provenance)."""
    ctx = get_context()
    info = ctx.info
    return {
        "gl_vendor": str(info.get("GL_VENDOR", "")),
        "gl_renderer": str(info.get("GL_RENDERER", "")),
        "gl_version": str(info.get("GL_VERSION", "")),
        "glsl_version": str(info.get("GL_SHADING_LANGUAGE_VERSION", "")),
        "subpixel_bits": str(info.get("GL_SUBPIXEL_BITS", "")),
        **{f"gl_env_{k}": v for k, v in _workaround.items()},
    }


def has_extension(name: str) -> bool:
    return name in get_context().extensions

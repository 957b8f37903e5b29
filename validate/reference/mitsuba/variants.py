"""Choosing the Mitsuba variant without ever letting the main process abort.

``llvm_ad_rgb`` is about 8x faster than ``scalar_rgb`` but, with Debian 12's LLVM 15, drjit's
generated code makes LLVM abort the process (MITSUBA_NOTES.md, section 0). So before the main
process imports Mitsuba we

1. point ``DRJIT_LIBLLVM_PATH`` at a newer libLLVM when the machine has one (Debian's
   ``libllvm19``) and the user has not chosen one;
2. run a probe render in a SUBPROCESS that exercises what used to abort (directional, constant
   and point emitters, the box filter, ``dr.maximum`` in a Python plugin): if it exits cleanly,
   the variant is usable; otherwise we fall back to ``scalar_rgb`` with a warning.

The probe's verdict is cached on disk (keyed by mitsuba/drjit versions and the LLVM library),
so later processes skip the ~2 s probe.

LLVM variants compile for one portable numeric target (``validate.reference.mitsuba.targets``),
put in force here before any kernel compiles.
"""

from __future__ import annotations

import glob
import json
import logging
import os
import re
import subprocess
import sys
import threading
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from validate.devices import package_versions
from validate.errors import MitsubaError
from validate.reference.mitsuba import targets
from validate.reference.mitsuba.targets import Target

DEFAULT_VARIANT = "llvm_ad_rgb"
FALLBACK_VARIANT = "scalar_rgb"

_PROBE = r"""
import sys
import drjit as dr
import mitsuba as mi
if sys.argv[1].startswith("llvm"):
    from validate.reference.mitsuba import targets
    targets.apply()  # the probe compiles for the target the renders will use
mi.set_variant(sys.argv[1])

class Probe(mi.BSDF):
    def __init__(self, props):
        mi.BSDF.__init__(self, props)
        self.m_flags = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide
        self.m_components = [self.m_flags]
    def eval(self, ctx, si, wo, active=True):
        return mi.Color3f(dr.maximum(mi.Frame3f.cos_theta(wo), 0.0) / dr.pi)
    def sample(self, ctx, si, s1, s2, active=True):
        bs = dr.zeros(mi.BSDFSample3f)
        bs.wo = mi.warp.square_to_cosine_hemisphere(s2)
        bs.pdf = mi.warp.square_to_cosine_hemisphere_pdf(bs.wo)
        bs.eta = 1.0
        bs.sampled_type = mi.UInt32(+mi.BSDFFlags.DiffuseReflection)
        return bs, mi.Color3f(1.0)
    def pdf(self, ctx, si, wo, active=True):
        return mi.warp.square_to_cosine_hemisphere_pdf(wo)
    def eval_pdf(self, ctx, si, wo, active=True):
        return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)
    def traverse(self, cb):
        pass

mi.register_bsdf("validate_probe", lambda props: Probe(props))
scene = mi.load_dict({
    "type": "scene",
    "integrator": {"type": "direct"},
    "sensor": {"type": "perspective", "fov": 40,
               "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 4], target=[0, 0, 0], up=[0, 1, 0]),
               "film": {"type": "hdrfilm", "width": 8, "height": 8, "rfilter": {"type": "box"}},
               "sampler": {"type": "independent", "sample_count": 2}},
    "sun": {"type": "directional", "direction": [0, 0, -1], "irradiance": 1.0},
    "sky": {"type": "constant", "radiance": 0.5},
    "lamp": {"type": "point", "position": [0, 2, 2], "intensity": 3.0},
    "ball": {"type": "sphere", "bsdf": {"type": "validate_probe"}},
})
import numpy as np
value = float(np.asarray(mi.render(scene)).mean())
llvm = ".".join(str(v) for v in dr.detail.llvm_version()) if sys.argv[1].startswith("llvm") else ""
print("PROBE-OK", value, llvm)
"""


@dataclass(frozen=True)
class VariantChoice:
    variant: str
    llvm_version: str  # "" when not an LLVM variant
    llvm_library: str  # the libLLVM drjit was pointed at ("" = drjit's own choice)
    fallback_reason: str  # why the default was not used ("" when it was)
    target: Target | None = None  # the LLVM target in force (None: not an LLVM variant)

    @property
    def target_label(self) -> str:
        """The reference target's short name ("" for non-LLVM variants)."""
        return self.target.label if self.target is not None else ""


_lock = threading.Lock()
_chosen: VariantChoice | None = None


def find_libllvm() -> str | None:
    """The newest libLLVM >= 16 on the machine (Debian: /usr/lib/<triplet>/libLLVM.so.19.1)."""
    candidates: list[tuple[int, str]] = []
    for pattern in ("/usr/lib/*/libLLVM.so.*", "/usr/lib/*/libLLVM-*.so", "/usr/lib/llvm-*/lib/libLLVM*.so*"):
        for path in glob.glob(pattern):
            name = os.path.basename(path)
            digits = "".join(ch if ch.isdigit() else " " for ch in name).split()
            if digits and int(digits[0]) >= 16 and os.path.isfile(path):
                candidates.append((int(digits[0]), path))
    return max(candidates)[1] if candidates else None


def configure_llvm_env() -> str:
    """Set DRJIT_LIBLLVM_PATH to a new enough libLLVM unless the user already chose one."""
    chosen = os.environ.get("DRJIT_LIBLLVM_PATH", "")
    if not chosen:
        found = find_libllvm()
        if found:
            os.environ["DRJIT_LIBLLVM_PATH"] = found
            chosen = found
    return chosen


def _versions() -> dict[str, str]:
    return package_versions(("mitsuba", "drjit"), with_python=False)


_record_folder: list[Path] = []  # configure_record's folder, when one was given


def configure_record(folder: str | os.PathLike[str]) -> None:
    """Keep the probe's verdict in ``folder`` (the reference cache's root: ``--cache-dir``)."""
    _record_folder[:] = [Path(folder)]


def record_folder() -> Path | None:
    """The folder configure_record gave (None: $VALIDATE_CACHE_DIR, else the user's cache)."""
    return _record_folder[0] if _record_folder else None


def _probe_cache_file() -> Path:
    from platformdirs import user_cache_dir

    if _record_folder:
        return _record_folder[0] / "variant-probe.json"
    root = os.environ.get("VALIDATE_CACHE_DIR") or user_cache_dir("rt-shading-validate")
    return Path(root) / "variant-probe.json"


def probe_variant(variant: str, timeout: float = 180.0) -> tuple[bool, str, str]:
    """Run the probe render in a subprocess: (usable, llvm_version, detail)."""
    env = dict(os.environ)
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE, variant],
            capture_output=True, text=True, timeout=timeout, env=env, check=False,
        )
    except subprocess.TimeoutExpired:
        return False, "", f"probe render timed out after {timeout:.0f} s"
    ok_line = next((ln for ln in proc.stdout.splitlines() if ln.startswith("PROBE-OK")), None)
    if proc.returncode == 0 and ok_line:
        parts = ok_line.split()
        return True, parts[2] if len(parts) > 2 else "", ""
    tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
    return False, "", f"probe exited with status {proc.returncode}: {' | '.join(tail)}"


def choose_variant(requested: str | None = None) -> VariantChoice:
    """Decide the variant once per process (``requested`` overrides; it must pass the probe)."""
    global _chosen
    with _lock:
        if _chosen is not None and (requested is None or requested == _chosen.variant):
            return _chosen
        library = configure_llvm_env()
        variant = requested or os.environ.get("VALIDATE_VARIANT") or DEFAULT_VARIANT
        import mitsuba as mi  # importing is safe; only JIT compilation can abort

        if variant not in mi.variants():
            raise MitsubaError(
                f"Mitsuba variant {variant!r} is not available; this build has "
                f"{', '.join(mi.variants())}"
            )
        if variant.startswith("scalar"):
            _chosen = VariantChoice(variant, "", library, "")
            return _chosen
        # before any kernel compiles in this process (cuda variants: no LLVM target)
        target = targets.apply() if variant.startswith("llvm") else None
        key = {"variant": variant, "library": library, **_versions(),
               "target": target.label if target is not None else ""}
        cache = _probe_cache_file()
        cached: dict[str, Any] = {}
        try:
            cached = json.loads(cache.read_text())
        except (OSError, ValueError):
            cached = {}
        if cached.get("key") == key:
            ok, llvm, detail = cached["ok"], cached["llvm"], cached["detail"]
        else:
            ok, llvm, detail = probe_variant(variant)
            try:
                from validate.scene.imageio import write_bytes_atomic

                write_bytes_atomic(cache, json.dumps(
                    {"key": key, "ok": ok, "llvm": llvm, "detail": detail}).encode())
            except OSError:
                pass
        if ok:
            _chosen = VariantChoice(variant, llvm, library, "", target)
        else:
            if requested:
                raise MitsubaError(f"Mitsuba variant {variant!r} is not usable here: {detail}")
            reason = (f"{variant} failed its probe render ({detail}); install Debian's "
                      f"libllvm19 or set DRJIT_LIBLLVM_PATH. Falling back to {FALLBACK_VARIANT} "
                      "(about 8x slower).")
            warnings.warn(reason, RuntimeWarning, stacklevel=2)
            _chosen = VariantChoice(FALLBACK_VARIANT, "", library, reason, None)
        return _chosen


def activate(requested: str | None = None) -> VariantChoice:
    """Choose the variant and make it Mitsuba's current one; register our plugins; route
    Mitsuba's log through Python's logging."""
    choice = choose_variant(requested)
    import mitsuba as mi

    if mi.variant() != choice.variant:
        mi.set_variant(choice.variant)
    route_log()
    from validate.reference.mitsuba import plugins

    plugins.register()
    return choice


_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_routed: set[str] = set()
log = logging.getLogger(__name__)


def route_log() -> None:
    """Send Mitsuba's log (its warnings: a sampler rounding its sample count, a plugin's
    complaint) to the ``validate.reference.mitsuba.variants`` logger instead of Mitsuba's own
    colour-coded stdout appender: the CLI prints it on stderr, plain where stderr is not a
    terminal; pytest's caplog sees it. Once per variant (each has its own bindings)."""
    import mitsuba as mi

    variant = str(mi.variant())
    if variant in _routed:
        return
    levels = {mi.LogLevel.Trace: logging.DEBUG, mi.LogLevel.Debug: logging.DEBUG,
              mi.LogLevel.Info: logging.INFO, mi.LogLevel.Warn: logging.WARNING,
              mi.LogLevel.Error: logging.ERROR}

    class _ToLogging(mi.Appender):  # type: ignore[misc,name-defined]
        def append(self, level, text):  # type: ignore[no-untyped-def]
            log.log(levels.get(level, logging.WARNING), "Mitsuba: %s", _ANSI.sub("", str(text)))

        def log_progress(self, progress, name, formatted, eta, ptr=None):  # type: ignore[no-untyped-def]
            pass

    logger = mi.logger()
    logger.clear_appenders()
    logger.add_appender(_ToLogging())
    _routed.add(variant)

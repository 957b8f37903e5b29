"""An external renderer, called once per pass: ``--renderer-cmd 'CMD {scene} {out}'``.

``run_pass`` writes the pass document (``validate.scene.documents``, docs/scene-json.md) to a
temporary ``pass.json``, substitutes ``{scene}`` and ``{out}`` in the command (split like a
shell line, run without a shell), and reads the linear EXR, or PFM (told apart by its magic
bytes, whatever the name), the program writes to ``{out}``.
Exit status 3 means "this renderer does not support the scene" (its last line on stderr says
why): the scene is then not applicable. Anything else that goes wrong (the program is missing,
crashes, exits non-zero, runs past the timeout, writes nothing, writes something that is not an
EXR or PFM of the film's size) is an ``ExternalRendererError`` naming the pass and the command.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from validate.errors import ExternalRendererError, ImageError
from validate.scene import imageio
from validate.scene.documents import pass_document
from validate.scene.model import Scene
from validate.scene.passes import PassSpec

EXIT_NOT_SUPPORTED = 3


class NotSupportedByCommand(Exception):
    """The command exited with status 3: it does not support this scene."""


def command_line(command: str, scene_json: Path, out: Path) -> list[str]:
    """The argument vector: ``command`` split like a shell line, placeholders substituted."""
    try:
        words = shlex.split(command)
    except ValueError as err:
        raise ExternalRendererError(f"--renderer-cmd {command!r}: {err}") from None
    if not words:
        raise ExternalRendererError("--renderer-cmd is empty")
    for placeholder, what in (("{out}", "where the program writes its EXR"),
                              ("{scene}", "the pass document it renders: without it every "
                                          "pass would get the same image")):
        if not any(placeholder in w for w in words):
            raise ExternalRendererError(f"--renderer-cmd {command!r}: has no {placeholder} "
                                        f"placeholder ({what})")
    return [w.replace("{scene}", str(scene_json)).replace("{out}", str(out)) for w in words]


_CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f-\x9f]")


def _tail(text: bytes, lines: int = 6) -> str:
    """The last ``lines`` lines of a command's stderr, its control characters (terminal escape
    sequences, carriage returns) shown as escapes rather than sent to the user's terminal."""
    decoded = _CONTROL.sub(lambda m: f"\\x{ord(m.group(0)):02x}",
                           text.decode("utf-8", "replace"))
    out = decoded.strip().splitlines()
    return "\n    ".join(out[-lines:])


def _run_in_own_group(argv: list[str], timeout_s: float, where: str, stderr_path: Path
                      ) -> subprocess.CompletedProcess[bytes]:
    """Run ``argv`` to its end, in a process group of its own: past the timeout the whole group
    is killed, the processes the command started included (a wrapper script's renderer would
    otherwise run on after the suite gave up on it). Its stderr goes to ``stderr_path`` and its
    stdout nowhere, never to pipes: the wait is for the program itself, not for the end of
    its output, which a process it left running in another session (a daemon, a licence
    server) may hold open for as long as it lives; and a verbose renderer's log costs no
    memory. The result's stderr is the file's last 64 KiB."""
    with open(stderr_path, "w+b") as err:
        try:
            proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=err,
                                    start_new_session=True)
        except FileNotFoundError:
            if shutil.which(argv[0]) is not None:  # it exists: its #! interpreter does not
                raise ExternalRendererError(f"{where}: program {argv[0]!r} cannot start: the "
                                            "interpreter on its #! line was not found") from None
            raise ExternalRendererError(f"{where}: program {argv[0]!r} not found") from None
        except PermissionError:
            raise ExternalRendererError(f"{where}: program {argv[0]!r} is not executable"
                                        ) from None
        except OSError as err:  # ENOEXEC (a script without #!, a foreign binary), E2BIG, ...
            raise ExternalRendererError(f"{where}: program {argv[0]!r} cannot start: "
                                        f"{err.strerror or err}") from None
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            _kill_group(proc.pid)
            proc.wait()
            raise ExternalRendererError(f"{where}: timed out after {timeout_s:g} s") from None
        except BaseException:  # KeyboardInterrupt: take the command's processes down too
            _kill_group(proc.pid)
            proc.wait()
            raise
        # what the command left running after its own exit holds nothing of ours: end it too
        _kill_group(proc.pid)
        size = err.seek(0, os.SEEK_END)
        err.seek(max(0, size - 65536))
        stderr = err.read()
    return subprocess.CompletedProcess(argv, proc.returncode, b"", stderr)


def _kill_group(pgid: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, signal.SIGKILL)


def run_pass(command: str, scene: Scene, spec: PassSpec, timeout_s: float = 120.0
             ) -> np.ndarray:
    """(H, W, 3) float32 linear radiance of pass ``spec`` from the external command."""
    where = f"{scene.file}: pass {spec.name}: --renderer-cmd {command!r}"
    with tempfile.TemporaryDirectory(prefix="rt-validate-pass-") as tmp:
        scene_json = Path(tmp) / "pass.json"
        out = Path(tmp) / "out.exr"
        scene_json.write_text(json.dumps(pass_document(scene, spec)))
        argv = command_line(command, scene_json, out)
        proc = _run_in_own_group(argv, timeout_s, where, Path(tmp) / "stderr.txt")
        if proc.returncode == EXIT_NOT_SUPPORTED:
            reason = _tail(proc.stderr, 1) or "no reason given"
            raise NotSupportedByCommand(f"--renderer-cmd {command!r} does not support this "
                                        f"scene (exit 3): {reason}")
        if proc.returncode != 0:
            how = (f"was killed by signal {-proc.returncode}" if proc.returncode < 0
                   else f"exited with status {proc.returncode}")
            raise ExternalRendererError(f"{where}: {how}; its stderr ends:\n    "
                                        f"{_tail(proc.stderr) or '(empty)'}")
        if not out.is_file() or out.stat().st_size == 0:
            raise ExternalRendererError(f"{where}: exited 0 but wrote nothing to {{out}}")
        if imageio.is_pfm(out):  # by its magic bytes: {out}'s name says .exr whatever it holds
            rgb = _read_pfm_out(out, where)
        else:
            rgb = _read_exr_out(out, where)
    want = (scene.render.height, scene.render.width, 3)
    if rgb.shape != want:
        raise ExternalRendererError(f"{where}: wrote an image of shape {rgb.shape}, the film "
                                    f"is {want} (height, width, RGB)")
    return np.asarray(rgb, np.float32)


def _read_pfm_out(out: Path, where: str) -> np.ndarray:
    """The (H, W, 3) radiance of a PFM the command wrote to ``out``: a grey ``Pf`` is broadcast
    to RGB as an EXR's lone Y channel is; ``abs(scale)`` multiplies the values
    (``imageio.read_pfm``); NaN and Inf are kept, for the verdict to fail as an EXR's."""
    try:
        pfm = imageio.read_pfm(out)
    except (ImageError, OSError) as err:
        # the file is the suite's temporary {out}, gone when this is read: not its path
        why = str(err.message if isinstance(err, ImageError) else err).replace(str(out),
                                                                            "{out}")
        raise ExternalRendererError(f"{where}: wrote an unreadable PFM to {{out}}: {why}"
                                    ) from None
    if pfm.pixels.shape[2] == 1:
        return np.repeat(pfm.pixels, 3, axis=-1)
    return pfm.pixels


def _read_exr_out(out: Path, where: str) -> np.ndarray:
    """The (H, W, 3) radiance of the EXR the command wrote to ``out`` (docs/scene-json.md)."""
    types: dict[str, str] = {}
    try:
        channels, origin = imageio.read_exr_window(out, types)
        rgb = imageio.rgb_of_channels(channels, out)
    except (ImageError, OSError, ValueError) as err:
        # the file is the suite's temporary {out}, gone when this is read: not its path
        why = str(err.message if isinstance(err, ImageError) else err).replace(str(out),
                                                                            "{out}")
        raise ExternalRendererError(f"{where}: wrote an unreadable image to {{out}} "
                                    f"(neither a linear RGB EXR nor a PFM): {why}") from None
    integer = sorted(name for name, kind in types.items()
                     if name in ("R", "G", "B", "Y") and not kind.startswith("float"))
    if integer:  # UINT channels are codes, not radiance (docs/scene-json.md)
        raise ExternalRendererError(f"{where}: wrote integer (UINT) channels "
                                    f"{', '.join(integer)}: the suite reads linear radiance "
                                    "as HALF or FLOAT")
    if origin != (0, 0):  # film pixel (0, 0) is the top-left: never a shifted window
        raise ExternalRendererError(f"{where}: wrote an EXR whose data window starts at "
                                    f"pixel {origin}, not at (0, 0) (the film's top-left)")
    return rgb

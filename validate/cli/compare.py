"""``validate compare``: two images (EXR, PFM or PNG) -> metrics, idiff-like thresholds, exit
codes.

Exit codes (idiff's): 0 pass, 1 warn, 2 fail, 3 size or channel mismatch, 4 an input could not be
read (or the arguments are invalid).
"""

from __future__ import annotations

import argparse
import builtins
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from validate.cli.common import LazyConsole, esc, nonneg_int

if TYPE_CHECKING:
    from validate.judge.imagecompare import ImageComparison

COMPARE_EXIT = {"pass": 0, "warn": 1, "fail": 2}
# where PSNR's peak came from, as the text report says it (ImageComparison.psnr_peak_source)
_PEAK_SOURCE = {"given": "--peak", "idiff": "--idiff's 1", "reference maximum": "reference max"}
COMPARE_EXIT_MISMATCH = 3
COMPARE_EXIT_UNREADABLE = 4


def _fmt_value(value: object, digits: int = 6) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def _report_lines(result: ImageComparison, code: int, esc: Callable[[object], str],
                  styled: Callable[[str, str], str]) -> list[str]:
    """The text report, one string a line. ``esc(text)`` quotes text that comes from the inputs
    (paths, messages) and ``styled(style, text)`` styles a part: rich markup (``esc`` escapes
    it, ``styled`` adds ``[style]...[/]``) or plain text (both leave the text as it is)."""
    mt = result.metrics
    w, h = result.reference.size
    lines = [f"Comparing {esc(result.reference.path)} (reference) and {esc(result.test.path)}",
             f"  size {w}x{h}, mask: {esc(result.mask_source)} ({result.mask_pixels} pixels)"]
    spaces = {result.reference.values, result.test.values}
    pngs = [i for i in (result.reference, result.test) if i.format == "png"]
    values = ("PNG code values / max code (idiff's)" if "png code values" in spaces else
              "linear light (PNG sRGB-decoded)" if pngs else "linear light")
    lines.append(f"  values compared: {values}")
    for role, image in (("reference", result.reference), ("test", result.test)):
        # which channels were read, and which were not (another layer, alpha): a layered
        # file's choice is said, not only in --json
        ignored = (f" (ignored: {', '.join(image.ignored_channels)})"
                   if image.ignored_channels else "")
        lines.append(f"  {role} channels: {esc(', '.join(image.colour_channels) + ignored)}")
    rows: list[tuple[str, str]] = [
        ("RMSE", _fmt_value(mt.rmse)),
        (f"PSNR (dB, peak {result.psnr_peak:.6g}: "
         f"{_PEAK_SOURCE.get(result.psnr_peak_source, result.psnr_peak_source)})",
         _fmt_value(result.psnr)),
        ("rel_mae", _fmt_value(mt.rel_mae)),
        ("max_rel", _fmt_value(mt.max_rel) + (f" @ {mt.max_rel_pixel} (ref {mt.max_rel_values[0]:.6g}, "
                                               f"test {mt.max_rel_values[1]:.6g})"
                                               if mt.max_rel_pixel and mt.max_rel_values else "")),
        ("relMSE", _fmt_value(result.rel_mse)),
    ]
    ma = result.max_abs
    rows.append(("max abs error", f"{ma.value:.6g} @ ({ma.pixel[0]}, {ma.pixel[1]}, {ma.channel}) "
                 f"(ref {ma.reference:.6g}, test {ma.test:.6g})" if ma else "-"))
    rows.append(("mean abs error", _fmt_value(result.mean_abs)))
    rows.append(("mean luminance difference (%)", _fmt_value(result.mean_luminance_diff_pct)))
    rows.append(("SSIM (sRGB display)", _fmt_value(result.ssim.mean if result.ssim else None)))
    def flip_row(fl: Any, key: str) -> str:
        if fl is None and result.notes.get(key) == "not requested":
            return "not requested (--flip)"
        return _fmt_value(fl.mean if fl else None)

    rows.append(("FLIP (LDR)", flip_row(result.flip_ldr, "flip_ldr")))
    if result.reference.hdr or result.test.hdr:
        rows.append(("FLIP (HDR)", flip_row(result.flip_hdr, "flip_hdr")))
    if mt.nonfinite:
        rows.append(("non-finite values", f"reference {mt.nonfinite_reference}, test "
                                          f"{mt.nonfinite_test}"))
    for label, value in rows:
        lines.append(f"  {label:<32} {esc(value)}")
    n = max(result.mask_pixels, 1)
    th = result.thresholds
    lines.append(f"  {result.pixels_failing} pixels ({100 * result.pixels_failing / n:.3g}%) over "
                 f"fail threshold abs {th.fail:g} / rel {th.fail_relative:g}")
    lines.append(f"  {result.pixels_warning} pixels ({100 * result.pixels_warning / n:.3g}%) over "
                 f"warn threshold abs {th.warn:g} / rel {th.warn_relative:g}")
    for name, why in result.notes.items():
        lines.append("  " + styled("dim", f"{esc(name)}: {esc(why)}"))
    colour = {"pass": "green", "warn": "yellow", "fail": "red"}[result.verdict]
    lines.append(f"{styled(colour, result.verdict.upper())} (exit {code})")
    for reason in result.reasons:
        lines.append("  " + styled(colour, esc(reason)))
    return lines


# What rich would not print as it is (with no terminal): control characters (it strips some and
# expands tabs), ``:name:`` (an emoji code), a backslash (markup escapes; kept to rich to be
# safe)
_NOT_PLAIN = re.compile(r"[\x00-\x1f\x7f\\]|:\S*:")


def _rich_would_style(stream: Any) -> bool:
    """Whether rich might write more than the plain text to ``stream``: a terminal, the
    environment variables that make it act as one (``FORCE_COLOR``, ``TTY_COMPATIBLE``,
    ``TTY_INTERACTIVE``), or an IPython / Jupyter session (rich.console.Console.is_terminal)."""
    if any(k in os.environ for k in ("FORCE_COLOR", "TTY_COMPATIBLE", "TTY_INTERACTIVE")):
        return True
    if hasattr(builtins, "get_ipython"):
        return True
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed file
        return False


def _print_comparison(result: ImageComparison, code: int) -> None:
    """The text report on stdout: through rich (colour) on a terminal, else the same text
    printed plainly, which is what rich prints there (importing rich costs a 256 x 256
    comparison more than all its metrics)."""
    stdout = sys.stdout
    if not _rich_would_style(stdout):
        lines = _report_lines(result, code, esc=str, styled=lambda _style, text: text)
        if not any(_NOT_PLAIN.search(line) for line in lines):
            try:
                stdout.write("".join(line + "\n" for line in lines))
                stdout.flush()
            except BrokenPipeError:  # as rich.console.Console.on_broken_pipe
                os.dup2(os.open(os.devnull, os.O_WRONLY), stdout.fileno())
                raise SystemExit(1) from None
            return
    from rich.console import Console

    out = Console(highlight=False, soft_wrap=True)
    for line in _report_lines(result, code, esc=esc, styled=lambda style, text:
                              f"[{style}]{text}[/]"):
        out.print(line)


# glibc's mallopt parameters (malloc.h), and the values compare sets (see _keep_freed_memory)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_THRESHOLD = 32 << 20  # glibc's own ceiling for its moving threshold
_TRIM_THRESHOLD = 1 << 30


def _keep_freed_memory() -> None:
    """Let this process reuse the memory its numpy temporaries free (glibc only; elsewhere
    nothing changes). By default glibc gives a freed block of more than 128 KiB (one channel
    plane of a 256 x 256 image is 512 KiB) back to the system and maps fresh, zeroed pages
    for the next one: a 256 x 256 comparison then spends about a third of its arithmetic's
    time in page faults (measured: 7500 faults, 3400 with this). A ``validate compare``
    process is short-lived, so keeping what it freed until it exits costs nothing. Only for
    that process (``args.whole_process``): not when ``main`` is called in a process that lives
    on (pytest, a tool), nor in the library."""
    try:
        import ctypes

        mallopt = ctypes.CDLL(None).mallopt
    except (AttributeError, OSError, TypeError):  # not glibc (macOS, Windows, ...)
        return
    mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD)
    mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD)


def cmd_compare(args: argparse.Namespace) -> int:
    from validate.errors import ComparisonError, ImageError, ImageMismatchError
    from validate.judge import imagecompare as ic

    if getattr(args, "whole_process", False):
        _keep_freed_memory()

    console = LazyConsole()  # stderr: rich is imported only if something goes there

    def refuse(code: int, message: str, **extra: object) -> int:
        """Exit 3 / 4: one message on stderr (and a JSON document with --json)."""
        if args.json:
            from validate.jsonio import dumps

            print(dumps({"verdict": "mismatch" if code == COMPARE_EXIT_MISMATCH else "error",
                         "exit_code": code, "reasons": [message], **extra}))
        console.print(f"[red]error:[/] {esc(message)}")
        return code

    png_values: ic.PngValues = "code" if args.idiff else "linear"
    peak = args.peak if args.peak is not None else (1.0 if args.idiff else None)
    use_stored_mask = not (args.no_mask or args.idiff)
    if args.heatmap and Path(args.heatmap).suffix.lower() != ".png":
        return refuse(COMPARE_EXIT_UNREADABLE, f"--heatmap {args.heatmap}: the heat map is a "
                      "PNG: give a path ending in .png")
    if args.heatmap and args.heatmap_metric == "flip" and args.no_flip:
        return refuse(COMPARE_EXIT_UNREADABLE, "--heatmap-metric flip draws the FLIP map, "
                      "which --no-flip turns off")
    try:
        thresholds = ic.Thresholds(
            fail=args.fail, fail_relative=args.fail_relative, fail_percent=args.fail_percent,
            hard_fail=args.hard_fail, allow_failures=args.allow_failures, warn=args.warn,
            warn_relative=args.warn_relative, warn_percent=args.warn_percent,
            hard_warn=args.hard_warn)
        # OpenEXR's binding prints a damaged file's warnings on stdout: kept out of --json's
        # document, and said with the error they explain (--json only: the capture swaps
        # file descriptors, a few milliseconds the plain report does not need to spend)
        import contextlib

        from validate.scene import imageio

        capture = imageio.stdout_captured() if args.json else contextlib.nullcontext([])
        with capture as said:
            try:
                reference = ic.load_image(args.reference, png_values)
                test = ic.load_image(args.test, png_values)
                mask = (ic.load_mask(args.mask, reference.size, reference.origin)
                        if args.mask else None)
            except ImageError as err:
                detail = "; ".join(line.strip() for line in said if line.strip())
                if detail and type(err) is ImageError:
                    raise ImageError(err.path, f"{err.message} (OpenEXR: {detail})") from None
                raise
        result = ic.compare_images(
            reference, test, mask=mask,
            mask_source=f"mask image {args.mask}" if args.mask else None,
            use_stored_mask=use_stored_mask, thresholds=thresholds, flip_ppd=args.ppd,
            with_flip=_wants_flip(args), with_hdr_flip=not args.no_hdr_flip, peak=peak)
    except ImageMismatchError as err:
        return refuse(COMPARE_EXIT_MISMATCH, str(err))
    except ImageError as err:
        return refuse(COMPARE_EXIT_UNREADABLE, f"cannot read {err}")
    except ComparisonError as err:
        return refuse(COMPARE_EXIT_UNREADABLE, str(err))
    if args.idiff and args.peak is None:  # the peak is idiff's 1, not one the user gave
        from dataclasses import replace

        result = replace(result, psnr_peak_source="idiff")
    code = COMPARE_EXIT[result.verdict]
    if args.heatmap:
        try:
            imageio.write_png(args.heatmap, ic.heatmap(result, args.heatmap_metric))
        except (ComparisonError, ImageError, OSError) as err:
            if code != COMPARE_EXIT["fail"]:
                return refuse(COMPARE_EXIT_UNREADABLE, f"heatmap {args.heatmap}: {err}")
            # the comparison failed (non-finite values leave no FLIP map, say): that verdict
            # is the answer, the missing heat map a note beside it
            console.print(f"[yellow]warning:[/] no heatmap written to {esc(args.heatmap)}: "
                          f"{esc(err)}")
            args.heatmap = None
    if args.json:
        from validate.jsonio import dumps

        doc = result.to_dict()
        doc["exit_code"] = code
        if args.heatmap:
            doc["heatmap"] = {"path": args.heatmap, "metric": args.heatmap_metric}
        print(dumps(doc))
    else:
        _print_comparison(result, code)
        if args.heatmap:
            console.print(f"wrote {esc(args.heatmap)} ({args.heatmap_metric} error)")
    return code


def _wants_flip(args: argparse.Namespace) -> bool:
    """FLIP runs only when asked for (``--flip``, or a FLIP heatmap): it costs more than every
    other metric together, and no threshold reads it (the verdict is the same without it)."""
    return (args.flip or args.heatmap_metric == "flip") and not args.no_flip


def _nonneg_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value >= 0:  # also rejects NaN
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def _percent(text: str) -> float:
    value = _nonneg_float(text)
    if value > 100:
        raise argparse.ArgumentTypeError(f"a percentage is in [0, 100], got {text}")
    return value


def _positive_float(text: str) -> float:
    value = _nonneg_float(text)
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def add_parser(sub: Any) -> None:
    from validate.judge.imagecompare import DEFAULT_THRESHOLD

    p = sub.add_parser(
        "compare", help="compare two images (EXR, PFM or PNG): metrics, idiff-like thresholds",
        description="Compare TEST against REFERENCE (EXR or PFM linear, or PNG sRGB, any combination): "
                    "RMSE, PSNR, rel_mae, max_rel, relMSE, max abs error, mean luminance "
                    "difference, SSIM; with --flip also FLIP (LDR; HDR when an input is EXR or PFM). "
                    "A pixel fails "
                    "when a channel is over --fail absolutely AND over --fail-relative "
                    "relatively (DESIGN.md's relative error). Exit status: 0 pass, 1 warn, "
                    "2 fail, 3 size or channel mismatch, 4 unreadable input or bad arguments.")
    p.add_argument("reference", metavar="REFERENCE", help="the reference image (.exr, .pfm or .png)")
    p.add_argument("test", metavar="TEST", help="the image under test (.exr, .pfm or .png)")
    g = p.add_argument_group("thresholds (idiff semantics; over the mask)")
    g.add_argument("--fail", type=_nonneg_float, default=DEFAULT_THRESHOLD, metavar="A",
                   help=f"absolute difference a failing channel exceeds (default {DEFAULT_THRESHOLD:g})")
    g.add_argument("--fail-relative", type=_nonneg_float, default=0.0, metavar="R",
                   help="relative error a failing channel also exceeds (default 0)")
    g.add_argument("--fail-percent", type=_percent, default=0.0, metavar="P",
                   help="allow this percentage of masked pixels to fail (default 0)")
    g.add_argument("--hard-fail", type=_nonneg_float, default=float("inf"), metavar="H",
                   help="fail if any channel differs by more than H (default inf)")
    g.add_argument("--allow-failures", type=nonneg_int, default=0, metavar="N",
                   help="allow this many pixels to fail by any amount (default 0)")
    g.add_argument("--warn", type=_nonneg_float, default=DEFAULT_THRESHOLD, metavar="A",
                   help=f"absolute warning threshold (default {DEFAULT_THRESHOLD:g})")
    g.add_argument("--warn-relative", type=_nonneg_float, default=0.0, metavar="R",
                   help="relative warning threshold (default 0)")
    g.add_argument("--warn-percent", type=_percent, default=0.0, metavar="P",
                   help="allow this percentage of masked pixels over the warn thresholds")
    g.add_argument("--hard-warn", type=_nonneg_float, default=float("inf"), metavar="H",
                   help="warn if any channel differs by more than H (default inf)")
    g = p.add_argument_group("mask")
    m = g.add_mutually_exclusive_group()
    m.add_argument("--mask", metavar="IMAGE",
                   help="compare only where this image is set (PNG first channel > 50%%, EXR "
                        "channel interior/Y/R/A or PFM first channel > 0.5); default: the 'interior' channel stored "
                        "in EXRs from validate render/run, else every pixel")
    m.add_argument("--no-mask", action="store_true",
                   help="ignore stored interior masks and compare every pixel")
    g = p.add_argument_group("conventions (docs/compare.md: where they differ from idiff's)")
    g.add_argument("--peak", type=_positive_float, default=None, metavar="P",
                   help="PSNR's peak value (default: the reference's maximum, DESIGN.md; "
                        "idiff uses 1)")
    g.add_argument("--idiff", action="store_true",
                   help="idiff-compatible: PNGs compared in code values / max code instead of "
                        "linear light, PSNR peak 1 (unless --peak), every pixel (no stored "
                        "mask unless --mask)")
    g = p.add_argument_group("output")
    g.add_argument("--json", action="store_true",
                   help="print one JSON document (no NaN or Infinity: null + a reason)")
    g.add_argument("--heatmap", metavar="OUT.png",
                   help="write a false-colour error image with a legend")
    g.add_argument("--heatmap-metric", choices=("relative", "absolute", "flip"),
                   default="relative", help="what the heatmap shows (default relative)")
    g.add_argument("--ppd", type=_positive_float, default=None, metavar="PPD",
                   help="FLIP's pixels per degree of visual angle (default 67: 0.7 m from a "
                        "0.7 m wide 4K monitor)")
    f = g.add_mutually_exclusive_group()
    f.add_argument("--flip", action="store_true",
                   help="also compute FLIP: LDR-FLIP of the display encodings and, when an input "
                        "is EXR or PFM, HDR-FLIP (not by default: no threshold reads it, and it costs "
                        "more than the other metrics together; --heatmap-metric flip implies it)")
    f.add_argument("--no-flip", action="store_true",
                   help="skip FLIP (LDR and HDR), even for --heatmap-metric flip (the default "
                        "without --flip)")
    g.add_argument("--no-hdr-flip", action="store_true",
                   help="with --flip, skip HDR-FLIP, the slowest metric: one LDR-FLIP per "
                        "exposure stop, and a black background widens the exposure range to ~25 "
                        "stops")
    # library_log False: nothing compare imports logs (validate.reference does), so main need
    # not import logging (tests/test_cli_compare.py checks what a comparison imports);
    # exit_at_once: it leaves nothing open, so its process may skip the interpreter's teardown
    p.set_defaults(func=cmd_compare, library_log=False, exit_at_once=True)



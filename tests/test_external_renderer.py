"""``--renderer-cmd``: the pass document (docs/scene-json.md), the example ray caster
(examples/external/raycast.py) through the suite, and every way a command can go wrong."""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from validate.cli.main import main
from validate.errors import ExternalRendererError
from validate.external import run_pass
from validate.reference.sources import DirectReferences
from validate.renderers import ExternalCommand
from validate.runner import RunSettings, run_scene
from validate.scene.documents import SCHEMA_VERSION, pass_document
from validate.scene.loader import load_scene
from validate.scene.passes import model_passes

pytestmark = pytest.mark.usefixtures("gl_context", "mitsuba_variant")

ROOT = Path(__file__).resolve().parent.parent
RAYCAST_DIR = ROOT / "examples" / "external"
RAYCAST = f"{sys.executable} {RAYCAST_DIR / 'raycast.py'} {{scene}} {{out}}"

SCENE = """
name = "two_lights_plane"
[render]
width = 24
height = 16
ssaa = 2
[camera]
position = [0.0, 2.0, 2.5]
target = [0.0, 0.0, 0.0]
fov = 50.0
[[lights]]
type = "point"
position = [0.3, 1.0, 0.2]
intensity = 2.0
[[lights]]
type = "spot"
position = [-0.5, 1.5, 0.0]
target = [0.0, 0.0, 0.0]
intensity = 5.0
cutoff_angle = 30.0
beam_width = 20.0
[[lights]]
type = "ambient"
radiance = 0.25
[materials.m]
ka = 0.4
kd = [0.8, 0.5, 0.3]
ks = 0.3
shininess = 20.0
[[objects]]
shape = "plane"
material = "m"
scale = 3.0
"""


def test_pass_document_is_versioned_and_holds_only_its_light(make_scene) -> None:  # type: ignore[no-untyped-def]
    scene = make_scene(SCENE)
    passes = {p.name: p for p in model_passes(scene)}
    doc = json.loads(json.dumps(pass_document(scene, passes["light[1]"])))
    assert doc["schema"] == "rt_validate.pass" and doc["version"] == SCHEMA_VERSION == 1
    assert [light["type"] for light in doc["lights"]] == ["spot"]
    spot = doc["lights"][0]
    axis = np.array([0.5, -1.5, 0.0]) / np.linalg.norm([0.5, -1.5, 0.0])
    np.testing.assert_allclose(spot["axis_world"], axis, rtol=1e-12)
    assert doc["ambient_radiance"] is None and doc["terms"]["lights"]
    amb = pass_document(scene, passes["ambient"])
    assert amb["lights"] == [] and amb["ambient_radiance"] == [0.25, 0.25, 0.25]
    world = np.array(doc["objects"][0]["world_from_object"])
    np.testing.assert_allclose(world[:3, :3], 3.0 * np.eye(3))  # scale 3, row-major
    assert doc["materials"]["m"]["specular_norm"] == pytest.approx(1.0 / np.pi)
    cam = doc["camera"]
    assert cam["tan_half_fov_y"] == pytest.approx(cam["tan_half_fov_x"] * 16 / 24)



def test_pass_document_says_what_geometry_the_reference_renders(make_scene) -> None:  # type: ignore[no-untyped-def]
    """Found by a probe: a sphere's document held only its mesh, so a program tracing spheres
    analytically could not tell a scene judged against Mitsuba's analytic sphere (where it
    agrees to 5e-7) from one judged against the mesh (where it fails by its tessellation
    error, rel_mae 4e-4), nor the sphere's radius but from the mesh's vertices."""
    text = SCENE.replace('shape = "plane"', 'shape = "sphere"\nradius = 0.7\n'
                         'reference_geometry = "analytic"\nsegments = 8\nrings = 4')
    text = text.replace("scale = 3.0", "scale = 2.0")
    text += '[[objects]]\nshape = "plane"\nmaterial = "m"\nposition = [0.0, -2.0, 0.0]\n'
    for scene_text, geometry in ((text, "analytic"),
                                 (text.replace('reference_geometry = "analytic"', ""), "mesh")):
        scene = make_scene(scene_text)
        doc = json.loads(json.dumps(pass_document(scene, model_passes(scene)[0])))
        sphere, plane = doc["objects"]
        assert sphere["reference_geometry"] == geometry and sphere["radius"] == 0.7
        assert plane["reference_geometry"] == "mesh" and plane["radius"] is None

def test_example_ray_caster_passes_through_the_suite(make_scene) -> None:  # type: ignore[no-untyped-def]
    scene = make_scene(SCENE)
    r = run_scene(scene, RunSettings(timing_frames=0, deviations=False,
                                     renderer=ExternalCommand(RAYCAST)), DirectReferences())
    assert r.status == "pass", (r.verdict.reasons, r.error)
    assert set(r.passes) == {"light[0]", "light[1]", "ambient"}


def _raycast_wrapper(tmp_path: Path, name: str, body: str) -> str:
    """A command running the example ray caster with ``--pfm``, after ``body`` (Python, with
    ``raycast``, ``struct`` and ``np`` imported) patched it."""
    wrapper = tmp_path / f"{name}.py"
    wrapper.write_text(f"import struct, sys\nimport numpy as np\n"
                       f"sys.path.insert(0, {str(RAYCAST_DIR)!r})\nimport raycast\n{body}\n"
                       "raycast.main(*sys.argv[1:], pfm=True)\n")
    return f"{sys.executable} {wrapper} {{scene}} {{out}}"


PFM_BIG_ENDIAN = "raycast.PFM_BYTE_ORDER = '>'"
PFM_TOP_ROW_FIRST = (  # a writer that forgot PFM's bottom-up row order
    "def top_first(path, rgb):\n"
    "    h, w, _ = rgb.shape\n"
    "    with open(path, 'wb') as f:\n"
    "        f.write(b'PF\\n%d %d\\n-1\\n' % (w, h))\n"
    "        f.write(np.ascontiguousarray(rgb, '<f4').tobytes())\n"
    "raycast.write_pfm = top_first")


@pytest.mark.parametrize("byte_order", ["little-endian", "big-endian"])
def test_example_ray_caster_writing_pfm_passes_through_the_suite(byte_order: str, make_scene,  # type: ignore[no-untyped-def]
                                                                  tmp_path: Path) -> None:
    # a renderer without an EXR library: PFM written with struct alone (examples/external/)
    command = (f"{sys.executable} {RAYCAST_DIR / 'raycast.py'} --pfm {{scene}} {{out}}"
               if byte_order == "little-endian"
               else _raycast_wrapper(tmp_path, "big", PFM_BIG_ENDIAN))
    scene = make_scene(SCENE)
    r = run_scene(scene, RunSettings(timing_frames=0, deviations=False,
                                     renderer=ExternalCommand(command)), DirectReferences())
    assert r.status == "pass", (r.verdict.reasons, r.error)
    assert set(r.passes) == {"light[0]", "light[1]", "ambient"}


def test_pfm_passes_equal_the_exr_passes_bit_for_bit(make_scene, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    # the rows bottom-up and either byte order read back as the EXR of the same floats
    scene = make_scene(SCENE)
    little = f"{sys.executable} {RAYCAST_DIR / 'raycast.py'} --pfm {{scene}} {{out}}"
    big = _raycast_wrapper(tmp_path, "big", PFM_BIG_ENDIAN)
    flipped = _raycast_wrapper(tmp_path, "flipped", PFM_TOP_ROW_FIRST)
    for spec in model_passes(scene):
        exr = run_pass(RAYCAST, scene, spec)
        assert exr.std() > 0 and not np.array_equal(exr, exr[::-1])  # rows tell apart
        for command in (little, big):
            np.testing.assert_array_equal(run_pass(command, scene, spec), exr)
        np.testing.assert_array_equal(run_pass(flipped, scene, spec), exr[::-1])


def test_a_pfm_written_top_row_first_fails_the_scene(make_scene, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    # PFM's rows go from the bottom up: a writer storing the top row first renders the scene
    # upside down, which must fail, never pass
    scene = make_scene(SCENE)
    command = _raycast_wrapper(tmp_path, "flipped", PFM_TOP_ROW_FIRST)
    r = run_scene(scene, RunSettings(timing_frames=0, deviations=False,
                                     renderer=ExternalCommand(command)), DirectReferences())
    assert r.status == "fail", (r.verdict.reasons, r.error)


def _write_pfm(path: Path, magic: bytes, scale: str, rows_bottom_up: np.ndarray) -> None:
    order = "<f4" if scale.startswith("-") else ">f4"
    h, w = rows_bottom_up.shape[:2]
    path.write_bytes(magic + b"\n%d %d\n" % (w, h) + scale.encode() + b"\n"
                     + np.ascontiguousarray(rows_bottom_up, order).tobytes())


@pytest.mark.parametrize(("magic", "scale", "factor"), [(b"Pf", "-1", 1.0), (b"Pf", "1.0", 1.0),
                                                       (b"PF", "-4", 4.0), (b"Pf", "0.5", 0.5)])
def test_a_grey_pfm_is_grey_and_its_scale_multiplies(magic: bytes, scale: str, factor: float,
                                                    make_scene, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    # "Pf" is broadcast to RGB as an EXR's lone Y channel is; |scale| multiplies the values, as
    # pbrt's and Mitsuba's PFM readers do (docs/scene-json.md)
    channels = 1 if magic == b"Pf" else 3
    top_first = np.arange(16 * 24 * channels, dtype=np.float32).reshape(16, 24, channels) / 64
    source = tmp_path / "image.pfm"
    _write_pfm(source, magic, scale, top_first[::-1])
    command = (f"{sys.executable} -c \"import shutil, sys; shutil.copy({str(source)!r}, "
               "sys.argv[1])\" {out} {scene}")
    scene = make_scene(SCENE)
    rgb = run_pass(command, scene, model_passes(scene)[0])
    np.testing.assert_array_equal(rgb, np.broadcast_to(top_first * np.float32(factor),
                                                       (16, 24, 3)))


def test_non_finite_pfm_values_are_judged_as_an_exrs(make_scene, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    # NaN and Inf are read as they are, and fail the scene with the EXR path's reasons
    patch = ("def spoil(rgb):\n    rgb = rgb.copy(); rgb[3, 5, 1] = np.nan; rgb[7, 2, 0] = np.inf\n"
             "    return rgb\n"
             "write_pfm, write_exr = raycast.write_pfm, raycast.write_exr\n"
             "raycast.write_pfm = lambda path, rgb: write_pfm(path, spoil(rgb))\n"
             "raycast.write_exr = lambda path, rgb: write_exr(path, spoil(rgb))\n"
             "if '--exr' in sys.argv:\n"
             "    sys.argv.remove('--exr'); raycast.main(*sys.argv[1:]); sys.exit()")
    pfm = _raycast_wrapper(tmp_path, "spoilt", patch)
    scene = make_scene(SCENE)
    spec = model_passes(scene)[0]
    image = run_pass(pfm, scene, spec)
    assert np.isnan(image[3, 5, 1]) and np.isposinf(image[7, 2, 0])
    results = [run_scene(scene, RunSettings(timing_frames=0, deviations=False,
                                            renderer=ExternalCommand(command)),
                         DirectReferences())
               for command in (pfm, pfm.replace(" {scene}", " --exr {scene}"))]
    assert [r.status for r in results] == ["fail", "fail"]
    assert results[0].verdict.reasons == results[1].verdict.reasons
    assert any("non-finite" in reason for reason in results[0].verdict.reasons)


def test_example_ray_caster_says_not_applicable_for_a_sphere(make_scene) -> None:  # type: ignore[no-untyped-def]
    scene = make_scene(SCENE.replace('shape = "plane"', 'shape = "sphere"'))
    r = run_scene(scene, RunSettings(timing_frames=0, deviations=False,
                                     renderer=ExternalCommand(RAYCAST)), DirectReferences())
    assert r.status == "not_applicable"
    assert "triangles (at most 64)" in r.not_applicable


def _pfm_writer(content: str) -> str:
    """A command writing the bytes of the Python expression ``content`` to {out}."""
    return (f"{sys.executable} -c \"import sys; open(sys.argv[1], 'wb').write({content})\" "
            "{out} {scene}")


BAD_COMMANDS = {  # what the command does -> what the error must say
    "garbage": (f"{sys.executable} -c \"import sys; open(sys.argv[1], 'w').write('garbage')\" "
                "{out} {scene}", "wrote an unreadable image"),
    "nothing": (f"{sys.executable} -c pass {{scene}} {{out}}", "wrote nothing"),
    "crash": (f"{sys.executable} -c \"import sys; sys.exit('boom: ' + sys.argv[1][-9:])\" "
              "{scene} {out}", "exited with status 1; its stderr ends:\n    boom: pass.json"),
    "timeout": (f"{sys.executable} -c \"import time; time.sleep(30)\" {{out}} {{scene}}",
                "timed out after 0.5 s"),
    "missing": ("/nonexistent/renderer {scene} {out}", "program '/nonexistent/renderer' not found"),
    "not a program": (f"{Path(__file__).resolve().parent / '__init__.py'} {{scene}} {{out}}",
                      "is not executable"),


    "shifted window": (f"{sys.executable} -c \"import sys, numpy as np, OpenEXR; "
                       "OpenEXR.File({'dataWindow': ((2, 1), (25, 16)), 'displayWindow': "
                       "((0, 0), (23, 15))}, {'R': np.zeros((16, 24), np.float32), 'G': "
                       "np.zeros((16, 24), np.float32), 'B': np.zeros((16, 24), np.float32)})"
                       ".write(sys.argv[1])\" {out} {scene}",
                       "data window starts at pixel (2, 1), not at (0, 0)"),
    "wrong size": (f"{sys.executable} -c \"import sys, numpy as np; "
                   "from validate.scene.imageio import write_exr; "
                   "write_exr(sys.argv[1], np.zeros((2, 3, 3)))\" {out} {scene}",
                   "wrote an image of shape (2, 3, 3), the film is (16, 24, 3)"),
    "uint channels": (f"{sys.executable} -c \"import sys, numpy as np, OpenEXR; "
                      "z = np.zeros((16, 24), np.uint32); "
                      "OpenEXR.File({}, {c: z for c in 'RGB'}).write(sys.argv[1])\" "
                      "{out} {scene}", "wrote integer (UINT) channels B, G, R"),
    "multi-part": (f"{sys.executable} -c \"import sys, numpy as np, OpenEXR; "
                   "z = np.zeros((16, 24), np.float32); "
                   "OpenEXR.File([OpenEXR.Part({}, {c: z + 0.25 for c in 'RGB'}, 'aov'), "
                   "OpenEXR.Part({}, {c: z for c in 'RGB'}, 'beauty')]).write(sys.argv[1])\" "
                   "{out} {scene}",  # read as its first part, the AOV, without a word
                   "multi-part EXR (2 parts: 'aov' (B, G, R); 'beauty' (B, G, R))"),
    # PFM: the same errors, each naming the scene, the pass and the command
    "pfm truncated header": (_pfm_writer("b'PF' + chr(10).encode() + b'24 16'"),
                             "wrote an unreadable PFM to {out}: truncated PFM header: the file "
                             "ends within it, after 'PF 24 16'"),
    "pfm bad scale": (_pfm_writer("b'PF 24 16 0 ' + bytes(24 * 16 * 12)"),
                      "wrote an unreadable PFM to {out}: malformed PFM header: scale '0' is not "
                      "a finite non-zero number"),
    "pfm bad width": (_pfm_writer("b'PF 24.0 16 -1 ' + bytes(24 * 16 * 12)"),
                      "malformed PFM header: width '24.0' is not a positive integer"),
    "pfm bad magic": (_pfm_writer("b'PF4 24 16 -1 ' + bytes(24 * 16 * 16)"),
                      "malformed PFM header: magic 'PF4' is not 'PF' or 'Pf' followed by "
                      "whitespace"),
    "pfm short data": (_pfm_writer("b'PF 24 16 -1 ' + bytes(24 * 15 * 12)"),
                       "PFM pixel data is 4320 bytes, a 24 x 16 RGB PFM holds 4608 (24 x 16 x 3 "
                       "float32): truncated"),
    "pfm long data": (_pfm_writer("b'Pf 24 16 -1 ' + bytes(24 * 16 * 12)"),  # RGB data, grey header
                      "PFM pixel data is 4608 bytes, a 24 x 16 grey PFM holds 1536 (24 x 16 x 1 "
                      "float32): trailing data after the pixels"),
    "pfm wrong size": (_pfm_writer("b'PF 16 24 -1 ' + bytes(24 * 16 * 12)"),  # width, height swapped
                       "wrote an image of shape (24, 16, 3), the film is (16, 24, 3)"),
    "escape sequences": (f"{sys.executable} -c \"import sys; "
                         "sys.stderr.write(chr(27) + '[2J' + 'cleared'); sys.exit(1)\" "
                         "{out} {scene}", "\\x1b[2Jcleared"),
}
BAD_PROGRAMS = {  # file content (made executable) -> what the error must say
    "no #! line": (b"echo render\n", "cannot start: Exec format error"),
    "missing #! interpreter": (b"#!/nonexistent/interpreter\n", "cannot start: the interpreter "
                               "on its #! line was not found"),
}


@pytest.mark.parametrize("case", sorted(BAD_COMMANDS))
def test_failing_command_is_an_error_naming_the_pass_and_the_command(case: str,
                                                                     make_scene) -> None:  # type: ignore[no-untyped-def]
    command, message = BAD_COMMANDS[case]
    scene = make_scene(SCENE)
    spec = model_passes(scene)[0]
    with pytest.raises(ExternalRendererError) as err:
        run_pass(command, scene, spec, timeout_s=0.5 if case == "timeout" else 30.0)
    text = str(err.value)
    assert f"pass {spec.name}: --renderer-cmd {command!r}" in text
    assert message in text


def test_cli_garbage_command_exits_2_without_a_report(make_scene, tmp_path: Path,  # type: ignore[no-untyped-def]
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    scene = make_scene(SCENE)
    out = tmp_path / "out"
    code = main(["run", scene.file, "--renderer-cmd", BAD_COMMANDS["garbage"][0],
                 "--out", str(out), "--no-sweeps", "--no-cache", "-q"])
    err = capsys.readouterr().err
    assert code == 2
    assert "pass light[0]" in err and "unreadable image" in err and "Traceback" not in err
    assert "rt-validate-pass-" not in err  # not the temporary file's path, gone by now
    assert not out.exists()


def test_cli_refuses_a_command_without_out_placeholder(make_scene, tmp_path: Path,  # type: ignore[no-untyped-def]
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    scene = make_scene(SCENE)
    code = main(["run", scene.file, "--renderer-cmd", "render {scene}",
                 "--out", str(tmp_path / "o"), "--no-sweeps", "--no-cache", "-q"])
    assert code == 2 and "has no {out} placeholder" in capsys.readouterr().err


def test_a_timed_out_command_takes_the_processes_it_started_down_with_it(
        make_scene, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    # A wrapper that starts the real renderer and waits: past the timeout both must end, or the
    # renderer runs on after the suite gave up on it (the grandchild closes its copies of the
    # output pipes, so that only the kill, not the wait for them, can end it)
    pid_file = tmp_path / "renderer.pid"
    child = ("import os, sys, time; os.close(1); os.close(2); "
             f"open({str(pid_file)!r}, 'w').write(str(os.getpid())); time.sleep(60)")
    wrapper = (f"import subprocess, sys; subprocess.run([sys.executable, '-c', {child!r}])")
    command = f"{sys.executable} -c {shlex.quote(wrapper)} {{out}} {{scene}}"
    scene = make_scene(SCENE)
    with pytest.raises(ExternalRendererError, match="timed out after 2 s"):
        run_pass(command, scene, model_passes(scene)[0], timeout_s=2.0)
    pid = int(pid_file.read_text())
    for _ in range(100):  # the killed process is reaped by init: give it up to 5 s
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.05)
    os.kill(pid, signal.SIGKILL)
    pytest.fail(f"the command's own child {pid} was still running after the timeout")


def test_a_run_where_no_scene_applies_says_so(make_scene, tmp_path: Path,  # type: ignore[no-untyped-def]
                                              capsys: pytest.CaptureFixture[str]) -> None:
    # a renderer that supports nothing (exit 3 for every pass): not applicable changes no exit
    # status, but the summary must not read as a plain pass
    scene = make_scene(SCENE)
    command = (f"{sys.executable} -c \"import sys; sys.stderr.write('planes only'); "
               "sys.exit(3)\" {scene} {out}")
    code = main(["run", scene.file, "--renderer-cmd", command, "--out", str(tmp_path / "out"),
                 "--no-sweeps", "--no-cache"])
    captured = capsys.readouterr()
    text = " ".join((captured.out + captured.err).split())  # (rich may wrap the lines)
    assert code == 0
    assert "warning: no scene was judged: all 1 are not applicable" in text
    assert "planes only" in text


def test_a_process_left_holding_the_output_does_not_hold_up_the_run(
        make_scene, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    # the renderer starts a helper in a session of its own (out of the group the timeout
    # kills) that keeps the renderer's stdout and stderr open, writes its image and exits 0:
    # the pass is done then, not when the helper ends, and never reported as timed out
    pid_file = tmp_path / "helper.pid"
    helper = f"import os, time; open({str(pid_file)!r}, 'w').write(str(os.getpid())); time.sleep(60)"
    renderer = ("import subprocess, sys, numpy as np; "
                f"subprocess.Popen([sys.executable, '-c', {helper!r}], start_new_session=True); "
                "from validate.scene.imageio import write_exr; "
                "write_exr(sys.argv[1], np.zeros((16, 24, 3)))")
    command = f"{sys.executable} -c {shlex.quote(renderer)} {{out}} {{scene}}"
    scene = make_scene(SCENE)
    start = time.monotonic()
    try:
        rgb = run_pass(command, scene, model_passes(scene)[0], timeout_s=20.0)
        assert rgb.shape == (16, 24, 3)
        assert time.monotonic() - start < 15.0
    finally:
        for _ in range(100):
            if pid_file.exists() and pid_file.read_text():
                os.kill(int(pid_file.read_text()), signal.SIGKILL)
                break
            time.sleep(0.05)


def test_a_command_that_prints_a_lot_keeps_only_the_end_of_its_stderr(make_scene) -> None:  # type: ignore[no-untyped-def]
    command = (f"{sys.executable} -c \"import sys; sys.stdout.write('x' * 50_000_000); "
               "sys.stderr.write('y' * 1_000_000 + chr(10) + 'the real error'); sys.exit(1)\" {out} {scene}")
    scene = make_scene(SCENE)
    with pytest.raises(ExternalRendererError) as err:
        run_pass(command, scene, model_passes(scene)[0])
    text = str(err.value)
    assert text.endswith("the real error") and len(text) < 70_000


@pytest.mark.parametrize("case", sorted(BAD_PROGRAMS))
def test_a_program_that_cannot_start_is_an_error_naming_it(case: str, make_scene,  # type: ignore[no-untyped-def]
                                                           tmp_path: Path) -> None:
    # not an internal error of the scene (the run would go on, and write a report)
    content, message = BAD_PROGRAMS[case]
    program = tmp_path / "render.sh"
    program.write_bytes(content)
    program.chmod(0o755)
    scene = make_scene(SCENE)
    with pytest.raises(ExternalRendererError, match=message):
        run_pass(f"{program} {{scene}} {{out}}", scene, model_passes(scene)[0])


@pytest.mark.parametrize("option", ["--renderer-cmd", "--shader", "--vertex"])
def test_cli_refuses_an_empty_renderer_option(option: str, make_scene, tmp_path: Path,  # type: ignore[no-untyped-def]
                                              capsys: pytest.CaptureFixture[str]) -> None:
    # --renderer-cmd "$UNSET" must not validate rt_shading's own renderer in its place
    scene = make_scene(SCENE)
    out = tmp_path / "out"
    code = main(["run", scene.file, f"{option}=", "--out", str(out), "--no-sweeps",
                 "--no-cache", "-q"])
    assert code == 2 and f"{option} is empty" in capsys.readouterr().err


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf"])
def test_cli_refuses_a_renderer_timeout_that_is_no_time_limit(value: str, tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]
                                                              ) -> None:
    # 0 and below timed every pass out at once; NaN and inf were an internal error per scene
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_:
        main(["run", "--renderer-cmd", RAYCAST, f"--renderer-timeout={value}",
              "--out", str(out), "--no-sweeps", "--no-cache", "-q"])
    assert exit_.value.code == 2
    assert "argument --renderer-timeout: must be a finite number" in capsys.readouterr().err
    assert not out.exists()



def test_a_command_without_the_scene_placeholder_is_refused(make_scene) -> None:  # type: ignore[no-untyped-def]
    # every pass would get the same image: the program is never told which pass it renders
    scene = make_scene(SCENE)
    with pytest.raises(ExternalRendererError, match=r"has no \{scene\} placeholder"):
        run_pass(f"{sys.executable} render.py {{out}}", scene, model_passes(scene)[0])


@pytest.mark.parametrize(("scene", "gap"), [("point_plane_red", 1e-3), ("point_plane_red", 1e-2),
                                            ("cube_point_phong", 1e-3),
                                            ("directional_plane_tilted", 1e-2)])
def test_holes_between_triangles_are_diagnosed(scene: str, gap: float, tmp_path: Path) -> None:
    """The example ray caster with its edge test short of the edges (barycentrics must clear
    them by ``gap``): rays near every triangle edge miss, black samples where the reference
    is lit on pixels both renderers cover. The run fails with ``holes`` first."""
    wrapper = tmp_path / "holes.py"
    wrapper.write_text(f"import sys\nsys.path.insert(0, {str(RAYCAST_DIR)!r})\nimport raycast\n"
                       f"raycast.EDGE_EPS = {-gap!r}\nraycast.main(*sys.argv[1:])\n")
    text = (ROOT / "reference_scenes" / f"{scene}.toml").read_text()
    text = re.sub(r"(?m)^(width|height) = \d+", r"\1 = 64", text)
    (tmp_path / f"{scene}.toml").write_text(text)
    command = f"{sys.executable} {wrapper} {{scene}} {{out}}"
    r = run_scene(load_scene(tmp_path / f"{scene}.toml"),
                  RunSettings(timing_frames=0, deviations=False,
                              renderer=ExternalCommand(command)), DirectReferences())
    assert r.status == "fail", r.error
    first = r.diagnosis[0] if r.diagnosis else {}
    assert first.get("bug") == "holes", [d["summary"] for d in r.diagnosis]
    assert first["residual"] <= 0.1 * first["baseline_residual"]
    assert first["parameters"]["samples_lost"] >= 1

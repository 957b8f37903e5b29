"""The environment keys of the scene format: defaults, six-face input, and every bad value is a
SceneError naming the file and the key."""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import numpy as np
import pytest

from validate.errors import AssetError, SceneError
from validate.scene import imageio
from validate.scene.loader import load_scene

BASE = """
[camera]
position = [0.0, 1.0, 4.0]
target = [0.0, 0.0, 0.0]

[materials.m]
kd = 0.0
kr = 1.0

[[objects]]
shape = "sphere"
material = "m"

[environment]
"""
FACES = ("px", "nx", "py", "ny", "pz", "nz")


def scene_with(tmp_path: Path, environment: str, expect: str = "") -> Path:
    path = tmp_path / "env.toml"
    path.write_text(textwrap.dedent(BASE) + textwrap.dedent(environment)
                    + (f"\n[expect]\n{textwrap.dedent(expect)}" if expect else ""))
    return path


def write_faces(folder: Path, sizes: tuple[int, ...] = (4,) * 6,
                widths: tuple[int, ...] | None = None) -> str:
    folder.mkdir(exist_ok=True)
    for name, n, w in zip(FACES, sizes, widths or sizes, strict=True):
        imageio.write_exr(folder / f"{name}.exr", np.full((n, w, 3), 0.5, np.float32))
    return "faces = [" + ", ".join(f'"{folder.name}/{f}.exr"' for f in FACES) + "]\n"


def test_environment_defaults(tmp_path: Path) -> None:
    imageio.write_exr(tmp_path / "sky.exr", np.full((5, 8, 3), 0.25, np.float32))
    env = load_scene(scene_with(tmp_path, 'map = "sky.exr"')).environment
    assert env is not None and env.map == (tmp_path / "sky.exr").resolve()
    assert (env.faces, env.cube_size, env.scale, env.mipmaps) == (None, 256, 1.0, False)


def test_faces_define_the_cube_size(tmp_path: Path) -> None:
    env = load_scene(scene_with(tmp_path, write_faces(tmp_path / "cube"))).environment
    assert env is not None and env.map is None and env.cube_size == 4
    assert [p.name for p in env.faces or ()] == [f"{f}.exr" for f in FACES]
    env = load_scene(scene_with(tmp_path, write_faces(tmp_path / "cube") + "cube_size = 16"))
    assert env.environment is not None and env.environment.cube_size == 16  # resampled


@pytest.mark.parametrize(("environment", "key", "message"), [
    ("", "environment.map", "is required (or faces)"),
    ('map = "sky.exr"\nfaces = ["a"]', "environment.faces", "must list 6 images"),
    ('map = "sky.exr"\ncube_size = 0', "environment.cube_size", "must be in [1, 4096], got 0"),
    ('map = "sky.exr"\ncube_size = 8192', "environment.cube_size", "must be in [1, 4096]"),
    ('map = "sky.exr"\nscale = -1.0', "environment.scale", "must be >= 0, got -1"),
    ('map = "sky.exr"\nmipmaps = 1', "environment.mipmaps", "must be true or false"),
    ('map = "sky.exr"\nrotation = 90', "environment.rotation", "unknown key"),
    ('map = "missing.exr"', "environment.map", "file not found"),
    ('map = "../sky.exr"', "environment.map", "leaves the scene's folder"),
])
def test_bad_environments_name_the_key(tmp_path: Path, environment: str, key: str,
                                       message: str) -> None:
    imageio.write_exr(tmp_path / "sky.exr", np.full((5, 8, 3), 0.25, np.float32))
    with pytest.raises(SceneError) as err:
        load_scene(scene_with(tmp_path, environment))
    assert f"env.toml: {key}: " in str(err.value) and message in str(err.value), str(err.value)


def test_map_and_faces_are_exclusive(tmp_path: Path) -> None:
    imageio.write_exr(tmp_path / "sky.exr", np.full((5, 8, 3), 0.25, np.float32))
    with pytest.raises(SceneError, match=r"environment.faces: map and faces are exclusive"):
        load_scene(scene_with(tmp_path, 'map = "sky.exr"\n' + write_faces(tmp_path / "cube")))


def test_faces_must_be_square_and_of_one_size(tmp_path: Path) -> None:
    with pytest.raises(AssetError, match=r"environment.faces: face -Y \(ny.exr\) is 8 pixels, "
                                         r"face \+X is 4"):
        load_scene(scene_with(tmp_path, write_faces(tmp_path / "a", (4, 4, 4, 8, 4, 4))))
    with pytest.raises(AssetError, match=r"environment.faces: face \+X \(px.exr\) is not "
                                         r"square: 6x4"):
        load_scene(scene_with(tmp_path, write_faces(tmp_path / "b", (4,) * 6, (6,) * 6)))


def test_negative_radiance_is_rejected(tmp_path: Path) -> None:
    data = np.full((5, 8, 3), 0.25, np.float32)
    data[2, 3, 1] = -1e-4
    imageio.write_exr(tmp_path / "sky.exr", data)
    with pytest.raises(AssetError, match=r"environment.map: 'sky.exr': environment has negative"):
        load_scene(scene_with(tmp_path, 'map = "sky.exr"'))


def test_negative_radiance_error_says_how_many_where_and_why(tmp_path: Path) -> None:
    """The CC0 HDRIs Blender ships are DWAB-compressed: hundreds of dark texels decode a few
    1e-3 below 0 and the bare "has negative radiance values" left the user to find them."""
    data = np.full((5, 8, 3), 0.25, np.float32)
    data[2, 3, 1] = -1e-4
    data[4, 6, 2] = -3e-3
    imageio.write_exr(tmp_path / "sky.exr", data)
    with pytest.raises(AssetError, match=r"'sky.exr': environment has negative radiance values: "
                                         r"2 of 120 texel channels, the lowest -0.003 \(row 4, "
                                         r"column 6, B\); lossy EXR compression .* clamp them"):
        load_scene(scene_with(tmp_path, 'map = "sky.exr"'))



@pytest.mark.parametrize("rows", [1, 2])
def test_latlong_map_needs_three_rows(tmp_path: Path, rows: int) -> None:
    """A 4 x 2 map failed as a 'convention mismatch' (baseline rel_mae 0.34): Mitsuba pads it to
    3 rows. It is refused at load, naming the file, the key and the size."""
    imageio.write_exr(tmp_path / "sky.exr", np.full((rows, 4, 3), 0.25, np.float32))
    with pytest.raises(AssetError, match=rf"environment.map: 'sky.exr': a lat-long map needs at "
                                         rf"least 3 rows .*, got 4x{rows}"):
        load_scene(scene_with(tmp_path, 'map = "sky.exr"'))


@pytest.mark.parametrize("rows", [2, 3, 4])
def test_mitsuba_envmap_rows_from_three_follow_the_convention(mitsuba_variant: str,
                                                              rows: int) -> None:
    """Why 3: Mitsuba's envmap puts row y of an H-row map at v = y / (H - 1) (the CPU
    convention, validate.scene.environments.sample_latlong) from H = 3 on, but a 2-row map's
    bottom row at v = 1/2. A map whose red channel is its row index, read at v = 0.25 and a
    column centre, gives (H - 1) / 4 by the convention."""
    import drjit as dr
    import mitsuba as mi

    from validate.scene import environments

    data = np.zeros((rows, 4, 3), np.float32)
    data[..., 0] = np.arange(rows)[:, None]
    d = environments.direction_from_latlong_uv(np.array([0.375]), np.array([0.25]))
    em = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(data)})
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.wi = mi.Vector3f(*(float(x) for x in -d[0]))  # the envmap is seen along d
    red = float(np.array(em.eval(si)).ravel()[0])
    convention = float(environments.sample_latlong(data, d)[0, 0])
    assert convention == pytest.approx((rows - 1) / 4, abs=1e-12)
    if rows >= 3:
        assert red == pytest.approx(convention, abs=1e-6)
    else:
        assert red == pytest.approx(0.5, abs=1e-6)  # 2 v: the padded third row

@pytest.mark.parametrize(("expect", "key", "message"), [
    ('parallax = "maybe"', "expect.parallax", "must be one of 'absent', 'present', 'report', 'ignore'"),
    ("background_rel_mae = 0", "expect.background_rel_mae", "must be > 0"),
    ('background_max_rel = "big"', "expect.background_max_rel", "must be a number"),
])
def test_environment_expectations(tmp_path: Path, expect: str, key: str, message: str) -> None:
    imageio.write_exr(tmp_path / "sky.exr", np.full((5, 8, 3), 0.25, np.float32))
    ok = load_scene(scene_with(tmp_path, 'map = "sky.exr"', 'parallax = "present"\n'
                               "background_rel_mae = 0.5\nbackground_max_rel = 2.0"))
    assert (ok.expect.parallax, ok.expect.background_rel_mae,
            ok.expect.background_max_rel) == ("present", 0.5, 2.0)
    with pytest.raises(SceneError) as err:
        load_scene(scene_with(tmp_path, 'map = "sky.exr"', expect))
    assert f"{key}: " in str(err.value) and message in str(err.value), str(err.value)


def test_environment_tolerances(tmp_path: Path) -> None:
    from validate.judge import tolerances as compare

    imageio.write_exr(tmp_path / "sky.exr", np.full((5, 8, 3), 0.25, np.float32))
    scene = load_scene(scene_with(tmp_path, 'map = "sky.exr"\nmipmaps = true'))
    reasons = compare.approximations(scene)
    assert any("cube map of 256^2" in r for r in reasons)
    assert any("mipmapped" in r for r in reasons)
    assert compare.scene_tolerance(scene) is None  # an approximation must state its bounds
    bounded = load_scene(scene_with(tmp_path, 'map = "sky.exr"',
                                    "rel_mae = 0.01\nmax_rel = 1.0\nbackground_max_rel = 5.0"))
    bg = compare.background_tolerance(bounded)
    assert bg is not None and (bg.rel_mae, bg.max_rel) == (0.01, 5.0)


def _write_windowed_exr(path: Path, data_window: tuple[int, int, int, int],
                        display_window: tuple[int, int, int, int]) -> None:
    import OpenEXR

    x0, y0, x1, y1 = data_window
    pixels = np.full((y1 - y0 + 1, x1 - x0 + 1), 0.25, np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              "dataWindow": (np.array([x0, y0], np.int32), np.array([x1, y1], np.int32)),
              "displayWindow": (np.array(display_window[:2], np.int32),
                                np.array(display_window[2:], np.int32))}
    with OpenEXR.File(header, {c: pixels.copy() for c in "RGB"}) as f:
        f.write(str(path))


@pytest.mark.parametrize(("data_window", "display_window"), [
    ((4, 2, 11, 5), (0, 0, 15, 8)),    # cropped: the data window inside the display window
    ((-2, -1, 17, 9), (0, 0, 15, 8)),  # overscan: the data window around it
])
def test_exr_map_whose_data_window_is_not_the_display_window_is_refused(
        tmp_path: Path, data_window: tuple[int, int, int, int],
        display_window: tuple[int, int, int, int]) -> None:
    """A cropped EXR (pixels stored only where the picture is not black) was read as the whole
    lat-long map: both renderers used a map that means another one, and the scene passed."""
    _write_windowed_exr(tmp_path / "sky.exr", data_window, display_window)
    with pytest.raises(AssetError, match=r"environment.map: 'sky.exr': EXR data window "
                                         r".* is not its display window \(0, 0\)-\(15, 8\)"):
        load_scene(scene_with(tmp_path, 'map = "sky.exr"'))


def test_png_map_declaring_a_linear_transfer_is_refused(tmp_path: Path) -> None:
    """A PNG with gAMA 1.0 holds linear codes; it was sRGB-decoded all the same (both
    renderers alike, so the scene passed with other radiances than the file states)."""
    import struct
    import zlib

    def chunk(tag: bytes, body: bytes) -> bytes:
        return (struct.pack(">I", len(body)) + tag + body
                + struct.pack(">I", zlib.crc32(tag + body) & 0xFFFFFFFF))

    rows = b"".join(b"\x00" + bytes([100, 50, 25] * 8) for _ in range(5))
    (tmp_path / "sky.png").write_bytes(
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 8, 5, 8, 2, 0, 0, 0))
        + chunk(b"gAMA", struct.pack(">I", 100000)) + chunk(b"IDAT", zlib.compress(rows))
        + chunk(b"IEND", b""))
    with pytest.raises(AssetError, match=r"environment.map: 'sky.png': a colour PNG is decoded "
                                         r"as sRGB, but its gAMA chunk declares gamma 1"):
        load_scene(scene_with(tmp_path, 'map = "sky.png"'))


def test_latlong_map_wider_than_a_gl_texture_is_refused(tmp_path: Path) -> None:
    """A 16385 x 3 map made the raster's lat-long baseline texture invalid (GL_INVALID_VALUE,
    every texelFetch 0): the scene failed as a 'convention mismatch' (baseline rel_mae 1)."""
    imageio.write_exr(tmp_path / "sky.exr", np.full((3, 16385, 3), 0.25, np.float32))
    with pytest.raises(AssetError, match=r"environment.map: 'sky.exr': a lat-long map may have "
                                         r"at most 16384 texels per side .* got 16385x3"):
        load_scene(scene_with(tmp_path, 'map = "sky.exr"'))


@pytest.mark.parametrize(("peak", "scale", "message"), [
    (1e30, "1.0", "radiance up to 1e+30, above the float32-safe limit 1e+15"),
    (1e3, "1e15", "radiance up to 1000 times scale 1e+15 is 1e+18, above the float32-safe"),
])
def test_radiance_beyond_the_float32_safe_limit_is_refused(tmp_path: Path, peak: float,
                                                           scale: str, message: str) -> None:
    """A texel of 1e30 under scale 1e15 overflowed both renderers (the raster clamped 5
    pixels to float32's largest value, the reference held infinities): texels are radiances,
    held to the limit every radiance has."""
    data = np.full((5, 8, 3), 0.25, np.float32)
    data[2, 3] = peak
    imageio.write_exr(tmp_path / "sky.exr", data)
    with pytest.raises(SceneError, match="environment.map: 'sky.exr': " + re.escape(message)):
        load_scene(scene_with(tmp_path, f'map = "sky.exr"\nscale = {scale}'))
    faces = write_faces(tmp_path / "cube")
    data = np.full((4, 4, 3), 0.5, np.float32)
    data[1, 1] = peak
    imageio.write_exr(tmp_path / "cube" / "pz.exr", data)
    with pytest.raises(SceneError, match=r"environment.faces: the faces': radiance up to"):
        load_scene(scene_with(tmp_path, faces + f"scale = {scale}"))


def test_faces_above_the_cube_size_limit_need_a_cube_size(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """Faces larger than the cube map's limit were used at their size (the default cube_size
    is the faces' own, and a default was not range-checked)."""
    from validate.scene import loader

    monkeypatch.setattr(loader, "MAX_CUBE_SIZE", 2)
    with pytest.raises(SceneError, match=r"environment.faces: faces of 4 pixels are above the "
                                         r"cube map's limit 2: give a cube_size"):
        load_scene(scene_with(tmp_path, write_faces(tmp_path / "cube")))
    env = load_scene(scene_with(tmp_path, write_faces(tmp_path / "cube") + "cube_size = 2"))
    assert env.environment is not None and env.environment.cube_size == 2

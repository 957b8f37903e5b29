"""Texture assets, their loading errors, the native GPU path and the supersampled reference.

Tolerances are named after their cause: FLOAT32 for single-precision round-off of rendering,
SRGB8_DECODE for llvmpipe's sRGB8 decode (DESIGN.md: up to 2.5 % relative at dark codes).
"""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from validate.errors import AssetError, SceneError
from validate.judge import metrics
from validate.scene import imageio
from validate.scene.loader import load_scene

ROOT = Path(__file__).resolve().parent.parent
TEXTURES = ROOT / "reference_scenes" / "textures"
FLOAT32 = 2e-6
SRGB8_DECODE = 0.026

sys.path.insert(0, str(ROOT / "tools"))
import make_textures  # noqa: E402

PLANE = """
[render]
width = 32
height = 32
[camera]
position = [0.0, 2.0, 0.0]
target = [0.0, 0.0, 0.0]
up = [0.0, 0.0, -1.0]
fov = 40.0
[[lights]]
type = "directional"
direction = [0.0, -1.0, 0.0]
irradiance = 3.14159265
[materials.m]
kd = 1.0
{material}
[[objects]]
shape = "plane"
material = "m"
{object}
"""


def plane_scene(tmp_path: Path, material: str = "", obj: str = "", extra: str = "",
                name: str = "scene.toml"):  # type: ignore[no-untyped-def]
    path = tmp_path / name
    path.write_text(textwrap.dedent(PLANE.format(material=material, object=obj)) + extra)
    return load_scene(path)


# -- the asset script ---------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(make_textures.recipes()))
def test_assets_regenerate_bit_for_bit(name: str) -> None:
    expected = make_textures.recipes()[name]
    path = TEXTURES / name
    stored = (imageio.read_exr_rgb(path) if name.endswith(".exr")
              else imageio.read_png(path).squeeze())
    assert stored.dtype == expected.dtype and stored.shape == expected.shape
    assert np.array_equal(stored, expected), f"{name}: pixels differ from the recipe"
    assert path.read_bytes() == make_textures.encode(name, expected), (
        f"{name}: same pixels, different bytes (another zlib / OpenEXR?): rerun "
        "tools/make_textures.py")


def test_checker_corners_are_distinct_and_where_the_docs_say() -> None:
    img = imageio.read_png(TEXTURES / "checker_marked.png")
    corners = {"top-left": img[0, 0], "top-right": img[0, -1], "bottom-right": img[-1, -1],
               "bottom-left": img[-1, 0]}
    assert np.argmax(corners["top-left"]) == 0  # red
    assert np.argmax(corners["top-right"]) == 1  # green
    assert np.argmax(corners["bottom-right"]) == 2  # blue
    assert corners["bottom-left"][0] > 200 and corners["bottom-left"][1] > 200  # yellow
    assert len({tuple(c) for c in corners.values()}) == 4


def test_normal_map_is_the_height_maps_gradient_with_green_up() -> None:
    """On a brick's top bevel (height rising downward in the image) the normal tilts toward
    decreasing v (green > 0.5); on its left bevel (rising to the right) toward -u (red < 0.5)."""
    height = imageio.read_png(TEXTURES / "brick_height.png")[..., 0].astype(float)
    normal = imageio.read_png(TEXTURES / "brick_normal.png").astype(float)
    col, row = 32, 16  # inside the first brick of the first row
    top = next(r for r in range(row) if height[r, col] > 60)
    left = next(c for c in range(col) if height[row, c] > 60)
    assert height[top + 1, col] > height[top - 1, col] and normal[top, col, 1] > 140
    assert height[row, left + 1] > height[row, left - 1] and normal[row, left, 0] < 115
    assert np.all(normal[..., 2] > 127)  # every normal points out of the surface


# -- bad textures are SceneErrors naming the file and the key --------------------------------
@pytest.mark.parametrize(("key", "image", "message"), [
    ("diffuse_map", np.zeros((4, 4, 2), np.uint8), "needs 1, 3 or 4 channels, got 2"),
    ("normal_map", np.zeros((4, 4, 1), np.uint8), "a normal map needs 3 channels"),
    ("bump_map", np.zeros((4, 4, 3), np.uint8), "a bump map needs 1 channel"),
])
def test_wrong_channel_count(tmp_path: Path, key: str, image: np.ndarray, message: str) -> None:
    from PIL import Image

    mode = {1: "L", 2: "LA", 3: "RGB"}[image.shape[2]]
    Image.fromarray(image.squeeze() if image.shape[2] == 1 else image, mode).save(
        tmp_path / "t.png")
    with pytest.raises(AssetError, match=message) as err:
        plane_scene(tmp_path, f"{key} = 't.png'")
    assert err.value.key == f"materials.m.{key}"
    assert "scene.toml" in str(err.value) and "t.png" in str(err.value)


def test_missing_texture(tmp_path: Path) -> None:
    with pytest.raises(AssetError, match=r"file not found: 'nope\.png'") as err:
        plane_scene(tmp_path, "diffuse_map = 'nope.png'")
    assert err.value.key == "materials.m.diffuse_map"


@pytest.mark.parametrize("key", ["diffuse_map", "normal_map", "bump_map"])
def test_not_an_image(tmp_path: Path, key: str) -> None:
    (tmp_path / "t.png").write_text("this is not a PNG")
    with pytest.raises(AssetError, match=r"t\.png.*not a readable image") as err:
        plane_scene(tmp_path, f"{key} = 't.png'")
    assert err.value.key == f"materials.m.{key}"


def test_unsupported_image_type(tmp_path: Path) -> None:
    (tmp_path / "t.txt").write_text("x")
    with pytest.raises(AssetError, match=r"unsupported image type '\.txt'"):
        plane_scene(tmp_path, "normal_map = 't.txt'")


def test_grey_exr_height_map_stays_one_channel(tmp_path: Path) -> None:
    import OpenEXR

    heights = np.linspace(0, 1, 16, dtype=np.float32).reshape(4, 4)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"Y": heights}) as f:
        f.write(str(tmp_path / "h.exr"))
    scene = plane_scene(tmp_path, "bump_map = 'h.exr'")
    assert scene.materials["m"].bump_map is not None


@pytest.mark.parametrize(("low", "high", "message"), [
    (-1.0, 1.0, r"values in \[-1, 1\]: a map that stores n in \[-1, 1\] must be saved as"),
    (0.0, 1.5, r"values in \[0, 1\.5\]$"),
])
def test_normal_map_texels_outside_0_1_are_refused(tmp_path: Path, low: float, high: float,
                                                   message: str) -> None:
    """n = 2 c - 1: an EXR that stores n itself ([-1, 1]) was read as 2 n - 1 by both renderers
    and the scene passed; it is refused naming the file, the key and the range."""
    n = np.zeros((2, 2, 3), np.float32)
    n[..., 2] = 1.0
    n[0, 0] = [low, 0.0, high]
    imageio.write_exr(tmp_path / "n.exr", n)
    with pytest.raises(AssetError, match=r"materials\.m\.normal_map: 'n\.exr': a normal map's "
                                         r"texels must lie in \[0, 1\] \(n = 2 c - 1\), got "
                                         + message) as err:
        plane_scene(tmp_path, "normal_map = 'n.exr'")
    assert err.value.key == "materials.m.normal_map"
    # the bounds themselves are valid encodings (of -1 and +1)
    imageio.write_exr(tmp_path / "ok.exr", np.clip(n, 0.0, 1.0), half=True)
    assert plane_scene(tmp_path, "normal_map = 'ok.exr'").materials["m"].normal_map is not None
    # rounding just outside (a baking tool's (n + 1) / 2 of an n a few ulps long) is accepted
    near = np.clip(n, 0.0, 1.0)
    near[0, 0] = [-1e-6, 0.5, 1.0 + 1e-6]
    imageio.write_exr(tmp_path / "near.exr", near)
    assert plane_scene(tmp_path, "normal_map = 'near.exr'").materials["m"].normal_map is not None


def _write_png16(path: Path, codes: np.ndarray) -> None:
    """A 16-bit PNG of uint16 ``codes`` (H, W, C), C = 2 (grey+alpha), 3 or 4, written with zlib
    alone (Pillow cannot write 16-bit colour PNGs)."""
    import struct
    import zlib

    h, w, c = codes.shape
    colour_type = {2: 4, 3: 2, 4: 6}[c]
    raw = b"".join(b"\0" + codes[y].astype(">u2").tobytes() for y in range(h))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + tag + data
                + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF))

    path.write_bytes(b"\x89PNG\r\n\x1a\n"
                     + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 16, colour_type, 0, 0, 0))
                     + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


@pytest.mark.parametrize("channels", [3, 4])
def test_16_bit_colour_png_keeps_all_16_bits(tmp_path: Path, channels: int) -> None:
    """Pillow reads 16-bit RGB / RGBA PNGs as 8 bits per channel (the high byte); the docs
    promise 16-bit PNGs, so every code must arrive whole (sRGB-decoded from code / 65535)."""
    from validate.scene import assets

    rng = np.random.default_rng(5)
    codes = rng.integers(0, 65536, (3, 5, channels), dtype=np.uint16)
    codes[0, 0, :3] = [1234, 3702, 64301]  # low bytes that the high byte alone loses
    _write_png16(tmp_path / "c16.png", codes)
    np.testing.assert_array_equal(imageio.read_png(tmp_path / "c16.png"), codes)
    scene = plane_scene(tmp_path, "diffuse_map = 'c16.png'")
    texels = assets.load_color_texture(scene.materials["m"].diffuse_map)
    expected = imageio.srgb_to_linear(codes[..., :3].astype(np.float64) / 65535.0)
    np.testing.assert_array_equal(texels, expected)
    from rt_shading import textures as rt_textures

    # native mode stores 16-bit files as half floats (docs/scene-format.md), not as sRGB8
    assert rt_textures._storage(tmp_path / "c16.png", "color", "native", 3)[1] == "f2"

# -- [reference] supersample ------------------------------------------------------------------
def test_supersample_key(tmp_path: Path) -> None:
    assert plane_scene(tmp_path).reference.supersample == 1
    scene = plane_scene(tmp_path, extra="[reference]\nsupersample = 4\n")
    assert scene.reference.supersample == 4
    with pytest.raises(SceneError, match=r"reference.supersample: must be in \[1, 64\], got 0"):
        plane_scene(tmp_path, extra="[reference]\nsupersample = 0\n")
    big = PLANE.replace("width = 32\nheight = 32", "width = 4096\nheight = 4096")
    (tmp_path / "big.toml").write_text(textwrap.dedent(big.format(material="", object=""))
                                       + "[reference]\nsupersample = 8\n")
    with pytest.raises(SceneError, match="reference samples exceeds the limit"):
        load_scene(tmp_path / "big.toml")


def test_supersampled_reference_of_a_constant_image_is_exact(tmp_path: Path,
                                                             mitsuba_variant: str) -> None:
    """A lit plane seen from above under a directional light is one constant colour: the
    jittered (k N)^2-sample pixel integral must equal the k x k grid's value."""
    from validate.reference.mitsuba.adapter import render_pass
    from validate.scene.passes import model_passes

    scene = plane_scene(tmp_path, obj="scale = 4.0", extra="[reference]\nsupersample = 6\n")
    spec = model_passes(scene)[0]
    ref = render_pass(scene, spec)
    # (ssaa N)^2 = 36 asked for, rendered as two independent halves of at least 18 samples
    # each; the stratified sampler takes squares, so each half is a 5 x 5 grid and the
    # reference reports the 50 samples it holds (not the 36 asked for)
    assert ref.spp == 50 and ref.stochastic and ref.meta["supersample"] == 6
    np.testing.assert_allclose(ref.rgb, 1.0, rtol=FLOAT32)


# -- the native path ---------------------------------------------------------------------------
def _fetch_all_srgb_codes() -> tuple[np.ndarray, np.ndarray]:
    """(GPU decode, exact decode) of the 256 sRGB8 codes through a GL_SRGB8_ALPHA8 texture."""
    import moderngl

    from rt_shading.context import get_context
    from rt_shading.textures import GL_SRGB8_ALPHA8

    ctx = get_context()
    codes = np.arange(256, dtype=np.uint8)
    data = np.stack([codes, codes, codes, np.full(256, 255, np.uint8)], -1)
    tex = ctx.texture((256, 1), 4, data.tobytes(), internal_format=GL_SRGB8_ALPHA8)
    prog = ctx.program(
        vertex_shader="#version 330 core\nin vec2 p; void main() { gl_Position = vec4(p, 0, 1); }",
        fragment_shader="#version 330 core\nuniform sampler2D t; out vec4 o;\n"
                        "void main() { o = texelFetch(t, ivec2(int(gl_FragCoord.x), 0), 0); }")
    vbo = ctx.buffer(np.array([-1, -1, 3, -1, -1, 3], np.float32).tobytes())
    vao = ctx.vertex_array(prog, [(vbo, "2f", "p")])
    target = ctx.texture((256, 1), 4, dtype="f4")
    fbo = ctx.framebuffer([target])
    fbo.use()
    tex.use(0)
    vao.render(moderngl.TRIANGLES)
    gpu = np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32).reshape(256, 4)[:, 0]
    for obj in (fbo, target, vao, vbo, prog, tex):
        obj.release()
    return gpu.astype(np.float64), imageio.srgb_to_linear(codes / 255.0).astype(np.float64)


def test_gpu_srgb8_decode_error_is_within_the_native_bound(gl_context) -> None:  # type: ignore[no-untyped-def]
    gpu, exact = _fetch_all_srgb_codes()
    rel = np.abs(gpu - exact)[1:] / exact[1:]
    print(f"sRGB8 decode: max relative error {rel.max():.4f} at code {int(rel.argmax()) + 1}")
    assert gpu[0] == 0.0 and gpu[255] == 1.0
    assert rel.max() <= SRGB8_DECODE


def test_native_path_is_close_but_not_exact(tmp_path: Path, gl_context) -> None:  # type: ignore[no-untyped-def]
    import rt_shading

    (tmp_path / "t.png").write_bytes((TEXTURES / "brick_albedo.png").read_bytes())
    exact = rt_shading.render(plane_scene(tmp_path, "diffuse_map = 't.png'", name="a.toml"))
    native = rt_shading.render(plane_scene(
        tmp_path, "diffuse_map = 't.png'\ntexture_mode = 'native'", name="b.toml"))
    m = metrics.compute(native.rgb, exact.rgb, exact.interior)
    assert 0.0 < m.max_rel <= SRGB8_DECODE + 1.0 / 256
    assert m.rel_mae > 1e-5  # the 8-bit path is measurably not the exact one


@pytest.mark.parametrize("mode", ["native", "exact"])
def test_gpu_filtered_mirror_wrap_is_mirrored(tmp_path: Path, gl_context, mode: str) -> None:  # type: ignore[no-untyped-def]
    """The GPU sampler's mirror wrap (GL_MIRRORED_REPEAT, set outside moderngl) matches the
    exact path's mirror and differs from repeat, on a magnified 4 x 4 texture of distinct
    colours repeated 2.5 times (about 3 pixels per texel: mip level 0)."""
    import rt_shading

    texels = (np.arange(48).reshape(4, 4, 3) * 5 + 10).astype(np.uint8)
    imageio.write_png(tmp_path / "t.png", texels)
    obj = "scale = 2.0\nuv_scale = [2.5, 2.5]"
    exact = rt_shading.render(plane_scene(
        tmp_path, "diffuse_map = 't.png'\ntexture_wrap = 'mirror'", obj, name="a.toml"))
    gpu = {wrap: rt_shading.render(plane_scene(
        tmp_path, f"diffuse_map = 't.png'\ntexture_wrap = '{wrap}'\n"
                  f"texture_filter = 'trilinear'\ntexture_mode = '{mode}'", obj,
        name=f"{wrap}.toml")) for wrap in ("mirror", "repeat")}
    mirrored = metrics.compute(gpu["mirror"].rgb, exact.rgb, exact.interior)
    repeated = metrics.compute(gpu["repeat"].rgb, exact.rgb, exact.interior)
    assert mirrored.rel_mae < 0.1 * repeated.rel_mae


def test_mip_chain_averages_areas() -> None:
    from rt_shading.textures import mip_chain

    level0 = np.arange(4 * 6 * 1, dtype=np.float64).reshape(4, 6, 1)
    levels = mip_chain(level0)
    assert [lv.shape[:2] for lv in levels] == [(4, 6), (2, 3), (1, 1)]
    np.testing.assert_allclose(levels[1][0, 0, 0], level0[:2, :2, 0].mean())
    for lv in levels:
        np.testing.assert_allclose(lv.mean(), level0.mean())


# -- which texture settings are exact-equivalence scenes ---------------------------------------
@pytest.mark.parametrize(("material", "extra", "exact"), [
    ("diffuse_map = 't.png'\ntexture_filter = 'nearest'", "", True),
    ("diffuse_map = 't.png'", "", True),
    ("normal_map = 't.png'", "", True),
    ("bump_map = 'h.png'", "", True),
    ("diffuse_map = 't.png'\ntexture_mode = 'native'", "", False),
    ("diffuse_map = 't.png'\ntexture_filter = 'trilinear'", "", False),
    ("normal_map = 't.png'\ntexture_filter = 'anisotropic'", "", False),
    ("normal_map = 't.png'\ntangent_frame = 'vertex'", "", False),
    ("bump_map = 'h.png'\nbump_derivative = 'finite_difference'", "", False),
    ("diffuse_map = 't.png'", "[reference]\nsupersample = 2\n", False),
    # kr without an environment reflects nothing: no reflection term, still exact (an
    # environment makes any scene an approximation: tests/test_environment_loader.py)
    ("diffuse_map = 't.png'\nkr = 0.5", "", True),
])
def test_exact_and_approximate_texture_settings(tmp_path: Path, material: str, extra: str,
                                                exact: bool) -> None:
    from validate.judge import tolerances as compare

    imageio.write_png(tmp_path / "t.png", np.full((4, 4, 3), 128, np.uint8))
    imageio.write_png(tmp_path / "h.png", np.full((4, 4), 128, np.uint8))
    reasons = compare.approximations(plane_scene(tmp_path, material, extra=extra))
    assert (reasons == []) == exact, reasons


def test_a_bilevel_png_is_a_grey_bump_map(tmp_path: Path) -> None:
    """Found by a probe: a 1-bit PNG was read as RGB, and a bump map refused it ("got 3")."""
    from PIL import Image

    bits = np.zeros((4, 4), bool)
    bits[1:3, 1:3] = True
    Image.fromarray(bits).convert("1").save(tmp_path / "b.png")
    grey = imageio.read_png(tmp_path / "b.png")
    assert grey.ndim == 2 or grey.shape[2] == 1
    np.testing.assert_array_equal(np.asarray(grey).reshape(4, 4), bits * 255)
    plane_scene(tmp_path, "bump_map = 'b.png'")

"""Material uniforms (the coefficients of DESIGN.md's model for one draw) and the material's
texture maps: which shader features they switch on, their uniforms and their textures."""

from __future__ import annotations

from dataclasses import dataclass

import moderngl

from rt_shading import normalmaps, textures
from validate.scene.model import Material, SceneObject

WRAP_MODES = {"repeat": 0, "mirror": 1, "clamp": 2}
NORMAL_MAP_FRAMES = {"mitsuba": 1, "vertex": 2}
BUMP_DERIVATIVES = {"exact": 1, "finite_difference": 2}


def material_uniforms(material: Material) -> dict[str, object]:
    return {
        "ka": material.ka,
        "kd": material.kd,
        "ks": material.ks,
        "shininess": float(material.shininess),
        "specular_norm": material.specular_norm,
    }


@dataclass(frozen=True)
class MaterialMaps:
    """A material's diffuse, normal and bump maps as one draw uses them."""

    material: Material
    # diagnostics (RenderOptions.diffuse_map_undecoded): the diffuse map's file values as they
    # are, an sRGB-encoded texel taken as linear (textures.py's "display" kind)
    diffuse_undecoded: bool = False

    @property
    def any(self) -> bool:
        return self.material.has_maps

    def program_features(self) -> dict[str, int | bool]:
        """ProgramKey fields (all maps of a material share its filter, wrap and mode)."""
        m = self.material
        if not self.any:
            return {}
        sampling = textures.Sampling.of(m)
        return {
            "has_diffuse_map": m.diffuse_map is not None,
            "filter_nearest": m.texture_filter == "nearest",
            "wrap_mode": WRAP_MODES[m.texture_wrap],
            "texture_gpu_filter": sampling.gpu_filtered,
            "normal_map": NORMAL_MAP_FRAMES[m.tangent_frame] if m.normal_map is not None else 0,
            "bump_map": BUMP_DERIVATIVES[m.bump_derivative] if m.bump_map is not None else 0,
        }

    def uniforms(self, obj: SceneObject) -> dict[str, object]:
        if not self.any:
            return {}
        out: dict[str, object] = {"uv_scale": obj.uv_scale,
                                  "uv_agreement": textures.UV_AGREEMENT}
        if self.material.bump_map is not None:
            out["bump_scale"] = float(self.material.bump_scale)
        if self.material.normal_map is not None or self.material.bump_map is not None:
            out["normal_step"] = normalmaps.normal_step(self.material, obj)
        return out

    def textures(self) -> list[tuple[str, moderngl.Texture]]:
        """(sampler uniform, texture) pairs, bound to consecutive units by the draw."""
        m = self.material
        out: list[tuple[str, moderngl.Texture]] = []
        if m.diffuse_map is not None:
            out.append(("diffuse_map", textures.material_texture(
                m.diffuse_map, "display" if self.diffuse_undecoded else "color", m)))
        if m.normal_map is not None:
            out.append(("normal_map", textures.material_texture(m.normal_map, "data", m)))
        if m.bump_map is not None:
            out.append(("bump_map", textures.material_texture(m.bump_map, "data", m)))
        return out


def material_maps(material: Material, diffuse_undecoded: bool = False) -> MaterialMaps:
    return MaterialMaps(material, diffuse_undecoded)

"""What the diagnosis's modules share (``validate.judge.diagnosis`` is the entry point and has
the table of findings): the thresholds of the fits, ``Finding`` (a fitted model, its
parameters and residuals) and ``BUGS`` (each finding's pattern and likely bug), and the RMS and
straight-line fit the findings use.

Arrays: images (H, W, 3) float32 linear radiance, row 0 = top; masks (H, W) bool.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

# A model "explains" the error when its residual is at most this fraction of the no-bug one
EXPLAINS = 0.5
# Fitted exponents within this of the bug's signature value match it: the fits below run on
# box-averaged pixels of float32 images, whose log-ratio noise is far below 0.01; 0.15 leaves
# room for the pixel-averaged geometry (positions and normals are pixel means, the shading is
# evaluated at the mean, a second-order error of the pixel footprint)
EXPONENT_MATCH = 0.15
# The specular fit's exponents: a grid in octaves of the declared shininess (refined between
# neighbours); an exponent within half a step of the declared one is the declared one
EXPONENT_GRID = 0.25
# The share of the error inside a region for "the error lies there" findings
REGION_SHARE = 0.85
MIN_PIXELS = 32


@dataclass
class Finding:
    bug: str  # a key of BUGS
    pass_name: str
    parameters: dict[str, float | str]
    residual: float
    baseline_residual: float
    detail: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def score(self) -> float:
        return self.residual / self.baseline_residual if self.baseline_residual > 0 else 1.0

    def to_dict(self) -> dict[str, Any]:
        pattern, likely = BUGS[self.bug]
        params = ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}"
                           for k, v in self.parameters.items())
        return {
            "bug": self.bug, "pass": self.pass_name, "looks_like": pattern,
            "likely_bug": likely, "parameters": self.parameters,
            "residual": self.residual, "baseline_residual": self.baseline_residual,
            "score": self.score, "detail": self.detail,
            "summary": f"{self.pass_name}: {pattern} ({params}; residual {self.residual:.3g} "
                       f"vs {self.baseline_residual:.3g} without it): {likely}",
        }


# bug -> (what the error looks like, likely bug)
BUGS: dict[str, tuple[str, str]] = {
    "missing_inv_pi": ("ratio constant at pi", "missing 1/pi in the diffuse term, or the "
                       "whole light term times pi (`term` says which where a highlight is "
                       "in view; without one the two give the same image)"),
    "constant_factor": ("ratio constant", "a light or material term scaled by a constant"),
    "no_falloff": ("ratio proportional to r^2", "no inverse-square falloff"),
    "missing_cosine": ("ratio proportional to 1/cos(theta)", "n.l missing"),
    "light_not_normalised": ("ratio equal to the distance r to the light",
                             "the direction to the light not normalised (n . (light - p)), "
                             "or the falloff 1 / r in place of 1 / r^2 (the ratio alone does "
                             "not tell them apart)"),
    "falloff_exponent": ("ratio a power r^p of the distance r to the light, p neither 0, 1 "
                         "nor 2", "a wrong falloff exponent: 1 / r^(2 - p) in place of the "
                         "inverse square (pow(r2, -1.025), r^-1.9, a typo in the exponent)"),
    "attenuation_polynomial": ("ratio r^2 / (kc + kl r + kq r^2)",
                               "an engine's attenuation 1 / (kc + kl r + kq r^2) in place of "
                               "the inverse square 1 / r^2"),
    "missing_clamp": ("error only where n.l < 0", "missing clamp max(n.l, 0)"),
    "phong_blinn_swapped": ("highlight displaced or the wrong size: the other lobe fits",
                            "Phong and Blinn swapped"),
    "wrong_exponent": ("highlight the wrong size", "a wrong specular exponent"),
    "specular_factor": ("highlight too bright or too dim (or missing) with the diffuse term "
                        "right: the declared lobe scaled by a constant fits",
                        "the specular term scaled by mistake: ks or S (specular_norm) applied "
                        "wrongly (`matches` names the usual slips that give this factor); at "
                        "scale 0, no highlight at all"),
    "spot_ramp": ("spot edge too hard or too soft", "the spot ramp"),
    "spot_angle_units": ("spot transition far from the ramp (negative): Mitsuba's ramp with "
                         "an angle in degrees fits", "the spot's angles in degrees and radians "
                         "mixed (degrees(acos(cos_theta)) against the cutoff in radians, or "
                         "radians() of a cutoff already in radians)"),
    "silhouette_growth": ("error growing towards silhouettes",
                          "normal not renormalised after interpolation, or not taken through "
                          "the inverse transpose"),
    "normal_not_renormalised": ("shading as if the interpolated normal were unit: the model "
                                "with the raw interpolated normal fits",
                                "normal not renormalised after interpolation"),
    "normal_not_inverse_transpose": ("shading of a non-uniformly scaled object as if its "
                                     "normals went through the object's matrix",
                                     "normal not taken through the inverse transpose"),
    "normal_map_green_inverted": ("bumps lit from the wrong side: the model with the normal "
                                  "map's green negated fits", "green inverted: the normal-map "
                                  "convention (green up in the image, Mitsuba's)"),
    "normal_map_not_decoded": ("bumps tilted one way: the model with the normal map's texel "
                               "used as the normal fits", "the normal map read without the "
                               "* 2 - 1 decode (rgb = (m + 1) / 2)"),
    "texture_v_flipped": ("texture upside down: the model with the maps looked up at 1 - v "
                          "fits", "the uv convention: v flipped (v = 0 at the image's top "
                          "here)"),
    "uv_scale_ignored": ("texture repeating at the wrong rate: the model with the maps looked "
                         "up at v_uv (or v_uv * uv_scale^2) fits", "uv_scale not applied in "
                         "the map lookups (texture(map, v_uv)), or applied twice (`lookup` "
                         "says which): look up at v_uv * uv_scale"),
    "diffuse_map_decoded_twice": ("texture too dark and too contrasted: the model with "
                                  "pow(texel, 2.2) fits", "the diffuse map decoded twice: its "
                                  "texels are linear already (or the GPU decoded an sRGB "
                                  "texture)"),
    "diffuse_map_not_decoded": ("texture too bright and washed out: the model with the PNG "
                                "diffuse map's sRGB values used as linear albedo fits",
                                "the diffuse map not sRGB-decoded: a PNG's texels are display "
                                "values, decode them to linear (or upload the texture as sRGB)"),
    "vertex_normal_not_normalised": ("shading of a non-uniformly scaled object slightly off "
                                     "across its triangles: the model with the vertex normals "
                                     "interpolated at their transformed length fits",
                                     "the vertex normals not normalised after the inverse "
                                     "transpose (only the interpolated one is)"),
    "holes": ("black samples along triangle edges where the reference is lit",
              "holes between triangles: a ray slipping between two triangles (an edge test "
              "with no slack, or a float32 gap), a shared edge neither triangle claims"),
    "cube_map_convention": ("mirror image rotated or flipped",
                            "cube-map face or axis convention"),
    "srgb_encoded": ("the test is the reference display-encoded (sRGB or gamma 1/2.2)",
                     "sRGB or gamma encoding applied to the output: write linear radiance"),
    "output_clamped": ("the test is the reference clamped to [0, 1] (an HDR scene)",
                       "the output clamped (clamp / saturate / min(c, 1)): write the linear "
                       "radiance unclamped, it exceeds 1 here"),
    "light_reversed": ("lit where the reference is dark: the model with the light's direction "
                       "negated fits", "the direction to the light reversed (p - light "
                       "instead of light - p, or the light's direction of travel used as l)"),
    "spot_axis_reversed": ("the spot lights the wrong side (or nothing in view): the model "
                           "with its cone pointing backward fits",
                           "the spot's axis sign flipped in the cone test: cos theta = "
                           "dot(l, axis) where it is dot(-l, axis) (l points to the light, "
                           "the axis away from it)"),
    "view_reversed": ("surfaces facing the camera black, those facing away shaded: the model "
                      "with v = p - eye fits", "the view vector reversed (p - "
                      "camera_position_world): the n.v > 0 test then keeps the back sides"),
    "back_facing_not_black": ("lit where the visible surface faces away from the viewer "
                              "(n.v < 0: black in the model, and occluding)",
                              "a discard (or no depth write) where n.v <= 0, showing what "
                              "lies behind, or the n.v > 0 test missing (`shows` says which "
                              "the image supports): write black there"),
    "specular_times_cos": ("highlight dimmed toward the light's horizon: the lobe times n.l "
                           "fits", "n.l multiplied into the specular term (the model's lobe "
                           "has no n.l factor)"),
    "phong_reflect_sign": ("highlight on the wrong side, toward the rim: the Phong lobe of "
                           "-r fits", "reflect(l, n) in place of reflect(-l, n) (GLSL's "
                           "reflect takes the incident direction)"),
    "half_vector_not_normalised": ("highlight too bright and broad: the Blinn lobe of "
                                   "n.(l + v) fits", "the half vector l + v not normalised"),
    "view_from_origin": ("highlight in the wrong place: the model with v = normalize(-p) "
                         "fits", "the view vector taken from the world origin, not from "
                         "camera_position_world (a view-space habit)"),
    "feature_not_implemented": ("the model with a declared feature switched off fits",
                                "a feature the shader declares (#pragma rt_features) is not "
                                "implemented"),
    "non_finite": ("NaN or infinite values in the test image",
                   "a NaN or Inf: pow of a negative base (an unclamped lobe), pow of a base "
                   "above 1 overflowing (a half vector not normalised), normalize of a zero "
                   "vector, a division by zero, sqrt or acos outside [-1, 1]"),
}


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else 0.0


def _linear_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """(slope, intercept, RMS residual) of y = a + p x."""
    a = np.vstack([x, np.ones_like(x)]).T
    (p, c), *_ = np.linalg.lstsq(a, y, rcond=None)
    return float(p), float(c), _rms(y - (p * x + c))

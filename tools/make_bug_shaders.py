"""Write examples/shaders/bugs/*.frag: copies of examples/shaders/phong.frag with one classic
bug each (the diagnosis's test cases, tests/test_own_shaders.py). Run after editing phong.frag;
a test checks that the files are what this writes. (bugs/normals_world_matrix.vert is written
by hand: a vertex stage of its own.)

    python tools/make_bug_shaders.py [--check]   (--check: compare, write nothing; exit 1 if stale)
"""

from __future__ import annotations

import sys
from pathlib import Path

SHADERS = Path(__file__).resolve().parent.parent / "examples" / "shaders"

# name -> (what is wrong, the correct text in phong.frag, the text with the bug)
BUGS: dict[str, tuple[str, str, str]] = {
    "missing_inv_pi": (
        "the diffuse term lacks 1/pi (kd * n.l instead of kd / pi * n.l)",
        "vec3 f_cos = kd_eff * (n_dot_l / PI);",
        "vec3 f_cos = kd_eff * n_dot_l;   // BUG: no 1/pi"),
    "no_falloff": (
        "point lights without the inverse-square falloff (E = I)",
        "radiance += brdf_cos(n, d * inversesqrt(r2), v, kd_eff, point_intensity[i] / r2);",
        "radiance += brdf_cos(n, d * inversesqrt(r2), v, kd_eff, point_intensity[i]);"
        "   // BUG: no 1/r^2"),
    "missing_cosine": (
        "the diffuse term lacks n.l (kd / pi only)",
        "vec3 f_cos = kd_eff * (n_dot_l / PI);",
        "vec3 f_cos = kd_eff / PI;   // BUG: no n.l"),
    "missing_clamp": (
        "n.l is not clamped: surfaces facing away from a light go negative",
        "    if (n_dot_l <= 0.0 || dot(n_base, l) <= 0.0) return vec3(0.0);\n"
        "    vec3 f_cos = kd_eff * (n_dot_l / PI);",
        "    vec3 f_cos = kd_eff * (n_dot_l / PI);   // BUG: no max(n.l, 0)\n"
        "    if (n_dot_l <= 0.0 || dot(n_base, l) <= 0.0) return f_cos * e;"),
    "specular_below_horizon": (
        "the specular term is not zeroed where n.l <= 0 (only the diffuse n.l is clamped)",
        "    if (n_dot_l <= 0.0 || dot(n_base, l) <= 0.0) return vec3(0.0);\n"
        "    vec3 f_cos = kd_eff * (n_dot_l / PI);",
        "    vec3 f_cos = kd_eff * (max(n_dot_l, 0.0) / PI);"
        "   // BUG: the lobe is added below the horizon too"),
    "light_reversed": (
        "the direction to a point light reversed (p - light instead of light - p)",
        "radiance += brdf_cos(n, d * inversesqrt(r2), v, kd_eff, point_intensity[i] / r2);",
        "radiance += brdf_cos(n, -d * inversesqrt(r2), v, kd_eff, point_intensity[i] / r2);"
        "   // BUG: l reversed"),
    "specular_times_cos": (
        "n.l multiplied into the specular term (the model's lobe has none)",
        "    f_cos += ks * (specular_norm * lobe);",
        "    f_cos += ks * (specular_norm * lobe * n_dot_l);   // BUG: n.l on the lobe"),
    "two_sided_ignored": (
        "declares two_sided but does not flip the normal toward the viewer",
        "#if TWO_SIDED\n    if (dot(n, v) < 0.0) n = -n;\n#endif",
        "    // BUG: two_sided declared, the flip toward the viewer missing"),
    "normal_map_ignored": (
        "declares normal_map but shades with the unperturbed normal",
        "    vec3 m = m_local.x * s + m_local.y * t + m_local.z * n_front;",
        "    vec3 m = n_front;   // BUG: the normal map is read but not applied"),
    "blinn_for_phong": (
        "Phong and Blinn swapped: the lobe is always Blinn's n.h",
        "#if MODEL_BLINN\n    float x = max(dot(n, normalize(l + v)), 0.0);\n#else\n"
        "    float x = max(dot(reflect(-l, n), v), 0.0);\n#endif",
        "    float x = max(dot(n, normalize(l + v)), 0.0);   // BUG: Blinn for both models"),
    "fixed_exponent": (
        "a hard-coded specular exponent of 32 instead of the material's shininess",
        "float lobe = shininess == 0.0 ? 1.0 : (x > 0.0 ? pow(x, shininess) : 0.0);",
        "float lobe = x > 0.0 ? pow(x, 32.0) : 0.0;   // BUG: exponent fixed at 32"),
    "spot_smoothstep": (
        "the spot ramp is smoothstep in cos(theta), not linear in the angle",
        "                falloff = cos_theta >= spot_cos_beam[i] ? 1.0\n"
        "                    : (spot_cutoff_rad[i] - rt_acos(cos_theta)) * "
        "spot_inv_transition_rad[i];",
        "                falloff = smoothstep(spot_cos_cutoff[i], spot_cos_beam[i], cos_theta);"
        "   // BUG"),
    "cube_flip_z": (
        "the cube-map lookup flips z (a left-handed / right-handed mix-up)",
        "radiance += kr * texture(environment_cube, r).rgb * environment_scale;",
        "radiance += kr * texture(environment_cube, vec3(r.x, r.y, -r.z)).rgb"
        " * environment_scale;   // BUG"),
    "no_renormalize": (
        "the interpolated normal is used without renormalising it",
        "    vec3 n = unit_or_zero(v_normal_world);",
        "    vec3 n = v_normal_world;   // BUG: not renormalised after interpolation"),
    "green_inverted": (
        "the normal map's green channel read with the other convention (green down)",
        "    vec3 m_local = 2.0 * texture(normal_map, v_uv * uv_scale).rgb - 1.0;",
        "    vec3 m_local = 2.0 * texture(normal_map, v_uv * uv_scale).rgb - 1.0;\n"
        "    m_local.y = -m_local.y;   // BUG: DirectX-style green"),
    "srgb_output": (
        "the output is gamma-encoded for display (the suite wants linear radiance)",
        "    out_radiance = vec4(radiance, 1.0);",
        "    out_radiance = vec4(pow(radiance, vec3(1.0 / 2.2)), 1.0);   // BUG: gamma"),
    "unclamped_lobe": (
        "the lobe's base is not clamped: pow of a negative r.v is NaN",
        "    float lobe = shininess == 0.0 ? 1.0 : (x > 0.0 ? pow(x, shininess) : 0.0);",
        "    x = dot(reflect(-l, n), v);   // BUG: no max(r.v, 0) before pow\n"
        "    float lobe = shininess == 0.0 ? 1.0 : pow(x, shininess);"),
}


def bug_source(name: str) -> str:
    """The text of bugs/<name>.frag."""
    what, correct, wrong = BUGS[name]
    text = (SHADERS / "phong.frag").read_text()
    if text.count(correct) != 1:
        raise SystemExit(f"phong.frag no longer contains exactly one {correct!r} ({name})")
    text = text.replace(correct, wrong)
    first = text.index("\n", text.index("#version")) + 1
    header = (f"// BUG ({name}): {what}\n// A copy of examples/shaders/phong.frag with this one "
              "classic bug, for the diagnosis test (tools/make_bug_shaders.py).\n")
    return text[:first] + header + text[first:]


def main() -> int:
    check = "--check" in sys.argv[1:]
    stale = []
    for name in BUGS:
        path = SHADERS / "bugs" / f"{name}.frag"
        if check:
            if not path.is_file() or path.read_text() != bug_source(name):
                stale.append(path.name)
        else:
            path.write_text(bug_source(name))
    if stale:
        print(f"stale: {', '.join(stale)} (run python tools/make_bug_shaders.py)")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())

"""Energy checks of a scene's materials: warnings, never refusals.

A material that reflects more light than it receives is physically impossible, but a scene may
mean it (a test of the model's arithmetic, an over-bright artistic material, the hard cases'
kr above 1). The loader therefore accepts it, and these warnings travel with the scene's
results (results.json ``warnings``, the report, the pytest plugin's summary) instead:

- a reflectance above 1 in any channel: ``kd``, ``ks`` or ``kr`` (kd is the albedo of the
  Lambert lobe; kr that of the mirror; a texture multiplies kd by at most 1, so kd bounds it);
- ``kd + ks`` above 1 in any channel for a normalised lobe (``normalized = true``): with the
  energy-normalising S of DESIGN.md the specular lobe's albedo at normal incidence is ks,
  so the two lobes together reflect up to kd + ks of the incident light.

The unnormalised lobe (S = 1/pi) is not summed: its albedo depends on the shininess and the
angle (the lecture's formula has no n.l factor), so kd + ks bounds nothing there.
"""

from __future__ import annotations

from validate.scene.model import Material, Scene

REFLECTANCES = ("kd", "ks", "kr")


def _fmt(color: tuple[float, ...]) -> str:
    return "[" + ", ".join(f"{c:g}" for c in color) + "]"


def material_warnings(material: Material) -> list[str]:
    """The energy warnings of one material, each ``file key: message`` without the file."""
    out = []
    for name in REFLECTANCES:
        value = getattr(material, name)
        if any(c > 1.0 for c in value):
            out.append(f"{material.key}.{name} = {_fmt(value)}: reflectance above 1 (the "
                       "material reflects more light than it receives)")
    if material.normalized:
        total = tuple(d + s for d, s in zip(material.kd, material.ks, strict=True))
        if any(c > 1.0 for c in total):
            out.append(f"{material.key}: kd + ks = {_fmt(total)} is above 1 for a normalised "
                       "lobe (the two lobes reflect more light than they receive)")
    return out


def energy_warnings(scene: Scene) -> list[str]:
    """The energy warnings of every material the scene's objects use, ``file: key: message``."""
    used = sorted({o.material for o in scene.objects})
    return [f"{scene.file}: {w}" for name in used
            for w in material_warnings(scene.materials[name])]

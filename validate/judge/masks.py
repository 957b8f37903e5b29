"""Which pixels a comparison looks at: erosions of the raster's coverage masks.

``agreed_interior`` builds the interior both renderers agree on (from the raster's id buffer and
the reference's coverage pass); the other helpers derive the per-pass masks from a raster image
(``rt_shading.RasterImage``: ``interior``, ``background``, ``object_ids`` at k x the resolution).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from validate.scene.model import Scene
from validate.scene.passes import COVERAGE, PassSpec


def erode_with(mask: np.ndarray, edge_value: bool) -> np.ndarray:
    """``mask`` pixels whose 8 neighbours are in ``mask`` too (outside the image: edge_value)."""
    h, w = mask.shape
    padded = np.pad(mask, 1, constant_values=edge_value)
    out = mask.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            out &= padded[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
    return out


def background_mask(raster: Any) -> np.ndarray:
    """(H, W) bool: background pixels (all k x k samples miss) whose 8 neighbours are background
    too. A sample within float32 distance of a silhouette edge can miss in GL and hit in Mitsuba
    (measured on env_mirror_sphere: 2 such pixels); pixels next to an object are silhouette
    territory, measured with the silhouette metrics, not as background."""
    return erode_with(np.asarray(raster.background, bool), True)


def interior_core(raster: Any) -> np.ndarray:
    """(H, W) bool: interior pixels whose 8 neighbours are interior pixels of the same object,
    for the environment passes: a mirror turns the rare sample whose coverage differs between
    GL and Mitsuba at a silhouette (a 64 px mirror cube had one) into a full-contrast error."""
    k = raster.object_ids.shape[0] // raster.interior.shape[0]
    interior = np.asarray(raster.interior, bool)
    h, w = interior.shape
    first = raster.object_ids.reshape(h, k, w, k)[:, 0, :, 0]  # the object of each pixel
    out = erode_with(interior, True)
    padded = np.pad(first, 1, mode="edge")
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            out &= padded[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] == first
    return out


def pass_mask(spec: PassSpec, raster: Any, interior: np.ndarray | None = None) -> np.ndarray:
    """Pixels a model pass is compared on: the background pass on ``background_mask``, the
    reflection pass on ``interior_core``, every other pass on the interior (``interior``: the
    mask both renderers agree on, where the caller has it; else the raster's)."""
    if spec.kind == "background":
        return background_mask(raster)
    if spec.kind == "reflection":
        core = interior_core(raster)
        return core if interior is None else core & interior
    return raster.interior if interior is None else interior
def erode(mask: np.ndarray) -> np.ndarray:
    """Pixels of ``mask`` whose 8 neighbours are in ``mask`` too."""
    return erode_with(mask, False)


def agreed_interior(scene: Scene, raster: Any, references: Any,
                    counts: dict[str, int]) -> np.ndarray:
    """Pixels whose k x k samples hit the same object, on the same side, in BOTH renderers (and
    none of which is near a discontinuity of the model in the raster). Where a sample lies on
    an edge to within round-off, rasterization and ray casting may disagree about it (coverage
    at a silhouette; a ray slipping through the crack between two triangles and hitting the
    far side; two surfaces crossing within the depth budget, ``raster.intersection``): such a
    pixel is an edge pixel, measured with the silhouettes."""
    k = scene.render.ssaa
    h, w = scene.render.height, scene.render.width
    cov, _ = references.get(scene, COVERAGE)
    mitsuba_ids = np.rint(cov.rgb[..., 0]).astype(np.int32)
    mitsuba_back = cov.rgb[..., 1] > 0.5
    same = (mitsuba_ids == raster.object_ids) & (mitsuba_back == raster.back_side)
    agree = same.reshape(h, k, w, k).all(axis=(1, 3))
    interior = raster.interior & agree
    crossing = getattr(raster, "intersection", None)
    if crossing is not None:
        # two surfaces within the depth budget (rt_shading.layers): which one a sample sees is
        # round-off, as a silhouette's coverage is
        counts["intersection"] = int((interior & crossing).sum())
        interior = interior & ~crossing
    counts["interior"] = int(interior.sum())
    counts["coverage_disagreement"] = int((~agree).sum())
    counts["near_discontinuity"] = int(raster.discontinuity.sum())
    counts["silhouette"] = int((~interior & ~raster.background).sum())
    counts["saturated"] = int(np.count_nonzero(getattr(raster, "saturated", False)))
    return interior

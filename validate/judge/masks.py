"""Which pixels a comparison looks at: erosions of the raster's coverage masks.

``agreed_interior`` builds the interior both renderers agree on (from the raster's id buffer and
the reference's coverage pass); the other helpers derive the per-pass masks from a raster image
(``rt_shading.RasterImage``: ``interior``, ``background``, ``object_ids`` at k x the resolution).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from validate.judge.creases import across_creases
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


@dataclass(frozen=True)
class CoverageMasks:
    """Which pixels of a frame are judged, and how (all (H, W), row 0 = top).

    interior    : bool, judged against the scene's bounds beyond the float32 budget
    edges       : bool, covered but not interior, no sample flagged or clamped, every sample on
                  the same object and side in both renderers (silhouettes, mixed objects):
                  judged with the sub-pixel bound (``validate.judge.bounds.edge_budget``)
    disagreeing : float64 in [0, 1], the share of the pixel's k x k samples whose object or side
                  differs between the two renderers
    """

    interior: np.ndarray
    edges: np.ndarray
    disagreeing: np.ndarray


# Keys of the mask counts that are not reasons to leave a covered pixel unjudged (every other
# key, e.g. "near_discontinuity", "saturated", is one: ``judged_fraction`` counts them all)
# ("crease_disagreement" is a part of "coverage_disagreement", counted again on its own)
NOT_EXCLUSIONS = frozenset({"interior", "covered", "judged_edges", "silhouette",
                            "mixed_coverage", "crease_disagreement"})


def coverage_masks(scene: Scene, raster: Any, references: Any,
                   counts: dict[str, int]) -> CoverageMasks:
    """The interior both renderers agree on (``agreed_interior``) and the edge pixels judged
    beside it; ``counts`` receives the pixel counts by reason (a pixel may have several)."""
    k = scene.render.ssaa
    h, w = scene.render.height, scene.render.width
    cov, _ = references.get(scene, COVERAGE)
    mitsuba_ids = np.rint(cov.rgb[..., 0]).astype(np.int32)
    mitsuba_back = cov.rgb[..., 1] > 0.5
    same = (mitsuba_ids == raster.object_ids) & (mitsuba_back == raster.back_side)
    raster_triangles = np.asarray(getattr(raster, "primitive_ids", np.zeros((0, 0))))
    if raster_triangles.shape == mitsuba_ids.shape:
        # the same object, but faces on either side of a crease (validate.judge.creases)
        crease = across_creases(scene, raster.object_ids, raster_triangles, mitsuba_ids,
                                np.rint(cov.rgb[..., 2]).astype(np.int64))
        counts["crease_disagreement"] = int(crease.reshape(h, k, w, k).any(axis=(1, 3)).sum())
        same &= ~crease
    disagreeing = 1.0 - same.reshape(h, k, w, k).mean(axis=(1, 3))
    agree = disagreeing == 0.0
    interior = raster.interior & agree
    # covered: some sample hits an object in either renderer
    covered = ~np.asarray(raster.background, bool) | (mitsuba_ids > 0).reshape(
        h, k, w, k).any(axis=(1, 3))
    flagged = np.asarray(getattr(raster, "flagged", np.zeros((0, 0), bool)), bool)
    if flagged.shape != interior.shape:  # a raster image without per-pixel flags
        flagged = np.asarray(raster.discontinuity, bool)
    saturated = np.asarray(getattr(raster, "saturated", np.zeros((0, 0), bool)), bool)
    if saturated.shape != interior.shape:
        saturated = np.zeros_like(interior)
    crossing = getattr(raster, "intersection", None)
    crossing = (np.asarray(crossing, bool) if crossing is not None
                else np.zeros_like(interior))
    # two surfaces within the depth budget (rt_shading.layers): which one a sample sees is
    # round-off, as a silhouette's coverage is; neither interior nor a judged edge
    counts["intersection"] = int((covered & crossing).sum())
    interior = interior & ~crossing
    edges = covered & ~interior & ~flagged & ~saturated & agree & ~crossing
    counts["covered"] = int(covered.sum())
    counts["interior"] = int(interior.sum())
    counts["judged_edges"] = int(edges.sum())
    counts["coverage_disagreement"] = int((covered & ~agree).sum())
    counts["mixed_coverage"] = int((covered & ~np.asarray(raster.discontinuity, bool)
                                    & ~np.asarray(raster.interior, bool)).sum())
    counts["near_discontinuity"] = int((covered & flagged).sum())
    counts["silhouette"] = int((~interior & covered).sum())
    counts["saturated"] = int(np.count_nonzero(saturated))
    return CoverageMasks(interior, edges, disagreeing)


def agreed_interior(scene: Scene, raster: Any, references: Any,
                    counts: dict[str, int]) -> np.ndarray:
    """Pixels whose k x k samples hit the same object, on the same side, in BOTH renderers (and
    none of which is near a discontinuity of the model in the raster). Where a sample lies on
    an edge to within round-off, rasterization and ray casting may disagree about it (coverage
    at a silhouette; a ray slipping through the crack between two triangles and hitting the
    far side): such a pixel is an edge pixel, judged with the sub-pixel bound
    (``coverage_masks``)."""
    return coverage_masks(scene, raster, references, counts).interior

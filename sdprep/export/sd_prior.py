"""An info's ``sd_map`` as SD-prior models take it: fixed-count polylines with a one-hot class, a BEV raster.

Plain numpy and OpenCV (no mmcv, no torch), for a dataset's pipeline step:

- :func:`sd_vectors`: every SD polyline resampled to ``n_points`` points evenly spaced along it (ends
  kept; :func:`sdprep.raster.vectors.resample`), optionally normalised to [0, 1] over the point-cloud
  range as MapTR normalises its GT points, with a one-hot road class per polyline (the polyline
  tokens SMERF-style models embed), padded to ``max_polylines`` with a mask where a fixed count is
  needed;
- :func:`sd_raster`: the polylines burnt into a BEV canvas on MapTR's grid (its aux segmentation's
  ``line_ego_to_mask``: column ``int((x - x0) * W / (x1 - x0))``, row ``int((y - y0) * H / (y1 - y0))``,
  ``cv2.polylines`` ``thickness`` pixels wide), one channel for every way or one per class.

Coordinates are the info's frame (nuScenes: MapTRv2's LiDAR patch frame; av2: the ego frame), so the
canvas lines up with MapTRv2's own GT masks: ``(200, 100)`` (H, W) for its nuScenes configs, ``(100,
200)`` for av2 (:data:`MAPTR_BEV_HW`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final

import cv2
import numpy as np
from numpy.typing import NDArray

from sdprep.errors import ConfigError
from sdprep.raster.vectors import VECTOR_CLASSES, resample

#: Points per polyline by default: MapTRv2's ``fixed_ptsnum_per_gt_line`` (its configs).
SD_POINTS: Final[int] = 20
#: MapTRv2's BEV grid (bev_h_, bev_w_) of its nuScenes and av2 configs.
MAPTR_BEV_HW: Final[dict[str, tuple[int, int]]] = {"nuscenes": (200, 100), "av2": (100, 200)}
#: Line width of MapTRv2's aux segmentation masks (``line_ego_to_mask(..., thickness=3)``), pixels.
MAPTR_THICKNESS_PX: Final[int] = 3


@dataclass(frozen=True)
class SdVectors:
    """A sample's SD polylines at a fixed count.

    ``points`` (L, n_points, 2) float32 (metres in the info's frame, or [0, 1] when normalised);
    ``one_hot`` (L, C) float32 over ``classes``; ``mask`` (L,) bool, False for padding;
    ``osm_id`` (L,) int64, ``oneway`` (L,) int8, ``lanes`` (L,) int16 (0 for padding).
    """

    points: NDArray[np.float32]
    one_hot: NDArray[np.float32]
    mask: NDArray[np.bool_]
    osm_id: NDArray[np.int64]
    oneway: NDArray[np.int8]
    lanes: NDArray[np.int16]
    classes: tuple[str, ...]


def _class_index(sd_map: Mapping[str, Any], classes: Sequence[str]) -> NDArray[np.int64]:
    """Each polyline's index into ``classes`` (-1 for a class not among them)."""
    lookup = {c: k for k, c in enumerate(classes)}
    return np.array([lookup.get(str(c), -1) for c in sd_map["road_class"]], dtype=np.int64)


def sd_vectors(
    sd_map: Mapping[str, Any],
    n_points: int = SD_POINTS,
    classes: Sequence[str] = VECTOR_CLASSES,
    pc_range: Sequence[float] | None = None,
    max_polylines: int | None = None,
) -> SdVectors:
    """``sd_map``'s polylines resampled to ``n_points`` each, with a one-hot of their class.

    ``classes``: the one-hot's classes in order (default every road class of sdprep's OSM table; a
    polyline of another class is dropped). ``pc_range`` (x0, y0, z0, x1, y1, z1): normalise x, y to
    [0, 1] over it (points outside fall outside [0, 1]). ``max_polylines``: pad (mask False) or cut
    to that many, in the file's order.
    """
    if n_points < 2:
        raise ConfigError(f"n_points must be >= 2, got {n_points}")
    idx = _class_index(sd_map, classes)
    keep = np.flatnonzero(idx >= 0)
    if max_polylines is not None:
        keep = keep[:max_polylines]
    total = len(keep) if max_polylines is None else max_polylines
    points = np.zeros((total, n_points, 2), np.float32)
    one_hot = np.zeros((total, len(classes)), np.float32)
    mask = np.zeros(total, bool)
    osm_id, oneway, lanes = np.zeros(total, np.int64), np.zeros(total, np.int8), np.zeros(total, np.int16)
    lines = sd_map["polylines"]
    for row, k in enumerate(keep):
        points[row] = resample(np.asarray(lines[k], np.float32)[:, :2], n_points)
        one_hot[row, idx[k]] = 1.0
        mask[row] = True
        osm_id[row], oneway[row], lanes[row] = sd_map["osm_id"][k], sd_map["oneway"][k], sd_map["lanes"][k]
    if pc_range is not None:
        lo = np.array([pc_range[0], pc_range[1]], np.float32)
        size = np.array([pc_range[3] - pc_range[0], pc_range[4] - pc_range[1]], np.float32)
        points[mask] = (points[mask] - lo) / size
    return SdVectors(points, one_hot, mask, osm_id, oneway, lanes, tuple(classes))


def sd_raster(
    sd_map: Mapping[str, Any],
    pc_range: Sequence[float],
    canvas_hw: tuple[int, int],
    thickness_px: int = MAPTR_THICKNESS_PX,
    classes: Sequence[str] | None = None,
) -> NDArray[np.uint8]:
    """(C, H, W) uint8 0/1: ``sd_map`` burnt into MapTR's BEV grid of ``pc_range`` at ``canvas_hw``.

    ``classes`` None: one channel of every way; else one channel per class, in order. Row i grows
    with y and column j with x, as MapTR's masks (no flip).
    """
    h, w = canvas_hw
    if h < 1 or w < 1 or thickness_px < 1:
        raise ConfigError(f"canvas {canvas_hw} and thickness {thickness_px} must be positive")
    channels = 1 if classes is None else len(classes)
    out = np.zeros((channels, h, w), np.uint8)
    which = np.zeros(len(sd_map["polylines"]), np.int64) if classes is None else _class_index(sd_map, classes)
    sx, sy = w / (pc_range[3] - pc_range[0]), h / (pc_range[4] - pc_range[1])
    # MapTR's arithmetic: scale about the origin, then shift by half the canvas (a centred range)
    tx = w / 2 if pc_range[0] == -pc_range[3] else -pc_range[0] * sx
    ty = h / 2 if pc_range[1] == -pc_range[4] else -pc_range[1] * sy
    for line, c in zip(sd_map["polylines"], which, strict=True):
        xy = np.asarray(line, np.float64)[:, :2]
        if c < 0 or len(xy) < 2:
            continue
        px = np.stack([xy[:, 0] * sx + tx, xy[:, 1] * sy + ty], axis=1).astype(np.int32)
        cv2.polylines(out[c], [px.reshape(-1, 1, 2)], False, color=1, thickness=thickness_px)
    return out


__all__ = ["MAPTR_BEV_HW", "MAPTR_THICKNESS_PX", "SD_POINTS", "SdVectors", "sd_raster", "sd_vectors"]

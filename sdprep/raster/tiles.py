"""Pure rasterizing: map-frame layers -> ego-centred uint8 tiles (C, H, W) of 0/1. No files here.

Per tile: the tile's footprint polygon in the map frame queries each layer's STRtree
(``predicate="intersects"``), the candidates' vertices go through one affine to OpenCV pixel
coordinates (centres on integers, so the u - 0.5, v - 0.5 of docs/contract.md section 3; 4 fractional
bits), and OpenCV burns them: one ``fillPoly`` call per polygon (its exterior and holes, even-odd
within the polygon, union across polygons) and one ``polylines`` call per line layer at the layer's
width.
"""

from __future__ import annotations

import cv2
import numpy as np
import shapely
from numpy.typing import NDArray

from sdprep.frames.poses import rotation_2d
from sdprep.frames.tile import TileSpec
from sdprep.raster.layers import Layer

SHIFT = 4
_ONE = 1 << SHIFT


class TileRasterizer:
    """Renders a fixed list of layers on a fixed tile grid for any ego pose."""

    def __init__(self, tile: TileSpec, layers: list[Layer]) -> None:
        self.tile = tile
        self.layers = layers
        self._thickness = [
            max(1, round(layer.width_m / tile.res_m_per_px)) if layer.kind == "line" else 0
            for layer in layers
        ]
        pad = max((layer.width_m for layer in layers), default=0.0) + tile.res_m_per_px
        self._corners_ego = np.array(
            [
                [tile.x_min_m - pad, tile.y_min_m - pad],
                [tile.x_max_m + pad, tile.y_min_m - pad],
                [tile.x_max_m + pad, tile.y_max_m + pad],
                [tile.x_min_m - pad, tile.y_max_m + pad],
            ]
        )

    def footprint(self, pose: tuple[float, float, float]) -> shapely.Polygon:
        """The tile (grown by the widest line) as a polygon in the map frame."""
        x, y, yaw = pose
        pts = self._corners_ego @ rotation_2d(yaw).T + [x, y]
        return shapely.Polygon(pts)

    def render(self, pose: tuple[float, float, float]) -> NDArray[np.uint8]:
        """(C, H, W) uint8 0/1 for the ego pose (x_m, y_m, yaw_rad) in the map frame."""
        h, w = self.tile.shape
        out = np.zeros((len(self.layers), h, w), np.uint8)
        box = self.footprint(pose)
        a = self.tile.map_to_pixel_affine(np.array(pose))
        lin = a[:, :2].T * _ONE
        off = (a[:, 2] - 0.5) * _ONE

        def px(coords: NDArray[np.float64]) -> NDArray[np.int32]:
            return np.round(coords @ lin + off).astype(np.int32)

        for c, layer in enumerate(self.layers):
            idx = layer.tree.query(box, predicate="intersects")
            if idx.size == 0:
                continue
            canvas = out[c]
            if layer.kind == "polygon":
                for i in idx:
                    cv2.fillPoly(canvas, [px(r) for r in layer.parts[i]], 1, lineType=cv2.LINE_8, shift=SHIFT)
            else:
                lines = [px(layer.parts[i][0]) for i in idx]
                cv2.polylines(canvas, lines, False, 1, self._thickness[c], lineType=cv2.LINE_8, shift=SHIFT)
        return out

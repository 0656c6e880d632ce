"""The ``sd`` tile drawn from a sample's polylines with the rasterizer's own line drawing.

:func:`draw_sd` burns the polylines into the channels a store's manifest names (``road``: every way;
a class name: the ways of that class) at the store's SD line width, through
:func:`sdprep.raster.tiles.draw_ego_lines` (the steps of the vector renderer that burnt the store's
tiles), so that a corrupted tile and the corrupted polylines show the same map. The clean polylines
drawn back give the stored tile within the IoU docs/model.md states (the polylines are clipped to
the tile and stored as float32; tests/sdprior/test_draw.py measures it).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sdprep.frames.tile import TileSpec
from sdprep.raster.tiles import draw_ego_lines
from sdprep.raster.vectors import VECTOR_CLASSES
from sdprep.sdprior.polylines import SdPolylines


def draw_sd(
    polys: SdPolylines,
    tile: TileSpec,
    channels: tuple[str, ...],
    width_m: float,
    out: NDArray[np.uint8] | None = None,
) -> NDArray[np.uint8]:
    """(C, H, W) uint8 0/1: ``polys`` (ego frame of ``tile``) burnt into ``channels`` at ``width_m``.

    ``out``: a zero (C, H, W) uint8 array to draw into (returned), else a new one.
    """
    canvas = np.zeros((len(channels), *tile.shape), np.uint8) if out is None else out
    for c, name in enumerate(channels):
        chosen = polys if name == "road" else polys.take(polys.road_class == VECTOR_CLASSES.index(name))
        draw_ego_lines(canvas[c], tile, chosen.xy_m, chosen.lengths, width_m)
    return canvas


__all__ = ["draw_sd"]

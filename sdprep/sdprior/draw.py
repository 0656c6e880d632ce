"""The ``sd`` tile drawn from a sample's polylines with the rasterizer's own line drawing.

:func:`draw_sd` burns the polylines into the channels a store's manifest names (``road``: every way;
a class name: the ways of that class) at the store's SD line width, through
:func:`sdprep.raster.tiles.draw_ego_lines` (the steps of the vector renderer that burnt the store's
tiles), so that a corrupted tile and the corrupted polylines show the same map; :func:`draw_sd_batch`
draws a batch of samples' tiles (:class:`sdprep.sdprior.polylines.SdBatch`) with one pixel
conversion per channel. The clean polylines drawn back give the stored tile within the IoU
docs/model.md states (the polylines are clipped to the tile and stored as float32;
tests/bev/test_sd_corruption.py measures it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sdprep.frames.tile import TileSpec
from sdprep.raster.tiles import draw_ego_lines_many
from sdprep.raster.vectors import VECTOR_CLASSES, PolylineShard
from sdprep.sdprior.corrupt import corrupt_batch
from sdprep.sdprior.polylines import SdBatch, SdPolylines
from sdprep.sdprior.spec import CorruptionSpec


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
    draw_sd_batch(SdBatch.of([polys]), tile, channels, width_m, canvas[None])
    return canvas


def draw_sd_batch(
    batch: SdBatch,
    tile: TileSpec,
    channels: tuple[str, ...],
    width_m: float,
    out: NDArray[np.uint8] | None = None,
) -> NDArray[np.uint8]:
    """(B, C, H, W) uint8 0/1: sample k's polylines of ``batch`` drawn as :func:`draw_sd` draws them.

    ``out``: a zero (B, C, H, W) uint8 array to draw into (returned), else a new one.
    """
    canvas = np.zeros((batch.n_samples, len(channels), *tile.shape), np.uint8) if out is None else out
    polys = batch.polys
    for c, name in enumerate(channels):
        if name == "road":
            chosen, offsets = polys, batch.sample_offsets
        else:
            keep = polys.road_class == VECTOR_CLASSES.index(name)
            sub = batch.select(keep)
            chosen, offsets = sub.polys, sub.sample_offsets
        draw_ego_lines_many(canvas[:, c], tile, chosen.xy_m, chosen.lengths, offsets, width_m)
    return canvas


@dataclass(frozen=True)
class CorruptedSd:
    """One sample's corrupted SD prior.

    Its tile (C, H, W), or None where the stored tile shows it (only classes changed, and no channel
    draws a class), and, when asked, its polylines: row ``row`` of ``shard``.
    """

    tile: NDArray[np.uint8] | None
    shard: PolylineShard | None
    row: int


def corrupt_and_draw(
    clean: SdBatch,
    spec: CorruptionSpec,
    *,
    tokens: Sequence[str],
    cities: Sequence[str],
    poses: ArrayLike,
    tile: TileSpec,
    channels: tuple[str, ...],
    width_m: float,
    epoch: int = 0,
    with_shard: bool = False,
) -> list[CorruptedSd | None]:
    """A batch's SD prior under ``spec``: per sample its tile drawn from its corrupted polylines.

    :func:`sdprep.sdprior.corrupt.corrupt_batch` (unclipped: the drawing lights the range's edge
    pixels as the rasterizer would) and :func:`draw_sd_batch` of the samples whose drawn lines it
    changed; None for a sample it leaves alone (every level 0, or ``mix`` drew level 0), which keeps
    its stored tile and polylines. A sample whose classes alone changed (``reclass``) keeps its
    stored tile when every channel is ``road`` (tile None): drawn again, it would only differ from
    the stored one where OpenCV redraws a clipped line. ``with_shard``: the corrupted polylines too,
    as one :class:`PolylineShard` of the changed samples.
    """
    bad, changed, lines = corrupt_batch(
        clean, spec, tokens=tokens, cities=cities, poses=poses, tile=tile, epoch=epoch, clip=False
    )
    out: list[CorruptedSd | None] = [None] * clean.n_samples
    keep = np.flatnonzero(changed)
    if keep.size == 0:
        return out
    bad = bad.take_samples(keep)
    redraw = lines[keep] | any(c != "road" for c in channels)
    drawn = np.flatnonzero(redraw)
    tiles = draw_sd_batch(bad.take_samples(drawn), tile, channels, width_m) if drawn.size else None
    slot = np.cumsum(redraw) - 1
    shard = bad.to_shard() if with_shard else None
    for r, k in enumerate(keep.tolist()):
        image = tiles[slot[r]] if tiles is not None and redraw[r] else None
        out[k] = CorruptedSd(image, shard, r)
    return out


__all__ = ["CorruptedSd", "corrupt_and_draw", "draw_sd", "draw_sd_batch"]

"""The ``sd`` tile drawn from a sample's polylines with the rasterizer's own line drawing.

:func:`draw_sd` burns the polylines into the channels a store's manifest names (``road``: every way;
a class name: the ways of that class) at the store's SD line width, through
:func:`sdprep.raster.tiles.draw_ego_lines` (the steps of the vector renderer that burnt the store's
tiles), so that a corrupted tile and the corrupted polylines show the same map; :func:`draw_sd_batch`
draws a batch of samples' tiles (:class:`sdprep.sdprior.polylines.SdBatch`) with one pixel
conversion per channel. The raster members edit a tile instead: :func:`mask_tiles` zeroes the
masked cells, :func:`perturb_sd` moves it as the SD noise does. The clean polylines drawn back give
the stored tile within the IoU
docs/model.md states (the polylines are clipped to the tile and stored as float32;
tests/bev/test_sd_corruption.py measures it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from sdprep.frames.tile import TileSpec
from sdprep.raster.tiles import draw_ego_lines_many
from sdprep.raster.vectors import VECTOR_CLASSES, PolylineShard
from sdprep.sdprior.corrupt import CLASS_ONLY, RASTER_MEMBERS, MaskGrid, cell_pixel_edges, corrupt_stages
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
    inner_px: NDArray[np.int64] | None = None,
    samples: NDArray[np.int64] | None = None,
) -> NDArray[np.uint8]:
    """(B, C, H, W) uint8 0/1: sample k's polylines of ``batch`` drawn as :func:`draw_sd` draws them.

    ``samples`` (K,): those samples only, tile k of (K, C, H, W) showing sample ``samples[k]``.
    ``out``: a zero array of that shape to draw into (returned), else a new one. ``inner_px`` (one
    per tile): only tile k less ``inner_px[k]`` pixels on each side is wanted; the segments that
    cannot light it are not drawn (:func:`sdprep.raster.tiles.draw_ego_lines_many`: that window's
    pixels are the whole drawing's, the rest is not).
    """
    n = batch.n_samples if samples is None else len(samples)
    canvas = np.zeros((n, len(channels), *tile.shape), np.uint8) if out is None else out
    polys = batch.polys
    for c, name in enumerate(channels):
        if name == "road":
            chosen, offsets = polys, batch.sample_offsets
        else:
            keep = polys.road_class == VECTOR_CLASSES.index(name)
            sub = batch.select(keep)
            chosen, offsets = sub.polys, sub.sample_offsets
        draw_ego_lines_many(
            canvas[:, c], tile, chosen.xy_m, chosen.lengths, offsets, width_m, inner_px, samples
        )
    return canvas


def perturb_sd(
    sd: NDArray[np.uint8],
    margin_px: int,
    res_m: float,
    shift: tuple[float, float, float],
    out_hw: tuple[int, int],
    ego_px: tuple[float, float],
) -> NDArray[np.uint8]:
    """The SD tile as seen from an ego displaced by ``shift`` (ego frame), cropped to ``out_hw``.

    ``sd`` (C, H + 2m, W + 2m) carries ``margin_px`` around the tile; content from outside it is 0.
    Rows grow to the left (+y), columns forward (+x); rotation about the ego at ``ego_px`` (u, v) of the
    margin-free tile. The SD noise's move (:class:`sdprep.bev.noise.SdNoise`) and the ``pose``
    member's (with ``margin_px`` 0: the whole stored range in and out).
    """
    dx, dy, yaw = shift
    h, w = out_hw
    # output pixel (u, v) at ego point p -> source point R p + t, in margin-tile pixels
    cx, cy = ego_px
    c, s = math.cos(yaw), math.sin(yaw)  # rotation_2d(yaw), without numpy's cost on a 2 x 2
    m = np.array(
        [
            [c, -s, cx + margin_px - (c * cx - s * cy) + dx / res_m],
            [s, c, cy + margin_px - (s * cx + c * cy) + dy / res_m],
        ]
    )
    out = np.empty((sd.shape[0], h, w), np.uint8)
    for k in range(sd.shape[0]):
        cv2.warpAffine(
            sd[k],
            m,
            (w, h),
            dst=out[k],
            flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
    return out


def mask_tiles(tiles: NDArray[np.uint8], grids: Sequence[MaskGrid | None], tile: TileSpec) -> None:
    """Zero, in place, the masked cells of ``grids[k]`` in ``tiles[k]`` ((B, C, H, W) of ``tile``).

    The cells' edges lie on pixel edges (:func:`sdprep.sdprior.corrupt.cell_pixel_edges`, the grids'
    metres are those pixels), so a cell is a block of whole pixels: P-MapNet's masking of the
    prior's raster.
    """
    for grid in sorted({g.grid for g in grids if g is not None}):
        rows = [k for k, g in enumerate(grids) if g is not None and g.grid == grid]
        col_edges, row_edges = cell_pixel_edges(tile, grid)
        cols_px, rows_px = col_edges[1:] - col_edges[:-1], row_edges[1:] - row_edges[:-1]
        kept = ~np.stack([grids[k].masked for k in rows])  # type: ignore[union-attr]
        keep = np.repeat(np.repeat(kept, cols_px, axis=2), rows_px, axis=1).view(np.uint8)  # (n, H, W)
        for r, k in enumerate(rows):  # in place, tile by tile: a fancy-indexed *= copies them twice
            np.multiply(tiles[k], keep[r], out=tiles[k])


@dataclass(frozen=True)
class CorruptedSd:
    """One sample's corrupted SD prior.

    ``tile`` (C, H, W), or None where the stored tile shows it (only classes changed and no channel
    draws a class, no line moved, or ``pose`` alone); ``pose``: the ``pose`` member's draw
    (dx_m, dy_m, yaw_rad) still to apply to the tile, by :func:`perturb_sd` as the SD noise applies
    its own (:func:`sdprep.sdprior.corrupt.then_shift` composes the two), or None; when asked, its
    polylines (every member applied, ``pose`` included): row ``row`` of ``shard``.
    """

    tile: NDArray[np.uint8] | None
    shard: PolylineShard | None
    row: int
    pose: tuple[float, float, float] | None = None


def needs_polylines(spec: CorruptionSpec, channels: tuple[str, ...], with_shard: bool) -> bool:
    """Whether :func:`corrupt_and_draw` reads the clean polylines for ``spec``.

    Not when every member is a raster one (``mask``, ``pose``) or changes classes only while no
    channel draws a class, and the polylines are not asked for: the tiles then follow from the
    stored ones and the draws alone (a batch of :meth:`SdBatch.empty` samples gives them).
    """
    on = {name for name, level in spec.levels if level > 0}
    classes = any(c != "road" for c in channels)
    lines = any(n not in RASTER_MEMBERS and (n not in CLASS_ONLY or classes) for n in on)
    return with_shard or lines


def corrupt_and_draw(
    clean: SdBatch,
    spec: CorruptionSpec,
    *,
    stored: Sequence[NDArray[np.uint8]],
    tokens: Sequence[str],
    cities: Sequence[str],
    poses: ArrayLike,
    tile: TileSpec,
    channels: tuple[str, ...],
    width_m: float,
    epoch: int = 0,
    with_shard: bool = False,
    out: NDArray[np.uint8] | None = None,
    inner_px: int = 0,
) -> list[CorruptedSd | None]:
    """A batch's SD prior under ``spec``: per sample its tile and, ``with_shard``, its polylines.

    ``stored``: each sample's stored tile (C, H, W) of ``tile`` (margin included). The members before
    the raster ones (:func:`sdprep.sdprior.corrupt.corrupt_stages`, unclipped: the drawing lights the
    range's edge pixels as the rasterizer would) give the polylines the tile is drawn from
    (:func:`draw_sd_batch`), for the samples whose lines they moved, added, deleted or cut; the
    others keep their stored tile. A sample whose classes alone changed (``reclass``) keeps its
    stored tile when every channel is ``road``: drawn again, it would only differ from the stored
    one where OpenCV redraws a clipped line. Then ``mask`` zeroes the masked cells
    (:func:`mask_tiles`), and ``pose`` is left to the caller as a move of the tile
    (:attr:`CorruptedSd.pose`, one resampling with the SD noise's when both apply). None for a
    sample the spec leaves alone (every level 0, or ``mix`` drew level 0), which keeps its stored
    tile and polylines. ``with_shard``: the polylines after every member, as one
    :class:`PolylineShard` of the changed samples. ``out``: a (>= B, C, H, W) uint8 array, C-contiguous,
    the drawn tiles are drawn into (a caller's buffer kept from batch to batch: no fresh pages to
    fault in per batch); the returned tiles are then views of it, valid until it is drawn into again.
    ``inner_px``: only the tile less that many pixels on each side is read of a sample that ``pose``
    leaves in place (the caller crops the margin and moves nothing): lines that light none of it
    are not drawn there, whose pixels are then the whole drawing's only inside it.
    """
    st = corrupt_stages(
        clean,
        spec,
        tokens=tokens,
        cities=cities,
        poses=poses,
        tile=tile,
        epoch=epoch,
        clip=False,
        final=with_shard,
    )
    result: list[CorruptedSd | None] = [None] * clean.n_samples
    keep = np.flatnonzero(st.changed)
    if keep.size == 0:
        return result
    masked, posed = st.edits.masked, st.edits.posed
    redraw = st.lines_changed | (st.classes_changed & any(c != "road" for c in channels))
    drawn = np.flatnonzero(redraw)
    tiles: list[NDArray[np.uint8] | None] = [None] * clean.n_samples
    if drawn.size:
        canvas = None
        if out is not None:
            canvas = out[: drawn.size]
            canvas[...] = 0
        inner = np.where(posed[drawn], 0, inner_px) if inner_px else None  # a posed tile moves: all of it
        some = None if drawn.size == clean.n_samples else drawn  # the others: not gathered out
        images = draw_sd_batch(st.lines, tile, channels, width_m, canvas, inner, some)
        for k, image in zip(drawn.tolist(), images, strict=True):
            tiles[k] = image
    edit = np.flatnonzero(masked).tolist()
    if edit:  # drawn or stored, then masked
        base = np.stack([stored[k] if tiles[k] is None else tiles[k] for k in edit])  # type: ignore[misc]
        mask_tiles(base, [st.edits.masks[k] for k in edit], tile)
        for r, k in enumerate(edit):
            tiles[k] = base[r]
    shard = None
    if with_shard:
        assert st.final is not None
        shard = st.final.take_samples(keep).to_shard()
    for r, k in enumerate(keep.tolist()):
        move = tuple(float(v) for v in st.edits.shifts[k]) if posed[k] else None
        result[k] = CorruptedSd(tiles[k], shard, r, move)  # type: ignore[arg-type]
    return result


__all__ = [
    "CorruptedSd",
    "corrupt_and_draw",
    "draw_sd",
    "draw_sd_batch",
    "mask_tiles",
    "needs_polylines",
    "perturb_sd",
]

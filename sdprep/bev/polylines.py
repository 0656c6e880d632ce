"""The Dataset's SD polylines: one sample's polylines as the model sees them, and their collate.

A sample's stored polylines (``sd_polylines``, clipped to the SD tile, ego frame) are moved by the
same SD noise as its tile (:func:`sdprep.sdprior.draw.perturb_sd` samples the source tile at
``R(yaw) p + (dx, dy)`` for an output point ``p``, so a stored vertex ``q`` moves to
``R(yaw)^T (q - (dx, dy))``), clipped to the margin-free tile the Dataset returns (shapely's
``clip_by_rect``, all of a sample's polylines in one call; a piece that leaves and re-enters gives
two; the rasterizer's own move and clip, :func:`sdprep.raster.vectors.to_ego` and
:func:`~sdprep.raster.vectors.clip_lines`), and optionally resampled to a fixed number of points
each (MapTR-style models).

Batches pack them (:func:`pack`): ``sd_polylines`` float32 (V, 2), every polyline's vertices one
after the other, and ``sd_polyline_offsets`` int64 (L + 1,) (polyline l is
``sd_polylines[offsets[l]:offsets[l + 1]]``); with a fixed count N, ``sd_polylines`` is (L, N, 2)
and ``sd_polyline_offsets`` is ``arange(L + 1) * N``. ``sd_polyline_batch`` int64 (B + 1,): the
polylines of batch sample b are ``batch[b] .. batch[b + 1]``. Attributes per polyline, int64 (L,):
``sd_polyline_class`` (index into the manifest's ``sd_vectors.classes``), ``sd_polyline_osm_id``,
``sd_polyline_oneway``, ``sd_polyline_lanes``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
import shapely
from numpy.typing import NDArray

from sdprep.frames.poses import rotation_2d
from sdprep.frames.tile import TileSpec
from sdprep.raster.vectors import PolylineShard, clip_lines, resample, to_ego

#: The per-polyline attributes a sample carries, as int64 (L,) each (key suffixes of the batch).
ATTRIBUTES: Final[tuple[str, ...]] = ("class", "osm_id", "oneway", "lanes")
_FIELD = {"class": "road_class", "osm_id": "osm_id", "oneway": "oneway", "lanes": "lanes"}


@dataclass
class SamplePolylines:
    """One sample's polylines: vertices (ego frame, metres, float32) and int64 attributes."""

    lines: list[NDArray[np.float32]]
    attrs: dict[str, NDArray[np.int64]]


def sample_polylines(
    shard: PolylineShard,
    j: int,
    tile: TileSpec,
    clip: bool,
    shift: tuple[float, float, float] | None = None,
    points: int | None = None,
) -> SamplePolylines:
    """Row ``j`` of ``shard``: moved by the SD noise ``shift`` (dx_m, dy_m, yaw_rad), clipped to ``tile``.

    ``clip``: clip to ``tile`` (needed when the stored range is larger: an SD margin, or a shift);
    ``points``: resample each polyline to that many points.
    """
    a, b = int(shard.sample_offsets[j]), int(shard.sample_offsets[j + 1])
    v0, v1 = int(shard.vertex_offsets[a]), int(shard.vertex_offsets[b])
    xy = shard.xy_m[v0:v1].astype(np.float64)
    counts = np.diff(shard.vertex_offsets[a : b + 1])
    attrs = {k: np.asarray(getattr(shard, _FIELD[k])[a:b], np.int64) for k in ATTRIBUTES}
    if shift is not None:
        dx, dy, yaw = shift
        xy = to_ego(xy, np.array([dx, dy]), rotation_2d(yaw))
    if b == a:
        lines: list[NDArray[np.float32]] = []
    elif clip or shift is not None:
        pieces, src = clip_lines(xy, np.repeat(np.arange(b - a), counts), b - a, tile)
        lines = [np.asarray(shapely.get_coordinates(g), np.float32) for g in pieces]
        attrs = {k: v[src] for k, v in attrs.items()}
    else:
        cuts = np.cumsum(counts)[:-1]
        lines = [p.astype(np.float32) for p in np.split(xy, cuts)]
    if points is not None:
        lines = [resample(line, points) for line in lines]
    return SamplePolylines(lines, attrs)


def pack(samples: list[SamplePolylines], points: int | None) -> dict[str, NDArray[np.generic]]:
    """The batch keys of the module docstring for ``samples`` (numpy; the Dataset makes tensors)."""
    lines = [line for s in samples for line in s.lines]
    per_sample = np.array([len(s.lines) for s in samples], np.int64)
    out: dict[str, NDArray[np.generic]] = {
        "sd_polyline_batch": np.concatenate([[0], np.cumsum(per_sample)]).astype(np.int64)
    }
    if points is None:
        counts = np.array([len(line) for line in lines], np.int64)
        out["sd_polylines"] = (
            np.concatenate(lines).astype(np.float32) if lines else np.zeros((0, 2), np.float32)
        )
    else:
        counts = np.full(len(lines), points, np.int64)
        out["sd_polylines"] = (
            np.stack(lines).astype(np.float32) if lines else np.zeros((0, points, 2), np.float32)
        )
    out["sd_polyline_offsets"] = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    for k in ATTRIBUTES:
        parts = [s.attrs[k] for s in samples]
        out[f"sd_polyline_{k}"] = np.concatenate(parts).astype(np.int64) if parts else np.zeros(0, np.int64)
    return out


__all__ = ["ATTRIBUTES", "SamplePolylines", "pack", "sample_polylines"]

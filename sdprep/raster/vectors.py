"""Per-sample SD polylines: the aligned skeleton's ways clipped to each tile, in the ego frame.

``rasterize`` writes them beside the ``sd`` tiles (docs/contract.md section 6, docs/rasterize.md),
from the same skeleton and the same pose: for a shard of poses at a time, the tiles' footprints
(the SD tile range, margin included) query one STRtree over the skeleton's line parts (shapely's
vectorised query), every candidate part is moved into its tile's ego frame in one numpy pass
(:func:`to_ego`), and ``shapely.clip_by_rect`` clips them all in one call to the SD tile range
(:func:`clip_lines`); a way that leaves and re-enters the tile gives one polyline per piece. The
Dataset moves and clips a sample's stored polylines with the same two functions. Each polyline
keeps its way's ``road_class`` (an index into :data:`VECTOR_CLASSES`), ``osm_id``, ``oneway`` and
``lanes``.

A shard's polylines are one :class:`PolylineShard`: ragged arrays packed with offsets (polylines
per sample, vertices per polyline), written into the store as one element of the ``sd_polylines``
array (:func:`encode_shard`: an uncompressed ``.npz`` of plain arrays, compressed by the array's
zstd; read back with ``allow_pickle=False``).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import shapely
from numpy.typing import NDArray

from sdprep.errors import InputFileError
from sdprep.frames.poses import rotation_2d
from sdprep.frames.tile import TileSpec
from sdprep.raster.config import SD_CLASS_CHANNELS

#: The road classes a polyline's ``road_class`` code indexes (the OSM class table's classes, in order).
VECTOR_CLASSES: Final[tuple[str, ...]] = SD_CLASS_CHANNELS
#: The arrays of one shard's record, in the order they are written (docs/contract.md section 6).
SHARD_FIELDS: Final[tuple[str, ...]] = (
    "sample_offsets",
    "vertex_offsets",
    "xy_m",
    "road_class",
    "osm_id",
    "oneway",
    "lanes",
)


@dataclass
class WayTable:
    """A city's skeleton as line parts (a MultiLineString way gives one part per line) with attributes."""

    parts: NDArray[np.object_]  # (P,) shapely LineStrings, map frame, metres
    road_class: NDArray[np.int8]  # (P,) index into VECTOR_CLASSES
    osm_id: NDArray[np.int64]
    oneway: NDArray[np.int8]
    lanes: NDArray[np.int16]
    tree: shapely.STRtree

    def __getstate__(self) -> tuple[NDArray[np.float64], NDArray[np.int64], tuple[NDArray[np.integer], ...]]:
        # pickled to worker processes as vertex arrays; the lines and their tree are rebuilt there
        xy, idx = shapely.get_coordinates(self.parts, return_index=True)
        return xy, idx, (self.road_class, self.osm_id, self.oneway, self.lanes)

    def __setstate__(
        self, state: tuple[NDArray[np.float64], NDArray[np.int64], tuple[NDArray[np.integer], ...]]
    ) -> None:
        xy, idx, attrs = state
        self.road_class, self.osm_id = np.asarray(attrs[0], np.int8), np.asarray(attrs[1], np.int64)
        self.oneway, self.lanes = np.asarray(attrs[2], np.int8), np.asarray(attrs[3], np.int16)
        n = len(self.road_class)
        self.parts = _lines(xy, idx, n)
        self.tree = shapely.STRtree(self.parts)

    @classmethod
    def from_skeleton(
        cls,
        geometry: NDArray[np.object_],
        road_class: list[str],
        osm_id: NDArray[np.int64],
        oneway: NDArray[np.int8],
        lanes: NDArray[np.int16],
    ) -> WayTable:
        """The skeleton's ways (LineString / MultiLineString, map frame) exploded into line parts."""
        geoms = np.asarray(geometry, dtype=object)
        parts, way = (
            shapely.get_parts(geoms, return_index=True) if len(geoms) else (np.array([]), np.array([]))
        )
        keep = ~shapely.is_empty(parts) if len(parts) else np.zeros(0, bool)
        parts, way = np.asarray(parts[keep], dtype=object), np.asarray(way[keep], dtype=np.int64)
        code = {c: k for k, c in enumerate(VECTOR_CLASSES)}
        cls_code = np.array([code[c] for c in road_class], dtype=np.int8).reshape(-1)
        return cls(
            parts,
            cls_code[way],
            np.asarray(osm_id, np.int64)[way],
            np.asarray(oneway, np.int8)[way],
            np.asarray(lanes, np.int16)[way],
            shapely.STRtree(parts),
        )


def _lines(xy: NDArray[np.float64], idx: NDArray[np.int64], n: int) -> NDArray[np.object_]:
    """(n,) LineStrings of the vertices ``xy`` grouped by ``idx`` (0 .. n - 1, each at least 2 vertices)."""
    if n == 0:
        return np.array([], dtype=object)
    out: NDArray[np.object_] = np.asarray(shapely.linestrings(xy, indices=idx), dtype=object)
    return out


@dataclass
class PolylineShard:
    """The polylines of one shard's samples, ragged arrays packed with offsets.

    Sample i owns polylines ``sample_offsets[i] .. sample_offsets[i + 1]``, polyline k the vertices
    ``xy_m[vertex_offsets[k] : vertex_offsets[k + 1]]`` (ego frame, metres, float32).
    """

    sample_offsets: NDArray[np.int64]  # (n + 1,)
    vertex_offsets: NDArray[np.int64]  # (L + 1,)
    xy_m: NDArray[np.float32]  # (V, 2)
    road_class: NDArray[np.int8]  # (L,)
    osm_id: NDArray[np.int64]  # (L,)
    oneway: NDArray[np.int8]  # (L,)
    lanes: NDArray[np.int16]  # (L,)

    @property
    def n_samples(self) -> int:
        """Samples in the shard."""
        return len(self.sample_offsets) - 1

    @classmethod
    def concat(cls, shards: list[PolylineShard]) -> PolylineShard:
        """The shards' samples one after the other (runs of one city each, into one shard)."""
        s_off, v_off = [np.zeros(1, np.int64)], [np.zeros(1, np.int64)]
        n_lines = n_verts = 0
        for s in shards:
            s_off.append(s.sample_offsets[1:] + n_lines)
            v_off.append(s.vertex_offsets[1:] + n_verts)
            n_lines += len(s.road_class)
            n_verts += len(s.xy_m)
        return cls(
            np.concatenate(s_off),
            np.concatenate(v_off),
            np.concatenate([s.xy_m for s in shards]).reshape(-1, 2).astype(np.float32),
            np.concatenate([s.road_class for s in shards]).astype(np.int8),
            np.concatenate([s.osm_id for s in shards]).astype(np.int64),
            np.concatenate([s.oneway for s in shards]).astype(np.int8),
            np.concatenate([s.lanes for s in shards]).astype(np.int16),
        )

    @classmethod
    def empty(cls, n: int) -> PolylineShard:
        """``n`` samples without polylines (a city without an alignment)."""
        z = np.zeros(0, np.int64)
        return cls(
            np.zeros(n + 1, np.int64),
            np.zeros(1, np.int64),
            np.zeros((0, 2), np.float32),
            z.astype(np.int8),
            z,
            z.astype(np.int8),
            z.astype(np.int16),
        )


def to_ego(
    xy: NDArray[np.floating], origin_m: NDArray[np.floating], rot: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Points ``xy`` (V, 2) into the frame at ``origin_m`` rotated by ``rot``: ``rot^T (xy - origin)``.

    ``origin_m`` (2,) or (V, 2) and ``rot`` (2, 2) or (V, 2, 2) (:func:`sdprep.frames.poses.rotation_2d`
    of the frame's yaw) hold one frame for all points or one per point: the skeleton's vertices into
    each tile's ego frame (``ego = ego_R_map (map - t)``), a stored vertex ``q`` under the SD noise
    (``R(yaw)^T (q - (dx, dy))``).
    """
    d = np.asarray(xy, np.float64) - np.asarray(origin_m, np.float64)
    out: NDArray[np.float64] = np.matmul(d[:, None, :], rot)[:, 0]  # row d @ R = (R^T d)^T
    return out


def clip_lines(
    xy: NDArray[np.floating], line_of: NDArray[np.int64], n_lines: int, tile: TileSpec
) -> tuple[NDArray[np.object_], NDArray[np.int64]]:
    """The ``n_lines`` polylines of vertices ``xy`` (V, 2) clipped to ``tile`` in one ``clip_by_rect``.

    ``line_of``: each vertex's line (0 .. n_lines - 1, grouped). Returns the pieces (LineStrings of
    at least 2 vertices; a line that leaves and re-enters gives two) and the line each came from.
    """
    lines = _lines(np.asarray(xy, np.float64), line_of, n_lines)
    clipped = shapely.clip_by_rect(lines, tile.x_min_m, tile.y_min_m, tile.x_max_m, tile.y_max_m)
    pieces, src = shapely.get_parts(clipped, return_index=True)
    is_line = shapely.get_type_id(pieces) == shapely.GeometryType.LINESTRING
    keep = is_line & (shapely.get_num_coordinates(pieces) >= 2)
    return np.asarray(pieces[keep], dtype=object), np.asarray(src[keep], dtype=np.int64)


class SdVectorizer:
    """Clips a city's skeleton to the SD tile of any ego pose: :meth:`shard` for a shard of poses."""

    def __init__(self, tile: TileSpec, ways: WayTable | None) -> None:
        self.tile = tile
        self.ways = ways
        t = tile
        self._corners_ego = np.array(
            [[t.x_min_m, t.y_min_m], [t.x_max_m, t.y_min_m], [t.x_max_m, t.y_max_m], [t.x_min_m, t.y_max_m]]
        )

    def shard(self, poses: NDArray[np.float64]) -> PolylineShard:
        """The polylines of the ego poses (n, 3) (x_m, y_m, yaw_rad, map frame), clipped, ego frame."""
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        n = len(p)
        ways = self.ways
        if ways is None or len(ways.parts) == 0 or n == 0:
            return PolylineShard.empty(n)
        rot = rotation_2d(p[:, 2])  # (n, 2, 2) map_R_ego
        boxes = shapely.polygons(self._corners_ego @ rot.transpose(0, 2, 1) + p[:, None, :2])
        which, hits = ways.tree.query(boxes)  # bounding boxes: clip_by_rect drops what misses
        order = np.lexsort((hits, which))
        which, hits = which[order], hits[order]
        xy, idx = shapely.get_coordinates(ways.parts[hits], return_index=True)
        t_of = which[idx]  # each vertex moves with its tile's pose
        ego = to_ego(xy, p[t_of, :2], rot[t_of])
        pieces, src = clip_lines(ego, idx, len(hits), self.tile)
        vxy, vidx = shapely.get_coordinates(pieces, return_index=True)
        counts = np.bincount(vidx, minlength=len(pieces)).astype(np.int64)
        per_sample = np.bincount(which[src], minlength=n).astype(np.int64)
        part = hits[src]
        return PolylineShard(
            np.concatenate([[0], np.cumsum(per_sample)]).astype(np.int64),
            np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
            vxy.astype(np.float32),
            ways.road_class[part],
            ways.osm_id[part],
            ways.oneway[part],
            ways.lanes[part],
        )


def encode_shard(shard: PolylineShard) -> bytes:
    """One shard's record as bytes: an uncompressed ``.npz`` of :data:`SHARD_FIELDS` (plain arrays)."""
    buf = io.BytesIO()
    np.savez(buf, **{f: getattr(shard, f) for f in SHARD_FIELDS})
    return buf.getvalue()


def decode_shard(data: bytes, where: str) -> PolylineShard:
    """The :class:`PolylineShard` of :func:`encode_shard`'s bytes; ``where`` names it in errors."""
    try:
        with np.load(io.BytesIO(bytes(data)), allow_pickle=False) as z:
            fields = {f: np.asarray(z[f]) for f in SHARD_FIELDS}
    except (ValueError, KeyError, OSError, EOFError) as exc:
        raise InputFileError(f"{where} is damaged ({exc}): rasterize the store again") from None
    return PolylineShard(**fields)


def read_shard(array: Any, k: int, where: str) -> PolylineShard:
    """Shard ``k``'s record of the store array ``sd_polylines`` (one read), decoded."""
    return decode_shard(array[k : k + 1][0], f"{where}, sd_polylines shard {k}")


def resample(xy: NDArray[np.float32], n: int) -> NDArray[np.float32]:
    """``xy`` (k, 2) resampled to ``n`` points evenly spaced along its length (ends kept), float32."""
    if n < 2:
        raise ValueError(f"resample: n must be >= 2, got {n}")
    pts = np.asarray(xy, dtype=np.float64)
    seg = np.hypot(*np.diff(pts, axis=0).T) if len(pts) > 1 else np.zeros(0)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if len(pts) == 0:
        return np.zeros((n, 2), np.float32)
    if s[-1] <= 0:
        return np.repeat(pts[:1], n, axis=0).astype(np.float32)
    q = np.linspace(0.0, s[-1], n)
    out = np.stack([np.interp(q, s, pts[:, 0]), np.interp(q, s, pts[:, 1])], axis=1)
    return out.astype(np.float32)


__all__ = [
    "SHARD_FIELDS",
    "VECTOR_CLASSES",
    "PolylineShard",
    "SdVectorizer",
    "WayTable",
    "clip_lines",
    "decode_shard",
    "encode_shard",
    "read_shard",
    "resample",
    "to_ego",
]

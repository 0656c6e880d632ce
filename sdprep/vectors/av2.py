"""Argoverse 2 GT vectors as MapTRv2's av2 converter makes them, in its ego frame (x forward, y left, z up).

Behaviour read from hustvl/MapTR, branch ``maptrv2``, ``tools/maptrv2/custom_av2_map_converter.py``
(``extract_local_map`` and the functions it calls), written here against shapely 2 and for a log map
held once (:class:`Av2VectorMap`) rather than re-read per frame:

- the patch: the point-cloud range's rectangle (``pc_range`` x0 y0 z0 x1 y1 z1; default MapTRv2's av2
  ``[-30, -15, -5, 30, 15, 3]``: 60 m along x by 30 m) centred on the ego and rotated by its yaw, in
  the city frame;
- ``divider``: the lane boundaries between neighbouring lanes of the lane segments that are not
  intersections and whose polygon meets the patch (a segment's left boundary where it has a left
  neighbour, its right one where it has a right neighbour, the boundary two neighbours share once),
  chained into paths through the segments' predecessors and successors, simplified at 0.2 m, clipped to
  the patch; of those whose 1 m buffers overlap with IoU >= 0.9, the first is kept. (The converter's
  ``get_divider``, which keeps boundaries by painted mark, is not what its export calls.)
- ``ped_crossing``: the crossings meeting the patch, clipped to it; crossings whose minimum rotated
  rectangles run within 8 degrees of each other and whose boxes overlap are united; each polygon's
  exterior, counter-clockwise, clipped to the patch shrunk by 0.2 m and line-merged (pieces that stay
  apart are joined end to end, as the converter does);
- ``boundary``: the rings of the union of the drivable areas clipped to the patch, exteriors clockwise
  and interiors counter-clockwise, clipped to the patch shrunk by 0.2 m and line-merged;
- ``centerline``: the lane-segment centrelines (av2's ``get_lane_segment_centerline``, rounded to
  1 mm) of the segments meeting the patch, chained into paths through the lane graph, simplified at
  0.2 m, clipped to the patch and de-duplicated as the dividers.

Every instance is an (N, 3) float64 array in the ego frame, as the converter writes them (MapTRv2's av2
configs with ``code_size=3`` read z; its 2-D ones take ``[:, :2]``). Candidates are found with STRtrees
and kept in the map's own order, so the result is the converter's loop over every record; the lane
graph's paths are walked by :func:`sdprep.vectors.maptr.simple_paths` (networkx's order, as the
converter's ``all_simple_paths``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely import affinity, ops
from shapely.geometry import LineString, MultiLineString, MultiPolygon, Polygon, box

from sdprep.vectors.maptr import simple_paths

F64 = NDArray[np.float64]

#: MapTRv2's av2 point-cloud range (tools/maptrv2/custom_av2_map_converter.py, ``--pc-range`` default).
AV2_PC_RANGE: Final[tuple[float, ...]] = (-30.0, -15.0, -5.0, 30.0, 15.0, 3.0)
#: The classes of the converter's ``annotation``, in its order.
AV2_CLASSES: Final[tuple[str, ...]] = ("divider", "ped_crossing", "boundary", "centerline")
_SIMPLIFY_M: Final[float] = 0.2  # LineString.simplify(0.2, preserve_topology=True)
_SHRINK_M: Final[float] = 0.2  # local_patch = box(-max_x + 0.2, ...)
_DEDUPE_IOU: Final[float] = 0.90


@dataclass(frozen=True)
class _Lane:
    """What the converter uses of one lane segment (city frame, 3-D)."""

    id: int
    polygon: Polygon
    centerline: F64  # (N, 3), rounded to 1 mm
    left: F64  # (N, 3) left lane boundary
    right: F64
    predecessors: tuple[int, ...]
    successors: tuple[int, ...]
    left_neighbor: int | None
    right_neighbor: int | None
    is_intersection: bool


class Av2VectorMap:
    """One log map archive, prepared once: its lanes, crossings and drivable areas with STRtrees."""

    def __init__(self, static_map: Any) -> None:
        """``static_map``: av2's ``ArgoverseStaticMap`` of a log map archive (the adapter reads it)."""
        lanes = []
        for ls in static_map.get_scenario_lane_segments():
            lanes.append(
                _Lane(
                    int(ls.id),
                    Polygon(ls.polygon_boundary),
                    np.asarray(static_map.get_lane_segment_centerline(ls.id), np.float64).round(3),
                    np.asarray(ls.left_lane_boundary.xyz, np.float64),
                    np.asarray(ls.right_lane_boundary.xyz, np.float64),
                    tuple(int(p) for p in ls.predecessors),
                    tuple(int(s) for s in ls.successors),
                    None if ls.left_neighbor_id is None else int(ls.left_neighbor_id),
                    None if ls.right_neighbor_id is None else int(ls.right_neighbor_id),
                    bool(ls.is_intersection),
                )
            )
        self.lanes = lanes
        lane_polys = np.array([ln.polygon for ln in lanes], dtype=object)
        self._lane_valid = np.asarray(shapely.is_valid(lane_polys), bool).reshape(-1)
        self._lane_tree = shapely.STRtree(lane_polys)
        self.crossings = [Polygon(pc.polygon) for pc in static_map.get_scenario_ped_crossings()]
        self._crossing_tree = shapely.STRtree(np.array(self.crossings, dtype=object))
        self.areas = [Polygon(da.xyz) for da in static_map.get_scenario_vector_drivable_areas()]
        self._area_tree = shapely.STRtree(np.array(self.areas, dtype=object))

    def _meeting(self, tree: shapely.STRtree, patch: Polygon) -> NDArray[np.int64]:
        """Indices (in the map's order) of the geometries of ``tree`` that meet ``patch``."""
        idx = tree.query(patch, predicate="intersects")
        return np.sort(np.asarray(idx, np.int64))

    def vectors(
        self, city_R_ego: ArrayLike, city_t_ego: ArrayLike, pc_range: Sequence[float] = AV2_PC_RANGE
    ) -> dict[str, list[F64]]:
        """The frame's ``annotation`` {divider, ped_crossing, boundary, centerline}: (N, 3) ego-frame arrays.

        ``city_R_ego`` (3, 3) and ``city_t_ego`` (3,): the frame's ``city_SE3_egovehicle``.
        """
        rot = np.asarray(city_R_ego, np.float64).reshape(3, 3)
        t = np.asarray(city_t_ego, np.float64).reshape(3)
        patch_h, patch_w = float(pc_range[4] - pc_range[1]), float(pc_range[3] - pc_range[0])
        yaw_deg = float(np.degrees(np.arctan2(rot[1, 0], rot[0, 0])))  # quaternion_yaw of the rotation
        patch = _patch(float(t[0]), float(t[1]), patch_h, patch_w, yaw_deg)
        local = box(
            -patch_w / 2 + _SHRINK_M,
            -patch_h / 2 + _SHRINK_M,
            patch_w / 2 - _SHRINK_M,
            patch_h / 2 - _SHRINK_M,
        )

        def to_ego(xyz: F64) -> F64:
            out: F64 = (np.asarray(xyz, np.float64) - t) @ rot  # ego_SE3_city: R^T (p - t)
            return out

        nearby = [self.lanes[i] for i in self._meeting(self._lane_tree, patch) if self._lane_valid[i]]
        return {
            "divider": _clip_dedupe(_divider_paths(nearby), patch, to_ego),
            "ped_crossing": _ped_crossings(
                [self.crossings[i] for i in self._meeting(self._crossing_tree, patch)], patch, local, to_ego
            ),
            "boundary": _boundaries(
                [self.areas[i] for i in self._meeting(self._area_tree, patch)], patch, local, to_ego
            ),
            "centerline": _clip_dedupe(
                _paths({ln.id: (ln.centerline, ln.predecessors, ln.successors) for ln in nearby}),
                patch,
                to_ego,
            ),
        }


def _patch(x: float, y: float, h: float, w: float, yaw_deg: float) -> Polygon:
    """The devkit's ``get_patch_coord``: the box (w along x, h along y) about (x, y), rotated by yaw."""
    rect = box(x - w / 2.0, y - h / 2.0, x + w / 2.0, y + h / 2.0)
    out: Polygon = affinity.rotate(rect, yaw_deg, origin=(x, y), use_radians=False)
    return out


def _paths(lines: dict[int, tuple[F64, tuple[int, ...], tuple[int, ...]]]) -> list[LineString]:
    """The converter's ``get_path``: polylines joined through predecessors / successors, every path.

    Nodes are the lines' vertices rounded to 1 mm; every simple path from a node without incoming
    edges to one without outgoing edges is one line, simplified at 0.2 m.
    """
    edges: list[tuple[tuple[float, ...], tuple[float, ...]]] = []
    for pts, preds, succs in lines.values():
        p = np.asarray(pts, np.float64).round(3)
        edges.extend((tuple(a), tuple(b)) for a, b in zip(p[:-1], p[1:], strict=True))
        for pred in preds:
            if pred in lines:
                edges.append((tuple(np.asarray(lines[pred][0]).round(3)[-1]), tuple(p[0])))
        for succ in succs:
            if succ in lines:
                edges.append((tuple(p[-1]), tuple(np.asarray(lines[succ][0]).round(3)[0])))
    # networkx's DiGraph + all_simple_paths from each root to the leaves, as the converter walks it
    out = [LineString(path).simplify(_SIMPLIFY_M, preserve_topology=True) for path in simple_paths(edges)]
    return out


def _divider_paths(nearby: list[_Lane]) -> list[LineString]:
    """``generate_nearby_dividers``: the boundaries between neighbouring lanes, each shared one once."""
    lanes = [ln for ln in nearby if not ln.is_intersection]
    left = {ln.id: ln for ln in lanes if ln.left_neighbor is not None}
    right = {ln.id: ln for ln in lanes if ln.right_neighbor is not None}
    for ln in list(left.values()):
        right.pop(ln.left_neighbor, None)  # type: ignore[arg-type]
    for ln in list(right.values()):
        left.pop(ln.right_neighbor, None)  # type: ignore[arg-type]
    left_paths = _paths({k: (v.left, v.predecessors, v.successors) for k, v in left.items()})
    right_paths = _paths({k: (v.right, v.predecessors, v.successors) for k, v in right.items()})
    return left_paths + right_paths


def _line_parts(geom: shapely.Geometry) -> list[LineString]:
    """The non-empty LineStrings of ``geom`` (a LineString, MultiLineString or collection)."""
    return [g for g in shapely.get_parts(geom) if g.geom_type == "LineString" and not g.is_empty]


def _clip_dedupe(lines: list[LineString], patch: Polygon, to_ego: Any) -> list[F64]:
    """``extract_local_divider`` / ``extract_local_centerline``: clip, to the ego frame, drop near-copies."""
    ego: list[LineString] = []
    for line in lines:
        if line.is_empty:
            continue
        clipped = line.intersection(patch)
        if clipped.is_empty:
            continue
        for part in _line_parts(clipped) if clipped.geom_type != "LineString" else [clipped]:
            ego.append(LineString(to_ego(np.asarray(part.coords))))
    if not ego:
        return []
    polys = shapely.buffer(np.array(ego, dtype=object), 1.0, cap_style="flat", join_style="mitre")
    tree = shapely.STRtree(polys)
    remain = np.ones(len(ego), bool)
    kept: list[F64] = []
    for i, pline in enumerate(polys):
        if not remain[i]:
            continue
        remain[i] = False
        kept.append(np.asarray(ego[i].coords, np.float64))
        for o in tree.query(pline):
            if not remain[o]:
                continue
            inter = polys[o].intersection(pline).area
            union = polys[o].union(pline).area
            if union > 0 and inter / union >= _DEDUPE_IOU:
                remain[o] = False
    return kept


def _polygon_to_ego(poly: Polygon, to_ego: Any) -> Polygon:
    """``proc_polygon``: exterior and interiors moved to the ego frame."""
    return Polygon(
        to_ego(np.asarray(poly.exterior.coords)), [to_ego(np.asarray(r.coords)) for r in poly.interiors]
    )


def _clip_polygons(polys: list[Polygon], patch: Polygon, to_ego: Any) -> list[MultiPolygon]:
    """The converter's shared step for crossings and drivable areas: clip, to ego, keep valid parts."""
    out: list[MultiPolygon] = []
    for poly in polys:
        if not poly.is_valid:
            continue
        clipped = poly.intersection(patch)
        if clipped.is_empty:
            continue
        if clipped.geom_type == "Polygon":
            if not clipped.is_valid:
                continue
            moved = _polygon_to_ego(clipped, to_ego)
            if not moved.is_valid:
                continue
            out.append(MultiPolygon([moved]))
        elif clipped.geom_type == "MultiPolygon":
            parts = []
            for single in clipped.geoms:
                if not single.is_valid or single.is_empty:
                    continue
                moved = _polygon_to_ego(single, to_ego)
                if moved.is_valid:
                    parts.append(moved)
            if parts:
                multi = MultiPolygon(parts)
                if multi.is_valid:
                    out.append(multi)
        # the converter raises on other types (a polygon meeting the patch in a line or a point only)
    return out


def _direction(geom: shapely.Geometry) -> tuple[F64, float]:
    """``get_rec_direction``: the longest edge of the minimum rotated rectangle, and its length."""
    rect = geom.minimum_rotated_rectangle
    v_p = np.asarray(rect.exterior.coords)[:3, :2]
    v = v_p[1:] - v_p[:-1]
    norm = np.linalg.norm(v, axis=-1)
    k = int(norm.argmax())
    return v[k], float(norm[k])


def _ped_crossings(polys: list[Polygon], patch: Polygon, local: Polygon, to_ego: Any) -> list[F64]:
    """``extract_local_ped_crossing``: parallel crossings united, exteriors CCW clipped to the local patch."""
    geoms: list[shapely.Geometry] = list(_clip_polygons(polys, patch, to_ego))
    if not geoms:
        return []
    tree = shapely.STRtree(np.array(geoms, dtype=object))
    remain = np.ones(len(geoms), bool)
    merged: list[shapely.Geometry] = []
    for i, g in enumerate(geoms):
        if not remain[i]:
            continue
        remain[i] = False
        v, n = _direction(g)
        merged.append(g)
        for o in tree.query(g):
            if not remain[o]:
                continue
            ov, on = _direction(geoms[o])
            cos = float(v.dot(ov) / (n * on))
            if 1 - abs(cos) < 0.01:  # theta < 8 degrees
                merged[-1] = merged[-1].union(geoms[o])
                remain[o] = False
    out: list[F64] = []
    for g in merged:
        for poly in shapely.get_parts(g):
            if poly.geom_type != "Polygon":
                continue
            ring = poly.exterior
            if not ring.is_ccw:
                ring = shapely.reverse(ring)
            lines = ring.intersection(local)
            if lines.geom_type != "LineString":
                lines = ops.linemerge(_line_parts(lines)) if _line_parts(lines) else LineString()
            if lines.geom_type != "LineString":  # the same crossing in pieces: joined end to end
                lines = LineString(np.concatenate([np.asarray(p.coords) for p in lines.geoms]))
            out.append(_coords3(lines))
    return out


def _boundaries(polys: list[Polygon], patch: Polygon, local: Polygon, to_ego: Any) -> list[F64]:
    """``extract_local_boundary``: rings of the union of the drivable areas, clipped and line-merged."""
    clipped = _clip_polygons(polys, patch, to_ego)
    if not clipped:
        return []
    union = ops.unary_union(clipped)
    rings = []
    for poly in shapely.get_parts(union):
        if poly.geom_type != "Polygon":
            continue
        ext = poly.exterior
        rings.append(shapely.reverse(ext) if ext.is_ccw else ext)  # exteriors clockwise
        rings.extend(r if r.is_ccw else shapely.reverse(r) for r in poly.interiors)  # interiors CCW
    out: list[F64] = []
    for ring in rings:
        lines = ring.intersection(local)
        if isinstance(lines, MultiLineString):
            lines = ops.linemerge(lines)
        if lines.is_empty:
            continue
        # a ring touching the shrunk patch in a point only has no line (the converter raises there)
        out.extend(np.asarray(p.coords, np.float64) for p in _line_parts(lines))
    return out


def _coords3(line: shapely.Geometry) -> F64:
    """(N, 3) coordinates of a line; (0, 3) for an empty one (the MapTR loader skips N < 2)."""
    xyz = np.asarray(line.coords, np.float64) if not line.is_empty else np.zeros((0, 3))
    return xyz.reshape(-1, 3) if xyz.size else np.zeros((0, 3))


__all__ = ["AV2_CLASSES", "AV2_PC_RANGE", "Av2VectorMap"]

"""An independent measure of alignment: OSM two-way centrelines against the HD map's road dividers.

A road divider separates the two directions of a road, so the OSM centreline of a two-way road
should lie on it. The distance from points every ``spacing_m`` along the two-way OSM ways to the
nearest road divider within ``reach_m`` that runs the same way (within ``max_angle_deg``) measures
the alignment without the road surface that ``--refine`` fits to (docs/align.md). Junctions and
points with no such divider in reach (roads without a painted divider, roads beyond the HD map)
are left out.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Final

import numpy as np
import shapely
from numpy.typing import NDArray

from sdprep.align.register import sample_lines
from sdprep.align.surface import CentreField
from sdprep.records import ResidualStats

DIVIDER_REACH_M: Final = 6.0
DIVIDER_MAX_ANGLE_DEG: Final = 20.0


def divider_offsets(
    geometry: NDArray[np.object_],
    oneway: NDArray[np.int8],
    dividers: Sequence[shapely.LineString],
    field: CentreField | None = None,
    spacing_m: float = 2.0,
    reach_m: float = DIVIDER_REACH_M,
    max_angle_deg: float = DIVIDER_MAX_ANGLE_DEG,
) -> NDArray[np.float64]:
    """Metres from the two-way OSM centreline points (``oneway`` 0) to their road divider.

    ``geometry``: the OSM ways in the map frame; ``dividers``: the HD road dividers (map frame);
    ``field``: the HD surface's centre field, whose junctions are left out (None: keep every point).
    """
    lines = [d for d in dividers if not d.is_empty]
    two_way = np.asarray(geometry, dtype=object)[np.asarray(oneway) == 0]
    if not lines or not len(two_way):
        return np.zeros(0)
    samples = sample_lines(two_way, spacing_m)
    points = samples.points
    if field is not None and len(points):
        points_ok = ~field.in_junction(points)
        points, normals = points[points_ok], samples.normals[points_ok]
    else:
        normals = samples.normals
    if not len(points):
        return np.zeros(0)
    div = np.array(lines, dtype=object)
    tree = shapely.STRtree(div)
    pts = shapely.points(points)
    i_pt, i_div = tree.query_nearest(pts, max_distance=reach_m, all_matches=False)
    if not len(i_pt):
        return np.zeros(0)
    near = div[i_div]
    at = shapely.line_locate_point(near, pts[i_pt])
    ahead = shapely.get_coordinates(shapely.line_interpolate_point(near, at + 1.0))
    behind = shapely.get_coordinates(shapely.line_interpolate_point(near, np.maximum(at - 1.0, 0.0)))
    direction = ahead - behind
    length = np.linalg.norm(direction, axis=1)
    tangent = np.column_stack([normals[i_pt, 1], -normals[i_pt, 0]])
    cos = np.abs((direction * tangent).sum(axis=1)) / np.maximum(length, 1e-9)
    parallel = (length > 1e-6) & (cos >= np.cos(np.radians(max_angle_deg)))
    return np.asarray(shapely.distance(pts[i_pt[parallel]], near[parallel]), dtype=np.float64)


def divider_stats(offsets: NDArray[np.float64]) -> ResidualStats:
    """Median, p90 and count of :func:`divider_offsets` (None, None, 0: no point had a divider in reach)."""
    if not len(offsets):
        return ResidualStats(None, None, 0)
    return ResidualStats(float(np.median(offsets)), float(np.percentile(offsets, 90)), int(len(offsets)))

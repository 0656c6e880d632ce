"""nuScenes GT vectors exactly as MapTRv2 makes them, from a city's HD map prepared once.

MapTRv2 (hustvl/MapTR, branch ``maptrv2``, ``tools/maptrv2/custom_nusc_map_converter.py``,
``VectorizedLocalMap``) walks every record of every layer for each keyframe. The geometry here is
the same, operation for operation (the same patch polygon, the same GEOS intersections, unions and
line merges, the same rotation arithmetic, the same lane graph), on the records an STRtree finds
under the patch, vectorised over them. Per keyframe, in MapTRv2's LiDAR patch frame (x right,
y forward, metres; rotated by the LIDAR_TOP yaw only):

- ``divider``: road_divider then lane_divider lines clipped to the patch, multi-part lines split;
- ``ped_crossing``: the rings of the union of the clipped crossings (exteriors clockwise, interiors
  counter-clockwise), clipped to the patch grown by 0.2 m and line-merged;
- ``boundary``: the same rings of the union of road_segment and lane polygons, clipped to the patch
  shrunk by 0.2 m;
- ``centerline``: lane_connector and lane centrelines (discretised at 0.5 m, rounded to the mm)
  clipped to the patch, joined through the map's connectivity into every simple path from a point
  without predecessor to one without successor, each simplified at 0.2 m.

Where MapTRv2 would raise (a clip that leaves a point beside a line, a lane whose arcline path
discretises to under two points, a lane missing from ``connectivity``) this keeps the lines and
reads a missing link list as empty.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from math import cos, pi, sin
from pathlib import Path
from typing import Final

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from pyquaternion import Quaternion
from shapely import affinity

from sdprep.datasets.nuscenes import VectorMapRecords, vector_map_records

F64 = NDArray[np.float64]
Geoms = NDArray[np.object_]

#: MapTRv2's point-cloud range (its nuScenes configs' ``point_cloud_range``): x, y, z min then max,
#: metres, LiDAR frame. Only the extents count: the patch is centred on the LiDAR, as in MapTRv2.
MAPTR_PC_RANGE: Final[tuple[float, float, float, float, float, float]] = (-15.0, -30.0, -2.0, 15.0, 30.0, 2.0)
#: The four classes, in the order of MapTRv2's ``map_classes``.
MAPTR_CLASSES: Final[tuple[str, ...]] = ("divider", "ped_crossing", "boundary", "centerline")
#: ped_crossing rings are clipped to the patch grown by this; boundary rings to it shrunk by this.
RING_MARGIN_M: Final[float] = 0.2
#: Tolerance of the centreline paths' ``simplify(0.2, preserve_topology=True)``.
CENTERLINE_SIMPLIFY_M: Final[float] = 0.2
#: Decimals of the lane graph's points (MapTRv2 rounds patch-frame points with ``round(3)``).
GRAPH_DECIMALS: Final[int] = 3

_EMPTY: Final[Geoms] = np.empty(0, dtype=object)
_STOP: Final = object()


def _objects(geoms: Sequence[shapely.Geometry]) -> Geoms:
    out = np.empty(len(geoms), dtype=object)
    out[:] = list(geoms)
    return out


class CityVectorMap:
    """One nuScenes map prepared for :func:`maptr_vectors`: geometry, STRtrees and the lane graph.

    Built once per map (:meth:`from_dataroot`, or :meth:`from_records` on what
    :func:`sdprep.datasets.nuscenes.vector_map_records_of` read from a loaded devkit map); read-only
    afterwards, so one instance serves any number of keyframes.
    """

    def __init__(self, records: VectorMapRecords) -> None:
        self.map_name = records.map_name
        self.records = records
        cls = records.centrelines
        layers: list[tuple[Sequence[shapely.Geometry], Sequence[shapely.Geometry]]] = [
            (records.road_divider, records.road_divider),
            (records.lane_divider, records.lane_divider),
            (records.ped_crossing, records.ped_crossing),
            (records.road_segment, records.road_segment),
            (records.lane, records.lane),
            # a centreline is taken where its lane's polygon meets the patch, then clipped itself
            ([c.polygon for c in cls], [c.line for c in cls]),
        ]
        n = [len(select) for select, _ in layers]
        #: what the STRtree is queried with, and what is clipped, one entry per record, layer by layer
        self.select: Geoms = _objects([g for select, _ in layers for g in select])
        self.clipped: Geoms = _objects([g for _, clip in layers for g in clip])
        self.layer_of: NDArray[np.intp] = np.repeat(np.arange(len(layers)), n)
        self.first_of: NDArray[np.intp] = np.r_[0, np.cumsum(n)][:-1]
        self.tree = shapely.STRtree(self.select)
        # connectivity as indices into centrelines; a token the map has no centreline for never joins
        index = {c.token: i for i, c in enumerate(cls)}
        self.incoming: list[list[int]] = [[index[t] for t in c.incoming if t in index] for c in cls]
        self.outgoing: list[list[int]] = [[index[t] for t in c.outgoing if t in index] for c in cls]

    @classmethod
    def from_records(cls, records: VectorMapRecords) -> CityVectorMap:
        """The prepared map of ``records``."""
        return cls(records)

    @classmethod
    def from_dataroot(cls, dataroot: Path, map_name: str) -> CityVectorMap:
        """The prepared map of ``<dataroot>/maps/expansion/<map_name>.json`` (read by the adapter)."""
        return cls(vector_map_records(dataroot, map_name))


def lidar2global(
    lidar2ego_translation: ArrayLike,
    lidar2ego_rotation: ArrayLike,
    ego2global_translation: ArrayLike,
    ego2global_rotation: ArrayLike,
) -> tuple[F64, F64]:
    """LiDAR -> global translation (3,) and rotation quaternion (w, x, y, z) (4,), as MapTRv2 forms them.

    ``ego2global @ lidar2ego`` as 4 x 4 matrices, the quaternion read back with pyquaternion
    (``obtain_vectormap`` of MapTRv2's converter): the inputs of :func:`maptr_vectors`.
    """
    lidar2ego = np.eye(4)
    lidar2ego[:3, :3] = Quaternion(np.asarray(lidar2ego_rotation, np.float64)).rotation_matrix
    lidar2ego[:3, 3] = np.asarray(lidar2ego_translation, np.float64)
    ego2global = np.eye(4)
    ego2global[:3, :3] = Quaternion(np.asarray(ego2global_rotation, np.float64)).rotation_matrix
    ego2global[:3, 3] = np.asarray(ego2global_translation, np.float64)
    m = ego2global @ lidar2ego
    return m[:3, 3].copy(), np.asarray(Quaternion(matrix=m).q, np.float64)


def patch_angle_deg(lidar2global_rotation: ArrayLike) -> float:
    """The patch's rotation, degrees: the yaw of the rotated x axis (the devkit's ``quaternion_yaw``)."""
    v = np.dot(Quaternion(np.asarray(lidar2global_rotation, np.float64)).rotation_matrix, np.array([1, 0, 0]))
    return float(np.arctan2(v[1], v[0]) / np.pi * 180)


def _to_patch(geoms: Geoms, angle_deg: float, x0: float, y0: float) -> Geoms:
    """MapTRv2's ``affinity.rotate(g, -angle, origin=(x0, y0))`` then translate by (-x0, -y0).

    The same arithmetic as shapely's ``rotate`` and ``affine_transform`` (so the same floats), on
    all the geometries' coordinates at once.
    """
    angle = -angle_deg * pi / 180.0
    cosp, sinp = cos(angle), sin(angle)
    if abs(cosp) < 2.5e-16:
        cosp = 0.0
    if abs(sinp) < 2.5e-16:
        sinp = 0.0
    a, b, xoff = cosp, -sinp, x0 - x0 * cosp + y0 * sinp
    d, e, yoff = sinp, cosp, y0 - x0 * sinp - y0 * cosp

    def affine(coords: F64) -> F64:
        x, y = coords.T
        xr = a * x + b * y + xoff
        yr = d * x + e * y + yoff
        xt = 1.0 * xr + 0.0 * yr + -x0
        yt = 0.0 * xr + 1.0 * yr + -y0
        return np.stack([xt, yt]).T

    out: Geoms = shapely.transform(geoms, affine)
    return out


def _lines(geoms: Geoms) -> Geoms:
    """The non-empty LineStrings of ``geoms`` in order, multi-part geometries split into their parts."""
    if not len(geoms):
        return _EMPTY
    parts = shapely.get_parts(shapely.get_parts(geoms))
    keep = (shapely.get_type_id(parts) == shapely.GeometryType.LINESTRING) & ~shapely.is_empty(parts)
    out: Geoms = parts[keep]
    return out


def _union(polygons: Geoms) -> shapely.Geometry:
    """MapTRv2's ``ops.unary_union`` of its clipped polygons, each a MultiPolygon (as it wraps them).

    The wrapping is kept so that GEOS gets the very collection MapTRv2 gives it (the rings' start
    vertices and order are those of the union: the equality test holds them, not only their shape).
    """
    if not len(polygons):
        return shapely.GeometryCollection()
    single = shapely.get_type_id(polygons) == shapely.GeometryType.POLYGON
    wrapped = polygons.copy()
    if single.any():
        wrapped[single] = shapely.multipolygons(polygons[single], indices=np.arange(int(single.sum())))
    return shapely.union_all(wrapped)


def _ring_instances(union: shapely.Geometry, local_patch: shapely.Polygon) -> Geoms:
    """MapTRv2's rings of a union: exteriors clockwise, then interiors counter-clockwise; clipped, merged."""
    polys = shapely.get_parts(union)
    polys = polys[shapely.get_type_id(polys) == shapely.GeometryType.POLYGON]
    if not len(polys):
        return _EMPTY
    rings, owner = shapely.get_rings(polys, return_index=True)
    first = np.r_[True, owner[1:] != owner[:-1]]  # each polygon's first ring is its exterior
    rings = np.concatenate([rings[first], rings[~first]])
    is_ext = np.r_[np.ones(first.sum(), bool), np.zeros((~first).sum(), bool)]
    ccw = shapely.is_ccw(rings)
    flip = (is_ext & ccw) | (~is_ext & ~ccw)
    rings[flip] = shapely.reverse(rings[flip])
    lines = shapely.intersection(rings, local_patch)
    multi = shapely.get_type_id(lines) == shapely.GeometryType.MULTILINESTRING
    if multi.any():
        lines[multi] = shapely.line_merge(lines[multi])
    return _lines(lines)


def _centerline_paths(city: CityVectorMap, idx: NDArray[np.intp], clipped: Geoms) -> Geoms:
    """MapTRv2's ``union_centerline``: the lane graph of the clipped centrelines, every root-to-leaf path."""
    if not len(idx):
        return _EMPTY
    # a clip may be a collection holding multi-part lines: flatten twice, keep each part's owner
    members, member_of = shapely.get_parts(clipped, return_index=True)
    parts, part_of_member = shapely.get_parts(members, return_index=True)
    owner = member_of[part_of_member]
    is_line = shapely.get_type_id(parts) == shapely.GeometryType.LINESTRING
    parts, owner = parts[is_line], owner[is_line]
    coords, part_of = shapely.get_coordinates(parts, return_index=True)
    # the graph's nodes are the rounded points (as MapTRv2's tuples): numbered, equal points one node
    rounded = np.ascontiguousarray(coords.round(GRAPH_DECIMALS))
    nodes, node_of = np.unique(rounded.view(np.complex128).ravel(), return_inverse=True)
    pts: list[int] = node_of.tolist()
    bounds = np.r_[0, np.cumsum(np.bincount(part_of, minlength=len(parts)))].tolist()
    # per selected centreline: its parts' point ranges
    ranges: dict[int, list[tuple[int, int]]] = {}
    for p, o in enumerate(owner.tolist()):
        ranges.setdefault(int(idx[o]), []).append((bounds[p], bounds[p + 1]))
    start = {k: pts[r[0][0]] for k, r in ranges.items()}
    end = {k: pts[r[-1][1] - 1] for k, r in ranges.items()}
    edges: list[tuple[int, int]] = []
    for k, rs in ranges.items():
        for s, t in rs:
            edges.extend(zip(pts[s : t - 1], pts[s + 1 : t], strict=True))
        edges.extend((end[p], start[k]) for p in city.incoming[k] if p in ranges)
        edges.extend((end[k], start[q]) for q in city.outgoing[k] if q in ranges)
    paths = simple_paths(edges)
    if not paths:
        return _EMPTY
    flat = np.fromiter((n for path in paths for n in path), np.intp)
    xy = np.stack([nodes.real, nodes.imag], axis=1)[flat]
    which = np.repeat(np.arange(len(paths)), [len(p) for p in paths])
    out: Geoms = shapely.simplify(
        shapely.linestrings(xy, indices=which), CENTERLINE_SIMPLIFY_M, preserve_topology=True
    )
    return out


def simple_paths(edges: Sequence[tuple[Hashable, Hashable]]) -> list[list[Hashable]]:
    """Every simple path from a node without predecessor to one without successor, in networkx's order.

    What MapTRv2 gets from a ``networkx.DiGraph`` built with ``add_edge`` in the order of ``edges``
    and ``all_simple_paths(G, root, leaves)`` for each root in node order: the same depth-first
    walk, successors in insertion order, but over chains (runs of nodes with one predecessor and one
    successor are walked once and stepped over whole), not node by node.
    """
    succ: dict[Hashable, dict[Hashable, None]] = {}
    indeg: dict[Hashable, int] = {}
    for u, v in edges:
        su = succ.get(u)
        if su is None:
            su = succ[u] = {}
            indeg[u] = 0
        if v not in succ:
            succ[v] = {}
            indeg[v] = 0
        if v not in su:
            su[v] = None
            indeg[v] += 1
    leaves = {n for n, s in succ.items() if not s}
    if not leaves:
        return []
    chains: dict[Hashable, list[Hashable] | None] = {}

    def chain(start: Hashable) -> list[Hashable] | None:
        """``start`` and the nodes after it up to the first with another in- or out-degree than 1."""
        if start in chains:
            return chains[start]
        out: list[Hashable] | None = [start]
        node = start
        while indeg[node] == 1 and len(succ[node]) == 1:
            node = next(iter(succ[node]))
            if node == start:  # a closed run: it leads back to itself only
                out = None
                break
            out.append(node)  # type: ignore[union-attr]
        chains[start] = out
        return out

    paths: list[list[Hashable]] = []
    for root in [n for n, d in indeg.items() if d == 0]:
        path, on = [root], {root}
        stack = [(iter(succ[root]), 1)]
        while stack:
            it, size = stack[-1]
            if len(path) > size:
                on.difference_update(path[size:])
                del path[size:]
            nxt = next(it, _STOP)
            if nxt is _STOP:
                stack.pop()
                continue
            if nxt in on:
                continue
            run = chain(nxt)
            if run is None or run[-1] in on:
                continue
            if run[-1] in leaves:
                paths.append(path + run)
                continue
            path.extend(run)
            on.update(run)
            stack.append((iter(succ[run[-1]]), len(path)))
    return paths


def _arrays(geoms: Geoms) -> list[F64]:
    """Each geometry's coordinates as its own (N, 2) float64 array (``np.array(g.coords)``)."""
    if not len(geoms):
        return []
    coords, which = shapely.get_coordinates(geoms, return_index=True)
    cuts = np.cumsum(np.bincount(which, minlength=len(geoms)))[:-1]
    return [a.copy() for a in np.split(coords, cuts)]


def maptr_vectors(
    city_map: CityVectorMap,
    lidar2global_translation: ArrayLike,
    lidar2global_rotation: ArrayLike,
    pc_range: Sequence[float] = MAPTR_PC_RANGE,
) -> dict[str, list[F64]]:
    """One keyframe's GT vectors as MapTRv2's converter stores them in ``info["annotation"]``.

    ``lidar2global_translation`` (3,) and ``lidar2global_rotation`` (w, x, y, z) (4,) are the
    LIDAR_TOP pose in the map frame (:func:`lidar2global` forms them from a sample's calibration and
    ego pose as MapTRv2 does). Returns ``{"divider", "ped_crossing", "boundary", "centerline"}``:
    lists of (N, 2) float64 arrays, metres, LiDAR patch frame (x right, y forward), raw vertices (not
    resampled to a fixed count: MapTRv2's dataset does that when it loads them), in MapTRv2's order.
    The patch is ``pc_range``'s extent (y by x) centred on the LiDAR.
    """
    t = np.asarray(lidar2global_translation, np.float64)
    x0, y0 = float(t[0]), float(t[1])
    angle = patch_angle_deg(lidar2global_rotation)
    patch_h = pc_range[4] - pc_range[1]
    patch_w = pc_range[3] - pc_range[0]
    patch = affinity.rotate(
        shapely.box(x0 - patch_w / 2.0, y0 - patch_h / 2.0, x0 + patch_w / 2.0, y0 + patch_h / 2.0),
        angle,
        origin=(x0, y0),
        use_radians=False,
    )
    max_x, max_y = patch_w / 2, patch_h / 2
    m = RING_MARGIN_M

    # every record under the patch (record order within each layer), clipped and rotated at once
    idx = np.sort(city_map.tree.query(patch, predicate="intersects"))
    clipped = shapely.intersection(city_map.clipped[idx], patch)
    keep = ~shapely.is_empty(clipped)
    idx, clipped = idx[keep], _to_patch(clipped[keep], angle, x0, y0)
    cuts = np.searchsorted(city_map.layer_of[idx], np.arange(1, len(city_map.first_of)))
    road_div, lane_div, peds, roads, lanes, centres = np.split(clipped, cuts)

    divider = _lines(np.concatenate([road_div, lane_div]))
    ped = _ring_instances(_union(peds), shapely.box(-max_x - m, -max_y - m, max_x + m, max_y + m))
    union_roads = _union(roads)
    union_lanes = _union(lanes)
    surface = shapely.union_all([union_roads, union_lanes])
    boundary = _ring_instances(surface, shapely.box(-max_x + m, -max_y + m, max_x - m, max_y - m))
    centre_idx = idx[cuts[-1] :] - city_map.first_of[-1]
    centre = _centerline_paths(city_map, centre_idx, centres)

    return {
        "divider": _arrays(divider),
        "ped_crossing": _arrays(ped),
        "boundary": _arrays(boundary),
        "centerline": _arrays(centre),
    }

"""The general cases of MapTRv2's geometry on a hand-made map, against the oracle.

A map in the map-expansion schema, read by the devkit, that holds what real maps hold and the
generated worlds may miss: a road ring around a hole (interior rings), separate surfaces
(MultiPolygons), an invalid polygon, overlapping crossings and one with a hole, divider lines that
leave and re-enter the patch, a line without nodes, a lane that leaves and re-enters the patch
(a multi-part centreline), a junction where lanes split and merge (several incoming and outgoing),
a lane_connector without a polygon, a lane without an arcline path, a lane missing from
connectivity; each seen from poses at several headings, and from a pose off the map.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from maptrv2_oracle import obtain_lidar2global, oracle_for
from test_maptr import TOLERANCE_M, match_worst_m, same_in_order

from sdprep.datasets.nuscenes import vector_map_records_of
from sdprep.frames.poses import quaternion_from_yaw
from sdprep.vectors import MAPTR_CLASSES, CityVectorMap, maptr_vectors

C = np.array([500.0, 500.0])  # the map's centre
# the devkit loads only the four nuScenes map names: the hand-made map takes one of them
CASE_MAP = "singapore-onenorth"


class MapWriter:
    """Records of a map-expansion JSON, tokens numbered."""

    def __init__(self) -> None:
        self.doc: dict[str, Any] = {
            k: []
            for k in (
                "polygon", "line", "node", "drivable_area", "road_segment", "road_block", "lane",
                "ped_crossing", "walkway", "stop_line", "carpark_area", "road_divider", "lane_divider",
                "traffic_light", "lane_connector",
            )
        }  # fmt: skip
        self.doc.update(
            {"version": "1.3", "canvas_edge": [1000.0, 1000.0], "arcline_path_3": {}, "connectivity": {}}
        )
        self.n = 0

    def token(self) -> str:
        self.n += 1
        return f"t{self.n:05d}"

    def nodes(self, pts: Any) -> list[str]:
        out = []
        for x, y in np.asarray(pts, np.float64).reshape(-1, 2):
            t = self.token()
            self.doc["node"].append({"token": t, "x": float(x), "y": float(y)})
            out.append(t)
        return out

    def polygon(self, exterior: Any, holes: tuple[Any, ...] = ()) -> str:
        t = self.token()
        self.doc["polygon"].append(
            {
                "token": t,
                "exterior_node_tokens": self.nodes(exterior),
                "holes": [{"token": self.token(), "node_tokens": self.nodes(h)} for h in holes],
            }
        )
        return t

    def record(self, layer: str, geometry_token: str) -> None:
        """A road_segment or ped_crossing (of a polygon) or a divider (of a line)."""
        key = "line_token" if layer.endswith("divider") else "polygon_token"
        self.doc[layer].append({"token": self.token(), key: geometry_token})

    def line(self, pts: Any) -> str:
        t = self.token()
        self.doc["line"].append({"token": t, "node_tokens": self.nodes(pts) if len(pts) else []})
        return t

    def lane(
        self, layer: str, centre: Any, links: bool = True, arcline: bool = True, polygon: bool = True
    ) -> str:
        t = self.token()
        line = shapely.LineString(centre)
        poly = (
            self.polygon(np.asarray(line.buffer(1.7, cap_style="flat").exterior.coords)[:-1])
            if polygon
            else None
        )
        rec: dict[str, Any] = {"token": t, "polygon_token": poly}
        if layer == "lane":
            rec.update(lane_type="CAR", from_edge_line_token=None, to_edge_line_token=None,
                       left_lane_divider_segments=[], right_lane_divider_segments=[])  # fmt: skip
        self.doc[layer].append(rec)
        if arcline:
            pts = np.asarray(centre, np.float64)
            self.doc["arcline_path_3"][t] = [
                {
                    "start_pose": [*a, float(np.arctan2(*(b - a)[::-1]))],
                    "end_pose": [*b, float(np.arctan2(*(b - a)[::-1]))],
                    "shape": "LSR",
                    "radius": 999.999,
                    "segment_length": [0.0, float(np.hypot(*(b - a))), 0.0],
                }
                for a, b in zip(pts[:-1].tolist(), pts[1:], strict=True)
            ]
        if links:
            self.doc["connectivity"][t] = {"incoming": [], "outgoing": []}
        return t

    def link(self, a: str, b: str) -> None:
        self.doc["connectivity"][a]["outgoing"].append(b)
        self.doc["connectivity"][b]["incoming"].append(a)


def square(cx: float, cy: float, half: float) -> np.ndarray:
    return np.array(
        [[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half], [cx - half, cy + half]]
    )


def build_case_map(root: Path) -> None:
    """The hand-made map as ``<root>/maps/expansion/<CASE_MAP>.json``."""
    w = MapWriter()
    x, y = C
    # a road ring around a hole, and a separate surface; a bow-tie (invalid) one
    w.record("road_segment", w.polygon(square(x, y, 24), (square(x, y, 9),)))
    w.record("road_segment", w.polygon(square(x + 40, y + 40, 5)))
    w.record("road_segment", w.polygon([[x - 5, y + 30], [x + 5, y + 40], [x + 5, y + 30], [x - 5, y + 40]]))
    # crossings: two overlapping (clockwise and counter-clockwise rings), one with a hole
    w.record("ped_crossing", w.polygon(square(x - 20, y, 3)))
    w.record("ped_crossing", w.polygon(square(x - 17, y + 2, 3)[::-1]))
    w.record("ped_crossing", w.polygon(square(x + 20, y - 20, 4), (square(x + 20, y - 20, 1.5),)))
    # dividers: a zigzag that leaves and re-enters the patch, one without nodes, one far away, a bent one
    zig = np.stack([np.linspace(x - 40, x + 40, 17), y + np.tile([-20.0, 20.0], 9)[:17]], axis=1)
    w.record("lane_divider", w.line(zig))
    w.record("lane_divider", w.line([]))
    w.record("road_divider", w.line([[x - 300, y], [x - 250, y]]))
    w.record("road_divider", w.line([[x, y - 50], [x + 1, y], [x, y + 50]]))
    # a junction: A and E come in, split and merge through connectors into B and D
    t = np.linspace(0, 1, 25)[:, None]
    a = w.lane("lane", C + np.array([-4, -40]) + t * [0, 30])
    e = w.lane("lane", C + np.array([-30, -6]) + t * [20, 0])
    b = w.lane("lane", C + np.array([-4, 6]) + t * [0, 34])
    d = w.lane("lane", C + np.array([6, -4]) + t * [30, 0])
    for src, dst in ((a, b), (a, d), (e, b)):
        p0 = np.asarray(w.doc["arcline_path_3"][src][-1]["end_pose"][:2])
        p1 = np.asarray(w.doc["arcline_path_3"][dst][0]["start_pose"][:2])
        c = w.lane("lane_connector", p0 + t * (p1 - p0))
        w.link(src, c)
        w.link(c, dst)
    # a U-shaped lane that leaves the patch and comes back; lanes the devkit cannot discretise or link
    u = np.concatenate([C + [12, -20] + t * [0, 50], C + [12 + 6 * np.sin(np.pi * 0.5), 30] + 0 * t[:1],
                        C + [24, 30] - t * [0, 50]])  # fmt: skip
    w.lane("lane", u)
    w.lane("lane", C + [-20, 20] + t * [10, 0], arcline=False)
    w.lane("lane", C + [-20, 24] + t * [10, 0], links=False)
    w.lane("lane_connector", C + [-20, 28] + t * [10, 0], polygon=False)
    out = root / "maps" / "expansion"
    out.mkdir(parents=True)
    (out / f"{CASE_MAP}.json").write_text(json.dumps(w.doc))


@pytest.fixture(scope="module")
def case_map(tmp_path_factory: pytest.TempPathFactory) -> Any:
    from nuscenes.map_expansion.map_api import NuScenesMap

    root = tmp_path_factory.mktemp("cases")
    build_case_map(root)
    return NuScenesMap(dataroot=str(root), map_name=CASE_MAP)


POSES = [
    (dx, dy, yaw)
    for dx, dy in ((0.0, 0.0), (8.0, -5.0), (-15.0, 12.0))
    for yaw in (0.0, 0.6, 1.5708, -2.1, 3.0)
]


def info(dx: float, dy: float, yaw: float) -> dict[str, Any]:
    return {
        "lidar2ego_translation": [0.94, 0.0, 1.84],
        "lidar2ego_rotation": [
            0.7077955119163518,
            -0.006492242056004365,
            0.010646214713995808,
            -0.7063073142877817,
        ],
        "ego2global_translation": [C[0] + dx, C[1] + dy, 0.0],
        "ego2global_rotation": quaternion_from_yaw(yaw).tolist(),
    }


def test_the_general_cases_equal_maptrv2(case_map: Any) -> None:
    records = vector_map_records_of(case_map, CASE_MAP)
    assert records.invalid_polygons == 1  # the bow-tie
    assert records.dropped_centrelines == 1  # the lane without an arcline path
    ours_map = CityVectorMap.from_records(records)
    oracle = oracle_for(case_map, cache_records=True)
    seen = dict.fromkeys(MAPTR_CLASSES, 0)
    rings_with_holes = multi_part_centre = 0
    for pose in POSES:
        translation, rotation = obtain_lidar2global(info(*pose))
        ours = maptr_vectors(ours_map, translation, rotation)
        theirs = oracle.gen_vectorized_samples(translation, rotation)
        for cls in MAPTR_CLASSES:
            assert len(ours[cls]) == len(theirs[cls]), (pose, cls)
            assert match_worst_m(ours[cls], theirs[cls]) <= TOLERANCE_M[cls], (pose, cls)
            assert same_in_order(ours[cls], theirs[cls]), (pose, cls)
            seen[cls] += len(ours[cls])
        # exteriors run clockwise, interiors counter-clockwise: a closed ring of each kind appears
        closed = [a for a in ours["boundary"] if np.array_equal(a[0], a[-1])]
        rings_with_holes += sum(1 for a in closed if shapely.LinearRing(a).is_ccw)
        multi_part_centre += len(ours["centerline"]) > 3
    assert all(seen.values()), seen
    assert rings_with_holes > 0  # the ring road's hole was seen whole from some pose
    assert multi_part_centre > 0


def test_a_pose_off_the_map_has_no_instances(case_map: Any) -> None:
    ours_map = CityVectorMap.from_records(vector_map_records_of(case_map, CASE_MAP))
    out = maptr_vectors(ours_map, [5000.0, 5000.0, 0.0], [1.0, 0.0, 0.0, 0.0])
    assert out == {cls: [] for cls in MAPTR_CLASSES}

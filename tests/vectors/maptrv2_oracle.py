"""The oracle: MapTRv2's nuScenes GT-vector geometry, ported from reading its code.

Source: hustvl/MapTR, branch ``maptrv2`` @ e03f097abef19e1ba3fed5f471a8d80fbfa0a064,
``tools/maptrv2/custom_nusc_map_converter.py``: ``obtain_vectormap``, ``VectorizedLocalMap``
(``gen_vectorized_samples``, ``get_map_geom``, ``get_divider_line``, ``get_contour_line``,
``get_ped_crossing_line``, ``line_geoms_to_instances``, ``ped_poly_geoms_to_instances``,
``poly_geoms_to_instances``, ``get_centerline_geom``, ``union_centerline``) and
``CNuScenesMapExplorer._get_centerline``. Written the way it is written: every record of every
layer walked per keyframe through the devkit's ``NuScenesMap``, one shapely call per record.

What differs, each where MapTRv2 cannot run under shapely 2 or raises:
- the ring reversal ``ext.coords = list(ext.coords)[::-1]`` raises under shapely 2 (coords has no
  setter): the ring is rebuilt reversed (``LinearRing(list(ext.coords)[::-1])``) instead;
- a lane whose arcline path discretises to fewer than two points is skipped (MapTRv2 fails on
  ``np.array([])[:, :2]`` or on a one-point LineString);
- a lane missing from ``connectivity`` has no links (the devkit raises ValueError);
- a clipped line that is a GeometryCollection keeps its lines (MapTRv2 raises NotImplementedError).
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
from nuscenes.eval.common.utils import Quaternion, quaternion_yaw
from shapely import affinity, ops
from shapely.geometry import LinearRing, LineString, MultiLineString, MultiPolygon, box

MAPTRV2_COMMIT = "e03f097abef19e1ba3fed5f471a8d80fbfa0a064"


def obtain_lidar2global(info: dict[str, Any]) -> tuple[list[float], list[float]]:
    """``obtain_vectormap``'s lidar2global translation and rotation from an info's four poses."""
    lidar2ego = np.eye(4)
    lidar2ego[:3, :3] = Quaternion(info["lidar2ego_rotation"]).rotation_matrix
    lidar2ego[:3, 3] = info["lidar2ego_translation"]
    ego2global = np.eye(4)
    ego2global[:3, :3] = Quaternion(info["ego2global_rotation"]).rotation_matrix
    ego2global[:3, 3] = info["ego2global_translation"]
    lidar2global = ego2global @ lidar2ego
    return list(lidar2global[:3, 3]), list(Quaternion(matrix=lidar2global).q)


def to_patch_coord(geom: Any, patch_angle: float, patch_x: float, patch_y: float) -> Any:
    geom = affinity.rotate(geom, -patch_angle, origin=(patch_x, patch_y), use_radians=False)
    return affinity.affine_transform(geom, [1.0, 0.0, 0.0, 1.0, -patch_x, -patch_y])


def _lines_of(geom: Any) -> list[Any]:
    if geom.geom_type == "MultiLineString":
        return list(geom.geoms)
    if geom.geom_type == "LineString":
        return [geom]
    if geom.geom_type == "GeometryCollection":  # MapTRv2 raises NotImplementedError
        return [g for part in geom.geoms for g in _lines_of(part)]
    return []


class OracleVectorizedLocalMap:
    """``VectorizedLocalMap`` of the converter over a devkit ``NuScenesMap``."""

    def __init__(
        self, nusc_map: Any, explorer: Any, patch_size: tuple[float, float], cache_records: bool = False
    ) -> None:
        self.nusc_map = nusc_map
        # MapTRv2 rebuilds every record's geometry per keyframe (the bench times that); the tests may
        # keep what the devkit returns, the same objects, to run in seconds
        wrap = functools.lru_cache(maxsize=None) if cache_records else (lambda f: f)
        self.extract_polygon = wrap(nusc_map.extract_polygon)
        self.extract_line = wrap(nusc_map.extract_line)
        self.discretize = wrap(lambda token: list(nusc_map.discretize_lanes([token], 0.5).values())[0])
        self.map_explorer = explorer
        self.patch_size = patch_size
        self.line_classes = ["road_divider", "lane_divider"]
        self.ped_crossing_classes = ["ped_crossing"]
        self.polygon_classes = ["road_segment", "lane"]
        self.centerline_classes = ["lane_connector", "lane"]

    def gen_vectorized_samples(
        self, lidar2global_translation: Any, lidar2global_rotation: Any
    ) -> dict[str, Any]:
        map_pose = lidar2global_translation[:2]
        rotation = Quaternion(lidar2global_rotation)
        patch_box = (map_pose[0], map_pose[1], self.patch_size[0], self.patch_size[1])
        patch_angle = quaternion_yaw(rotation) / np.pi * 180
        map_dict: dict[str, list[Any]] = {"divider": [], "ped_crossing": [], "boundary": [], "centerline": []}
        line_geom = self.get_map_geom(patch_box, patch_angle, self.line_classes)
        for instances in self.line_geoms_to_instances(line_geom).values():
            for instance in instances:
                map_dict["divider"].append(np.array(instance.coords))
        ped_geom = self.get_map_geom(patch_box, patch_angle, self.ped_crossing_classes)
        for instance in self.ped_poly_geoms_to_instances(ped_geom):
            map_dict["ped_crossing"].append(np.array(instance.coords))
        polygon_geom = self.get_map_geom(patch_box, patch_angle, self.polygon_classes)
        for instance in self.poly_geoms_to_instances(polygon_geom):
            map_dict["boundary"].append(np.array(instance.coords))
        centerline_geom = self.get_centerline_geom(patch_box, patch_angle, self.centerline_classes)
        for instance in self._one_type_line_geom_to_instances(self.union_centerline(centerline_geom)):
            map_dict["centerline"].append(np.array(instance.coords))
        return map_dict

    # -- records per layer -------------------------------------------------------------------
    def get_map_geom(self, patch_box: Any, patch_angle: float, layer_names: list[str]) -> dict[str, Any]:
        map_geom = {}
        for layer_name in layer_names:
            if layer_name in self.line_classes:
                map_geom[layer_name] = self.get_divider_line(patch_box, patch_angle, layer_name)
            elif layer_name in self.polygon_classes:
                map_geom[layer_name] = self.get_contour_line(patch_box, patch_angle, layer_name)
            elif layer_name in self.ped_crossing_classes:
                map_geom[layer_name] = self.get_polygons(patch_box, patch_angle, "ped_crossing")
        return map_geom

    def get_divider_line(self, patch_box: Any, patch_angle: float, layer_name: str) -> list[Any]:
        patch_x, patch_y = patch_box[0], patch_box[1]
        patch = self.map_explorer.get_patch_coord(patch_box, patch_angle)
        line_list = []
        for record in getattr(self.nusc_map, layer_name):
            line = self.extract_line(record["line_token"])
            if line.is_empty:
                continue
            new_line = line.intersection(patch)
            if not new_line.is_empty:
                line_list.append(to_patch_coord(new_line, patch_angle, patch_x, patch_y))
        return line_list

    def get_contour_line(self, patch_box: Any, patch_angle: float, layer_name: str) -> list[Any]:
        return self.get_polygons(patch_box, patch_angle, layer_name)

    def get_polygons(self, patch_box: Any, patch_angle: float, layer_name: str) -> list[Any]:
        """``get_contour_line`` / ``get_ped_crossing_line``: valid polygons clipped, to patch, multi."""
        patch_x, patch_y = patch_box[0], patch_box[1]
        patch = self.map_explorer.get_patch_coord(patch_box, patch_angle)
        polygon_list = []
        for record in getattr(self.nusc_map, layer_name):
            polygon = self.extract_polygon(record["polygon_token"])
            if polygon.is_valid:
                new_polygon = polygon.intersection(patch)
                if not new_polygon.is_empty:
                    new_polygon = to_patch_coord(new_polygon, patch_angle, patch_x, patch_y)
                    if new_polygon.geom_type == "Polygon":
                        new_polygon = MultiPolygon([new_polygon])
                    polygon_list.append(new_polygon)
        return polygon_list

    # -- instances ---------------------------------------------------------------------------
    def line_geoms_to_instances(self, line_geom: dict[str, Any]) -> dict[str, list[Any]]:
        return {t: self._one_type_line_geom_to_instances(lines) for t, lines in line_geom.items()}

    def _one_type_line_geom_to_instances(self, line_geom: list[Any]) -> list[Any]:
        out = []
        for line in line_geom:
            if not line.is_empty:
                out.extend(_lines_of(line))
        return out

    def _rings_to_instances(self, union_segments: Any, local_patch: Any) -> list[Any]:
        exteriors, interiors = [], []
        if union_segments.geom_type != "MultiPolygon":
            union_segments = MultiPolygon([union_segments])
        for poly in union_segments.geoms:
            exteriors.append(poly.exterior)
            interiors.extend(poly.interiors)
        results = []
        for ext in exteriors:
            if ext.is_ccw:
                ext = LinearRing(list(ext.coords)[::-1])  # MapTRv2: ext.coords = ... (raises under shapely 2)
            lines = ext.intersection(local_patch)
            if isinstance(lines, MultiLineString):
                lines = ops.linemerge(lines)
            results.append(lines)
        for inter in interiors:
            if not inter.is_ccw:
                inter = LinearRing(list(inter.coords)[::-1])
            lines = inter.intersection(local_patch)
            if isinstance(lines, MultiLineString):
                lines = ops.linemerge(lines)
            results.append(lines)
        return self._one_type_line_geom_to_instances(results)

    def ped_poly_geoms_to_instances(self, ped_geom: dict[str, Any]) -> list[Any]:
        union_segments = ops.unary_union(ped_geom["ped_crossing"])
        max_x, max_y = self.patch_size[1] / 2, self.patch_size[0] / 2
        return self._rings_to_instances(
            union_segments, box(-max_x - 0.2, -max_y - 0.2, max_x + 0.2, max_y + 0.2)
        )

    def poly_geoms_to_instances(self, polygon_geom: dict[str, Any]) -> list[Any]:
        union_roads = ops.unary_union(polygon_geom["road_segment"])
        union_lanes = ops.unary_union(polygon_geom["lane"])
        union_segments = ops.unary_union([union_roads, union_lanes])
        max_x, max_y = self.patch_size[1] / 2, self.patch_size[0] / 2
        return self._rings_to_instances(
            union_segments, box(-max_x + 0.2, -max_y + 0.2, max_x - 0.2, max_y - 0.2)
        )

    # -- centrelines -------------------------------------------------------------------------
    def get_centerline_geom(
        self, patch_box: Any, patch_angle: float, layer_names: list[str]
    ) -> dict[str, Any]:
        map_geom: dict[str, Any] = {}
        for layer_name in layer_names:
            map_geom.update(self._get_centerline(patch_box, patch_angle, layer_name))
        return map_geom

    def _links(self, token: str, key: str) -> list[str]:
        conn = self.nusc_map.connectivity
        if not isinstance(conn, dict) or token not in conn:  # the devkit raises ValueError
            return []
        return list(conn[token][key])

    def _get_centerline(self, patch_box: Any, patch_angle: float, layer_name: str) -> dict[str, Any]:
        """``CNuScenesMapExplorer._get_centerline``."""
        patch_x, patch_y = patch_box[0], patch_box[1]
        patch = self.map_explorer.get_patch_coord(patch_box, patch_angle)
        centerline_dict = {}
        for record in getattr(self.nusc_map, layer_name):
            if record["polygon_token"] is None:
                continue
            polygon = self.extract_polygon(record["polygon_token"])
            if polygon.is_valid:
                new_polygon = polygon.intersection(patch)
                if not new_polygon.is_empty:
                    poses = self.discretize(record["token"])
                    if len(poses) < 2:  # MapTRv2 raises here
                        continue
                    centerline = LineString(np.array(poses)[:, :2].round(3))
                    if centerline.is_empty:
                        continue
                    centerline = centerline.intersection(patch)
                    if not centerline.is_empty:
                        centerline = to_patch_coord(centerline, patch_angle, patch_x, patch_y)
                        centerline_dict[record["token"]] = dict(
                            centerline=centerline,
                            token=record["token"],
                            incoming_tokens=self._links(record["token"], "incoming"),
                            outgoing_tokens=self._links(record["token"], "outgoing"),
                        )
        return centerline_dict

    @staticmethod
    def _ends(geom: Any) -> tuple[Any, Any] | None:
        lines = _lines_of(geom)
        if not lines:
            return None
        return np.array(lines[0].coords).round(3)[0], np.array(lines[-1].coords).round(3)[-1]

    def union_centerline(self, centerline_geoms: dict[str, Any]) -> list[Any]:
        pts_g = nx.DiGraph()
        for value in centerline_geoms.values():
            geom = value["centerline"]
            ends = self._ends(geom)
            if ends is None:  # a clip that left only points: MapTRv2 raises NotImplementedError
                continue
            start_pt, end_pt = ends
            for single in _lines_of(geom):
                pts = np.array(single.coords).round(3)
                for idx in range(len(pts) - 1):
                    pts_g.add_edge(tuple(pts[idx]), tuple(pts[idx + 1]))
            for pred in value["incoming_tokens"]:
                if pred in centerline_geoms:
                    pred_ends = self._ends(centerline_geoms[pred]["centerline"])
                    if pred_ends is not None:
                        pts_g.add_edge(tuple(pred_ends[1]), tuple(start_pt))
            for succ in value["outgoing_tokens"]:
                if succ in centerline_geoms:
                    succ_ends = self._ends(centerline_geoms[succ]["centerline"])
                    if succ_ends is not None:
                        pts_g.add_edge(tuple(end_pt), tuple(succ_ends[0]))
        roots = (v for v, d in pts_g.in_degree() if d == 0)
        leaves = [v for v, d in pts_g.out_degree() if d == 0]
        all_paths = []
        for root in roots:
            all_paths.extend(nx.all_simple_paths(pts_g, root, leaves))
        return [LineString(path).simplify(0.2, preserve_topology=True) for path in all_paths]


def oracle_for(
    nusc_map: Any,
    pc_range: tuple[float, ...] = (-15.0, -30.0, -2.0, 15.0, 30.0, 2.0),
    cache_records: bool = False,
) -> Any:
    """The oracle's vector map of a devkit map, as ``obtain_vectormap`` sizes the patch.

    ``cache_records`` keeps the devkit's record geometry between keyframes (the tests; same results).
    """
    from nuscenes.map_expansion.map_api import NuScenesMapExplorer

    patch_size = (pc_range[4] - pc_range[1], pc_range[3] - pc_range[0])
    return OracleVectorizedLocalMap(nusc_map, NuScenesMapExplorer(nusc_map), patch_size, cache_records)


def keyframe_infos(dataroot: Path, version: str) -> list[dict[str, Any]]:
    """Every keyframe's map and LIDAR_TOP poses, read with the devkit as MapTRv2's converter does."""
    from nuscenes.nuscenes import NuScenes

    nusc = NuScenes(version=version, dataroot=str(dataroot), verbose=False)
    infos = []
    for sample in nusc.sample:
        sd = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
        cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        pose = nusc.get("ego_pose", sd["ego_pose_token"])
        infos.append(
            {
                "token": sample["token"],
                "map_location": nusc.get("log", nusc.get("scene", sample["scene_token"])["log_token"])[
                    "location"
                ],
                "lidar2ego_translation": cs["translation"],
                "lidar2ego_rotation": cs["rotation"],
                "ego2global_translation": pose["translation"],
                "ego2global_rotation": pose["rotation"],
            }
        )
    return infos

"""Argoverse 2 sensor logs through the real av2 API: frames of a split's logs, and the HD map.

The adapter (:class:`Av2Adapter`, registered as ``av2``) is the only place sdprep reads an av2
dataroot: ``<dataroot>/<split>/<log_id>/`` with ``city_SE3_egovehicle.feather``, ``calibration/`` and
``map/log_map_archive_<log_id>____<CITY>_city_<n>.json``. Log folders may be symbolic links (a common
way to lay a dataset out); every search here follows them, so align and rasterize see the same logs.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Final

import numpy as np
import shapely
from numpy.typing import NDArray

from sdprep.core.layers import CityLayers, Layer, valid_polygons
from sdprep.core.samples import CameraCalib, KeyframeTable, Sample
from sdprep.core.surface import RoadSurface, polygon_parts
from sdprep.datasets.split_files import read_split_file
from sdprep.errors import ConfigError, InputFileError
from sdprep.frames.cities import City, av2_city
from sdprep.frames.poses import Se3

# The paper's Table 2 classes plus lane / lane_divider from lane segments, in gt array order.
GT_CHANNELS: Final[tuple[str, ...]] = ("drivable_area", "road_boundary", "lane", "lane_divider")
ROAD_CHANNELS: Final[tuple[str, ...]] = ("drivable_area",)

RING_CAMERAS = (
    "ring_front_left",
    "ring_front_center",
    "ring_front_right",
    "ring_side_left",
    "ring_rear_left",
    "ring_rear_right",
    "ring_side_right",
)
_ARCHIVE = re.compile(r"^log_map_archive_.*____(?P<city>[A-Z]{3})_city_\d+\.json$")


def map_archives(dataroot: Path, city_code: str | None = None) -> list[Path]:
    """Every log map archive under ``dataroot`` (any split, any depth, through symbolic links), sorted.

    With ``city_code``, only that city's, and none is an error naming the expected layout.
    """
    seen: set[str] = set()
    found: list[Path] = []
    for top, dirs, files in os.walk(dataroot, followlinks=True):
        real = os.path.realpath(top)
        if real in seen:  # a link back up the tree: walk each folder once
            dirs.clear()
            continue
        seen.add(real)
        for name in files:
            m = _ARCHIVE.match(name)
            if m and (city_code is None or m.group("city") == city_code):
                found.append(Path(top) / name)
    if city_code is not None and not found:
        raise InputFileError(
            f"no av2 log map archive of city {city_code} under {dataroot}: expected "
            f"<split>/<log_id>/map/log_map_archive_<log_id>____{city_code}_city_<n>.json"
        )
    return sorted(found)


def log_city(log_dir: Path) -> str:
    """The city code of a log, from its map archive's name (``..____PIT_city_<n>.json``)."""
    for path in sorted((Path(log_dir) / "map").glob("log_map_archive_*.json")):
        m = _ARCHIVE.match(path.name)
        if m:
            return m.group("city")
    raise InputFileError(
        f"{log_dir}/map has no log_map_archive_*____<CITY>_city_<n>.json: not an av2 sensor log"
    )


def split_logs(dataroot: Path, split: str) -> list[Path]:
    """Log folders of ``<dataroot>/<split>/`` (each holding city_SE3_egovehicle.feather)."""
    root = Path(dataroot) / split
    if not root.is_dir():
        have = (
            sorted(p.name for p in Path(dataroot).iterdir() if p.is_dir()) if Path(dataroot).is_dir() else []
        )
        raise InputFileError(
            f"{root} not found: av2 splits are folders of the dataroot (found: {have or 'none'})"
        )
    logs = sorted(p for p in root.iterdir() if (p / "city_SE3_egovehicle.feather").is_file())
    if not logs:
        raise InputFileError(f"{root} holds no av2 log (no <log_id>/city_SE3_egovehicle.feather)")
    return logs


def all_logs(dataroot: Path) -> list[Path]:
    """Every log folder: ``<dataroot>/<log_id>/`` or ``<dataroot>/<split>/<log_id>/``, sorted by log id."""
    root = Path(dataroot)
    if not root.is_dir():
        raise InputFileError(f"av2 dataroot {root} not found")
    found: dict[str, Path] = {}
    for top in [root, *sorted(p for p in root.iterdir() if p.is_dir())]:
        for p in sorted(top.iterdir()) if top.is_dir() else []:
            if (p / "city_SE3_egovehicle.feather").is_file():
                found.setdefault(p.name, p)
    if not found:
        raise InputFileError(
            f"{root} holds no av2 log (<log_id>/city_SE3_egovehicle.feather, directly or in a split folder)"
        )
    return [found[k] for k in sorted(found)]


def keyframe_table(dataroot: Path, stride: int) -> KeyframeTable:
    """Every ``stride``-th pose of every log of ``dataroot``: its log, city and split folder ("" if none)."""
    from av2.utils.io import read_city_SE3_ego

    if stride < 1:
        raise InputFileError(f"frame stride must be >= 1, got {stride}")
    tokens, units, cities, xy = [], [], [], []
    official = {}
    for log_dir in all_logs(dataroot):
        city = log_city(log_dir)
        parent = log_dir.parent
        official[log_dir.name] = "" if parent.resolve() == Path(dataroot).resolve() else parent.name
        poses = read_city_SE3_ego(log_dir)
        for k, ts in enumerate(sorted(poses)):
            if k % stride:
                continue
            tokens.append(f"{log_dir.name}_{ts}")
            units.append(log_dir.name)
            cities.append(city)
            xy.append((float(poses[ts].translation[0]), float(poses[ts].translation[1])))
    return KeyframeTable(
        tuple(tokens), tuple(units), tuple(cities), np.asarray(xy, np.float64).reshape(-1, 2), official, "log"
    )


def split_file_logs(dataroot: Path, split: str, split_file: Path) -> list[Path]:
    """The logs a split file lists under ``split``, anywhere in the dataroot (:func:`all_logs`)."""
    wanted = read_split_file(Path(split_file), dataset="av2").members(split)
    by_id = {p.name: p for p in all_logs(dataroot)}
    missing = [w for w in wanted if w not in by_id]
    if missing:
        raise InputFileError(
            f"split file {split_file}: {len(missing)} log(s) of split {split!r} are not under {dataroot} "
            f"(first: {missing[0]}): check --dataroot"
        )
    return [by_id[w] for w in sorted(wanted)]


class Av2Samples:
    """Every ``stride``-th pose of every log of the split (av2 poses are ~10 Hz lidar sweeps).

    A :class:`sdprep.core.samples.SampleSource`: each iteration reads the logs' poses and
    calibration again, log by log, and makes the samples one at a time.
    """

    def __init__(self, dataroot: Path, split: str, stride: int = 1, split_file: Path | None = None) -> None:
        if stride < 1:
            raise InputFileError(f"frame stride must be >= 1, got {stride}")
        self.dataroot, self.stride = Path(dataroot), stride
        if split_file is None:
            self.logs = split_logs(dataroot, split)
        else:
            self.logs = split_file_logs(dataroot, split, split_file)

    def __iter__(self) -> Iterator[Sample]:
        """The samples, log by log (sorted by log id), each log's in timestamp order."""
        from av2.utils.io import read_city_SE3_ego

        for log_dir in self.logs:
            city = log_city(log_dir)
            poses = read_city_SE3_ego(log_dir)
            cams = ring_cameras(log_dir)
            rel = log_dir.relative_to(self.dataroot)
            for k, ts in enumerate(sorted(poses)):
                if k % self.stride:
                    continue
                se3 = poses[ts]
                yaw = float(np.arctan2(se3.rotation[1, 0], se3.rotation[0, 0]))
                cam_rows = tuple(
                    CameraCalib(name, f"{rel}/sensors/cameras/{name}/{ts}.jpg", k3, ext)
                    for name, k3, ext in cams
                )
                yield Sample(
                    f"{log_dir.name}_{ts}",
                    city,
                    int(ts) // 1000,
                    (float(se3.translation[0]), float(se3.translation[1]), yaw),
                    cam_rows,
                )


def load_samples(
    dataroot: Path, split: str, stride: int = 1, split_file: Path | None = None
) -> list[Sample]:
    """The samples of :class:`Av2Samples` as a list.

    With ``split_file`` (an ``sdprep split`` file), the logs it lists under ``split``, found anywhere
    in the dataroot (:func:`all_logs`).
    """
    return list(Av2Samples(dataroot, split, stride, split_file))


def ring_cameras(
    log_dir: Path, names: tuple[str, ...] = RING_CAMERAS
) -> list[tuple[str, NDArray[np.float64], NDArray[np.float64]]]:
    """(name, K (3, 3), ego_T_camera (4, 4)) of the log's ring cameras ``names``, in that order.

    The cameras its calibration holds; [] without calibration files.
    """
    from av2.utils.io import read_feather

    calib = log_dir / "calibration"
    if (
        not (calib / "intrinsics.feather").is_file()
        or not (calib / "egovehicle_SE3_sensor.feather").is_file()
    ):
        return []
    intr = read_feather(calib / "intrinsics.feather").set_index("sensor_name")
    ext = read_feather(calib / "egovehicle_SE3_sensor.feather").set_index("sensor_name")

    rows = []
    for name in names:
        if name not in intr.index or name not in ext.index:
            continue
        i, e = intr.loc[name], ext.loc[name]
        k3 = np.array([[i.fx_px, 0.0, i.cx_px], [0.0, i.fy_px, i.cy_px], [0.0, 0.0, 1.0]])
        t = Se3.from_quaternion([e.qw, e.qx, e.qy, e.qz], [e.tx_m, e.ty_m, e.tz_m]).matrix()
        rows.append((name, k3, np.asarray(t, np.float64)))
    return rows


def road_surface(dataroot: Path, city_code: str) -> RoadSurface:
    """Drivable areas (and junction lane segments) of every av2 log map archive of ``city_code``."""
    from av2.map.map_api import ArgoverseStaticMap
    from shapely.geometry import Polygon

    archives = map_archives(dataroot, city_code)
    polys: list[Polygon] = []
    junctions: list[Polygon] = []
    seen: set[int] = set()
    for path in archives:
        static_map = ArgoverseStaticMap.from_json(path)
        for area_id, area in static_map.vector_drivable_areas.items():
            if area_id not in seen:
                seen.add(area_id)
                polys.extend(polygon_parts(shapely.make_valid(Polygon(area.xyz[:, :2]))))
        for seg in static_map.vector_lane_segments.values():
            if seg.is_intersection:
                ring = np.vstack([seg.left_lane_boundary.xyz[:, :2], seg.right_lane_boundary.xyz[::-1, :2]])
                junctions.extend(polygon_parts(shapely.make_valid(Polygon(ring))))
    return RoadSurface(
        tuple(polys), tuple(junctions), f"{len(archives)} av2 log map archives under {dataroot}"
    )


def gt_layers(dataroot: Path, city: str, divider_width_m: float) -> CityLayers:
    """drivable_area, road_boundary, lane, lane_divider of an av2 city from its log map archives."""
    from av2.map.lane_segment import LaneMarkType
    from av2.map.map_api import ArgoverseStaticMap

    areas: dict[int, shapely.Geometry] = {}
    lanes: dict[int, shapely.Geometry] = {}
    dividers: dict[tuple[int, str], shapely.Geometry] = {}
    out = CityLayers([])
    for path in map_archives(dataroot, city):
        static_map = ArgoverseStaticMap.from_json(path)
        for area_id, area in static_map.vector_drivable_areas.items():
            areas.setdefault(area_id, shapely.Polygon(area.xyz[:, :2]))
        for seg_id, seg in static_map.vector_lane_segments.items():
            ring = np.vstack([seg.left_lane_boundary.xyz[:, :2], seg.right_lane_boundary.xyz[::-1, :2]])
            lanes.setdefault(seg_id, shapely.Polygon(ring))
            for side, mark, bound in (
                ("left", seg.left_mark_type, seg.left_lane_boundary),
                ("right", seg.right_mark_type, seg.right_lane_boundary),
            ):
                if mark != LaneMarkType.NONE:
                    dividers.setdefault((seg_id, side), shapely.LineString(bound.xyz[:, :2]))
    area_polys: list[shapely.Geometry] = []
    for g in areas.values():
        polys, repaired = valid_polygons(g)
        out.repaired_polygons += repaired
        area_polys.extend(polys)
    lane_polys: list[shapely.Geometry] = []
    for g in lanes.values():
        polys, repaired = valid_polygons(g)
        out.repaired_polygons += repaired
        lane_polys.extend(polys)
    surface = shapely.union_all(np.array(area_polys, dtype=object)) if area_polys else shapely.Polygon()
    boundary = shapely.boundary(surface)
    out.layers = [
        Layer.from_geometries("drivable_area", "polygon", area_polys),
        Layer.from_geometries(
            "road_boundary", "line", [boundary] if not boundary.is_empty else [], divider_width_m
        ),
        Layer.from_geometries("lane", "polygon", lane_polys),
        Layer.from_geometries("lane_divider", "line", list(dividers.values()), divider_width_m),
    ]
    return out


class Av2Adapter:
    """Argoverse 2 sensor logs (av2 API): the ``av2`` dataset adapter."""

    name = "av2"
    gt_channels = GT_CHANNELS
    road_channels = ROAD_CHANNELS
    fixed_canvas = False

    def city(self, name: str) -> City:
        """The av2 city called ``name`` (code or alias)."""
        return av2_city(name)

    def projection_method(self, method: str) -> str:
        """av2 city frames are UTM (av2.geometry.utm): only the default applies; recorded as ``utm``."""
        if method != "mercator":
            raise ConfigError("av2 cities use UTM (av2.geometry.utm); --method applies to nuScenes only")
        return "utm"

    def record_version(self, version: str | None) -> str | None:
        """av2 has no table versions."""
        return None

    def load_samples(
        self, dataroot: Path, split: str, version: str | None, split_file: Path | None, frame_stride: int
    ) -> list[Sample]:
        """Every ``frame_stride``-th pose of every log of the split."""
        return list(self.sample_source(dataroot, split, version, split_file, frame_stride))

    def sample_source(
        self, dataroot: Path, split: str, version: str | None, split_file: Path | None, frame_stride: int
    ) -> Av2Samples:
        """:meth:`load_samples` as a source that reads the logs as it is iterated."""
        return Av2Samples(dataroot, split, frame_stride, split_file)

    def keyframe_table(self, dataroot: Path, version: str | None, frame_stride: int) -> KeyframeTable:
        """Every ``frame_stride``-th pose of every log under the dataroot."""
        return keyframe_table(dataroot, frame_stride)

    def road_surface(self, dataroot: Path, city: str) -> RoadSurface:
        """The drivable areas of the city's log map archives."""
        return road_surface(dataroot, city)

    def road_dividers(self, dataroot: Path, city: str) -> tuple[shapely.LineString, ...]:
        """None: av2's log maps mark lane boundaries by paint type, not a road-divider layer."""
        return ()

    def gt_layers(self, dataroot: Path, city: str, line_width_m: float) -> CityLayers:
        """The four GT layers of the city."""
        return gt_layers(dataroot, city, line_width_m)

    def map_box(
        self, city: City, surface: RoadSurface | None, margin_m: float
    ) -> tuple[float, float, float, float]:
        """av2 cities have no fixed canvas: the HD map's bounds grown by ``margin_m``."""
        if surface is None:
            raise ConfigError(
                "av2 cities have no fixed canvas: pass --dataroot so the log map archives define it"
            )
        x0, y0, x1, y1 = surface.bounds
        return x0 - margin_m, y0 - margin_m, x1 + margin_m, y1 + margin_m

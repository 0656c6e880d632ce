"""Map layers prepared once per city for fast per-tile queries: shapely STRtrees plus vertex arrays.

A ``Layer`` is pure geometry (map frame, metres); the loaders at the bottom build the GT layers of
SPEC section 4 through the datasets' own APIs and the SD layers from the aligned road skeleton.
Invalid HD polygons are repaired with ``shapely.make_valid`` and counted (the devkit drops them
silently); multi-part dividers are split into parts (the devkit raises on them under shapely 2).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import shapely
from numpy.typing import NDArray

from sdprep.errors import InputFileError

F64 = NDArray[np.float64]
Kind = Literal["polygon", "line"]

NUSCENES_GT: tuple[str, ...] = ("lane", "road_segment", "lane_divider", "road_divider")
AV2_GT: tuple[str, ...] = ("drivable_area", "road_boundary", "lane", "lane_divider")


@dataclass
class Layer:
    """One channel's geometry: polygons (rings per polygon) or line parts, with an STRtree over them."""

    name: str
    kind: Kind
    parts: list[list[F64]]
    tree: shapely.STRtree
    width_m: float = 0.0

    def __getstate__(self) -> tuple[str, Kind, list[list[F64]], float]:
        # Pickled to worker processes as vertex arrays; the tree is rebuilt there.
        return self.name, self.kind, self.parts, self.width_m

    def __setstate__(self, state: tuple[str, Kind, list[list[F64]], float]) -> None:
        self.name, self.kind, self.parts, self.width_m = state
        if self.kind == "polygon":
            geoms = [shapely.Polygon(p[0], p[1:]) for p in self.parts]
        else:
            geoms = [shapely.LineString(p[0]) for p in self.parts]
        self.tree = shapely.STRtree(np.array(geoms, dtype=object))

    @classmethod
    def from_geometries(
        cls, name: str, kind: Kind, geoms: list[shapely.Geometry], width_m: float = 0.0
    ) -> Layer:
        """Explode multi-part geometries; keep rings (polygons) or coordinate arrays (lines)."""
        flat = (
            [g for g in shapely.get_parts(np.array(geoms, dtype=object)) if not g.is_empty] if geoms else []
        )
        parts: list[list[F64]] = []
        for g in flat:
            if kind == "polygon":
                parts.append(
                    [np.asarray(g.exterior.coords)[:, :2]]
                    + [np.asarray(r.coords)[:, :2] for r in g.interiors]
                )
            else:
                parts.append([np.asarray(g.coords)[:, :2]])
        return cls(name, kind, parts, shapely.STRtree(np.array(flat, dtype=object)), width_m)


@dataclass
class CityLayers:
    """The GT (or SD) layers of one city in channel order, plus what was repaired on the way."""

    layers: list[Layer]
    repaired_polygons: int = 0
    dropped_empty: int = 0
    notes: list[str] = field(default_factory=list)


def _valid_polygons(geom: shapely.Geometry) -> tuple[list[shapely.Geometry], bool]:
    if geom.is_valid:
        return [geom], False
    fixed = shapely.make_valid(geom)
    return [g for g in shapely.get_parts(fixed) if g.geom_type == "Polygon" and g.area > 0], True


def nuscenes_gt_layers(dataroot: Path, map_name: str, divider_width_m: float) -> CityLayers:
    """lane, road_segment (polygons), lane_divider, road_divider (lines) of a nuScenes map (devkit)."""
    path = Path(dataroot) / "maps" / "expansion" / f"{map_name}.json"
    if not path.is_file():
        raise InputFileError(
            f"{path} not found: the dataroot needs the nuScenes map expansion in maps/expansion/"
        )
    from nuscenes.map_expansion.map_api import NuScenesMap

    nmap = NuScenesMap(dataroot=str(dataroot), map_name=map_name)
    out = CityLayers([])
    for name in ("lane", "road_segment"):
        geoms: list[shapely.Geometry] = []
        for rec in getattr(nmap, name):
            polys, repaired = _valid_polygons(nmap.extract_polygon(rec["polygon_token"]))
            out.repaired_polygons += repaired
            geoms.extend(polys)
        out.layers.append(Layer.from_geometries(name, "polygon", geoms))
    for name in ("lane_divider", "road_divider"):
        lines = [nmap.extract_line(rec["line_token"]) for rec in getattr(nmap, name)]
        out.dropped_empty += sum(1 for ln in lines if ln.is_empty)
        out.layers.append(
            Layer.from_geometries(name, "line", [ln for ln in lines if not ln.is_empty], divider_width_m)
        )
    return out


def av2_gt_layers(dataroot: Path, city: str, divider_width_m: float) -> CityLayers:
    """drivable_area, road_boundary, lane, lane_divider of an av2 city from its log map archives."""
    from av2.map.lane_segment import LaneMarkType
    from av2.map.map_api import ArgoverseStaticMap

    from sdprep.align.surface import av2_archives

    areas: dict[int, shapely.Geometry] = {}
    lanes: dict[int, shapely.Geometry] = {}
    dividers: dict[tuple[int, str], shapely.Geometry] = {}
    out = CityLayers([])
    for path in av2_archives(dataroot, city):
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
        polys, repaired = _valid_polygons(g)
        out.repaired_polygons += repaired
        area_polys.extend(polys)
    lane_polys: list[shapely.Geometry] = []
    for g in lanes.values():
        polys, repaired = _valid_polygons(g)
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


def sd_layers(
    geometry: NDArray[np.object_], road_class: list[str], channels: tuple[str, ...], width_m: float
) -> CityLayers:
    """SD channels from the skeleton: ``road`` (every way) or one channel per road class."""
    layers = []
    for ch in channels:
        keep = [g for g, c in zip(geometry, road_class, strict=True) if ch == "road" or c == ch]
        layers.append(Layer.from_geometries(ch, "line", keep, width_m))
    return CityLayers(layers)

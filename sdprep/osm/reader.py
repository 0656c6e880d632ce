"""Streaming OSM import with pyosmium: road-skeleton ways as shapely lines in WGS84.

One pass over the file: node locations go into pyosmium's ``sparse_mem_array`` index (C++, no
Python callback per node), ways reach Python through an entity filter, their geometry is built as
WKB by ``osmium.geom.WKBFactory`` and parsed once, vectorised and as bytes (GEOS reads the
factory's hex ~15x slower), by ``shapely.from_wkb``. Ways that reference nodes missing from the
extract (a bbox cut) keep the parts that exist and are counted. With a bbox, ways entirely outside
it are dropped during the pass, so memory stays bounded by what overlaps the city even for a
regional file.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray

from sdprep.errors import InputFileError
from sdprep.osm.classes import EXCLUDE_TAGS, lane_count, oneway_direction, road_class

OSM_SUFFIXES = (".osm", ".osm.pbf", ".pbf", ".osm.gz", ".osm.bz2", ".osm.xml", ".osm.xml.gz")
LonLatBox = tuple[float, float, float, float]  # lon_min, lat_min, lon_max, lat_max


@dataclass
class ImportStats:
    """What the import saw: ways read, kept, dropped by reason, the extent of all road ways in the file."""

    path: str
    ways_read: int = 0
    kept: int = 0
    dropped: Counter[str] = field(default_factory=Counter)
    kept_with_missing_nodes: int = 0
    roads_lonlat_bbox: LonLatBox | None = None

    def summary_lines(self) -> list[str]:
        """Lines for the one-screen summary."""
        lines = [
            f"ways read {self.ways_read}, kept {self.kept} "
            f"({self.kept_with_missing_nodes} cut by the extract's edge, kept in parts)"
        ]
        for reason, n in sorted(self.dropped.items(), key=lambda kv: -kv[1]):
            lines.append(f"  dropped {n:>7}  {reason}")
        return lines


@dataclass
class RoadWays:
    """Road-skeleton ways, columnar: ids, tags and (N,) shapely geometries in lon/lat degrees."""

    osm_id: NDArray[np.int64]
    highway: list[str]
    road_class: list[str]
    name: list[str]
    oneway: NDArray[np.int8]
    lanes: NDArray[np.int16]
    geometry: NDArray[np.object_]

    def __len__(self) -> int:
        return int(self.osm_id.shape[0])

    def take(self, index: NDArray[np.intp]) -> RoadWays:
        """The ways at ``index`` (an integer array), every column alike."""
        return RoadWays(
            self.osm_id[index],
            [self.highway[i] for i in index],
            [self.road_class[i] for i in index],
            [self.name[i] for i in index],
            self.oneway[index],
            self.lanes[index],
            self.geometry[index],
        )




def check_osm_path(path: Path) -> Path:
    """The path, or an :class:`InputFileError` naming what is wrong with it."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"OSM extract {path} not found: pass an existing .osm / .osm.pbf / .osm.gz file")
    if not any(path.name.endswith(s) for s in OSM_SUFFIXES):
        raise InputFileError(
            f"OSM extract {path.name} has an unknown suffix: use one of {', '.join(OSM_SUFFIXES)}"
        )
    return path


def _wkb_coords(wkb: bytes) -> NDArray[np.float64]:
    """Vertices (N, 2) of a little-endian WKB LineString."""
    return np.frombuffer(wkb, dtype=np.float64, offset=9).reshape(-1, 2)


@dataclass
class _Columns:
    """The kept ways, column by column, as the import pass appends them."""

    ids: list[int] = field(default_factory=list)
    highways: list[str] = field(default_factory=list)
    classes: list[str] = field(default_factory=list)
    names: list[str] = field(default_factory=list)
    oneways: list[int] = field(default_factory=list)
    lanes: list[int] = field(default_factory=list)
    # binary, not the factory's hex: GEOS parses hex WKB ~15x slower (5.2 s against 0.33 s for the
    # 40,000 ways of 400 vertices of the full-size benchmark's PBF)
    wkbs: list[bytes | None] = field(default_factory=list)
    # index -> geometry of ways cut by the extract's edge (kept in parts, no WKB)
    partial: dict[int, object] = field(default_factory=dict)

    def add(self, way: Any, highway: str, cls: str, wkb: bytes | None) -> None:
        tags = way.tags
        tag_dict = {
            "highway": highway,
            "oneway": tags.get("oneway", ""),
            "lanes": tags.get("lanes", ""),
            "junction": tags.get("junction", ""),
        }
        self.ids.append(way.id)
        self.highways.append(highway)
        self.classes.append(cls)
        self.names.append(tags.get("name", ""))
        self.oneways.append(oneway_direction(tag_dict))
        self.lanes.append(lane_count(tag_dict))
        self.wkbs.append(wkb)

    def road_ways(self) -> RoadWays:
        geometry = shapely.from_wkb(np.array([w if w is not None else None for w in self.wkbs], dtype=object))
        for index, geom in self.partial.items():
            geometry[index] = geom
        return RoadWays(
            np.array(self.ids, dtype=np.int64),
            self.highways,
            self.classes,
            self.names,
            np.array(self.oneways, dtype=np.int8),
            np.array(self.lanes, dtype=np.int16),
            np.asarray(geometry, dtype=object),
        )


def _drop_reason(tags: Any) -> tuple[str | None, str, str]:
    """(why the way is not a road of the skeleton or None, its highway value, its road class)."""
    highway: str | None = tags.get("highway")
    if highway is None:
        return "not a highway (building, railway, landuse ...)", "", ""
    cls = road_class(highway)
    if cls is None:
        return f"highway={highway}", highway, ""
    excluded = next((k for k, vals in EXCLUDE_TAGS.items() if tags.get(k) in vals), None)
    if excluded is not None:
        return f"{excluded}={tags.get(excluded)}", highway, cls
    return None, highway, cls


_MISSING_NODES = "nodes missing from the extract (fewer than 2 left)"


def _way_geometry(
    way: Any, wkbf: Any, invalid_location: type[Exception]
) -> tuple[bytes | None, NDArray[np.float64], list[list[tuple[float, float]]]] | str:
    """(WKB or None when cut, vertices (N, 2) lon/lat, located runs when cut), or a drop reason."""
    try:
        wkb = bytes.fromhex(wkbf.create_linestring(way))  # the factory writes hex
        coords = _wkb_coords(wkb)
        # the factory may skip unlocated nodes and bridge the gap: never draw across one
        if len(coords) < len(way.nodes) and any(not n.location.valid() for n in way.nodes):
            raise invalid_location("bridged gap")
        return wkb, coords, []
    except invalid_location:
        runs = _runs(way)
        if not runs:
            return _MISSING_NODES
        return None, np.array([p for r in runs for p in r], dtype=np.float64), runs
    except RuntimeError:  # fewer than two distinct points with a location
        if any(not n.location.valid() for n in way.nodes):
            return _MISSING_NODES
        return "degenerate (fewer than 2 distinct nodes)"


def read_road_ways(path: Path, bbox: LonLatBox | None = None) -> tuple[RoadWays, ImportStats]:
    """Import the road skeleton of an OSM extract (``.osm``, ``.osm.pbf``, ``.osm.gz``, ``.osm.bz2``).

    ``bbox`` (lon_min, lat_min, lon_max, lat_max): ways with no vertex inside are dropped during the
    pass (reason ``outside the city``).
    """
    import osmium

    path = check_osm_path(path)
    stats = ImportStats(path=str(path))
    wkbf = osmium.geom.WKBFactory()
    cols = _Columns()
    lo = np.array([bbox[0], bbox[1]]) if bbox else None
    hi = np.array([bbox[2], bbox[3]]) if bbox else None
    ext_min = np.array([np.inf, np.inf])
    ext_max = -ext_min
    try:
        processor = (
            osmium.FileProcessor(str(path))
            .with_locations("sparse_mem_array")
            .with_filter(osmium.filter.EntityFilter(osmium.osm.WAY))
        )
        for obj in processor:
            way: Any = obj
            stats.ways_read += 1
            reason, highway, cls = _drop_reason(way.tags)
            if reason is not None:
                stats.dropped[reason] += 1
                continue
            found = _way_geometry(way, wkbf, osmium.InvalidLocationError)
            if isinstance(found, str):
                stats.dropped[found] += 1
                continue
            wkb, coords, runs = found
            ext_min = np.minimum(ext_min, coords.min(axis=0))
            ext_max = np.maximum(ext_max, coords.max(axis=0))
            if (
                lo is not None
                and hi is not None
                and not np.any(np.all((coords >= lo) & (coords <= hi), axis=1))
            ):
                stats.dropped["outside the city"] += 1
                continue
            if wkb is None:
                cols.partial[len(cols.wkbs)] = (
                    shapely.LineString(runs[0]) if len(runs) == 1 else shapely.MultiLineString(runs)
                )
                stats.kept_with_missing_nodes += 1
            cols.add(way, highway, cls, wkb)
    except RuntimeError as exc:
        raise InputFileError(
            f"OSM extract {path.name} could not be read ({exc}): is it a complete OSM file?"
        ) from exc
    stats.kept = len(cols.ids)
    if np.all(np.isfinite(ext_min)):
        stats.roads_lonlat_bbox = (float(ext_min[0]), float(ext_min[1]), float(ext_max[0]), float(ext_max[1]))
    return cols.road_ways(), stats


def _runs(way: object) -> list[list[tuple[float, float]]]:
    """The located stretches (>= 2 distinct points) of a way whose extract lacks some nodes."""
    runs: list[list[tuple[float, float]]] = [[]]
    for node in way.nodes:  # type: ignore[attr-defined]
        if node.location.valid():
            pt = (node.lon, node.lat)
            if not runs[-1] or runs[-1][-1] != pt:
                runs[-1].append(pt)
        elif runs[-1]:
            runs.append([])
    return [r for r in runs if len(r) >= 2]

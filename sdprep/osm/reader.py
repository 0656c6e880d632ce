"""Streaming OSM import with pyosmium: road-skeleton ways as shapely lines in WGS84.

One pass over the file: node locations go into pyosmium's ``sparse_mem_array`` index (C++, no
Python callback per node), ways reach Python through an entity filter, their geometry is built as
WKB by ``osmium.geom.WKBFactory`` and parsed once, vectorised, by ``shapely.from_wkb``. Ways that
reference nodes missing from the extract (a bbox cut) keep the parts that exist and are counted.
With a bbox, ways entirely outside it are dropped during the pass, so memory stays bounded by what
overlaps the city even for a regional file.
"""

from __future__ import annotations

import hashlib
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


def sha256_of(path: Path) -> str:
    """Hex sha256 of a file, streamed."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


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


def _hex_coords(wkb_hex: str) -> NDArray[np.float64]:
    """Vertices (N, 2) of a little-endian WKB LineString given as hex (osmium's WKBFactory output)."""
    raw = bytes.fromhex(wkb_hex)
    return np.frombuffer(raw, dtype=np.float64, offset=9).reshape(-1, 2)


def read_road_ways(path: Path, bbox: LonLatBox | None = None) -> tuple[RoadWays, ImportStats]:
    """Import the road skeleton of an OSM extract (``.osm``, ``.osm.pbf``, ``.osm.gz``, ``.osm.bz2``).

    ``bbox`` (lon_min, lat_min, lon_max, lat_max): ways with no vertex inside are dropped during the
    pass (reason ``outside the city``).
    """
    import osmium

    path = check_osm_path(path)
    stats = ImportStats(path=str(path))
    wkbf = osmium.geom.WKBFactory()
    ids: list[int] = []
    highways: list[str] = []
    classes: list[str] = []
    names: list[str] = []
    oneways: list[int] = []
    lanes: list[int] = []
    wkbs: list[str | None] = []
    partial: dict[int, object] = {}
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
            tags = way.tags
            highway: str | None = tags.get("highway")
            if highway is None:
                stats.dropped["not a highway (building, railway, landuse ...)"] += 1
                continue
            cls = road_class(highway)
            if cls is None:
                stats.dropped[f"highway={highway}"] += 1
                continue
            excluded = next((k for k, vals in EXCLUDE_TAGS.items() if tags.get(k) in vals), None)
            if excluded is not None:
                stats.dropped[f"{excluded}={tags.get(excluded)}"] += 1
                continue
            wkb: str | None
            coords: NDArray[np.float64] | None
            try:
                wkb = wkbf.create_linestring(way)
                coords = _hex_coords(wkb)
                # the factory may skip unlocated nodes and bridge the gap: never draw across one
                if len(coords) < len(way.nodes) and any(not n.location.valid() for n in way.nodes):
                    raise osmium.InvalidLocationError("bridged gap")
            except osmium.InvalidLocationError:
                runs = _runs(way)
                if not runs:
                    stats.dropped["nodes missing from the extract (fewer than 2 left)"] += 1
                    continue
                wkb, coords = None, np.array([p for r in runs for p in r], dtype=np.float64)
            except RuntimeError:  # fewer than two distinct points with a location
                if any(not n.location.valid() for n in way.nodes):
                    stats.dropped["nodes missing from the extract (fewer than 2 left)"] += 1
                else:
                    stats.dropped["degenerate (fewer than 2 distinct nodes)"] += 1
                continue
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
                partial[len(wkbs)] = (
                    shapely.LineString(runs[0]) if len(runs) == 1 else shapely.MultiLineString(runs)
                )
                stats.kept_with_missing_nodes += 1
            tag_dict = {
                "highway": highway,
                "oneway": tags.get("oneway", ""),
                "lanes": tags.get("lanes", ""),
                "junction": tags.get("junction", ""),
            }
            ids.append(way.id)
            highways.append(highway)
            classes.append(cls)
            names.append(tags.get("name", ""))
            oneways.append(oneway_direction(tag_dict))
            lanes.append(lane_count(tag_dict))
            wkbs.append(wkb)
    except RuntimeError as exc:
        raise InputFileError(
            f"OSM extract {path.name} could not be read ({exc}): is it a complete OSM file?"
        ) from exc
    geometry = shapely.from_wkb(np.array([w if w is not None else None for w in wkbs], dtype=object))
    for index, geom in partial.items():
        geometry[index] = geom
    stats.kept = len(ids)
    if np.all(np.isfinite(ext_min)):
        stats.roads_lonlat_bbox = (float(ext_min[0]), float(ext_min[1]), float(ext_max[0]), float(ext_max[1]))
    return (
        RoadWays(
            np.array(ids, dtype=np.int64),
            highways,
            classes,
            names,
            np.array(oneways, dtype=np.int8),
            np.array(lanes, dtype=np.int16),
            np.asarray(geometry, dtype=object),
        ),
        stats,
    )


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

"""The aligned road skeleton of a city: GeoParquet (WKB geometry) in the map frame.

Columns: ``osm_id`` int64, ``highway`` string, ``road_class`` string, ``name`` string, ``oneway``
int8 (+1 along the way, -1 against, 0 both), ``lanes`` int16 (0 unknown), ``geometry`` binary (WKB
LineString / MultiLineString, metres, the dataset's map frame, alignment and refinement applied).
The file carries GeoParquet 1.0 ``geo`` metadata (``crs`` null: a local engineering frame) and an
``sdprep`` key naming the city, dataset and frame.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import shapely
from numpy.typing import NDArray

from sdprep.atomic import atomic_path
from sdprep.errors import InputFileError
from sdprep.osm.reader import RoadWays


@dataclass(frozen=True)
class Skeleton:
    """Road ways in the map frame plus the file's ``sdprep`` metadata."""

    ways: RoadWays
    meta: dict[str, Any]


def write_skeleton(
    path: Path, ways: RoadWays, geometry_map: NDArray[np.object_], meta: dict[str, Any]
) -> None:
    """Write ``ways`` with ``geometry_map`` (map frame) to ``path`` atomically."""
    wkb = shapely.to_wkb(geometry_map)
    table = pa.table(
        {
            "osm_id": pa.array(ways.osm_id, pa.int64()),
            "highway": pa.array(ways.highway, pa.string()),
            "road_class": pa.array(ways.road_class, pa.string()),
            "name": pa.array(ways.name, pa.string()),
            "oneway": pa.array(ways.oneway, pa.int8()),
            "lanes": pa.array(ways.lanes, pa.int16()),
            "geometry": pa.array(list(wkb), pa.binary()),
        }
    )
    types = sorted({str(t) for t in shapely.get_type_id(geometry_map)})
    names = {"1": "LineString", "5": "MultiLineString"}
    bbox = [float(v) for v in shapely.total_bounds(geometry_map)] if len(geometry_map) else []
    geo = {
        "version": "1.0.0",
        "primary_column": "geometry",
        "columns": {
            "geometry": {
                "encoding": "WKB",
                "geometry_types": [names.get(t, t) for t in types],
                "crs": None,
                "bbox": bbox,
            }
        },
    }
    table = table.replace_schema_metadata(
        {b"geo": json.dumps(geo).encode(), b"sdprep": json.dumps(meta).encode()}
    )
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")


def read_skeleton(path: Path) -> Skeleton:
    """Read a skeleton written by :func:`write_skeleton` (geometry as shapely, map frame)."""
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowInvalid) as exc:
        raise InputFileError(
            f"road skeleton {path} could not be read ({exc}): run `sdprep align` again"
        ) from exc
    meta = json.loads(table.schema.metadata.get(b"sdprep", b"{}"))
    cols = table.to_pydict()
    geometry = shapely.from_wkb(np.array(cols["geometry"], dtype=object))
    ways = RoadWays(
        np.array(cols["osm_id"], dtype=np.int64),
        cols["highway"],
        cols["road_class"],
        cols["name"],
        np.array(cols["oneway"], dtype=np.int8),
        np.array(cols["lanes"], dtype=np.int16),
        np.asarray(geometry, dtype=object),
    )
    return Skeleton(ways, meta)

"""Reading OSM extracts (pyosmium, streaming) into road-skeleton ways.

The names are loaded on first use (PEP 562), so importing one module of the package does not load
the others' dependencies.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sdprep import lazy_exports

if TYPE_CHECKING:
    from sdprep.osm.classes import ROAD_CLASSES, road_class
    from sdprep.osm.reader import ImportStats, RoadWays, read_road_ways

_EXPORTS = {
    "ROAD_CLASSES": "sdprep.osm.classes",
    "road_class": "sdprep.osm.classes",
    "ImportStats": "sdprep.osm.reader",
    "RoadWays": "sdprep.osm.reader",
    "read_road_ways": "sdprep.osm.reader",
}

__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = ["ROAD_CLASSES", "ImportStats", "RoadWays", "read_road_ways", "road_class"]

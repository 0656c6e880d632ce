"""Reading OSM extracts (pyosmium, streaming) into road-skeleton ways.

The names are loaded on first use (PEP 562), so importing one module of the package does not load
the others' dependencies.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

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


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["ROAD_CLASSES", "ImportStats", "RoadWays", "read_road_ways", "road_class"]

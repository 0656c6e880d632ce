"""Reading OSM extracts (pyosmium, streaming) into road-skeleton ways."""

from sdprep.osm.classes import ROAD_CLASSES, road_class
from sdprep.osm.reader import ImportStats, RoadWays, read_road_ways

__all__ = ["ROAD_CLASSES", "ImportStats", "RoadWays", "read_road_ways", "road_class"]

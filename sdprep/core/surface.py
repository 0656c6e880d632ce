"""The HD map's road surface: polygons and junctions in the map frame, as the dataset adapters load it.

Shared by :mod:`sdprep.datasets` (which reads it from the HD maps), :mod:`sdprep.align` (which
measures OSM against it, :mod:`sdprep.align.surface`) and :mod:`sdprep.verify` (its figures).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon


@dataclass(frozen=True)
class RoadSurface:
    """HD road-surface polygons and junction polygons (map frame, metres) and where they came from."""

    polygons: tuple[Polygon, ...]
    junctions: tuple[Polygon, ...]
    source: str

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """x_min, y_min, x_max, y_max of the surface."""
        b = shapely.total_bounds(np.array(self.polygons, dtype=object))
        return float(b[0]), float(b[1]), float(b[2]), float(b[3])


def polygon_parts(geom: shapely.Geometry) -> list[Polygon]:
    """The non-empty polygons of ``geom`` (any geometry type)."""
    return [g for g in shapely.get_parts(geom) if g.geom_type == "Polygon" and not g.is_empty]

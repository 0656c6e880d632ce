"""Map layers prepared once per city for fast per-tile queries: shapely STRtrees plus vertex arrays.

A ``Layer`` is pure geometry (map frame, metres). The GT layers come from the dataset adapters
(:mod:`sdprep.datasets`, which own the HD maps); the SD layers are built here from the aligned road
skeleton. Invalid HD polygons are repaired with :func:`valid_polygons` (``shapely.make_valid``, less
the zero-width folds it leaves) and counted (the devkit drops them silently); multi-part lines are
split into parts (the devkit raises on them under shapely 2).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final, Literal

import numpy as np
import shapely
from numpy.typing import NDArray

F64 = NDArray[np.float64]
Kind = Literal["polygon", "line"]

#: A part of a repaired polygon whose mean width (2 area / perimeter) is under this is left out: it is
#: the fold of a ring traced out and back along itself (HD maps converted from other formats hold
#: such rings), not a surface. ``fillPoly`` would draw it as a one-pixel line along its length.
MIN_REPAIRED_WIDTH_M: Final[float] = 0.1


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


def valid_polygons(geom: shapely.Geometry) -> tuple[list[shapely.Geometry], bool]:
    """``geom`` as valid polygons (repaired with ``shapely.make_valid`` when needed), and whether it was.

    A repaired polygon keeps the parts that are surfaces: polygons of a mean width of at least
    :data:`MIN_REPAIRED_WIDTH_M` (a ring that folds back along itself leaves slivers of millimetres).
    """
    if geom.is_valid:
        return [geom], False
    # a collection's members may be multi-part themselves (a MultiPolygon beside a dangling line)
    parts = shapely.get_parts(shapely.get_parts(shapely.make_valid(geom)))
    parts = parts[shapely.get_type_id(parts) == shapely.GeometryType.POLYGON]
    area = shapely.area(parts)
    wide = (area > 0) & (2.0 * area >= MIN_REPAIRED_WIDTH_M * shapely.length(parts))
    return list(parts[wide]), True


def sd_layers(
    geometry: NDArray[np.object_], road_class: list[str], channels: tuple[str, ...], width_m: float
) -> CityLayers:
    """SD channels from the skeleton: ``road`` (every way) or one channel per road class."""
    layers = []
    for ch in channels:
        keep = [g for g, c in zip(geometry, road_class, strict=True) if ch == "road" or c == ch]
        layers.append(Layer.from_geometries(ch, "line", keep, width_m))
    return CityLayers(layers)

"""Cities, map frames and poses: WGS84 <-> EPSG:3857 <-> map frame, SE(2)/SE(3), the tile grid.

The names are loaded on first use (PEP 562), so importing one module of the package does not load
the others' dependencies.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sdprep import lazy_exports

if TYPE_CHECKING:
    from sdprep.frames.cities import (
        AV2_CITY_CODES,
        NUSCENES_CITIES,
        Av2City,
        City,
        NuScenesCity,
        av2_city,
        get_city,
        nuscenes_city,
    )
    from sdprep.frames.poses import Se2, Se3, quaternion_from_yaw, yaw_from_quaternion
    from sdprep.frames.projection import METHODS, CityProjection, Method, projection_for, scale_for
    from sdprep.frames.tile import DISTANCE_BANDS_M, TileSpec

_EXPORTS = {
    "AV2_CITY_CODES": "sdprep.frames.cities",
    "NUSCENES_CITIES": "sdprep.frames.cities",
    "Av2City": "sdprep.frames.cities",
    "City": "sdprep.frames.cities",
    "NuScenesCity": "sdprep.frames.cities",
    "av2_city": "sdprep.frames.cities",
    "get_city": "sdprep.frames.cities",
    "nuscenes_city": "sdprep.frames.cities",
    "Se2": "sdprep.frames.poses",
    "Se3": "sdprep.frames.poses",
    "quaternion_from_yaw": "sdprep.frames.poses",
    "yaw_from_quaternion": "sdprep.frames.poses",
    "METHODS": "sdprep.frames.projection",
    "CityProjection": "sdprep.frames.projection",
    "Method": "sdprep.frames.projection",
    "projection_for": "sdprep.frames.projection",
    "scale_for": "sdprep.frames.projection",
    "DISTANCE_BANDS_M": "sdprep.frames.tile",
    "TileSpec": "sdprep.frames.tile",
}

__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = [
    "AV2_CITY_CODES",
    "DISTANCE_BANDS_M",
    "METHODS",
    "NUSCENES_CITIES",
    "Av2City",
    "City",
    "CityProjection",
    "Method",
    "NuScenesCity",
    "Se2",
    "Se3",
    "TileSpec",
    "av2_city",
    "get_city",
    "nuscenes_city",
    "projection_for",
    "quaternion_from_yaw",
    "scale_for",
    "yaw_from_quaternion",
]

"""Cities, map frames and poses: WGS84 <-> EPSG:3857 <-> map frame, SE(2)/SE(3), the tile grid."""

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

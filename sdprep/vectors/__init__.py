"""Vector GT for the online-mapping models (MapTR / MapTRv2 and the SD-prior models built on them).

:func:`maptr_vectors` makes one keyframe's ``divider`` / ``ped_crossing`` / ``boundary`` /
``centerline`` instances as MapTRv2's nuScenes converter does, from a :class:`CityVectorMap` built
once per map (docs/vectors.md).
"""

from sdprep.vectors.maptr import (
    MAPTR_CLASSES,
    MAPTR_PC_RANGE,
    CityVectorMap,
    lidar2global,
    maptr_vectors,
    patch_angle_deg,
)

__all__ = [
    "MAPTR_CLASSES",
    "MAPTR_PC_RANGE",
    "CityVectorMap",
    "lidar2global",
    "maptr_vectors",
    "patch_angle_deg",
]

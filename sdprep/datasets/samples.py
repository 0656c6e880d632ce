"""What a store holds per sample, independent of the dataset it came from.

Slotted: a trainval split is 34k samples of seven objects each, held by the driver of a run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class CameraCalib:
    """A sample's camera: channel, image path (relative to the dataroot), K (3, 3), sensor-to-ego (4, 4)."""

    channel: str
    path: str
    intrinsics: F64
    sensor_to_ego: F64


@dataclass(frozen=True, slots=True)
class Sample:
    """One keyframe / frame: token, city, timestamp (us), ego pose (x_m, y_m, yaw_rad) in the map frame."""

    token: str
    city: str
    timestamp_us: int
    pose: tuple[float, float, float]
    cameras: tuple[CameraCalib, ...]


@dataclass(frozen=True)
class KeyframeTable:
    """Every keyframe of a dataroot with the unit a split keeps whole (nuScenes scene, av2 log).

    ``xy_m`` (N, 2) map frame; ``official`` the dataset's own split of each unit ("" where it has
    none: an av2 log outside a split folder, a nuScenes scene of no split of that version).
    """

    token: tuple[str, ...]
    unit: tuple[str, ...]
    city: tuple[str, ...]
    xy_m: F64
    official: dict[str, str]  # unit -> split name
    unit_kind: str  # "scene" or "log"

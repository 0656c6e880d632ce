"""What a store holds per sample, independent of the dataset it came from.

An adapter hands a split's samples out as a :class:`SampleSource`: an iterable that can be iterated
again, making each :class:`Sample` as it goes, so that the rasterize driver never holds a split's
samples together (one pass for the manifest's :class:`SampleDigest`, one to write the store's
per-sample arrays, a run of chunks at a time).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Protocol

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


class SampleSource(Protocol):
    """The samples of a split in store order; each ``iter()`` starts again from the first."""

    def __iter__(self) -> Iterator[Sample]:
        """The samples, made one at a time."""
        ...


@dataclass(frozen=True)
class SampleDigest:
    """What a store's manifest needs of all its samples, gathered in one pass without holding them.

    ``cities`` sorted; ``camera_channels`` in order of first appearance; ``tokens_sha256`` the sha256
    of the sample tokens joined by newlines (the ``samples`` part of the config hash); ``first`` the
    first sample (None for no samples).
    """

    n: int
    cities: tuple[str, ...]
    camera_channels: tuple[str, ...]
    tokens_sha256: str
    first: Sample | None

    @classmethod
    def of(cls, samples: Iterable[Sample]) -> SampleDigest:
        """The digest of ``samples`` (any iterable; consumed once)."""
        h = hashlib.sha256()
        cities: set[str] = set()
        channels: dict[str, None] = {}
        first: Sample | None = None
        n = 0
        for s in samples:
            if first is None:
                first = s
            else:
                h.update(b"\n")
            h.update(s.token.encode())
            cities.add(s.city)
            for c in s.cameras:
                channels.setdefault(c.channel)
            n += 1
        return cls(n, tuple(sorted(cities)), tuple(channels), h.hexdigest(), first)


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

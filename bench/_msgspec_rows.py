"""The nuScenes table rows bench_libraries.py decodes with msgspec: only the fields it needs.

A module of its own so that bench_libraries.py imports msgspec (the bench extra) only when a msgspec
reader runs, and mypy sees the rows as real classes (``list[SampleDataRow]`` is a type).
"""

from __future__ import annotations

# msgspec is typed; without the bench extra installed mypy cannot find it and sees Any, and these
# ignores cover that case (unused-ignore: with the extra installed they match nothing).
import msgspec  # type: ignore[import-not-found, unused-ignore]


class SampleDataRow(msgspec.Struct):  # type: ignore[misc, unused-ignore]
    """The fields of a sample_data.json row that the readers keep."""

    sample_token: str
    ego_pose_token: str
    calibrated_sensor_token: str
    filename: str
    is_key_frame: bool


class EgoPoseRow(msgspec.Struct):  # type: ignore[misc, unused-ignore]
    """The fields of an ego_pose.json row that the readers keep."""

    token: str
    translation: list[float]
    rotation: list[float]

"""What ``sdprep verify`` checks: the thresholds, one named check, and the per-city checks as a table.

:class:`Thresholds` is the one place the thresholds' defaults live (the CLI's options read them from
here; docs/verify.md lists them). Each per-city check compares a pooled metric of the city
(:data:`METRIC_CHECKS`) or its alignment residual (:data:`RESIDUAL_CHECK`) with one threshold. This
module imports nothing heavy, so ``sdprep --help`` shows the defaults without loading numpy or OpenCV.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, Final, Literal

from sdprep.errors import ConfigError
from sdprep.records import ResidualStats

#: Samples verify draws as overlay PNGs (``--samples``) and samples (seeded random) its metrics are
#: computed on (``--metric-samples``).
DRAWN_SAMPLES: Final = 8
METRIC_SAMPLES: Final = 500

# Thresholds that are fractions in [0, 1]; the others are distances in metres.
FRACTION_THRESHOLDS: Final[frozenset[str]] = frozenset(
    {"min_gt_centre_covered", "min_sd_on_road", "max_empty_fraction"}
)


def check_threshold(name: str, value: float) -> None:
    """Raise :class:`ConfigError` unless ``value`` fits threshold ``name`` (metres >= 0, fraction 0-1)."""
    if name in FRACTION_THRESHOLDS:
        if not 0.0 <= value <= 1.0:  # also False for nan
            raise ConfigError(
                f"verify threshold {name} is a fraction in [0, 1], got {value!r}: write 60 % as 0.6"
            )
    elif not (math.isfinite(value) and value >= 0.0):
        raise ConfigError(f"verify threshold {name} is a distance in metres >= 0, got {value!r}")


@dataclass(frozen=True)
class Thresholds:
    """What a passing store must measure (defaults documented in docs/verify.md)."""

    # Set from real data with margins (docs/verify.md, "Calibration"): real av2 logs and real nuScenes
    # HD-map excerpts aligned to real OSM with --refine measure a shift of 0.06-0.21 m; the same stores
    # with the roads moved 4 m north, east or north-east 3.06-4.07 m. The shift is what separates a
    # displaced store. The median / p90 centre offset and the on-road share do not separate them
    # (aligned real nuScenes maps read up to 3.2 m / 8.0 m / 59.6 %, moved ones 2.2-3.2 m / 4.0-6.4 m /
    # 55-98 %): their bounds catch gross errors only.
    max_sd_shift_m: float = 1.5
    max_centre_offset_m: float = 4.5
    max_centre_offset_p90_m: float = 10.0
    min_gt_centre_covered: float = 0.6
    min_sd_on_road: float = 0.5
    max_residual_m: float = 3.5
    max_empty_fraction: float = 0.2

    def __post_init__(self) -> None:
        for f in fields(self):
            check_threshold(f.name, getattr(self, f.name))


@dataclass(frozen=True)
class Check:
    """One named check: passed?, the measured value, the threshold, in words."""

    name: str
    passed: bool
    value: Any
    threshold: str

    def line(self) -> str:
        """``FAIL name: measured X (threshold Y)``."""
        return f"{'ok  ' if self.passed else 'FAIL'} {self.name}: {self.value} ({self.threshold})"

    def to_dict(self) -> dict[str, Any]:
        """The check as verify.json lists it (the value in words)."""
        return {
            "name": self.name,
            "passed": self.passed,
            "value": str(self.value),
            "threshold": self.threshold,
        }


@dataclass(frozen=True)
class Unit:
    """How a measured value and its threshold are written: ``value_format`` / ``limit_format``."""

    value_format: str
    limit_format: str


METRES: Final = Unit("{:.2f} m", "{} m")
PERCENT: Final = Unit("{:.1%}", "{:.0%}")


@dataclass(frozen=True)
class BoundCheck:
    """A per-city check: a measured value ``bound`` the :class:`Thresholds` field ``threshold``.

    A value that was not measured (None) fails and reads ``missing``; ``note`` follows the threshold
    in the printed line.
    """

    name: str
    threshold: str
    bound: Literal["<=", ">="]
    unit: Unit
    missing: str = "n/a"
    note: str = ""

    def check(self, city: str, value: float | None, thresholds: Thresholds) -> Check:
        """The check of ``city``'s ``value`` (NaN fails either bound)."""
        limit = getattr(thresholds, self.threshold)
        passed = value is not None and (value <= limit if self.bound == "<=" else value >= limit)
        return Check(
            f"{city}: {self.name}",
            passed,
            self.missing if value is None else self.unit.value_format.format(value),
            f"{self.bound} {self.unit.limit_format.format(limit)}{self.note}",
        )


NO_OFFSET: Final = "no SD pixel near a GT road"

# (key of the city's pooled metrics, see sdprep.verify.metrics.BandAccumulator.result; its check)
METRIC_CHECKS: Final[tuple[tuple[str, BoundCheck], ...]] = (
    (
        "sd_shift_m",
        BoundCheck(
            "consistent shift of the SD roads against the GT road centres",
            "max_sd_shift_m",
            "<=",
            METRES,
            "roads in too few directions to measure",
            note=" (the layer displaced as a whole)",
        ),
    ),
    (
        "sd_centre_offset_median_m",
        BoundCheck(
            "SD centreline offset from the GT road centre (median)",
            "max_centre_offset_m",
            "<=",
            METRES,
            NO_OFFSET,
        ),
    ),
    (
        "sd_centre_offset_p90_m",
        BoundCheck(
            "SD centreline offset from the GT road centre (p90)",
            "max_centre_offset_p90_m",
            "<=",
            METRES,
            NO_OFFSET,
            note=" (an offset along some roads only shows here)",
        ),
    ),
    (
        "gt_centre_covered",
        BoundCheck("GT road centre within 3 m of an SD road", "min_gt_centre_covered", ">=", PERCENT),
    ),
    ("sd_on_road", BoundCheck("SD road pixels on GT road", "min_sd_on_road", ">=", PERCENT)),
)
# The median residual after alignment, from the city's record in the manifest.
RESIDUAL_CHECK: Final = BoundCheck(
    "alignment residual (median, from the manifest)", "max_residual_m", "<=", METRES
)


def _number(value: float | int | list[float] | None) -> float | None:
    if isinstance(value, list):
        raise TypeError("a check compares one number")
    return None if value is None else float(value)


def city_checks(
    city: str,
    pooled: Mapping[str, float | int | list[float] | None],
    residual_after: ResidualStats | None,
    thresholds: Thresholds,
) -> list[Check]:
    """The checks of one city: its pooled metrics (:data:`METRIC_CHECKS`), then its residual.

    ``pooled``: the city's metrics over every band; ``residual_after``: its alignment record's
    residual after alignment, None when the store holds no record of the city (no residual check).
    """
    out = [spec.check(city, _number(pooled[key]), thresholds) for key, spec in METRIC_CHECKS]
    if residual_after is not None:
        out.append(RESIDUAL_CHECK.check(city, residual_after.median, thresholds))
    return out

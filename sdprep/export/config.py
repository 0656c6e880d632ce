"""The configuration of ``sdprep export maptrv2`` (:class:`MaptrExportConfig`), the one place for defaults.

Light on purpose (no numpy, no geometry, no dataset API), so that the CLI reads the defaults without
loading the export (:mod:`sdprep.export.maptrv2`); the SD corruption SPEC is parsed there, by
:func:`sdprep.export.maptrv2.corruption_spec`, before any dataset file is read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from sdprep.datasets.names import DATASET_NAMES
from sdprep.errors import ConfigError

#: MapTRv2's point-cloud range per dataset, x y z min then max, metres: nuScenes as the issue's default
#: (its configs' x / y extent; z does not enter the patch), av2 its converter's ``--pc-range`` default
#: (hustvl/MapTR maptrv2 tools/maptrv2/custom_av2_map_converter.py). The same values as
#: sdprep.vectors' MAPTR_PC_RANGE and AV2_PC_RANGE (tests/export/test_config.py holds them equal);
#: kept here so that the CLI's --help does not import the geometry.
PC_RANGES: Final[dict[str, tuple[float, ...]]] = {
    "nuscenes": (-15.0, -30.0, -2.0, 15.0, 30.0, 2.0),
    "av2": (-30.0, -15.0, -5.0, 30.0, 15.0, 3.0),
}
#: The SD range's default: the patch grown by this on every side, metres.
SD_MARGIN_M: Final[float] = 10.0
#: The SD range's edges are whole multiples of this (metres): the clip's grid.
SD_RANGE_STEP_M: Final[float] = 0.1
#: Each dataset's annotation frame, as the metadata names it.
FRAMES: Final[dict[str, str]] = {
    "nuscenes": "lidar: MapTRv2's LiDAR patch frame (origin LIDAR_TOP, rotated by its yaw only; x right, "
    "y forward; metres)",
    "av2": "ego: av2's egovehicle frame (x forward, y left, z up; metres)",
}


@dataclass(frozen=True)
class MaptrExportConfig:
    """One ``sdprep export maptrv2`` run; the one place for its defaults.

    ``pc_range`` None: MapTRv2's for the dataset (:data:`PC_RANGES`); ``sd_range_m`` (x0, y0, x1, y1)
    in the annotation frame, None: the patch grown by :data:`SD_MARGIN_M`. ``frame_stride`` (av2):
    keep every N-th pose. ``can_bus_root`` (nuScenes): the folder holding ``can_bus/`` (None: the
    dataroot). ``sd_corruption``: a corruption SPEC (docs/contract.md section 5) applied to each
    frame's SD polylines, ``sd_corruption_seed`` its seed where the SPEC has no ``seed=``.
    """

    dataset: str
    dataroot: Path
    align_dir: Path
    out: Path
    version: str = "v1.0-mini"
    split: str = "mini_train"
    split_file: Path | None = None
    pc_range: tuple[float, ...] | None = None
    sd_range_m: tuple[float, float, float, float] | None = None
    sd_corruption: str | None = None
    sd_corruption_seed: int | None = None
    write_json: bool = False
    frame_stride: int = 1
    max_sweeps: int = 10
    can_bus_root: Path | None = None
    figures: Path | None = None
    figure_samples: int = 4

    def __post_init__(self) -> None:
        if self.dataset not in DATASET_NAMES:
            raise ConfigError(f"unknown dataset {self.dataset!r}; known: {', '.join(DATASET_NAMES)}")
        pc = self.patch_range
        if len(pc) != 6 or not all(math.isfinite(v) for v in pc) or pc[3] <= pc[0] or pc[4] <= pc[1]:
            raise ConfigError(
                f"--pc-range {list(pc)}: give X0 Y0 Z0 X1 Y1 Z1 with X1 > X0 and Y1 > Y0 (metres)"
            )
        x0, y0, x1, y1 = self.sd_range
        if not (x1 > x0 and y1 > y0):
            raise ConfigError(f"--sd-range {[x0, y0, x1, y1]}: give X0 Y0 X1 Y1 with X1 > X0 and Y1 > Y0")
        for v in (x0, y0, x1, y1):
            if abs(v / SD_RANGE_STEP_M - round(v / SD_RANGE_STEP_M)) > 1e-6:
                raise ConfigError(
                    f"--sd-range {[x0, y0, x1, y1]}: edges must be multiples of {SD_RANGE_STEP_M} m"
                )
        if self.frame_stride < 1:
            raise ConfigError(f"--stride must be >= 1, got {self.frame_stride}")
        if self.max_sweeps < 0:
            raise ConfigError(f"--max-sweeps must be >= 0, got {self.max_sweeps}")

    @property
    def patch_range(self) -> tuple[float, ...]:
        """The point-cloud range in use (x0, y0, z0, x1, y1, z1)."""
        return tuple(float(v) for v in (self.pc_range or PC_RANGES[self.dataset]))

    @property
    def sd_range(self) -> tuple[float, float, float, float]:
        """The SD range (x0, y0, x1, y1) in the annotation frame, metres."""
        if self.sd_range_m is not None:
            return tuple(float(v) for v in self.sd_range_m)  # type: ignore[return-value]
        pc, m = self.patch_range, SD_MARGIN_M
        return (pc[0] - m, pc[1] - m, pc[3] + m, pc[4] + m)


__all__ = ["FRAMES", "PC_RANGES", "SD_MARGIN_M", "SD_RANGE_STEP_M", "MaptrExportConfig"]

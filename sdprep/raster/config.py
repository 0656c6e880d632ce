"""The configuration of one ``sdprep rasterize`` run, and the picklable job its workers get.

:class:`RasterConfig` is the one place for the stage's defaults (the CLI reads them from here);
:class:`RenderJob` is the part of it a worker needs, plus what identifies the run (its config hash,
store, sources and a run id), which keys the worker's cached context (:mod:`sdprep.raster.worker`).
"""

from __future__ import annotations

import math
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal, NamedTuple

from sdprep.datasets.names import DATASET_NAMES
from sdprep.errors import ConfigError
from sdprep.frames.tile import TileSpec
from sdprep.osm.classes import ROAD_CLASSES

#: The per-class SD channels: one per road class of the OSM class table, in table order.
SD_CLASS_CHANNELS: Final[tuple[str, ...]] = tuple(dict.fromkeys(ROAD_CLASSES.values()))
#: Every SD channel a store can have: ``road`` (every way of the skeleton), then the classes.
SD_CHANNELS: Final[tuple[str, ...]] = ("road", *SD_CLASS_CHANNELS)
#: How the camera cache decodes each JPEG (sdprep.raster.cameras.DECODE_FLAGS; docs/model.md).
CAMERA_DECODES: Final[tuple[str, ...]] = ("full", "reduced_2", "reduced_4", "reduced_8", "scaled")
#: How the camera cache stores each resized image (sdprep.raster.cameras.CAMERA_STORAGES).
CAMERA_STORAGES: Final[tuple[str, ...]] = ("zstd", "jpeg95")


@dataclass(frozen=True)
class RasterConfig:
    """One ``sdprep rasterize`` run; defaults are the paper's tile and the devkit's 2 px dividers.

    ``dataset`` is a name of :data:`sdprep.datasets.base.DATASET_NAMES`; ``version`` the table version
    where the dataset has one (ignored otherwise). ``sd_margin_px`` grows the SD tiles on every side;
    ``workers`` local processes, or ``scheduler`` a dask.distributed address (then workers is unused).
    ``sd_vectors``: write each sample's SD polylines (``sd_polylines``, docs/rasterize.md) beside the
    tiles (``--no-sd-vectors`` to leave them out).
    ``camera_cache``: write each camera resized for the model into the store (docs/rasterize.md),
    decoded per ``camera_decode`` and stored per ``camera_storage`` (the defaults: the choice
    measured in docs/model.md); None (the default): when the samples have cameras whose images
    exist (the first sample's are probed), False: never (``--no-camera-cache``), True: always.
    """

    dataset: Literal["nuscenes", "av2"]
    dataroot: Path
    align_dir: Path | None
    store: str | Path  # a folder or an object-store URL (docs/scale.md)
    version: str | None = "v1.0-mini"
    split: str = "mini_train"
    split_file: Path | None = None
    tile: TileSpec = field(default_factory=TileSpec)
    sd_channels: tuple[str, ...] = ("road",)
    sd_width_m: float = 2.0
    divider_width_m: float = 2.0
    sd_margin_px: int = 0
    shard_size: int = 64
    frame_stride: int = 1
    allow_missing_sd: bool = False
    workers: int = 1
    scheduler: str | None = None
    resume: bool = False
    camera_cache: bool | None = None
    camera_decode: str = "scaled"
    camera_storage: str = "jpeg95"
    sd_vectors: bool = True

    def __post_init__(self) -> None:
        if self.camera_decode not in CAMERA_DECODES:
            raise ConfigError(
                f"camera_decode (--camera-decode) {self.camera_decode!r} is unknown; use one of "
                f"{', '.join(CAMERA_DECODES)}"
            )
        if self.camera_storage not in CAMERA_STORAGES:
            raise ConfigError(
                f"camera_storage (--camera-storage) {self.camera_storage!r} is unknown; use one of "
                f"{', '.join(CAMERA_STORAGES)}"
            )
        if self.dataset not in DATASET_NAMES:
            raise ConfigError(f"dataset {self.dataset!r} is unknown; use one of {', '.join(DATASET_NAMES)}")
        _check_sd_channels(self.sd_channels)
        for name, option in (("sd_width_m", "--sd-width"), ("divider_width_m", "--divider-width")):
            width = getattr(self, name)
            if not (width > 0 and math.isfinite(width)):
                raise ConfigError(f"line width {name} ({option}) must be a number > 0 m, got {width!r}")
        for name, option in (
            ("shard_size", "--shard-size"),
            ("workers", "--workers"),
            ("frame_stride", "--stride"),
        ):
            count = getattr(self, name)
            if count < 1:
                raise ConfigError(f"{name} ({option}) must be a whole number >= 1, got {count!r}")
        if self.sd_margin_px < 0:
            raise ConfigError(f"sd_margin_px (--sd-margin) must be >= 0 px, got {self.sd_margin_px!r}")

    @classmethod
    def from_options(
        cls, tile_range: tuple[float, float, float, float], resolution: float, **fields: Any
    ) -> RasterConfig:
        """The run of ``sdprep rasterize``'s options: every option sets the field of its name.

        The tile is built from ``--range XMIN XMAX YMIN YMAX`` (``tile_range``) and ``--resolution``.
        """
        x_min, x_max, y_min, y_max = tile_range
        return cls(tile=TileSpec(x_min, x_max, y_min, y_max, resolution), **fields)


def _check_sd_channels(channels: tuple[str, ...]) -> None:
    if not channels:
        raise ConfigError(
            f"sd_channels (--sd-channels) is empty; use one or more of {', '.join(SD_CHANNELS)}"
        )
    bad = [c for c in channels if c not in SD_CHANNELS]
    if bad:
        raise ConfigError(
            f"sd_channels (--sd-channels): unknown channel(s) {', '.join(repr(c) for c in bad)}; use 'road' "
            f"or the classes {', '.join(SD_CLASS_CHANNELS)}"
        )


class RunKey(NamedTuple):
    """What identifies one run to a worker: the key of its cached context."""

    config_hash: str
    store: str
    dataroot: str
    align_dir: str | None
    run_id: str


@dataclass(frozen=True)
class RenderJob:
    """What a worker needs to render shards of one run (picklable, no open handles).

    ``run_id`` is new for every :func:`sdprep.raster.rasterize` call: two runs with the same
    configuration into the same store (the HD map may have changed in between) never share a worker
    context either.
    """

    dataset: str
    dataroot: str
    align_dir: str | None
    store: str
    tile: TileSpec
    sd_channels: tuple[str, ...]
    sd_width_m: float
    divider_width_m: float
    sd_margin_px: int
    config_hash: str
    run_id: str = ""
    camera_decode: str | None = None
    camera_storage: str = "zstd"
    sd_vectors: bool = False

    @classmethod
    def for_run(
        cls,
        cfg: RasterConfig,
        config_hash: str,
        camera_decode: str | None = None,
        camera_storage: str = "zstd",
        sd_vectors: bool = False,
    ) -> RenderJob:
        """The job of a new run of ``cfg`` whose manifest hashes to ``config_hash``.

        ``camera_decode``: the decode mode of the store's camera cache, None when it has none;
        ``camera_storage``: how the cache stores the images (the manifest's ``camera_cache.storage``).
        ``sd_vectors``: whether the store holds polylines (its manifest's ``sd_vectors``).
        """
        return cls(
            dataset=cfg.dataset,
            dataroot=str(cfg.dataroot),
            align_dir=None if cfg.align_dir is None else str(cfg.align_dir),
            store=str(cfg.store),
            tile=cfg.tile,
            sd_channels=cfg.sd_channels,
            sd_width_m=cfg.sd_width_m,
            divider_width_m=cfg.divider_width_m,
            sd_margin_px=cfg.sd_margin_px,
            config_hash=config_hash,
            run_id=uuid.uuid4().hex,
            camera_decode=camera_decode,
            camera_storage=camera_storage,
            sd_vectors=sd_vectors,
        )

    @property
    def key(self) -> RunKey:
        """The run this job belongs to (config hash, store, sources, run id)."""
        return RunKey(self.config_hash, self.store, self.dataroot, self.align_dir, self.run_id)


__all__ = [
    "CAMERA_DECODES",
    "CAMERA_STORAGES",
    "SD_CHANNELS",
    "SD_CLASS_CHANNELS",
    "RasterConfig",
    "RenderJob",
    "RunKey",
]

"""The data-prep sequence as one call: align a city's OSM extract, then rasterize splits into stores.

``sdprep demo``, the benchmarks, the docs' figure scripts and the tests all run this sequence; they
call :func:`align_and_rasterize` (any dataroot) or :func:`prepare_world` (a generated world;
:func:`build_and_prepare` builds it first) instead of writing it out, and :func:`rasterize_splits`
where one alignment feeds several stores. Each stage is still its own command (``sdprep align``,
``sdprep rasterize``) with its own config; this module only chains them. :class:`DemoConfig` and
:func:`train_and_evaluate` are the rest of ``sdprep demo`` (docs/contract.md section 5), so that the
command itself only prints.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from sdprep.align.pipeline import AlignConfig, AlignResult, align_city
from sdprep.errors import ConfigError, InputFileError
from sdprep.synthetic.world import WORLD_FILE, Misalignment, World, WorldConfig

if TYPE_CHECKING:
    from sdprep.bev.train import TrainConfig
    from sdprep.raster import RasterSummary

# The splits of a v1.0-mini world (8 + 2 scene names), as the devkit's mini split defines them.
DEMO_SPLITS: Final[tuple[str, str]] = ("mini_train", "mini_val")
# What the demo injects into its OSM extract (and ``align --refine`` must recover): 4 / -3 m, 0.3 deg.
DEMO_MISALIGNMENT: Final[Misalignment] = Misalignment(4.0, -3.0, 0.3, 1.0)


@dataclass(frozen=True)
class PreparedStores:
    """What :func:`align_and_rasterize` made: the alignment and one store (and its summary) per split."""

    alignment: AlignResult
    stores: dict[str, Path]
    summaries: dict[str, RasterSummary]

    @property
    def align_dir(self) -> Path:
        """The align folder (``alignment/<city>.json`` and ``skeleton/<city>.parquet`` below it)."""
        return self.alignment.record_path.parent.parent


def store_path(store_dir: Path, split: str) -> Path:
    """Where :func:`rasterize_splits` puts the store of ``split``: ``store_dir/<split>.zarr``."""
    return Path(store_dir) / f"{split}.zarr"


def rasterize_splits(
    align: AlignConfig,
    splits: Sequence[str],
    store_dir: Path,
    *,
    version: str | None = None,
    overwrite: bool = False,
    **raster_options: Any,
) -> dict[str, RasterSummary]:
    """``sdprep rasterize`` of each split, from the align folder ``align`` wrote, into ``store_dir``.

    The stores are :func:`store_path` ``(store_dir, split)``. ``raster_options`` are further
    :class:`sdprep.raster.RasterConfig` fields (tile, shard_size, sd_margin_px, workers, ...); dataset,
    dataroot and align folder come from ``align``, and ``version`` (the table version, when the dataset
    has one) when given. With ``overwrite``, stores of the same name are replaced; otherwise an existing
    store is an error.
    """
    from sdprep.raster import RasterConfig, rasterize

    if version is not None:
        raster_options["version"] = version
    summaries: dict[str, RasterSummary] = {}
    for split in splits:
        store = store_path(store_dir, split)
        if store.exists():
            if not overwrite:
                raise InputFileError(f"store {store} exists: pass overwrite=True or choose another folder")
            shutil.rmtree(store)
        cfg = RasterConfig(
            dataset=align.dataset,  # type: ignore[arg-type]
            dataroot=align.dataroot,
            align_dir=align.out,
            store=store,
            split=split,
            **raster_options,
        )
        summaries[split] = rasterize(cfg)
    return summaries


def align_and_rasterize(
    align: AlignConfig,
    splits: Sequence[str],
    store_dir: Path,
    *,
    version: str | None = None,
    overwrite: bool = False,
    on_aligned: Callable[[AlignResult], None] | None = None,
    **raster_options: Any,
) -> PreparedStores:
    """``sdprep align`` with ``align``, then ``sdprep rasterize`` of each split into ``store_dir/<split>``.

    The stores are ``store_dir/<split>.zarr``; ``splits`` may be empty (align only). ``on_aligned`` is
    called with the alignment before the first split is rasterized (``sdprep demo`` prints it there).
    ``version``, ``overwrite`` and ``raster_options`` as in :func:`rasterize_splits`.
    """
    result = align_city(align)
    if on_aligned is not None:
        on_aligned(result)
    summaries = rasterize_splits(
        align, splits, store_dir, version=version, overwrite=overwrite, **raster_options
    )
    stores = {split: store_path(store_dir, split) for split in summaries}
    return PreparedStores(result, stores, summaries)


def world_align_config(
    world: World, out: Path, *, refine: bool = True, osm: Path | None = None
) -> AlignConfig:
    """The ``sdprep align`` run :func:`prepare_world` makes for ``world``: into ``out/align``.

    ``osm``: which of the world's extracts to import (default: the last format written); ``refine``:
    ``--refine``. Method, bounds, margin and spacing are :class:`AlignConfig`'s defaults.
    """
    return AlignConfig(
        dataset=str(world.truth["dataset"]),
        city=world.city,
        dataroot=world.dataroot,
        osm=world.osm_paths[-1] if osm is None else Path(osm),
        out=Path(out) / "align",
        refine=refine,
    )


def prepare_world(
    world: World,
    out: Path,
    splits: Sequence[str],
    *,
    refine: bool = True,
    overwrite: bool = True,
    osm: Path | None = None,
    on_aligned: Callable[[AlignResult], None] | None = None,
    **raster_options: Any,
) -> PreparedStores:
    """Align a generated world's OSM extract (``--refine`` by default) and rasterize its splits.

    The alignment goes to ``out/align`` (:func:`world_align_config`, which also says what ``osm``
    picks), the stores to ``out/<split>.zarr`` with the world's table version; ``splits`` may be empty
    (align only). ``on_aligned`` and ``raster_options`` as in :func:`align_and_rasterize`.
    """
    return align_and_rasterize(
        world_align_config(world, out, refine=refine, osm=osm),
        splits,
        Path(out),
        version=world.truth.get("version"),
        overwrite=overwrite,
        on_aligned=on_aligned,
        **raster_options,
    )


def build_and_prepare(
    cfg: WorldConfig, out: Path, splits: Sequence[str], *, overwrite: bool = True, **options: Any
) -> tuple[World, PreparedStores]:
    """Build the world of ``cfg`` in ``out/world``, then :func:`prepare_world` it into ``out``.

    The whole world -> align -> rasterize sequence, for the benchmarks and the figure scripts: the
    alignment in ``out/align`` (``--refine`` unless ``refine=False``), the stores in
    ``out/<split>.zarr``. With ``overwrite`` an earlier world and stores there are replaced; further
    ``options`` as :func:`prepare_world` takes them.
    """
    from sdprep.synthetic.world import build_world

    world = build_world(cfg, Path(out) / "world", overwrite=overwrite)
    return world, prepare_world(world, out, splits, overwrite=overwrite, **options)


@dataclass(frozen=True)
class DemoConfig:
    """One ``sdprep demo`` run: the world to build in ``out/world``, and the short training at the end.

    The demo aligns with ``--refine``, rasterizes :data:`DEMO_SPLITS` into ``out/<split>.zarr`` with
    ``raster_workers`` processes, verifies the first store (``verify_samples`` sample figures) and trains
    BLOS-BEV (concat, width 16) for ``train_minutes`` of CPU on it (:meth:`train_config`).
    """

    out: Path
    world: WorldConfig = field(default_factory=lambda: WorldConfig(misalignment=DEMO_MISALIGNMENT))
    train_minutes: float = 1.0
    raster_workers: int = 2
    verify_samples: int = 4

    def __post_init__(self) -> None:
        if not self.train_minutes > 0:
            raise ConfigError(f"train_minutes (--train-minutes) must be > 0, got {self.train_minutes}")
        if self.raster_workers < 1:
            raise ConfigError(f"raster_workers must be >= 1, got {self.raster_workers}")
        if self.verify_samples < 1:
            raise ConfigError(f"verify_samples must be >= 1, got {self.verify_samples}")

    @property
    def city_name(self) -> str:
        """The world's city by its canonical name (``boston`` -> ``boston-seaport``)."""
        from sdprep.datasets import get_adapter

        return get_adapter(self.world.dataset).city(self.world.city).name

    @property
    def world_dir(self) -> Path:
        """Where the world is built: ``out/world``."""
        return self.out / "world"

    @property
    def verify_dir(self) -> Path:
        """Where ``sdprep verify`` of the first store writes: ``out/verify``."""
        return self.out / "verify"

    def check_out(self) -> None:
        """Refuse an ``out`` that holds files but no demo, so that rebuilding it never deletes them."""
        if self.out.exists() and any(self.out.iterdir()) and not (self.world_dir / WORLD_FILE).exists():
            raise InputFileError(
                f"{self.out} holds files that are not an sdprep demo: choose another --out (an empty "
                "or new folder, or an earlier demo's)"
            )

    def train_config(self, store: Path) -> TrainConfig:
        """The demo's short CPU run on ``store``, into ``out/train``, stopped after ``train_minutes``."""
        from sdprep.bev.train import TrainConfig

        return TrainConfig.from_recipe(
            "cpu-miniature",
            store,
            self.out / "train",
            variant="concat",
            epochs=50,
            batch_size=4,
            workers=0,
            max_minutes=self.train_minutes,
        )


def train_and_evaluate(run: TrainConfig, val_store: Path, log: Callable[[str], None]) -> dict[str, Any]:
    """Train ``run`` from scratch (its ``out`` folder replaced), then evaluate it on ``val_store``.

    Returns :func:`sdprep.bev.train.evaluate`'s result, also written to ``run.out/evaluate.json``.
    """
    from sdprep.bev.train import evaluate, train

    if run.out.exists():
        shutil.rmtree(run.out)
    train(run, log=log)
    return evaluate(val_store, run.out / "checkpoint.pt", run.out / "evaluate.json")


__all__ = [
    "DEMO_MISALIGNMENT",
    "DEMO_SPLITS",
    "DemoConfig",
    "PreparedStores",
    "align_and_rasterize",
    "build_and_prepare",
    "prepare_world",
    "rasterize_splits",
    "store_path",
    "train_and_evaluate",
    "world_align_config",
]

"""The data-prep sequence as one call: align a city's OSM extract, then rasterize splits into stores.

Scripts call :func:`align_and_rasterize` (any dataroot) instead of writing the sequence out, and
:func:`rasterize_splits` where one alignment feeds several stores. Each stage is still its own
command (``sdprep align``, ``sdprep rasterize``) with its own config; this module only chains them.
A generated world goes through the same calls from :mod:`sdprep.synthetic.prepare`
(``prepare_world``, ``build_and_prepare``), and ``sdprep demo``'s steps live in
:mod:`sdprep.synthetic.demo`: this module imports nothing of the test-world generator.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sdprep.align.config import AlignConfig
from sdprep.align.pipeline import AlignResult, align_city
from sdprep.errors import InputFileError
from sdprep.raster.config import RasterConfig
from sdprep.raster.job import RasterSummary, rasterize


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


__all__ = ["PreparedStores", "align_and_rasterize", "rasterize_splits", "store_path"]

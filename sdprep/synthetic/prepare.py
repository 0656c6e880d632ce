"""A generated world through the data-prep sequence: align its OSM extract, rasterize its splits.

The tests, the benchmarks, the docs' figure scripts and ``sdprep demo`` run a world of
:mod:`sdprep.synthetic.world` through :func:`sdprep.pipeline.align_and_rasterize` with these calls
(:func:`prepare_world`; :func:`build_and_prepare` builds the world first). They live beside the
generator, so that the library's stages and :mod:`sdprep.pipeline` import nothing of it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from sdprep.align.config import AlignConfig
from sdprep.align.pipeline import AlignResult
from sdprep.pipeline import PreparedStores, align_and_rasterize
from sdprep.synthetic.world import World, WorldConfig, build_world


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
    world = build_world(cfg, Path(out) / "world", overwrite=overwrite)
    return world, prepare_world(world, out, splits, overwrite=overwrite, **options)


__all__ = ["build_and_prepare", "prepare_world", "world_align_config"]

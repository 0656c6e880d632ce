"""The stores the torch-side tests read: the Boston world aligned and rasterized once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from sdprep.pipeline import rasterize_splits, store_path
from sdprep.synthetic.prepare import world_align_config

SD_MARGIN_PX = 10  # SD tiles carry this margin on every side (for the noise augmentation)
SHARD_SIZE = 4  # small shards: 18 mini_train samples in 5 shards, which two DDP ranks split unevenly


@pytest.fixture(scope="session")
def bev_stores(boston_world, boston_align, tmp_path_factory) -> dict[str, Path]:
    """``mini_train`` (18 samples) and ``mini_val`` (6) stores of the Boston world, with cameras.

    Rasterized with the session's alignment of the world (``boston_align``: ``align --refine`` of its
    PBF extract), as ``sdprep rasterize --align`` of that folder.
    """
    out = tmp_path_factory.mktemp("bev_stores")
    pbf = next(p for p in boston_world.osm_paths if p.name.endswith(".osm.pbf"))
    align = world_align_config(boston_world, boston_align.parent, osm=pbf)
    assert align.out == boston_align
    splits = ("mini_train", "mini_val")
    rasterize_splits(
        align,
        splits,
        out,
        version=boston_world.truth.get("version"),
        shard_size=SHARD_SIZE,
        sd_margin_px=SD_MARGIN_PX,
    )
    return {split: store_path(out, split) for split in splits}

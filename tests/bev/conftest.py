"""The stores the torch-side tests read: the Boston world aligned and rasterized once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from sdprep.synthetic.prepare import prepare_world

SD_MARGIN_PX = 10  # SD tiles carry this margin on every side (for the noise augmentation)
SHARD_SIZE = 4  # small shards: 18 mini_train samples in 5 shards, which two DDP ranks split unevenly


@pytest.fixture(scope="session")
def bev_stores(boston_world, tmp_path_factory) -> dict[str, Path]:
    """``mini_train`` (18 samples) and ``mini_val`` (6) stores of the Boston world, with cameras."""
    prepared = prepare_world(
        boston_world,
        tmp_path_factory.mktemp("bev_stores"),
        ("mini_train", "mini_val"),
        shard_size=SHARD_SIZE,
        sd_margin_px=SD_MARGIN_PX,
    )
    return prepared.stores

"""ShardEncoder: the workers' direct shard writes are the shards zarr itself writes, byte for byte."""

from __future__ import annotations

import numpy as np
import pytest
import zarr
from zarr.codecs import BloscCodec, BloscShuffle

from sdprep.store.shard_codec import ShardReader, shard_encoder
from sdprep.store.zarr_store import ShardWriter, tile_compressors

SHAPE = (2, 12, 20)


def tile_array(root, name, compressors, n=37, shard=16, chunk=8):
    return root.create_array(
        name,
        shape=(n, *SHAPE),
        dtype="uint8",
        chunks=(chunk, *SHAPE),
        shards=(shard, *SHAPE),
        compressors=compressors,
        fill_value=0,
    )


def tiles(n, seed=0):
    data = (np.random.default_rng(seed).uniform(size=(n, *SHAPE)) < 0.1).astype(np.uint8)
    data[3:11] = 0  # an all-zero chunk: stored (a few bytes), as zarr does with write_empty_chunks
    return data


def test_direct_shards_equal_zarrs_own_bytes_and_read_back_everywhere(tmp_path):
    root = zarr.open_group(str(tmp_path / "s.zarr"), mode="w", zarr_format=3)
    ours, theirs = (tile_array(root, name, tile_compressors()) for name in ("ours", "theirs"))
    theirs = theirs.with_config({"write_empty_chunks": True})
    data = tiles(37)
    encoder = shard_encoder(ours)
    assert encoder is not None
    for s0 in range(0, 37, 16):  # the last shard is ragged: 5 samples, its last chunk padded
        encoder.write(s0, data[s0 : s0 + 16])
        theirs[s0 : s0 + 16] = data[s0 : s0 + 16]
    for s in range(3):
        key = f"c/{s}/0/0/0"
        folder = tmp_path / "s.zarr"
        assert (folder / "ours" / key).read_bytes() == (folder / "theirs" / key).read_bytes()
    again = zarr.open_group(str(tmp_path / "s.zarr"), mode="r")["ours"]
    np.testing.assert_array_equal(again[:], data)
    reader = ShardReader(again)
    assert reader.direct
    np.testing.assert_array_equal(np.concatenate([reader.read(s) for s in range(3)]), data)


def test_only_whole_shards_are_encoded(tmp_path):
    root = zarr.open_group(str(tmp_path / "s.zarr"), mode="w", zarr_format=3)
    encoder = shard_encoder(tile_array(root, "gt", tile_compressors()))
    assert encoder is not None
    data = tiles(37)
    for s0, s1 in ((8, 24), (0, 15), (32, 36)):
        with pytest.raises(ValueError, match="not one whole shard"):
            encoder.encode(s0, data[s0:s1])


def test_other_layouts_are_written_through_zarr(tmp_path):
    """A Blosc store of an earlier version (resumed) keeps its codec: ShardWriter falls back to zarr."""
    root = zarr.open_group(str(tmp_path / "s.zarr"), mode="w", zarr_format=3)
    blosc = [BloscCodec(cname="zstd", clevel=5, shuffle=BloscShuffle.noshuffle, typesize=1)]
    for name in ("sd", "gt"):
        tile_array(root, name, blosc)
    for name in ("empty_gt", "done"):
        root.create_array(name, shape=(37,), dtype="bool", chunks=(16,), fill_value=False)
    writer = ShardWriter(root)
    assert writer.encoders == {"sd": None, "gt": None}
    data = tiles(37)
    writer.write(16, data[16:32], data[16:32][::-1], np.zeros(16, bool))
    again = zarr.open_group(str(tmp_path / "s.zarr"), mode="r")
    np.testing.assert_array_equal(again["sd"][16:32], data[16:32])
    np.testing.assert_array_equal(again["gt"][16:32], data[16:32][::-1])
    assert again["done"][:].tolist() == [False] * 16 + [True] * 16 + [False] * 5
    assert isinstance(again["gt"].metadata.codecs[0].codecs[1], BloscCodec)

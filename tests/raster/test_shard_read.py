"""ShardReader: the Dataset's direct shard decoding equals zarr's reads, and refuses corrupt shards."""

from __future__ import annotations

import numpy as np
import pytest
import zarr
from zarr.codecs import BloscCodec, BloscShuffle, GzipCodec

from sdprep.errors import InputFileError
from sdprep.store.shard_codec import ShardReader
from sdprep.store.zarr_store import tile_compressors


def tile_array(tmp_path, compressors, n=37, shard=16, chunk=8):
    """0/1 tiles with an all-empty chunk, an all-empty shard and a partial last shard and chunk."""
    root = zarr.open_group(str(tmp_path / "t.zarr"), mode="w", zarr_format=3)
    arr = root.create_array(
        "gt",
        shape=(n, 2, 12, 20),
        dtype="uint8",
        chunks=(chunk, 2, 12, 20),
        shards=(shard, 2, 12, 20),
        compressors=compressors,
        fill_value=0,
    )
    rng = np.random.default_rng(0)
    data = (rng.uniform(size=arr.shape) < 0.1).astype(np.uint8)
    data[8:16] = 0  # one chunk of shard 0 holds only the fill value: zarr leaves it out of the shard
    data[16:32] = 0  # shard 1: no file at all
    arr[:] = data
    return arr, data


#: today's tile codec (zstd) and the Blosc(zstd 5) of stores written before it: both decode directly
CODECS = {
    "zstd": tile_compressors,
    "blosc": lambda: [BloscCodec(cname="zstd", clevel=5, shuffle=BloscShuffle.noshuffle, typesize=1)],
}


@pytest.mark.parametrize("codec", sorted(CODECS))
def test_direct_reads_equal_zarr_including_absent_chunks_shards_and_the_ragged_end(tmp_path, codec):
    arr, data = tile_array(tmp_path, CODECS[codec]())
    reader = ShardReader(arr)
    assert reader.direct
    assert not (tmp_path / "t.zarr" / "gt" / "c" / "1" / "0" / "0" / "0").exists()
    for s in range(3):
        np.testing.assert_array_equal(reader.read(s), data[16 * s : 16 * (s + 1)])
    assert reader.read(2).shape == (5, 2, 12, 20)
    with pytest.raises(IndexError):
        reader.read(3)


def test_other_layouts_are_read_through_zarr(tmp_path):
    arr, data = tile_array(tmp_path, [GzipCodec(level=3)])
    reader = ShardReader(arr)
    assert not reader.direct
    np.testing.assert_array_equal(reader.read(2), data[32:])


@pytest.mark.parametrize("codec", sorted(CODECS))
@pytest.mark.parametrize("damage", ["index", "truncate", "chunk"])
def test_a_damaged_shard_is_an_error_naming_the_file(tmp_path, damage, codec):
    arr, _ = tile_array(tmp_path, CODECS[codec]())
    path = tmp_path / "t.zarr" / "gt" / "c" / "0" / "0" / "0" / "0"
    raw = bytearray(path.read_bytes())
    if damage == "index":
        raw[-10] ^= 0xFF
    elif damage == "truncate":
        raw = raw[:10]
    else:  # a chunk's header claims another size (Blosc: nbytes; zstd: the frame's content size)
        raw[4 if codec == "blosc" else 5] ^= 0x01
    path.write_bytes(bytes(raw))
    with pytest.raises(InputFileError, match=str(path)):
        ShardReader(arr).read(0)


def record_array(tmp_path):
    """An sd_polylines-like array: one variable-length record per chunk, zstd; record 2 never written."""
    from sdprep.store.zarr_store import _create_polylines, vlen_bytes_quiet

    root = zarr.open_group(str(tmp_path / "r.zarr"), mode="w", zarr_format=3)
    records = [b"first", bytes(range(256)) * 40, None, b""]
    with vlen_bytes_quiet():
        _create_polylines(root, len(records))
        arr = root["sd_polylines"]
        for k, rec in enumerate(records):
            if rec is not None:
                arr[k : k + 1] = np.array([rec], dtype=object)
    return arr, records


def test_records_read_directly_equal_zarr_and_an_absent_one_is_the_fill_value(tmp_path):
    from sdprep.store.shard_codec import RecordReader
    from sdprep.store.zarr_store import vlen_bytes_quiet

    arr, records = record_array(tmp_path)
    with vlen_bytes_quiet():
        reader = RecordReader(arr)
        assert reader.direct
        for k, rec in enumerate(records):
            assert reader.read(k) == bytes(arr[k : k + 1][0]) == (rec or b"")
        with pytest.raises(IndexError):
            reader.read(len(records))


def test_a_damaged_record_is_an_error_naming_its_file(tmp_path):
    from sdprep.store.shard_codec import RecordReader
    from sdprep.store.zarr_store import vlen_bytes_quiet

    arr, _ = record_array(tmp_path)
    chunk = tmp_path / "r.zarr" / "sd_polylines" / "c" / "1"
    chunk.write_bytes(chunk.read_bytes()[:-7])
    with vlen_bytes_quiet(), pytest.raises(InputFileError, match=r"c/1.*corrupt file"):
        RecordReader(arr).read(1)


def test_records_of_another_layout_are_read_through_zarr(tmp_path):
    from zarr.core.dtype import VariableLengthBytes

    from sdprep.store.shard_codec import RecordReader
    from sdprep.store.zarr_store import vlen_bytes_quiet

    root = zarr.open_group(str(tmp_path / "g.zarr"), mode="w", zarr_format=3)
    with vlen_bytes_quiet():
        arr = root.create_array(
            "v", shape=(4,), dtype=VariableLengthBytes(), chunks=(2,), compressors=[GzipCodec()]
        )
        arr[:] = np.array([b"a", b"bb", b"ccc", b"dddd"], dtype=object)
        reader = RecordReader(arr)
        assert not reader.direct
        assert [reader.read(k) for k in range(4)] == [b"a", b"bb", b"ccc", b"dddd"]

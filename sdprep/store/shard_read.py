"""Whole-shard reads of the tile arrays, decoded directly (the Dataset's fast path).

A zarr read call costs ~1 ms of event-loop and thread hand-offs whatever it decodes, which capped a
two-worker Dataset at ~3,000 samples/s, while the decode itself runs at ~50,000 default tiles/s.
For the layout :func:`sdprep.store.zarr_store.create_store` writes (shards along the sample axis of
``sharding_indexed`` with the index at the end, ``bytes`` + ``zstd`` inside (or ``blosc``, the codec of
earlier stores), ``bytes`` + ``crc32c`` on the index) :class:`ShardReader` reads the shard once, as
one object (a file read, or one GET on object storage: never a request per sample or per chunk),
checks the index checksum and decodes each chunk (a damaged one is an error naming the file). Any
other layout (a store written by another tool) is read through zarr; :attr:`ShardReader.direct`
says which. Tests hold both paths to identical arrays, missing chunks and shards included, on a
local folder and on S3.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import google_crc32c
import numcodecs.blosc
import numcodecs.zstd
import numpy as np
from numpy.typing import NDArray
from zarr.codecs import BloscCodec, BytesCodec, Crc32cCodec, ShardingCodec, ZstdCodec
from zarr.codecs.sharding import ShardingCodecIndexLocation
from zarr.storage import LocalStore

from sdprep.errors import InputFileError

#: The index entry of a chunk that is not stored (zarr's sharding codec: both fields all ones).
MISSING = np.uint64(2**64 - 1)


Fetch = Callable[[str], "bytes | None"]  # shard key (relative to the array) -> its bytes, None if absent


def _fetcher(array: Any) -> tuple[Fetch, str]:
    """How to get one shard's bytes in one read, and the array's location (for messages)."""
    if isinstance(array.store, LocalStore):
        folder = Path(array.store.root) / array.path

        def read_file(key: str) -> bytes | None:
            try:
                return bytes((folder / key).read_bytes())
            except FileNotFoundError:  # zarr writes no shard whose chunks are all fill value
                return None

        return read_file, str(folder)
    from zarr.core.buffer import default_buffer_prototype
    from zarr.core.sync import sync

    store, prefix = array.store, array.path

    def get(key: str) -> bytes | None:
        buf = sync(store.get(f"{prefix}/{key}", prototype=default_buffer_prototype()))
        return None if buf is None else bytes(buf.to_bytes())

    return get, f"{store}/{prefix}"


def tile_layout(array: Any) -> tuple[ShardingCodec, Any] | None:
    """(sharding codec, chunk compressor) when ``array`` has sdprep's tile layout, else None.

    The layout :func:`sdprep.store.zarr_store.create_store` writes: uint8, zarr v3, one
    ``sharding_indexed`` codec with shards and chunks along the first axis only, ``bytes`` and one
    compressor (zstd, or the Blosc of earlier stores) inside, ``bytes`` + ``crc32c`` on the index,
    the index at the end. Both direct paths (:class:`ShardReader`,
    :class:`sdprep.store.shard_write.ShardEncoder`) apply to it only.
    """
    if array.metadata.zarr_format != 3 or array.dtype != np.uint8:
        return None
    codecs = array.metadata.codecs
    if len(codecs) != 1 or not isinstance(codecs[0], ShardingCodec):
        return None
    sharding = codecs[0]
    inner, index = sharding.codecs, sharding.index_codecs
    if (
        sharding.index_location != ShardingCodecIndexLocation.end
        or len(inner) != 2
        or type(inner[0]) is not BytesCodec
        or type(inner[1]) not in (BloscCodec, ZstdCodec)
        or [type(c) for c in index] != [BytesCodec, Crc32cCodec]
    ):
        return None
    shape, shard, chunk = array.shape, array.shards, sharding.chunk_shape
    if tuple(shard[1:]) != tuple(shape[1:]) or tuple(chunk[1:]) != tuple(shape[1:]) or shard[0] % chunk[0]:
        return None
    return sharding, inner[1]


def _direct_layout(array: Any) -> tuple[Fetch, str, int, int, bool] | None:
    """(fetch, where, samples per chunk, chunks per shard, zstd (else Blosc)) for the fast path, else None."""
    layout = tile_layout(array)
    if layout is None:
        return None
    sharding, compressor = layout
    per_chunk = int(sharding.chunk_shape[0])
    fetch, where = _fetcher(array)
    return fetch, where, per_chunk, int(array.shards[0]) // per_chunk, isinstance(compressor, ZstdCodec)


class ShardReader:
    """Reads shard ``s`` (samples ``s * shard .. (s + 1) * shard``) of one array of a store."""

    def __init__(self, array: Any) -> None:
        self.array = array
        self.shard = int(array.shards[0]) if array.shards else int(array.chunks[0])
        self._layout = _direct_layout(array)

    @property
    def direct(self) -> bool:
        """Whether shards are decoded directly (else through zarr)."""
        return self._layout is not None

    def read(self, s: int) -> NDArray[Any]:
        """The samples of shard ``s`` as one array (fill value where a chunk or the shard is absent)."""
        n = self.array.shape[0]
        lo, hi = s * self.shard, min((s + 1) * self.shard, n)
        if not 0 <= lo < n:
            raise IndexError(f"shard {s} out of range for {n} samples")
        if self._layout is None:
            return np.asarray(self.array[lo:hi])
        fetch, where, per_chunk, n_chunks, zstd = self._layout
        rest = tuple(self.array.shape[1:])
        out = np.full((hi - lo, *rest), self.array.fill_value, np.uint8)
        key = self.array.metadata.encode_chunk_key((s,) + (0,) * len(rest))
        path = f"{where}/{key}"
        data = fetch(key)
        if data is None:
            return out
        index_len = 16 * n_chunks
        if len(data) < index_len + 4:
            raise InputFileError(
                f"{path}: truncated shard ({len(data)} bytes); rerun rasterize with --resume"
            )
        index_bytes = data[-index_len - 4 : -4]
        if np.uint32(google_crc32c.value(index_bytes)).tobytes() != data[-4:]:
            raise InputFileError(f"{path}: shard index checksum mismatch (corrupt file)")
        index = np.frombuffer(index_bytes, "<u8").reshape(n_chunks, 2)
        chunk_bytes = per_chunk * int(np.prod(rest))
        for c, (offset, length) in enumerate(index):
            c0, c1 = c * per_chunk, min((c + 1) * per_chunk, hi - lo)
            if offset == MISSING or c0 >= c1:
                continue
            src = data[int(offset) : int(offset + length)]
            if zstd:
                out[c0:c1] = _zstd_chunk(src, chunk_bytes, f"{path}: chunk {c}").reshape(per_chunk, *rest)[
                    : c1 - c0
                ]
                continue
            size = int.from_bytes(src[4:8], "little") if len(src) >= 16 else -1  # Blosc header: nbytes
            if size != chunk_bytes:
                raise InputFileError(
                    f"{path}: chunk {c} holds {size} bytes, not {chunk_bytes} (corrupt file)"
                )
            if c1 - c0 == per_chunk:
                numcodecs.blosc.decompress(src, out[c0:c1])
            else:  # the array's last chunk is stored at full chunk size
                full = np.frombuffer(numcodecs.blosc.decompress(src), np.uint8)
                out[c0:c1] = full.reshape(per_chunk, *rest)[: c1 - c0]
        return out


def _zstd_chunk(src: bytes, chunk_bytes: int, where: str) -> NDArray[np.uint8]:
    """One zstd chunk decoded, (chunk_bytes,) uint8; a damaged or wrong-sized one is an error."""
    try:
        raw = numcodecs.zstd.decompress(src)
    except RuntimeError as exc:
        raise InputFileError(f"{where} does not decode ({exc}; corrupt file)") from None
    if len(raw) != chunk_bytes:
        raise InputFileError(f"{where} holds {len(raw)} bytes, not {chunk_bytes} (corrupt file)")
    return np.frombuffer(raw, np.uint8)


__all__ = ["MISSING", "ShardReader", "tile_layout"]

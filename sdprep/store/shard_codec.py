"""Whole-shard reads and writes of the tile arrays, decoded and encoded directly (the fast paths).

This module is the only place that depends on how zarr lays out a shard and on zarr's internals
(``zarr.core.sync``, ``zarr.core.buffer``): it supports the zarr versions of :data:`ZARR_SUPPORTED`
(pyproject bounds zarr to the same range), and tests/raster/test_shard_codec_conformance.py fails
on any other zarr, and holds both paths to zarr's own reads and writes byte for byte.

Reads (the Dataset). :class:`RecordReader` does the same for the one-record chunks of the
``sd_polylines`` array. A zarr read call costs event-loop and thread hand-offs whatever it decodes,
which caps a two-worker Dataset well below the decode rate (bench/RESULTS.md has the figures).
For the layout :func:`sdprep.store.zarr_store.create_store` writes (shards along the sample axis of
``sharding_indexed`` with the index at the end, ``bytes`` + ``zstd`` inside (or ``blosc``, the codec of
earlier stores), ``bytes`` + ``crc32c`` on the index) :class:`ShardReader` reads the shard once, as
one object (a file read, or one GET on object storage: never a request per sample or per chunk),
checks the index checksum and decodes each chunk (a damaged one is an error naming the file). Any
other layout (a store written by another tool) is read through zarr; :attr:`ShardReader.direct`
says which. Tests hold both paths to identical arrays, missing chunks and shards included, on a
local folder and on S3.

Writes (the workers). zarr's ``arr[s0:s1] = block`` for one whole shard runs each chunk through
its asyncio codec pipeline (a task, a thread hand-off, a fill-value array and a copy per chunk). A
worker always writes whole shards of the tile layout, so :class:`ShardEncoder` builds the shard
object itself: each chunk compressed with the array's own zstd level and checksum flag, the
(offset, nbytes) index and its crc32c, as zarr's sharding codec lays them out, then one
``store.set`` of the whole object (zarr's ``LocalStore`` writes it to a temporary file and renames
it; on object storage it is one PUT), so a crash leaves the old shard or the new one, never a torn
one. Any other layout (a Blosc store of an earlier version being resumed) goes through zarr:
:func:`shard_encoder` returns None.

Measured against zarr's own path, zarr with the ``zarrs`` codec pipeline and tensorstore
(``python bench/bench_libraries.py --parts shards``; three runs on a loaded 2-core machine, the
tables in bench/RESULTS.md). Whole-shard writes per CPU second, relative to this module: zarr
0.10x, zarrs 0.49-0.54x, tensorstore 0.53-0.56x: the encoder is kept. Reads per CPU second: zarr
0.63-1.04x, zarrs 1.26-2.11x, tensorstore 0.69-1.13x: the reader is kept all the same, because it
serves local folders and S3 (fsspec's s3fs, one GET per shard) with one path, which zarrs (no
s3fs store) and tensorstore (its own S3 stack) cannot; decoding straight into the output array is
the open improvement.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, Final

import google_crc32c
import numcodecs.blosc
import numcodecs.zstd
import numpy as np
from numpy.typing import NDArray
from zarr.codecs import BloscCodec, BytesCodec, Crc32cCodec, ShardingCodec, ZstdCodec
from zarr.codecs.sharding import ShardingCodecIndexLocation
from zarr.storage import LocalStore

from sdprep.errors import InputFileError

#: The zarr versions whose shard layout and internals this module was checked against (pyproject
#: bounds zarr to this range; the conformance test fails loudly outside it).
ZARR_SUPPORTED: Final[tuple[str, str]] = (">=3.1", "<3.2")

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
    :class:`ShardEncoder`) apply to it only.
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


class RecordReader:
    """Reads record ``k`` of a 1-D variable-length bytes array stored one record per chunk (``sd_polylines``).

    For the layout :func:`sdprep.store.zarr_store.create_store` writes (zarr v3, chunks of one
    element, codecs ``vlen-bytes`` + ``zstd``) the chunk object is fetched in one read, zstd-decoded
    and split by numcodecs' ``VLenBytes`` (the codec zarr's ``vlen-bytes`` runs): zarr's own read of
    one element costs ~0.8 ms of event-loop hand-offs, more than decoding it (bench/bench_corrupt.py
    reads one per shard). Any other layout, and an absent record, go through zarr.
    """

    def __init__(self, array: Any) -> None:
        from zarr.codecs.vlen_utf8 import VLenBytesCodec

        self.array = array
        codecs = array.metadata.codecs if array.metadata.zarr_format == 3 else ()
        ok = (
            len(array.shape) == 1
            and tuple(array.chunks) == (1,)
            and [type(c) for c in codecs] == [VLenBytesCodec, ZstdCodec]
        )
        self._fetch = _fetcher(array) if ok else None

    @property
    def direct(self) -> bool:
        """Whether records are decoded directly (else through zarr)."""
        return self._fetch is not None

    def read(self, k: int) -> bytes:
        """Record ``k``'s bytes (the fill value, ``b""``, where it was never written)."""
        n = int(self.array.shape[0])
        if not 0 <= k < n:
            raise IndexError(f"record {k} out of range for {n}")
        if self._fetch is None:
            return bytes(self.array[k : k + 1][0])
        from numcodecs.vlen import VLenBytes

        fetch, where = self._fetch
        key = self.array.metadata.encode_chunk_key((k,))
        data = fetch(key)
        if data is None:
            return bytes(self.array[k : k + 1][0])
        try:
            items = VLenBytes().decode(numcodecs.zstd.decompress(data))
        except (RuntimeError, ValueError) as exc:
            raise InputFileError(f"{where}/{key} does not decode ({exc}; corrupt file)") from None
        if len(items) != 1:
            raise InputFileError(f"{where}/{key} holds {len(items)} records, not 1 (corrupt file)")
        return bytes(items[0])


def _zstd_chunk(src: bytes, chunk_bytes: int, where: str) -> NDArray[np.uint8]:
    """One zstd chunk decoded, (chunk_bytes,) uint8; a damaged or wrong-sized one is an error."""
    try:
        raw = numcodecs.zstd.decompress(src)
    except RuntimeError as exc:
        raise InputFileError(f"{where} does not decode ({exc}; corrupt file)") from None
    if len(raw) != chunk_bytes:
        raise InputFileError(f"{where} holds {len(raw)} bytes, not {chunk_bytes} (corrupt file)")
    return np.frombuffer(raw, np.uint8)


class ShardEncoder:
    """Encodes and stores whole shards of one zstd tile array (see the module docstring)."""

    def __init__(self, array: Any, sharding: ShardingCodec, zstd: ZstdCodec) -> None:
        self.array = array
        self.shard = int(array.shards[0])
        self.per_chunk = int(sharding.chunk_shape[0])
        self.n_chunks = self.shard // self.per_chunk
        self.level, self.checksum = int(zstd.level), bool(zstd.checksum)
        self.fill = np.uint8(array.fill_value)
        self.rest = tuple(int(v) for v in array.shape[1:])

    def encode(self, s0: int, block: NDArray[np.uint8]) -> bytes:
        """The shard object of samples s0 .. s0 + len(block); s0 starts a shard, the block fills it."""
        n = int(self.array.shape[0])
        if s0 % self.shard or len(block) != min(self.shard, n - s0) or block.shape[1:] != self.rest:
            raise ValueError(f"samples {s0}..{s0 + len(block)} are not one whole shard of {self.array.path}")
        data = np.ascontiguousarray(block, dtype=np.uint8)
        parts: list[bytes] = []
        index = np.full((self.n_chunks, 2), MISSING, np.uint64)
        offset = 0
        for c in range(self.n_chunks):
            chunk = data[c * self.per_chunk : (c + 1) * self.per_chunk]
            if len(chunk) == 0:  # past the array's end: no chunk
                continue
            if len(chunk) < self.per_chunk:  # the array's last chunk is stored at full size
                full = np.full((self.per_chunk, *self.rest), self.fill, np.uint8)
                full[: len(chunk)] = chunk
                chunk = full
            encoded = numcodecs.zstd.compress(chunk, self.level, self.checksum)
            index[c] = offset, len(encoded)
            offset += len(encoded)
            parts.append(encoded)
        index_bytes = index.astype("<u8").tobytes()
        crc = np.uint32(google_crc32c.value(index_bytes)).astype("<u4").tobytes()
        return b"".join([*parts, index_bytes, crc])

    def write(self, s0: int, block: NDArray[np.uint8]) -> None:
        """Store the shard of samples s0 .. s0 + len(block) as one object."""
        from zarr.core.buffer import default_buffer_prototype
        from zarr.core.sync import sync

        key = self.array.metadata.encode_chunk_key((s0 // self.shard,) + (0,) * len(self.rest))
        value = default_buffer_prototype().buffer.from_bytes(self.encode(s0, block))
        sync(self.array.store.set(f"{self.array.path}/{key}", value))


def shard_encoder(array: Any) -> ShardEncoder | None:
    """A :class:`ShardEncoder` for ``array`` when it has the tile layout with zstd chunks, else None."""
    layout = tile_layout(array)
    if layout is None or not isinstance(layout[1], ZstdCodec):
        return None
    return ShardEncoder(array, *layout)


__all__ = [
    "MISSING",
    "ZARR_SUPPORTED",
    "RecordReader",
    "ShardEncoder",
    "ShardReader",
    "shard_encoder",
    "tile_layout",
]

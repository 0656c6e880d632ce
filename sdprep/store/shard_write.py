"""Whole-shard writes of the tile arrays, encoded directly (the workers' fast path).

zarr's ``arr[s0:s1] = block`` for one whole shard runs each chunk through its asyncio codec
pipeline (a task, a thread hand-off, a fill-value array and a copy per chunk): on the default tiles
that cost about twice the zstd compression itself (docs/scale.md measures it). A worker always writes
whole shards of the layout :func:`sdprep.store.zarr_store.create_store` makes (``sharding_indexed``
along the sample axis, index at the end, ``bytes`` + ``zstd`` inside, ``bytes`` + ``crc32c`` on the
index), so :class:`ShardEncoder` builds that shard object itself: each chunk compressed with the
array's own zstd level and checksum flag, the (offset, nbytes) index and its crc32c, as zarr's
sharding codec lays them out, then one ``store.set`` of the whole object (zarr's ``LocalStore``
writes it to a temporary file and renames it; on object storage it is one PUT), so a crash leaves
the old shard or the new one, never a torn one. Tests hold the result to zarr's own reads, and to
zarr's own writes byte for byte. Any other layout (a Blosc store of an earlier version being
resumed) goes through zarr: :func:`shard_encoder` returns None.
"""

from __future__ import annotations

from typing import Any

import google_crc32c
import numcodecs.zstd
import numpy as np
from numpy.typing import NDArray
from zarr.codecs import ShardingCodec, ZstdCodec

from sdprep.store.shard_read import MISSING, tile_layout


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


__all__ = ["ShardEncoder", "shard_encoder"]

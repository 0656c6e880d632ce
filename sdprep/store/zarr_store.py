"""The zarr v3 store of SPEC section 6: layout, creation, shard writes, done flags, the writer lock.

Layout. Tile arrays (``sd``, ``gt``) have chunks of 8 samples (8, C, H, W), grouped into shards of
``shard_size`` (default 64) samples along N: a shard is one file, so a 34k-sample nuScenes store
has ~530 files per array and a million-frame av2 store ~16k (one file per sample per array would
be a million). Chunks are compressed with Blosc(zstd level 5, no shuffle): on 0/1 uint8 tiles that is
~800 B per default sample (240x) and decodes at ~50,000 samples/s on one core, where bit-shuffle
saved another third of the bytes but decoded 8x slower, the Dataset's bottleneck (measured in
docs/rasterize.md). A single-sample read costs a shard-index lookup and one chunk decode (8 tiles);
:class:`sdprep.store.shard_read.ShardReader` decodes whole shards without zarr's per-call cost.
Workers always write whole shards (never two writers on one file), then set that shard's ``done``
flags; ``done`` is chunked by shard too.

Per-sample arrays: ``pose`` float64 (N, 3), ``sample_token`` / ``city`` str (N,), ``timestamp_us``
int64 (N,), ``done`` bool (N,), ``empty_gt`` bool (N,) (no GT pixel in the tile, e.g. a pose outside
the HD map) and, when the samples have cameras, ``cam_path`` str (N, K), ``cam_intrinsics`` float64
(N, K, 3, 3), ``cam_sensor_to_ego`` float64 (N, K, 4, 4) with K = len(manifest camera_channels).
"""

from __future__ import annotations

import math
import os
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal

import numpy as np
import zarr
from numpy.typing import NDArray
from zarr.codecs import BloscCodec, BloscShuffle

from sdprep.datasets.samples import Sample
from sdprep.errors import InputFileError
from sdprep.frames.tile import TileSpec
from sdprep.schema import validate

LOCK_NAME = ".sdprep-writer.lock"
# Samples per chunk of the tile arrays: zarr costs ~0.2 ms per chunk read whatever its size, and a
# chunk of 8 default tiles decodes in ~0.8 ms; so a shard read (a Dataset worker) runs at several
# thousand samples/s while a random single-sample read decodes only 8 tiles.
SAMPLES_PER_CHUNK = 8


def tile_spec(manifest: dict[str, Any]) -> TileSpec:
    """The tile grid a store's manifest records (``tile_range_m``, ``resolution_m_per_px``)."""
    r = manifest["tile_range_m"]
    return TileSpec(r["x_min"], r["x_max"], r["y_min"], r["y_max"], manifest["resolution_m_per_px"])


def tile_compressors() -> list[Any]:
    """The compressor of the tile arrays' chunks (inside the sharding codec)."""
    return [BloscCodec(cname="zstd", clevel=5, shuffle=BloscShuffle.noshuffle, typesize=1)]


def create_store(
    path: Path,
    manifest: dict[str, Any],
    samples: list[Sample],
    sd_shape: tuple[int, int, int],
    gt_shape: tuple[int, int, int],
    shard_size: int,
) -> Any:
    """A new store at ``path`` holding the per-sample arrays, empty tile arrays and ``done`` = False."""
    validate("store", manifest, source=f"manifest of {path}")
    n = len(samples)
    if (Path(path) / "zarr.json").exists():
        raise InputFileError(f"store {path} exists already")
    root: Any = zarr.open_group(str(path), mode="a", zarr_format=3)  # the folder may hold the writer lock
    for name, shape in (("sd", sd_shape), ("gt", gt_shape)):
        root.create_array(
            name,
            shape=(n, *shape),
            dtype="uint8",
            chunks=(math.gcd(SAMPLES_PER_CHUNK, min(shard_size, n)), *shape),
            shards=(min(shard_size, n), *shape),
            compressors=tile_compressors(),
            fill_value=0,
            dimension_names=("sample", "channel", "row", "col"),
        )
    flat = min(shard_size, n)
    root.create_array("pose", shape=(n, 3), dtype="float64", chunks=(flat, 3))[:] = np.array(
        [s.pose for s in samples]
    )
    root.create_array("sample_token", shape=(n,), dtype=str, chunks=(flat,))[:] = np.array(
        [s.token for s in samples]
    )
    root.create_array("city", shape=(n,), dtype=str, chunks=(flat,))[:] = np.array([s.city for s in samples])
    root.create_array("timestamp_us", shape=(n,), dtype="int64", chunks=(flat,))[:] = np.array(
        [s.timestamp_us for s in samples], dtype=np.int64
    )
    channels = manifest["camera_channels"]
    if channels:
        k = len(channels)
        paths = np.full((n, k), "", dtype=object)
        intr = np.zeros((n, k, 3, 3))
        ext = np.zeros((n, k, 4, 4))
        for i, s in enumerate(samples):
            by_channel = {c.channel: c for c in s.cameras}
            for j, ch in enumerate(channels):
                if ch in by_channel:
                    cam = by_channel[ch]
                    paths[i, j], intr[i, j], ext[i, j] = cam.path, cam.intrinsics, cam.sensor_to_ego
        root.create_array("cam_path", shape=(n, k), dtype=str, chunks=(flat, k))[:] = paths.astype(str)
        root.create_array("cam_intrinsics", shape=(n, k, 3, 3), dtype="float64", chunks=(flat, k, 3, 3))[
            :
        ] = intr
        root.create_array("cam_sensor_to_ego", shape=(n, k, 4, 4), dtype="float64", chunks=(flat, k, 4, 4))[
            :
        ] = ext
    root.create_array("empty_gt", shape=(n,), dtype="bool", chunks=(flat,), fill_value=False)
    root.create_array("done", shape=(n,), dtype="bool", chunks=(flat,), fill_value=False)
    root.attrs["sdprep"] = manifest
    return root


def open_store(path: Path, mode: Literal["r", "r+"] = "r") -> Any:
    """Open an sdprep store, validating its manifest."""
    if not Path(path).is_dir():
        raise InputFileError(f"store {path} not found")
    try:
        root: Any = zarr.open_group(str(path), mode=mode, zarr_format=3)
        manifest = root.attrs["sdprep"]
    except (KeyError, FileNotFoundError, ValueError) as exc:
        raise InputFileError(
            f"{path} is not an sdprep store (no readable zarr v3 group with an 'sdprep' manifest)"
        ) from exc
    validate("store", manifest, source=f"manifest of {path}")
    return root


def read_done(root: Any) -> NDArray[np.bool_]:
    """The ``done`` flags; a shard whose flags cannot be decoded (a torn write) counts as not done."""
    arr = root["done"]
    n = arr.shape[0]
    step = arr.chunks[0]
    out = np.zeros(n, dtype=bool)
    for s0 in range(0, n, step):
        try:
            out[s0 : s0 + step] = arr[s0 : s0 + step]
        except Exception:  # noqa: BLE001 - any decode error means: redo this shard
            out[s0 : s0 + step] = False
    return out


def write_shard(
    root: Any, s0: int, sd: NDArray[np.uint8], gt: NDArray[np.uint8], empty: NDArray[np.bool_]
) -> None:
    """Write samples s0 .. s0 + len(sd) (one whole shard), then mark them done."""
    s1 = s0 + len(sd)
    root["sd"][s0:s1] = sd
    root["gt"][s0:s1] = gt
    root["empty_gt"][s0:s1] = empty
    root["done"][s0:s1] = True


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def writer_lock(path: Path) -> Iterator[str | None]:
    """Hold the store's writer lock; yields a note when a stale lock (its process gone) was taken over.

    A second writer on the same store is refused with the holder's host and pid.
    """
    lock = Path(path) / LOCK_NAME
    lock.parent.mkdir(parents=True, exist_ok=True)
    me = f"{socket.gethostname()} {os.getpid()}"
    note = None
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        holder = lock.read_text().strip() if lock.exists() else ""
        host, _, pid = holder.partition(" ")
        if host == socket.gethostname() and pid.isdigit() and not _pid_alive(int(pid)):
            note = f"took over a stale writer lock of pid {pid} (that process is gone)"
            lock.unlink()
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        else:
            raise InputFileError(
                f"store {path} is being written by {holder or 'another process'} (lock {lock}): wait for it "
                "to finish, or remove the lock file if that process is gone"
            ) from None
    with os.fdopen(fd, "w") as fh:
        fh.write(me)
    try:
        yield note
    finally:
        lock.unlink(missing_ok=True)

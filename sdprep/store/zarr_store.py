"""The zarr v3 store (docs/contract.md section 6): layout, creation, shard writes, done flags, the lock.

Layout. Tile arrays (``sd``, ``gt``) have chunks of 8 samples (8, C, H, W), grouped into shards of
``shard_size`` (default 64) samples along N: a shard is one file (one object on S3), so a
34k-sample nuScenes store has ~530 files per array and a million-frame av2 store ~16k (one file
per sample per array would be a million). Chunks are compressed with zstd level 3 (zarr's core
``zstd`` codec, :func:`tile_compressors`): on 0/1 uint8 tiles ~1.2 kB per default sample, much faster
to compress than the Blosc(zstd level 5) of earlier stores for somewhat more bytes, and decoded as
fast (docs/rasterize.md gives the figures; stores written with Blosc stay readable, their codec is
in their metadata). A single-sample read costs a shard-index lookup and one chunk decode (8 tiles);
:class:`sdprep.store.shard_codec.ShardReader` decodes whole shards without zarr's per-call cost.
Workers always write whole shards (never two writers on one file) through a :class:`ShardWriter`,
then set that shard's ``done`` flags; ``done`` is chunked by shard too. The store may be a folder
or an object-store URL (:mod:`sdprep.store.location`, docs/scale.md); the lock is a file or an
object created only if absent.

Per-sample arrays: ``pose`` float64 (N, 3), ``sample_token`` / ``city`` str (N,), ``timestamp_us``
int64 (N,), ``done`` bool (N,), ``empty_gt`` bool (N,) (no GT pixel in the tile, e.g. a pose outside
the HD map) and, when the samples have cameras, ``cam_path`` str (N, K), ``cam_intrinsics`` float64
(N, K, 3, 3), ``cam_sensor_to_ego`` float64 (N, K, 4, 4) with K = len(manifest camera_channels);
the first four in chunks of :data:`TABLE_CHUNK` samples, the others by shard.

Camera cache (manifest ``camera_cache``, on by default for samples with cameras): ``cam_image``
uint8 (N, K, H, W, 3) BGR, each camera resized to the model's input
(:data:`sdprep.raster.cameras.CAMERA_INPUT_HW`), in chunks of :data:`CAMERA_SAMPLES_PER_CHUNK`
samples inside shards of ``shard_size`` like the tiles, Blosc(zstd level 5, no shuffle)
(:func:`camera_compressors`, the choice measured in docs/model.md), and ``cam_image_src_hw`` int32
(N, K, 2), each source image's (h, w) (0 where the sample has no camera of that channel), which
scales the intrinsics. With ``camera_cache.storage`` ``jpeg95`` the images are ``cam_jpeg``
instead: variable-length bytes (N, K), each resized image as a JPEG of quality 95, chunked by shard
(no compressor: JPEG does not compress further). Workers write them with the shard's tiles, before
its ``done`` flags.
"""

from __future__ import annotations

import itertools
import logging
import math
import os
import socket
import threading
from collections.abc import Iterable, Iterator
from contextlib import AbstractContextManager, contextmanager, nullcontext
from pathlib import Path
from typing import Any, Final, Literal, NamedTuple

import numpy as np
import zarr
from numpy.typing import NDArray
from zarr.codecs import BloscCodec, BloscShuffle, ZstdCodec

from sdprep.core.arrays import (
    CAM_IMAGE,
    CAM_IMAGE_SRC_HW,
    CAM_INTRINSICS,
    CAM_PATH,
    CAM_SENSOR_TO_EGO,
    CITY,
    DONE,
    EMPTY_GT,
    GT,
    POSE,
    SAMPLE_TOKEN,
    SD,
    TIMESTAMP_US,
)
from sdprep.core.samples import Sample
from sdprep.errors import InputFileError, SdprepError
from sdprep.records import CameraCache, StoreManifest
from sdprep.store.location import LOCK_NAME, StoreLocation, store_errors
from sdprep.store.loops import storage_errors
from sdprep.store.shard_codec import shard_encoder

log = logging.getLogger("sdprep.store")

#: The root group attribute that holds the manifest (docs/contract.md section 6).
MANIFEST_ATTR: Final[str] = "sdprep"
# Samples per chunk of the tile arrays: zarr costs ~0.2 ms per chunk read whatever its size, and a
# chunk of 8 default tiles decodes in ~0.8 ms; so a shard read (a Dataset worker) runs at several
# thousand samples/s while a random single-sample read decodes only 8 tiles.
SAMPLES_PER_CHUNK: Final[int] = 8
# Samples per chunk of ``cam_image``: one sample's six 128 x 352 images are 811 kB raw already.
CAMERA_SAMPLES_PER_CHUNK: Final[int] = 2
#: Samples per chunk of ``pose``, ``sample_token``, ``city`` and ``timestamp_us``, which the driver
#: writes once and readers take whole (the Dataset, verify) or a chunk at a time (workers): zarr
#: costs ~1 ms per chunk written whatever its size (docs/scale.md). ``done`` and ``empty_gt``
#: (workers write them) and the camera arrays (the Dataset reads them a shard at a time) stay
#: chunked by shard.
TABLE_CHUNK: Final[int] = 1024
#: Samples written per call when a store is created: a few MB of Python-side values, whatever
#: the split's size (a million av2 frames whole took ~3.5 GB); zarr writes the run's chunks
#: concurrently.
FILL_SAMPLES: Final[int] = 4 * TABLE_CHUNK
#: zstd level of the tile chunks: level 3 compressed a default GT sample in 0.14 ms to ~1.2 kB on a
#: slow day, where Blosc's zstd level 5 (zstd's level 9) took 0.78 ms for 880 B (docs/rasterize.md).
TILE_ZSTD_LEVEL: Final[int] = 3
#: The arrays a worker writes per shard, in this order (``done`` last, docs/contract.md section 6).
SHARD_ARRAYS: Final[tuple[str, ...]] = (
    "sd",
    "gt",
    "empty_gt",
    CAM_IMAGE,
    "cam_jpeg",
    "cam_image_src_hw",
    "sd_polylines",
    "done",
)
#: zstd level of the ``sd_polylines`` records (float32 vertices and small integer arrays).
POLYLINE_ZSTD_LEVEL: Final[int] = 3


def tile_compressors() -> list[Any]:
    """The compressor of the tile arrays' chunks (inside the sharding codec): zstd level 3."""
    return [ZstdCodec(level=TILE_ZSTD_LEVEL)]


def camera_compressors() -> list[Any]:
    """The compressor of ``cam_image``'s chunks: lossless zstd level 5 (docs/model.md compares others)."""
    return [BloscCodec(cname="zstd", clevel=5, shuffle=BloscShuffle.noshuffle, typesize=1)]


def create_store(
    loc: StoreLocation,
    manifest: StoreManifest,
    samples: Iterable[Sample],
    sd_shape: tuple[int, int, int],
    gt_shape: tuple[int, int, int],
    shard_size: int,
) -> Any:
    """A new store at ``loc`` holding the per-sample arrays, empty tile arrays and ``done`` = False.

    ``samples``: the manifest's ``n_samples`` samples in store order, iterated once and written a
    run of whole chunks at a time (:func:`_fill_per_sample`): the split is never held whole.
    """
    if loc.has_group():
        raise InputFileError(f"store {loc} exists already")
    with store_errors(loc, "create"):
        n = manifest.n_samples
        # mode "a": the location may hold the writer lock already
        root: Any = zarr.open_group(loc.zarr_store(read_only=False), mode="a", zarr_format=3)
        for name, shape in ((SD, sd_shape), (GT, gt_shape)):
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
        table = min(TABLE_CHUNK, n)
        arrays = [
            root.create_array(name, shape=(n, *rest), dtype=dtype, chunks=(table, *rest))
            for name, dtype, rest in PER_SAMPLE_ARRAYS
        ]
        k = len(manifest.camera_channels)
        if k:  # the Dataset reads them by shard
            arrays += [
                root.create_array(CAM_PATH, shape=(n, k), dtype=str, chunks=(flat, k)),
                root.create_array(
                    CAM_INTRINSICS, shape=(n, k, 3, 3), dtype="float64", chunks=(flat, k, 3, 3)
                ),
                root.create_array(
                    CAM_SENSOR_TO_EGO, shape=(n, k, 4, 4), dtype="float64", chunks=(flat, k, 4, 4)
                ),
            ]
        _fill_per_sample(arrays, samples, manifest.camera_channels, math.lcm(table, flat))
        if manifest.camera_cache is not None:
            _create_camera_cache(root, manifest.camera_cache, k, n, flat)
        if manifest.sd_vectors is not None:
            _create_polylines(root, -(-n // flat))
        root.create_array(EMPTY_GT, shape=(n,), dtype="bool", chunks=(flat,), fill_value=False)
        root.create_array(DONE, shape=(n,), dtype="bool", chunks=(flat,), fill_value=False)
        root.attrs[MANIFEST_ATTR] = manifest.to_dict()
        return root


#: The per-sample arrays the driver writes once: name, dtype, shape after the sample axis.
PER_SAMPLE_ARRAYS: Final[tuple[tuple[str, Any, tuple[int, ...]], ...]] = (
    (POSE, "float64", (3,)),
    (SAMPLE_TOKEN, str, ()),
    (CITY, str, ()),
    (TIMESTAMP_US, "int64", ()),
)


def _fill_per_sample(
    arrays: list[Any], samples: Iterable[Sample], channels: tuple[str, ...], unit: int
) -> None:
    """Write the per-sample arrays (:data:`PER_SAMPLE_ARRAYS`, then the camera arrays) from ``samples``.

    In runs of about :data:`FILL_SAMPLES` samples, a multiple of ``unit`` (whole chunks of every
    array: no chunk written twice), so memory stays bounded while zarr still writes a run's chunks
    concurrently (one request each on object storage). A sample without a camera of a channel keeps
    an empty path and zero matrices there.
    """
    n = int(arrays[0].shape[0])
    step = max(1, FILL_SAMPLES // unit) * unit
    it = iter(samples)
    s0 = 0
    while block := list(itertools.islice(it, step)):
        if s0 + len(block) > n:
            raise InputFileError(f"the samples outgrew the store's {n} while it was created: rasterize again")
        values: list[Any] = [
            np.array([s.pose for s in block], dtype="float64"),
            np.array([s.token for s in block], dtype=str),
            np.array([s.city for s in block], dtype=str),
            np.array([s.timestamp_us for s in block], dtype="int64"),
        ]
        if channels:
            values += _camera_block(block, channels)
        for arr, v in zip(arrays, values, strict=True):
            arr[s0 : s0 + len(block)] = v
        s0 += len(block)
    if s0 != n:
        raise InputFileError(
            f"the store expected {n} samples but got {s0} while it was created: rasterize again"
        )


def _camera_block(block: list[Sample], channels: tuple[str, ...]) -> list[Any]:
    """``cam_path`` (B, K), ``cam_intrinsics`` (B, K, 3, 3), ``cam_sensor_to_ego`` (B, K, 4, 4) of a block."""
    k = len(channels)
    paths = np.full((len(block), k), "", dtype=object)
    intr = np.zeros((len(block), k, 3, 3))
    ext = np.zeros((len(block), k, 4, 4))
    for b, s in enumerate(block):
        by_channel = {c.channel: c for c in s.cameras}
        for c, ch in enumerate(channels):
            if ch in by_channel:
                cam = by_channel[ch]
                paths[b, c], intr[b, c], ext[b, c] = cam.path, cam.intrinsics, cam.sensor_to_ego
    return [paths.astype(str), intr, ext]


def _create_camera_cache(root: Any, cache: CameraCache, k: int, n: int, shard: int) -> None:
    """Empty ``cam_image`` (N, K, H, W, 3) uint8 (or ``cam_jpeg`` (N, K) bytes) and ``cam_image_src_hw``."""
    root.create_array(CAM_IMAGE_SRC_HW, shape=(n, k, 2), dtype="int32", chunks=(shard, k, 2), fill_value=0)
    if cache.storage == "jpeg95":
        from zarr.core.dtype import VariableLengthBytes

        with vlen_bytes_quiet():
            root.create_array(
                "cam_jpeg",
                shape=(n, k),
                dtype=VariableLengthBytes(),
                chunks=(shard, k),
                compressors=None,
                dimension_names=("sample", "camera"),
            )
        return
    shape = (k, cache.height_px, cache.width_px, 3)
    root.create_array(
        CAM_IMAGE,
        shape=(n, *shape),
        dtype="uint8",
        chunks=(math.gcd(CAMERA_SAMPLES_PER_CHUNK, shard), *shape),
        shards=(shard, *shape),
        compressors=camera_compressors(),
        fill_value=0,
        dimension_names=("sample", "camera", "row", "col", "bgr"),
    )


@contextmanager
def vlen_bytes_quiet() -> Iterator[None]:
    """Silence zarr's warning that variable-length bytes (``cam_jpeg``, ``sd_polylines``) have no v3 spec yet.

    zarr-python writes and reads them (its ``variable_length_bytes`` data type, pinned with zarr in
    constraints.txt); the warning would otherwise print on every open of the array.
    """
    import warnings

    from zarr.errors import UnstableSpecificationWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnstableSpecificationWarning)
        yield


def _create_polylines(root: Any, n_shards: int) -> None:
    """Empty ``sd_polylines`` (n_shards,) of variable-length bytes: one record per shard (for workers).

    zarr-python's variable-length bytes (codec ``vlen-bytes``) has no zarr v3 specification yet
    (:func:`vlen_bytes_quiet`); the store's format pins zarr 3 (docs/rasterize.md).
    """
    from zarr.core.dtype import VariableLengthBytes

    with vlen_bytes_quiet():
        root.create_array(
            "sd_polylines",
            shape=(n_shards,),
            dtype=VariableLengthBytes(),
            chunks=(1,),
            compressors=[ZstdCodec(level=POLYLINE_ZSTD_LEVEL)],
            dimension_names=("shard",),
        )


class OpenedStore(NamedTuple):
    """An opened store: its zarr root group and its parsed, validated manifest."""

    root: Any
    manifest: StoreManifest


def open_store(location: str | Path | StoreLocation, mode: Literal["r", "r+"] = "r") -> OpenedStore:
    """Open the sdprep store at ``location`` (a folder or a URL): the root group and its manifest.

    Every reader of a store (rasterize ``--resume``, its workers, verify, the Dataset, train,
    evaluate) opens it here and nowhere else. Errors name the store: :class:`InputFileError` when it
    is not found, not a zarr v3 group or has no ``sdprep`` manifest; :class:`SchemaError` when the
    manifest breaks ``store.schema.json``; :class:`StoreAccessError` when object storage cannot be
    reached or denies access.
    """
    loc = location if isinstance(location, StoreLocation) else StoreLocation.parse(location)
    if loc.local is not None and not loc.local.is_dir():
        raise InputFileError(f"store {loc} not found (expected a folder written by `sdprep rasterize`)")
    if loc.remote and not loc.has_group():
        raise InputFileError(f"store {loc} not found: {loc.why_missing()}")
    with store_errors(loc, "open"):
        try:
            root: Any = zarr.open_group(loc.zarr_store(read_only=mode == "r"), mode=mode, zarr_format=3)
            doc = root.attrs[MANIFEST_ATTR]
        except (KeyError, FileNotFoundError, ValueError, TypeError) as exc:
            raise InputFileError(
                f"{loc} is not an sdprep store (no readable zarr v3 group with an 'sdprep' manifest)"
            ) from exc
    manifest = StoreManifest.from_dict(dict(doc), source=f"manifest of {loc}")  # SchemaError names the field
    return OpenedStore(root, manifest)


def read_done(root: Any) -> NDArray[np.bool_]:
    """The ``done`` flags; a shard whose flags cannot be decoded (a torn write) counts as not done."""
    arr = root[DONE]
    n = arr.shape[0]
    step = arr.chunks[0]
    out = np.zeros(n, dtype=bool)
    unreachable = storage_errors()
    for s0 in range(0, n, step):
        try:
            out[s0 : s0 + step] = arr[s0 : s0 + step]
        except unreachable:
            raise  # the store cannot be read: not a torn shard (the caller names the store)
        except Exception:  # noqa: BLE001 - any decode error means: redo this shard
            out[s0 : s0 + step] = False
    return out


class ShardWriter:
    """Writes whole shards into an open store: tiles (and camera cache), then the ``done`` flags.

    It opens the arrays once (a store's metadata is not read again per shard: on S3 that is a GET
    per array per shard). The tile arrays' shards are encoded directly
    (:class:`sdprep.store.shard_codec.ShardEncoder`, one object per shard); the others go through
    zarr with ``write_empty_chunks`` on, because the check it skips, each chunk compared with its
    fill value, cost more CPU than compressing the chunk (docs/scale.md). All-zero chunks are
    stored as a few bytes of zstd, not left out.

    With ``location`` (the store's), a write that fails is a one-line
    :class:`sdprep.errors.StoreAccessError` naming the array, the shard and the object it was writing.
    """

    def __init__(self, root: Any, location: StoreLocation | None = None) -> None:
        names = [name for name in SHARD_ARRAYS if name in root]
        with vlen_bytes_quiet():
            self.arrays = {name: root[name].with_config({"write_empty_chunks": True}) for name in names}
        self.encoders = {name: shard_encoder(self.arrays[name]) for name in (SD, GT)}
        self.location = location

    def _errors(self, name: str, s0: int, s1: int) -> AbstractContextManager[None]:
        """A failure writing samples s0 .. s1 of array ``name`` as one line naming its object."""
        if self.location is None:
            return nullcontext()
        arr = self.arrays[name]
        along = int((arr.shards or arr.chunks)[0])  # samples per object
        key = arr.metadata.encode_chunk_key((s0 // along,) + (0,) * (arr.ndim - 1))
        shard = f"shard {s0 // along} (samples {s0}..{s1 - 1})"
        what = f"array {name}, {shard}, object {self.location.url}/{arr.path}/{key}"
        return store_errors(self.location, "write", what)

    def _tiles(self, name: str, s0: int, block: NDArray[np.uint8]) -> None:
        encoder = self.encoders[name]
        if encoder is None:
            self.arrays[name][s0 : s0 + len(block)] = block
        else:
            encoder.write(s0, block)

    def write(
        self,
        s0: int,
        sd: NDArray[np.uint8],
        gt: NDArray[np.uint8],
        empty: NDArray[np.bool_],
        cameras: tuple[NDArray[Any], NDArray[np.int32]] | None = None,
        polylines: bytes | None = None,
    ) -> None:
        """Write samples s0 .. s0 + len(sd) (one whole shard), then mark them done.

        ``cameras``: the shard's camera cache, ``cam_image`` (n, K, H, W, 3) uint8 (or ``cam_jpeg``
        (n, K) bytes objects) and ``cam_image_src_hw`` (n, K, 2), for a store that has one;
        ``polylines``: the shard's ``sd_polylines`` record (:func:`sdprep.raster.vectors.encode_shard`),
        for a store that has them.
        """
        s1 = s0 + len(sd)
        a = self.arrays
        with self._errors("sd", s0, s1):
            self._tiles(SD, s0, sd)
        with self._errors("gt", s0, s1):
            self._tiles(GT, s0, gt)
        with self._errors("empty_gt", s0, s1):
            a[EMPTY_GT][s0:s1] = empty
        if cameras is not None:
            images = "cam_jpeg" if "cam_jpeg" in a else "cam_image"
            with self._errors(images, s0, s1):
                a[images][s0:s1] = cameras[0]
            with self._errors("cam_image_src_hw", s0, s1):
                a[CAM_IMAGE_SRC_HW][s0:s1] = cameras[1]
        if polylines is not None:
            k = s0 // int(a[DONE].chunks[0])  # done is chunked by shard
            with self._errors("sd_polylines", s0, s1):
                a["sd_polylines"][k : k + 1] = np.array([polylines], dtype=object)
        with self._errors("done", s0, s1):
            a[DONE][s0:s1] = True


# The stores whose writer lock this process holds (a lock of this pid elsewhere was left behind).
_HELD: set[str] = set()
_HELD_LOCK = threading.Lock()


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def writer_lock(loc: StoreLocation) -> Iterator[str | None]:
    """Hold the store's writer lock; yields a note when a stale lock (its process gone) was taken over.

    The lock is a file (an object, on object storage) created only if absent: ``O_EXCL`` locally, a
    conditional put (``If-None-Match``) on S3. A second writer on the same store is refused with the
    holder's host and pid; a lock left by a dead process of this host is taken over, and so is one
    this process left behind itself (a failed run whose unlock failed too) while it holds none there.

    Measured against the ``filelock`` package for the local part (``python bench/bench_libraries.py
    --parts lock``; bench/RESULTS.md): acquire + release took 1.0 / 3.7 ms here against 1.9 / 6.0 ms
    for ``filelock.FileLock`` in two runs on a loaded 2-core machine, once per run either way. Kept:
    filelock is not within 10 %, and its ``flock`` names no holder (a second writer waits or times
    out without learning who holds the store), is local-only or refused on some shared file systems
    (Lustre without ``-o flock``, several FUSE mounts) where an ``O_EXCL`` create is atomic (NFSv3 and
    later too), and the object-store lock needs the same host/pid file anyway.
    """
    me = f"{socket.gethostname()} {os.getpid()}"
    where = loc.resolved()
    if loc.local is not None:
        acquire, holder, release = _local_lock(loc.local / LOCK_NAME)
    else:
        acquire, holder, release = _object_lock(loc)
    with _HELD_LOCK:  # a thread of this process never takes over a lock another thread holds
        note = None
        if not acquire(me):
            held = holder()
            host, _, pid = held.partition(" ")
            mine = held == me and where not in _HELD
            if mine or (host == socket.gethostname() and pid.isdigit() and not _pid_alive(int(pid))):
                gone = "a failed run of this process left it" if mine else "that process is gone"
                note = f"took over a stale writer lock of pid {pid} ({gone})"
                release()
                acquired = acquire(me)
            else:
                acquired = False
            if not acquired:
                raise InputFileError(
                    f"store {loc} is being written by {held or 'another process'} "
                    f"(lock {loc.url}/{LOCK_NAME}): wait for it to finish, or remove the lock if that "
                    "process is gone"
                ) from None
        _HELD.add(where)
    try:
        yield note
    except BaseException as exc:
        _HELD.discard(where)
        # the run failed: its error is the headline; a lock that cannot be removed (the endpoint
        # that failed the run is down still) is said after it, and the unlock's own error is logged
        try:
            release()
        except SdprepError as unlock:
            log.debug("after the failure above, the writer lock stays: %s", unlock)
            if isinstance(exc, SdprepError):
                raise amended(
                    exc,
                    f"the writer lock {loc.url}/{LOCK_NAME} is left behind (it could not be removed); "
                    "--resume from this host takes it over",
                ) from exc.__cause__
        raise
    else:
        _HELD.discard(where)
        release()


def amended(exc: SdprepError, text: str) -> SdprepError:
    """An error of ``exc``'s class whose message is ``exc``'s followed by ``text`` (still one line)."""
    new = type(exc)(f"{exc}; {text}")
    new.__traceback__ = exc.__traceback__
    return new


LockOps = tuple[Any, Any, Any]  # acquire(text) -> bool, holder() -> str, release() -> None


def _local_lock(lock: Path) -> LockOps:
    def acquire(text: str) -> bool:
        lock.parent.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return False
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        return True

    def holder() -> str:
        return lock.read_text().strip() if lock.exists() else ""

    return acquire, holder, lambda: lock.unlink(missing_ok=True)


def _object_lock(loc: StoreLocation) -> LockOps:
    key = loc.key(LOCK_NAME)

    def acquire(text: str) -> bool:
        with store_errors(loc, "lock"):
            try:
                with loc.fs.open(key, "xb") as fh:  # s3fs: a put with If-None-Match: *
                    fh.write(text.encode())
            except FileExistsError:
                return False
            except (NotImplementedError, ValueError) as exc:
                raise InputFileError(
                    f"store {loc}: this object store offers no create-if-absent write ({exc}), so the "
                    "writer lock cannot be held; use an s3:// store or a local folder"
                ) from exc
        return True

    def holder() -> str:
        with store_errors(loc, "read the lock of"):
            try:
                return bytes(loc.fs.cat_file(key)).decode(errors="replace").strip()
            except FileNotFoundError:
                return ""

    def release() -> None:
        with store_errors(loc, "unlock"):
            try:
                loc.fs.rm_file(key)
            except FileNotFoundError:
                pass
            loc.fs.invalidate_cache()

    return acquire, holder, release

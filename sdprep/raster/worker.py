"""The worker side of ``sdprep rasterize``: a per-process render context and :func:`render_shard`.

A context holds a run's open store and each city's tile rasterizers; building one costs the layers'
unpickling and the STRtrees, so a process keeps it between shards. The cache is keyed by the run
(:class:`sdprep.raster.config.RunKey`: config hash, store, dataroot, align folder, run id), so a
long-lived dask worker serving two runs of the same configuration writes each into its own store,
and it holds at most :data:`MAX_CONTEXTS` runs (the least recently used is dropped), so it does not
grow with every run a worker has served.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from functools import cached_property
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from sdprep.core.arrays import CAM_PATH, CITY, POSE
from sdprep.core.layers import Layer
from sdprep.errors import InputFileError
from sdprep.raster.cameras import CAMERA_INPUT_HW, cameras_present, encode_jpeg, read_camera
from sdprep.raster.config import RenderJob, RunKey
from sdprep.raster.tiles import TileRasterizer
from sdprep.raster.vectors import PolylineShard, SdVectorizer, WayTable, encode_shard
from sdprep.store.location import StoreLocation, store_errors
from sdprep.store.zarr_store import ShardWriter

#: city -> (GT layers, SD layers, the skeleton's ways for the polylines or None): what the driver
#: hands to every worker (picklable).
Payload = dict[str, tuple[list[Layer], list[Layer], WayTable | None]]
#: Runs whose contexts a process keeps: two, so that two drivers sharing one cluster do not evict
#: each other's context on every shard.
MAX_CONTEXTS: Final[int] = 2


class RenderContext:
    """A worker's open store and per-city rasterizers for one run."""

    def __init__(self, job: RenderJob, payload: Payload) -> None:
        import zarr

        # the driver created the store and checked its manifest; a worker only writes into it
        store = self.location = StoreLocation.parse(job.store)
        with store_errors(store, "open"):
            self.root: Any = zarr.open_group(store.zarr_store(read_only=False), mode="r+", zarr_format=3)
        sd_tile = job.tile.with_margin(job.sd_margin_px)
        self.gt = {city: TileRasterizer(job.tile, gt) for city, (gt, _, _) in payload.items()}
        self.sd = {city: TileRasterizer(sd_tile, sd) for city, (_, sd, _) in payload.items()}
        self.vectors = {city: SdVectorizer(sd_tile, ways) for city, (_, _, ways) in payload.items()}
        self._table: tuple[int, int, NDArray[np.float64], NDArray[np.str_]] | None = None

    @cached_property
    def pose(self) -> Any:
        """The store's ``pose`` array, opened once per run (not once per shard)."""
        return self.root[POSE]

    @cached_property
    def city(self) -> Any:
        """The store's ``city`` array, opened once per run."""
        return self.root[CITY]

    def poses_and_cities(self, s0: int, s1: int) -> tuple[NDArray[np.float64], NDArray[np.str_]]:
        """Samples s0 .. s1's poses (n, 3) and cities (n,), from the chunk of them last read.

        ``pose`` and ``city`` are chunked by many shards (``TABLE_CHUNK``): a process rendering
        consecutive shards reads and decodes each chunk once, not once per shard.
        """
        step = int(self.pose.chunks[0])
        c0, c1 = s0 // step * step, min(-(-s1 // step) * step, int(self.pose.shape[0]))
        table = self._table  # one read: a dask worker's threads share this context
        if table is None or not (table[0] <= s0 and s1 <= table[1]):
            poses = np.asarray(self.pose[c0:c1], dtype=np.float64)
            cities = np.array([str(c) for c in self.city[c0:c1]])
            table = self._table = (c0, c1, poses, cities)
        t0, _, poses, cities = table
        return poses[s0 - t0 : s1 - t0], cities[s0 - t0 : s1 - t0]

    @cached_property
    def writer(self) -> ShardWriter:
        """The run's shard writer (its arrays opened once)."""
        return ShardWriter(self.root, self.location)


_CONTEXTS: OrderedDict[RunKey, RenderContext] = OrderedDict()
_LOCK = threading.Lock()  # dask workers may run several threads in one process


def install_context(job: RenderJob, payload: Payload) -> RenderContext:
    """Build the context of ``job``'s run in this process (dropping the oldest beyond MAX_CONTEXTS)."""
    ctx = RenderContext(job, payload)
    with _LOCK:
        _CONTEXTS[job.key] = ctx
        _CONTEXTS.move_to_end(job.key)
        while len(_CONTEXTS) > MAX_CONTEXTS:
            _CONTEXTS.popitem(last=False)
    return ctx


def release_context(job: RenderJob) -> None:
    """Forget the context of ``job``'s run in this process (the driver, once the run is over)."""
    with _LOCK:
        _CONTEXTS.pop(job.key, None)


def cached_runs() -> list[RunKey]:
    """The runs this process holds a context for, oldest first."""
    with _LOCK:
        return list(_CONTEXTS)


def _context(job: RenderJob, payload: Payload | None) -> RenderContext:
    with _LOCK:
        ctx = _CONTEXTS.get(job.key)
        if ctx is not None:
            _CONTEXTS.move_to_end(job.key)
            return ctx
    if payload is None:
        raise RuntimeError(
            "render_shard: no context for this run in this process and no payload to build one"
        )
    return install_context(job, payload)


def render_shard(job: RenderJob, s0: int, s1: int, payload: Payload | None = None) -> tuple[int, int]:
    """Render samples s0 .. s1 (one shard) into the store; returns (samples, empty GT tiles).

    The process's context comes from its initializer (local pool), the driver (serial), or is built
    from ``payload`` on first use (dask).
    """
    ctx = _context(job, payload)
    store = ctx.location
    with store_errors(store, "read", f"arrays pose and city, samples {s0}..{s1 - 1}"):
        poses, cities = ctx.poses_and_cities(s0, s1)
    sd = render_by_city(ctx.sd, poses, cities)
    gt = render_by_city(ctx.gt, poses, cities)
    empty = np.asarray(~gt.reshape(len(gt), -1).any(axis=1), dtype=bool)
    cams = None if job.camera_decode is None else camera_cache(ctx.root, job, s0, s1)
    lines = encode_shard(vectors_by_city(ctx.vectors, poses, cities)) if job.sd_vectors else None
    with store_errors(store, "open", f"the metadata of the arrays for samples {s0}..{s1 - 1}"):
        writer = ctx.writer  # opened on a process's first shard
    with store_errors(store, "write"):  # a failing array names itself, its shard and its object
        writer.write(s0, sd, gt, empty, cams, lines)
    return s1 - s0, int(empty.sum())


def render_by_city(
    rasterizers: dict[str, TileRasterizer], poses: NDArray[np.float64], cities: NDArray[np.str_]
) -> NDArray[np.uint8]:
    """(n, C, H, W) tiles of the poses (n, 3), each by its city's rasterizer.

    Each run of consecutive samples of one city (a shard mostly holds one or two: a scene's samples
    are consecutive) is drawn straight into its rows of the result, not rendered apart and copied.
    """
    n = len(poses)
    if n == 0:
        raise ValueError("render_by_city: no poses")
    first = rasterizers[str(cities[0])]
    out = np.zeros((n, len(first.layers), *first.tile.shape), np.uint8)
    cuts = [0, *(np.flatnonzero(cities[1:] != cities[:-1]) + 1).tolist(), n]
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        rasterizers[str(cities[a])].render_many(poses[a:b], out[a:b])
    return out


def vectors_by_city(
    vectorizers: dict[str, SdVectorizer], poses: NDArray[np.float64], cities: NDArray[np.str_]
) -> PolylineShard:
    """The polylines of the poses (n, 3), each run of one city's samples by its city's vectorizer."""
    n = len(poses)
    cuts = [0, *(np.flatnonzero(cities[1:] != cities[:-1]) + 1).tolist(), n]
    runs = [vectorizers[str(cities[a])].shard(poses[a:b]) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    return runs[0] if len(runs) == 1 else PolylineShard.concat(runs)


def camera_cache(root: Any, job: RenderJob, s0: int, s1: int) -> tuple[NDArray[Any], NDArray[np.int32]]:
    """Samples s0 .. s1's cameras resized for the model (n, K, H, W, 3) and their source sizes (n, K, 2).

    With ``jpeg95`` storage the images are (n, K) JPEG bytes objects instead. Each image is fitted
    per the run's ``camera_fit``. A camera slot without an image
    (:func:`sdprep.raster.cameras.cameras_present`) stays zero (an empty JPEG); a missing or damaged
    image is an :class:`sdprep.errors.InputFileError` naming it.
    """
    with store_errors(StoreLocation.parse(job.store), "read", f"array cam_path, samples {s0}..{s1 - 1}"):
        paths = np.asarray(root[CAM_PATH][s0:s1])
    n, k = paths.shape
    images = np.zeros((n, k, *CAMERA_INPUT_HW, 3), np.uint8)
    src_hw = np.zeros((n, k, 2), np.int32)
    decode = job.camera_decode or "full"
    present = cameras_present(paths)
    for i, c in zip(*np.nonzero(present), strict=True):
        try:
            path = Path(job.dataroot) / str(paths[i, c])
            images[i, c], src_hw[i, c] = read_camera(path, decode, job.camera_fit)
        except InputFileError as exc:
            raise InputFileError(f"{exc}, or rasterize with --no-camera-cache (sample {s0 + i})") from None
    if job.camera_storage == "jpeg95":
        jpegs = np.full((n, k), b"", dtype=object)
        for i, c in zip(*np.nonzero(present), strict=True):
            jpegs[i, c] = encode_jpeg(images[i, c])
        return jpegs, src_hw
    return images, src_hw


__all__ = [
    "MAX_CONTEXTS",
    "Payload",
    "RenderContext",
    "camera_cache",
    "install_context",
    "release_context",
    "render_by_city",
    "render_shard",
    "vectors_by_city",
]

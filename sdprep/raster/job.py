"""``sdprep rasterize``: samples -> SD tiles + GT masks -> the zarr store, serial, local processes or dask.

The driver :func:`rasterize` loads the samples (through the dataset adapter), reads the alignment
records (:mod:`sdprep.align.io`), builds the manifest and its config hash
(:mod:`sdprep.store.manifest`), creates the store (or reopens it for ``--resume`` after checking
the hash), takes the writer lock and hands out whole shards to an executor
(:mod:`sdprep.raster.executors`). A worker (:mod:`sdprep.raster.worker`; any process, on any
machine that reaches the store: a local folder, a shared file system or object storage) renders its
shard, writes it and sets its ``done`` flags.
Rendering is deterministic, so the bytes do not depend on the worker count or on resumption.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdprep.align.io import read_alignments, skeleton_path
from sdprep.datasets.base import get_adapter
from sdprep.datasets.samples import Sample
from sdprep.errors import InputFileError
from sdprep.raster.config import RasterConfig, RenderJob
from sdprep.raster.executors import Shard, execute
from sdprep.raster.worker import Payload, install_context, release_context, render_shard
from sdprep.records import StoreManifest
from sdprep.store.location import StoreLocation, store_errors
from sdprep.store.manifest import build_manifest, missing_camera_image
from sdprep.store.zarr_store import create_store, open_store, read_done, writer_lock


@dataclass
class RasterSummary:
    """What the run did."""

    store: str
    n_samples: int
    rendered: int
    seconds: float
    bytes_per_sample: float
    empty_gt: int
    n_files: int
    notes: list[str]
    camera_bytes_per_sample: float = 0.0  # the camera cache (cam_image), not in bytes_per_sample

    def lines(self) -> list[str]:
        """The summary ``sdprep rasterize`` prints."""
        rate = self.rendered / self.seconds if self.seconds > 0 else float("nan")
        out = [
            f"store {self.store}: {self.n_samples} samples ({self.rendered} rendered now, "
            f"{self.n_samples - self.rendered} already done)",
            f"{rate:.0f} samples/s, {self.bytes_per_sample / 1024:.1f} KB/sample on disk, "
            f"{self.n_files} files",
            f"empty GT tiles (pose off the HD map): {self.empty_gt}",
        ]
        if self.camera_bytes_per_sample:
            out.append(f"camera cache: {self.camera_bytes_per_sample / 1024:.0f} KB/sample on disk")
        return out + self.notes


def build_payload(job: RenderJob, manifest: StoreManifest) -> tuple[Payload, dict[str, int]]:
    """Every city's GT layers (the dataset's API) and SD layers (the skeleton), and polygons repaired.

    A city without an alignment (``sd_missing_cities``) gets SD layers without geometry.
    """
    from sdprep.align.skeleton import read_skeleton
    from sdprep.raster.layers import sd_layers

    adapter = get_adapter(job.dataset)
    align_dir = None if job.align_dir is None else Path(job.align_dir)
    payload: Payload = {}
    repaired: dict[str, int] = {}
    for city in manifest.cities:
        gt = adapter.gt_layers(Path(job.dataroot), city, job.divider_width_m)
        repaired[city] = gt.repaired_polygons
        record = manifest.alignments.get(city)
        if record is None:
            geometry, classes = np.array([], dtype=object), []
        else:
            skel = read_skeleton(skeleton_path(align_dir, record))
            geometry, classes = skel.ways.geometry, skel.ways.road_class
        sd = sd_layers(geometry, classes, job.sd_channels, job.sd_width_m)
        payload[city] = (gt.layers, sd.layers)
    return payload, repaired


def rasterize(cfg: RasterConfig, progress: Callable[[int], None] | None = None) -> RasterSummary:
    """Build or complete the store of ``cfg``; ``progress`` is called with each shard's sample count."""
    samples = get_adapter(cfg.dataset).load_samples(
        cfg.dataroot, cfg.split, cfg.version, cfg.split_file, cfg.frame_stride
    )
    alignments, sd_missing = read_alignments(cfg.align_dir, (s.city for s in samples), cfg.allow_missing_sd)
    manifest = build_manifest(cfg, samples, alignments, sd_missing)
    store = StoreLocation.parse(cfg.store)
    if store.exists():
        _check_resumable(store, cfg.resume, manifest)
    notes: list[str] = []
    with writer_lock(store) as note:
        if note:
            notes.append(note)
        root = _open_or_create(store, manifest, samples)
        with store_errors(store, "read the done flags of"):
            todo = pending_shards(read_done(root), manifest.shard_size)
        cache = manifest.camera_cache
        job = RenderJob.for_run(
            cfg,
            manifest.config_hash,
            None if cache is None else cache.decode,
            "zstd" if cache is None else cache.storage,
        )
        # The driver builds the layers once through the dataset's API (a bad HD map fails here,
        # before any worker starts) and hands them to the workers, which never import dataset APIs.
        payload, repaired = build_payload(job, manifest)
        notes += _layer_notes(repaired, sd_missing) + _camera_notes(cfg, manifest, samples)
        install_context(job, payload)
        try:
            t_render = time.perf_counter()
            rendered = sum(k for k, _ in execute(cfg, job, payload, todo, progress))
            seconds = time.perf_counter() - t_render
        finally:
            release_context(job)
    return _summary(store, len(samples), rendered, seconds, notes)


def _check_resumable(store: StoreLocation, resume: bool, manifest: StoreManifest) -> None:
    """An existing store is completed only with ``--resume`` and only when written by this config."""
    if not resume:
        raise InputFileError(f"store {store} exists: pass --resume to complete it, or choose another --store")
    old = open_store(store).manifest.config_hash
    if old != manifest.config_hash:
        raise InputFileError(
            f"store {store} was written by another configuration (config hash {old[:12]} vs "
            f"{manifest.config_hash[:12]}): a store is never mixed from two configs; choose a new --store"
        )


def _open_or_create(store: StoreLocation, manifest: StoreManifest, samples: list[Sample]) -> Any:
    """The store's root group, created (per-sample arrays written, nothing done) when it is new."""
    if store.has_group():
        return open_store(store, mode="r+").root
    sd_shape = (len(manifest.sd_channels), *manifest.sd_tile.shape)
    gt_shape = (len(manifest.gt_channels), *manifest.tile.shape)
    return create_store(store, manifest, samples, sd_shape, gt_shape, manifest.shard_size)


def pending_shards(done: NDArray[np.bool_], shard_size: int) -> list[Shard]:
    """The shards (s0, s1) of ``shard_size`` samples with a ``done`` flag still False."""
    n = len(done)
    shards = [(s0, min(s0 + shard_size, n)) for s0 in range(0, n, shard_size)]
    return [(s0, s1) for s0, s1 in shards if not done[s0:s1].all()]


def _layer_notes(repaired: dict[str, int], sd_missing: list[str]) -> list[str]:
    notes = []
    fixed = {c: n for c, n in repaired.items() if n}
    if fixed:
        notes.append(
            "invalid HD polygons repaired with shapely.make_valid, zero-width folds left out "
            "(the devkit drops them): " + ", ".join(f"{c} {n}" for c, n in fixed.items())
        )
    if sd_missing:
        notes.append(f"WARNING: no alignment for {', '.join(sd_missing)}: their SD tiles are empty")
    return notes


def _camera_notes(cfg: RasterConfig, manifest: StoreManifest, samples: list[Sample]) -> list[str]:
    """Why a store of samples with cameras has no camera cache by default (its images are absent)."""
    if cfg.camera_cache is not None or not manifest.camera_channels or manifest.camera_cache is not None:
        return []
    missing = missing_camera_image(cfg.dataroot, samples[0])
    return [
        f"no camera cache: camera image {missing} not found, so the Dataset will decode the images "
        "from the dataroot; put them there and rasterize again (--camera-cache) to store them resized"
    ]


def _summary(store: StoreLocation, n: int, rendered: int, seconds: float, notes: list[str]) -> RasterSummary:
    root = open_store(store).root
    with store_errors(store, "read"):
        empty = int(np.asarray(root["empty_gt"][:]).sum())
    files = store.sizes()
    cam_size = sum(size for name, size in files.items() if name.startswith(("cam_image/", "cam_jpeg/")))
    size = sum(files.values()) - cam_size
    if empty:
        notes.append(f"{empty} samples have an empty GT tile (their pose lies off the HD map)")
    return RasterSummary(store.url, n, rendered, seconds, size / n, empty, len(files), notes, cam_size / n)


# RenderJob and render_shard were importable from here before the split; kept for their callers.
__all__ = ["RasterConfig", "RasterSummary", "RenderJob", "build_payload", "rasterize", "render_shard"]

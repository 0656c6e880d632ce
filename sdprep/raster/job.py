"""``sdprep rasterize``: samples -> SD tiles + GT masks -> the zarr store, serial, local processes or dask.

The driver :func:`rasterize` streams the samples (the dataset adapter's
:class:`~sdprep.core.samples.SampleSource`) twice and never holds them together: once for the
manifest's :class:`~sdprep.core.samples.SampleDigest` (count, cities, camera channels, the
tokens' hash), once into the store's per-sample arrays when it creates the store, a run of chunks
at a time; so its memory does not grow with the split. It reads the alignment records
(:mod:`sdprep.align.io`), builds the manifest and its config hash (:mod:`sdprep.raster.manifest`),
creates the store (or reopens it for ``--resume`` after checking the hash), takes the writer lock
and hands out whole shards to an executor (:mod:`sdprep.raster.executors`); the workers read each
shard's poses and cities from the store. A worker (:mod:`sdprep.raster.worker`; any process, on any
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
from sdprep.align.skeleton import read_skeleton
from sdprep.core.arrays import EMPTY_GT
from sdprep.core.layers import sd_layers
from sdprep.core.memory import release_freed_memory
from sdprep.core.samples import Sample, SampleDigest, SampleSource
from sdprep.datasets.base import get_adapter
from sdprep.errors import InputFileError, StoreAccessError
from sdprep.raster.config import RasterConfig, RenderJob
from sdprep.raster.executors import Shard, execute
from sdprep.raster.manifest import build_manifest, config_differences, missing_camera_image
from sdprep.raster.vectors import WayTable
from sdprep.raster.worker import Payload, install_context, release_context, render_shard
from sdprep.records import StoreManifest
from sdprep.store.location import StoreLocation, store_errors
from sdprep.store.zarr_store import amended, create_store, open_store, read_done, writer_lock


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
    polyline_bytes_per_sample: float = 0.0  # the SD polylines (sd_polylines), not in bytes_per_sample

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
        if self.polyline_bytes_per_sample:
            kb = self.polyline_bytes_per_sample / 1024
            out.append(f"SD polylines: {kb:.1f} KB/sample on disk (sd_polylines)")
        if self.camera_bytes_per_sample:
            out.append(f"camera cache: {self.camera_bytes_per_sample / 1024:.0f} KB/sample on disk")
        return out + self.notes


def build_payload(job: RenderJob, manifest: StoreManifest) -> tuple[Payload, dict[str, int]]:
    """Every city's GT layers (the dataset's API) and SD layers (the skeleton), and polygons repaired.

    A city without an alignment (``sd_missing_cities``) gets SD layers without geometry.
    """
    adapter = get_adapter(job.dataset)
    align_dir = None if job.align_dir is None else Path(job.align_dir)
    payload: Payload = {}
    repaired: dict[str, int] = {}
    for city in manifest.cities:
        gt = adapter.gt_layers(Path(job.dataroot), city, job.divider_width_m)
        repaired[city] = gt.repaired_polygons
        record = manifest.alignments.get(city)
        ways = None
        if record is None:
            geometry, classes = np.array([], dtype=object), []
        else:
            skel = read_skeleton(skeleton_path(align_dir, record))
            geometry, classes = skel.ways.geometry, skel.ways.road_class
            if job.sd_vectors:
                w = skel.ways
                ways = WayTable.from_skeleton(geometry, classes, w.osm_id, w.oneway, w.lanes)
        sd = sd_layers(geometry, classes, job.sd_channels, job.sd_width_m)
        payload[city] = (gt.layers, sd.layers, ways)
        release_freed_memory()  # the parse of this city's map, before the next one's (sdprep.core.memory)
    return payload, repaired


def rasterize(cfg: RasterConfig, progress: Callable[[int], None] | None = None) -> RasterSummary:
    """Build or complete the store of ``cfg``; ``progress`` is called with each shard's sample count."""
    source = get_adapter(cfg.dataset).sample_source(
        cfg.dataroot, cfg.split, cfg.version, cfg.split_file, cfg.frame_stride
    )
    digest = SampleDigest.of(source)
    alignments, sd_missing = read_alignments(cfg.align_dir, digest.cities, cfg.allow_missing_sd)
    manifest = build_manifest(cfg, digest, alignments, sd_missing)
    store = StoreLocation.parse(cfg.store)
    if store.exists():
        manifest = _check_resumable(store, cfg.resume, manifest, cfg, digest, alignments, sd_missing)
    notes: list[str] = []
    with writer_lock(store) as note:
        if note:
            notes.append(note)
        root = _open_or_create(store, manifest, source)
        del source  # the dataset's index (its tables) is not needed past here: workers read the store
        try:
            rendered, seconds = _render(cfg, store, manifest, root, sd_missing, digest.first, notes, progress)
        except StoreAccessError as exc:  # the store exists with its manifest: --resume completes it
            raise amended(exc, _incomplete(store)) from exc.__cause__
    return _summary(store, digest.n, rendered, seconds, notes)


def _render(
    cfg: RasterConfig,
    store: StoreLocation,
    manifest: StoreManifest,
    root: Any,
    sd_missing: list[str],
    first: Sample | None,
    notes: list[str],
    progress: Callable[[int], None] | None,
) -> tuple[int, float]:
    """Render the store's shards not done yet; (samples rendered, seconds). Adds the run's notes."""
    with store_errors(store, "read the done flags of"):
        todo = pending_shards(read_done(root), manifest.shard_size)
    cache = manifest.camera_cache
    job = RenderJob.for_run(
        cfg,
        manifest.config_hash,
        None if cache is None else cache.decode,
        "zstd" if cache is None else cache.storage,
        manifest.sd_vectors is not None,
        manifest.camera_fit,
    )
    # The driver builds the layers once through the dataset's API (a bad HD map fails here,
    # before any worker starts) and hands them to the workers, which never import dataset APIs.
    payload, repaired = build_payload(job, manifest)
    notes += _layer_notes(repaired, sd_missing) + _camera_notes(cfg, manifest, first)
    install_context(job, payload)
    try:
        t_render = time.perf_counter()
        rendered = sum(k for k, _ in execute(cfg, job, payload, todo, progress))
        return rendered, time.perf_counter() - t_render
    finally:
        release_context(job)


def _incomplete(store: StoreLocation) -> str:
    """What a run stopped by a storage failure leaves, and how to finish it (docs/scale.md)."""
    back = "the endpoint is back" if store.remote else "the store is writable again"
    return (
        f"the store is incomplete (finished shards are kept): once {back}, run the same command "
        "with --resume to finish it"
    )


def _check_resumable(
    store: StoreLocation,
    resume: bool,
    manifest: StoreManifest,
    cfg: RasterConfig,
    digest: SampleDigest,
    alignments: Any,
    sd_missing: list[str],
) -> StoreManifest:
    """An existing store is completed only with ``--resume`` and only when written by this config.

    Returns the manifest to complete it with: ``manifest``, or for a store of schema version 1 the
    manifest that version held for the same configuration (no polylines, the first axis wording).
    """
    if not resume:
        raise InputFileError(f"store {store} exists: pass --resume to complete it, or choose another --store")
    found = open_store(store).manifest
    old = found.config_hash
    if found.schema_version == 1:
        manifest = build_manifest(cfg, digest, alignments, sd_missing, like=found)
    if old != manifest.config_hash:
        differs = "; ".join(config_differences(found, manifest))
        raise InputFileError(
            f"store {store} was written by another configuration (the store's vs this run's: {differs}; "
            f"config hash {old[:12]} vs {manifest.config_hash[:12]}): a store is never mixed from two "
            "configs; rasterize again as it was written, or choose a new --store"
        )
    return manifest


def _open_or_create(store: StoreLocation, manifest: StoreManifest, samples: SampleSource) -> Any:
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


def _camera_notes(cfg: RasterConfig, manifest: StoreManifest, first: Sample | None) -> list[str]:
    """Why a store of samples with cameras has no camera cache by default (its images are absent)."""
    if cfg.camera_cache is not None or not manifest.camera_channels or manifest.camera_cache is not None:
        return []
    if first is None:
        return []
    missing = missing_camera_image(cfg.dataroot, first)
    return [
        f"no camera cache: camera image {missing} not found, so the Dataset will decode the images "
        "from the dataroot; put them there and rasterize again (--camera-cache) to store them resized"
    ]


def _summary(store: StoreLocation, n: int, rendered: int, seconds: float, notes: list[str]) -> RasterSummary:
    root = open_store(store).root
    with store_errors(store, "read"):
        empty = int(np.asarray(root[EMPTY_GT][:]).sum())
    files = store.sizes()
    cam_size = sum(size for name, size in files.items() if name.startswith(("cam_image/", "cam_jpeg/")))
    vec_size = sum(size for name, size in files.items() if name.startswith("sd_polylines/"))
    size = sum(files.values()) - cam_size - vec_size
    if empty:
        notes.append(f"{empty} samples have an empty GT tile (their pose lies off the HD map)")
    return RasterSummary(
        store.url, n, rendered, seconds, size / n, empty, len(files), notes, cam_size / n, vec_size / n
    )


# RenderJob and render_shard were importable from here before the split; kept for their callers.
__all__ = ["RasterConfig", "RasterSummary", "RenderJob", "build_payload", "rasterize", "render_shard"]

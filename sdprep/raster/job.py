"""``sdprep rasterize``: samples -> SD tiles + GT masks -> the zarr store, serial, local processes or dask.

The driver loads the samples (the datasets' own APIs), builds the manifest and its config hash,
creates the store (or reopens it for ``--resume`` after checking the hash), takes the writer lock
and hands out whole shards. A worker (any process, any machine with the store on a shared file
system) builds each city's layers once, renders its shard, writes it and sets its ``done`` flags.
Rendering is deterministic, so the bytes do not depend on the worker count or on resumption.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import importlib
import json
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from sdprep import __version__
from sdprep.datasets.samples import Sample
from sdprep.errors import ConfigError, InputFileError
from sdprep.frames.tile import TileSpec
from sdprep.osm.classes import ROAD_CLASSES
from sdprep.schema import validate

AXIS_CONVENTION = (
    "ego frame x forward, y left; column j covers x in [x_min + j res, x_min + (j+1) res) "
    "(columns grow forward), row i covers y in [y_min + i res, y_min + (i+1) res) (rows grow "
    "to the left); pixel centres at half-integers (SPEC section 3)"
)
SD_CLASS_CHANNELS = tuple(dict.fromkeys(ROAD_CLASSES.values()))


@dataclass(frozen=True)
class RasterConfig:
    """One ``sdprep rasterize`` run; defaults are the paper's tile and the devkit's 2 px dividers."""

    dataset: Literal["nuscenes", "av2"]
    dataroot: Path
    align_dir: Path | None
    store: Path
    version: str | None = "v1.0-mini"
    split: str = "mini_train"
    split_file: Path | None = None
    tile: TileSpec = field(default_factory=TileSpec)
    sd_channels: tuple[str, ...] = ("road",)
    sd_width_m: float = 2.0
    divider_width_m: float = 2.0
    sd_margin_px: int = 0
    shard_size: int = 64
    frame_stride: int = 1
    allow_missing_sd: bool = False
    workers: int = 1
    scheduler: str | None = None
    resume: bool = False

    def __post_init__(self) -> None:
        bad = [c for c in self.sd_channels if c != "road" and c not in SD_CLASS_CHANNELS]
        if bad or not self.sd_channels:
            raise ConfigError(
                f"unknown SD channel(s) {bad}; use 'road' or classes {', '.join(SD_CLASS_CHANNELS)}"
            )
        if self.sd_width_m <= 0 or self.divider_width_m <= 0:
            raise ConfigError("line widths must be > 0 m")
        if self.shard_size < 1 or self.workers < 1 or self.frame_stride < 1 or self.sd_margin_px < 0:
            raise ConfigError("shard size, workers and frame stride must be >= 1 and the SD margin >= 0")


@dataclass(frozen=True)
class RenderJob:
    """What a worker needs to render shards (picklable, no open handles)."""

    dataset: str
    dataroot: str
    align_dir: str | None
    store: str
    tile: TileSpec
    sd_channels: tuple[str, ...]
    sd_width_m: float
    divider_width_m: float
    sd_margin_px: int
    config_hash: str


@dataclass
class RasterSummary:
    """What the run did."""

    store: Path
    n_samples: int
    rendered: int
    seconds: float
    bytes_per_sample: float
    empty_gt: int
    n_files: int
    notes: list[str]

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
        return out + self.notes


def _gt_channels(dataset: str) -> tuple[str, ...]:
    from sdprep.raster.layers import AV2_GT, NUSCENES_GT

    return NUSCENES_GT if dataset == "nuscenes" else AV2_GT


def load_samples(cfg: RasterConfig) -> list[Sample]:
    """The split's samples through the dataset adapter."""
    if cfg.dataset == "nuscenes":
        from sdprep.datasets import nuscenes

        return nuscenes.load_samples(cfg.dataroot, cfg.version or "v1.0-mini", cfg.split, cfg.split_file)
    from sdprep.datasets import av2

    return av2.load_samples(cfg.dataroot, cfg.split, cfg.frame_stride)


def load_alignments(
    align_dir: Path | None, cities: Iterable[str], allow_missing: bool = False
) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """The alignment record of every city, validated, with its skeleton present; and the cities without one.

    A city without a record is an error unless ``allow_missing`` (its SD tiles are then empty, and the
    manifest lists it under ``sd_missing_cities``).
    """
    out: dict[str, dict[str, Any]] = {}
    missing: list[str] = []
    for city in sorted(set(cities)):
        path = Path(align_dir or ".") / "alignment" / f"{city}.json"
        if align_dir is None or not path.is_file():
            if allow_missing:
                missing.append(city)
                continue
            raise InputFileError(
                f"{path} not found: run `sdprep align --city {city} ... --out {align_dir}` first "
                "(or pass --allow-missing-sd to write empty SD tiles for that city)"
            )
        rec = json.loads(path.read_text())
        validate("alignment", rec, source=str(path))
        if not (Path(align_dir) / rec["skeleton"]).is_file():
            raise InputFileError(
                f"{Path(align_dir) / rec['skeleton']} (the road skeleton of {city}) is missing: "
                "run `sdprep align` again"
            )
        out[city] = rec
    return out, missing


def build_manifest(
    cfg: RasterConfig, samples: list[Sample], alignments: dict[str, dict[str, Any]], sd_missing: list[str]
) -> dict[str, Any]:
    """The store manifest (schema ``store``), its config hash over everything that shapes the bytes."""
    cams = list(dict.fromkeys(c.channel for s in samples for c in s.cameras))
    t = cfg.tile
    split_file = None
    if cfg.split_file is not None:
        split_file = {
            "file": str(cfg.split_file),
            "sha256": hashlib.sha256(Path(cfg.split_file).read_bytes()).hexdigest(),
        }
    manifest: dict[str, Any] = {
        "schema_version": 1,
        "sdprep_version": __version__,
        "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "dataset": cfg.dataset,
        "version": cfg.version if cfg.dataset == "nuscenes" else None,
        "split": cfg.split,
        "split_file": split_file,
        "n_samples": len(samples),
        "tile_range_m": {"x_min": t.x_min_m, "x_max": t.x_max_m, "y_min": t.y_min_m, "y_max": t.y_max_m},
        "resolution_m_per_px": t.res_m_per_px,
        "axis_convention": AXIS_CONVENTION,
        "sd_channels": list(cfg.sd_channels),
        "gt_channels": list(_gt_channels(cfg.dataset)),
        "sd_margin_px": cfg.sd_margin_px,
        "line_widths_m": {"sd": cfg.sd_width_m, "gt_lines": cfg.divider_width_m},
        "osm_class_table": dict(ROAD_CLASSES),
        "alignments": alignments,
        "sd_missing_cities": sd_missing,
        "camera_channels": cams,
        "shard_size": cfg.shard_size,
        "frame_stride": cfg.frame_stride,
        "config_hash": "0" * 64,
        "sources": {
            "dataroot": str(Path(cfg.dataroot).resolve()),
            "align_dir": None if cfg.align_dir is None else str(Path(cfg.align_dir).resolve()),
        },
    }
    hashed = {
        k: v for k, v in manifest.items() if k not in ("created", "sdprep_version", "config_hash", "sources")
    }
    hashed["alignments"] = {
        c: {k: v for k, v in r.items() if k not in ("created", "sdprep_version")}
        for c, r in alignments.items()
    }
    hashed["samples"] = hashlib.sha256("\n".join(s.token for s in samples).encode()).hexdigest()
    manifest["config_hash"] = hashlib.sha256(json.dumps(hashed, sort_keys=True).encode()).hexdigest()
    return manifest


# ---- worker side ---------------------------------------------------------------------------------

_CONTEXTS: dict[str, Any] = {}


Payload = dict[str, tuple[list[Any], list[Any]]]  # city -> (GT layers, SD layers), picklable


def build_payload(job: RenderJob, manifest: dict[str, Any]) -> tuple[Payload, dict[str, int]]:
    """Every city's GT layers (the dataset's API) and SD layers (the skeleton), and polygons repaired."""
    from sdprep.align.skeleton import read_skeleton
    from sdprep.raster.layers import av2_gt_layers, nuscenes_gt_layers, sd_layers

    payload: Payload = {}
    repaired: dict[str, int] = {}
    for city in sorted([*manifest["alignments"], *manifest.get("sd_missing_cities", [])]):
        if job.dataset == "nuscenes":
            gt = nuscenes_gt_layers(Path(job.dataroot), city, job.divider_width_m)
        else:
            gt = av2_gt_layers(Path(job.dataroot), city, job.divider_width_m)
        repaired[city] = gt.repaired_polygons
        rec = manifest["alignments"].get(city)
        if rec is None:
            geometry, classes = np.array([], dtype=object), []
        else:
            skel = read_skeleton(Path(job.align_dir or ".") / rec["skeleton"])
            geometry, classes = skel.ways.geometry, skel.ways.road_class
        sd = sd_layers(geometry, classes, job.sd_channels, job.sd_width_m)
        payload[city] = (gt.layers, sd.layers)
    return payload, repaired


class _Context:
    """A worker's open store and per-city rasterizers (built once per process)."""

    def __init__(self, job: RenderJob, payload: Payload) -> None:
        import zarr

        from sdprep.raster.tiles import TileRasterizer

        self.root: Any = zarr.open_group(job.store, mode="r+", zarr_format=3)
        sd_tile = job.tile.with_margin(job.sd_margin_px)
        self.gt = {city: TileRasterizer(job.tile, gt) for city, (gt, _) in payload.items()}
        self.sd = {city: TileRasterizer(sd_tile, sd) for city, (_, sd) in payload.items()}


def _init_worker(job: RenderJob, payload: Payload) -> None:
    _CONTEXTS[job.config_hash] = _Context(job, payload)


def render_shard(job: RenderJob, s0: int, s1: int, payload: Payload | None = None) -> tuple[int, int]:
    """Render samples s0 .. s1 (one shard) into the store; returns (samples, empty GT tiles).

    The process's context comes from its initializer (local pool), the driver (serial), or is built
    from ``payload`` on first use (dask).
    """
    from sdprep.store.zarr_store import write_shard

    ctx = _CONTEXTS.get(job.config_hash)
    if ctx is None:
        if payload is None:
            raise RuntimeError("render_shard: no context in this process and no payload to build one")
        ctx = _CONTEXTS[job.config_hash] = _Context(job, payload)
    poses = ctx.root["pose"][s0:s1]
    cities = ctx.root["city"][s0:s1]
    sd = np.stack([ctx.sd[str(c)].render(tuple(p)) for p, c in zip(poses, cities, strict=True)])
    gt = np.stack([ctx.gt[str(c)].render(tuple(p)) for p, c in zip(poses, cities, strict=True)])
    empty = np.asarray(~gt.reshape(len(gt), -1).any(axis=1), dtype=bool)
    write_shard(ctx.root, s0, sd, gt, empty)
    return s1 - s0, int(empty.sum())


# ---- driver --------------------------------------------------------------------------------------


def rasterize(cfg: RasterConfig, progress: Callable[[int], None] | None = None) -> RasterSummary:
    """Build or complete the store of ``cfg``; ``progress`` is called with each shard's sample count."""
    from sdprep.store.zarr_store import create_store, open_store, read_done, writer_lock

    samples = load_samples(cfg)
    alignments, sd_missing = load_alignments(cfg.align_dir, (s.city for s in samples), cfg.allow_missing_sd)
    manifest = build_manifest(cfg, samples, alignments, sd_missing)
    store = Path(cfg.store)
    notes: list[str] = []
    if store.exists():
        if not cfg.resume:
            raise InputFileError(
                f"store {store} exists: pass --resume to complete it, or choose another --store"
            )
        root = open_store(store, mode="r+")
        old = root.attrs["sdprep"]["config_hash"]
        if old != manifest["config_hash"]:
            raise InputFileError(
                f"store {store} was written by another configuration (config hash {old[:12]} vs "
                f"{manifest['config_hash'][:12]}): a store is never mixed from two configs; "
                "choose a new --store"
            )
    sd_shape = (
        len(cfg.sd_channels),
        cfg.tile.height_px + 2 * cfg.sd_margin_px,
        cfg.tile.width_px + 2 * cfg.sd_margin_px,
    )
    gt_shape = (len(manifest["gt_channels"]), *cfg.tile.shape)
    with writer_lock(store) as note:
        if note:
            notes.append(note)
        if not (store / "zarr.json").exists():
            root = create_store(store, manifest, samples, sd_shape, gt_shape, cfg.shard_size)
        else:
            root = open_store(store, mode="r+")
        done = read_done(root)
        n = len(samples)
        todo = [
            (s0, min(s0 + cfg.shard_size, n))
            for s0 in range(0, n, cfg.shard_size)
            if not done[s0 : min(s0 + cfg.shard_size, n)].all()
        ]
        job = RenderJob(
            cfg.dataset,
            str(cfg.dataroot),
            None if cfg.align_dir is None else str(cfg.align_dir),
            str(store),
            cfg.tile,
            cfg.sd_channels,
            cfg.sd_width_m,
            cfg.divider_width_m,
            cfg.sd_margin_px,
            manifest["config_hash"],
        )
        # The driver builds the layers once through the dataset's API (a bad HD map fails here,
        # before any worker starts) and hands them to the workers, which never import dataset APIs.
        payload, repaired_all = build_payload(job, manifest)
        _CONTEXTS[job.config_hash] = _Context(job, payload)
        repaired = {c: n for c, n in repaired_all.items() if n}
        if repaired:
            notes.append(
                "invalid HD polygons repaired with shapely.make_valid (the devkit drops them): "
                + ", ".join(f"{c} {n}" for c, n in repaired.items())
            )
        if sd_missing:
            notes.append(f"WARNING: no alignment for {', '.join(sd_missing)}: their SD tiles are empty")
        t_render = time.perf_counter()
        rendered = sum(k for k, _ in _execute(cfg, job, payload, todo, progress))
        seconds = time.perf_counter() - t_render
    root = open_store(store)
    empty = int(np.asarray(root["empty_gt"][:]).sum())
    files = [p for p in store.rglob("*") if p.is_file()]
    size = sum(p.stat().st_size for p in files)
    if empty:
        notes.append(f"{empty} samples have an empty GT tile (their pose lies off the HD map)")
    return RasterSummary(store, n, rendered, seconds, size / n, empty, len(files), notes)


def _execute(
    cfg: RasterConfig,
    job: RenderJob,
    payload: Payload,
    todo: list[tuple[int, int]],
    progress: Callable[[int], None] | None,
) -> Iterable[tuple[int, int]]:
    def report(res: tuple[int, int]) -> tuple[int, int]:
        if progress is not None:
            progress(res[0])
        return res

    if cfg.scheduler is not None:
        try:
            distributed: Any = importlib.import_module("distributed")
        except ImportError as exc:
            raise ConfigError(
                "--scheduler needs dask.distributed: pip install 'sdprep[distributed]'"
            ) from exc
        try:
            client = distributed.Client(cfg.scheduler, timeout=30)
        except OSError as exc:
            raise InputFileError(f"no dask scheduler at {cfg.scheduler} ({exc})") from exc
        try:
            shared = client.scatter(payload, broadcast=True)
            futures = [client.submit(render_shard, job, s0, s1, shared, pure=False) for s0, s1 in todo]
            return [report(f.result()) for f in distributed.as_completed(futures)]
        finally:
            client.close()
    if cfg.workers > 1 and len(todo) > 1:
        return _local_pool(cfg.workers, job, payload, todo, report)
    return [report(render_shard(job, s0, s1)) for s0, s1 in todo]


def _local_pool(
    workers: int,
    job: RenderJob,
    payload: Payload,
    todo: list[tuple[int, int]],
    report: Callable[[tuple[int, int]], tuple[int, int]],
) -> list[tuple[int, int]]:
    """``workers`` processes in all: the driver renders too while ``workers - 1`` spawned helpers start.

    Helpers get the layers once (initializer) and are kept two shards busy each; whenever they are,
    the driver renders the next shard itself, so start-up costs no idle core.
    """
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

    results: list[tuple[int, int]] = []
    queue = list(todo)
    pending: set[Future[tuple[int, int]]] = set()
    # spawn: zarr runs an event-loop thread, which a fork would copy mid-flight
    with ProcessPoolExecutor(
        max_workers=workers - 1,
        mp_context=mp.get_context("spawn"),
        initializer=_init_worker,
        initargs=(job, payload),
    ) as pool:
        while queue or pending:
            while queue and len(pending) < 2 * (workers - 1):
                s0, s1 = queue.pop()
                pending.add(pool.submit(render_shard, job, s0, s1))
            if queue:
                s0, s1 = queue.pop(0)
                results.append(report(render_shard(job, s0, s1)))
            finished, pending = wait(pending, timeout=0 if queue else None, return_when=FIRST_COMPLETED)
            results.extend(report(f.result()) for f in finished)
    return results


__all__ = ["RasterConfig", "RasterSummary", "rasterize", "render_shard"]

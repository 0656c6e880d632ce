"""Benchmark: sdprep rasterize against the nuScenes devkit, measured in one run (make bench).

World: a generated city-sized boston-seaport map (3 x 2 districts, 2.7 km x 1.4 km, the size of the
real map's core) with 40 scenes of 50 keyframes (v1.0-trainval scene names). Reports:
- GT only, per sample, four layers: sdprep's TileRasterizer vs NuScenesMap.get_map_mask on the same
  patches (the devkit scans every record per call), and the ratio;
- the two tile renderers (sdprep.raster.tiles): vector (the default, per tile) and city raster
  (drawn once per city, cut by warpAffine): CPU ms per tile and IoU against the devkit;
- the GT chunk codecs (bytes, encode and decode CPU per sample) on this world's tiles;
- where one sample's time goes in a worker (GT, SD, empty flags, compression + shard write), per shard;
- the per-sample cost on one core: serial rasterize runs of 20 and 40 scenes (best of three each),
  (t_40 - t_20) / (n_40 - n_20), so that start-up cancels;
- end to end (samples -> SD + GT -> sharded zarr store) with 1 and 2 worker processes: samples/s
  over the whole run and over the rendering phase, bytes/sample, files, peak RSS.
"""

from __future__ import annotations

import json
import os
import resource
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from sdprep.align import AlignConfig
    from sdprep.synthetic import World

VERSION = "v1.0-trainval"
SPLIT = "train"


def main() -> None:
    """Build the world, time both GT paths and the store, print the table."""
    from sdprep.synthetic import Misalignment, WorldConfig
    from sdprep.synthetic.prepare import build_and_prepare, world_align_config

    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        city_sized = WorldConfig(
            seed=1,
            n_scenes=40,
            keyframes_per_scene=50,
            version=VERSION,
            blocks=(3, 2),
            origin_m=(100.0, 100.0),
            image_width_px=64,
            misalignment=Misalignment(3.0, -2.0, 0.2),
        )
        world, _ = build_and_prepare(city_sized, Path(tmp), ())  # aligned: the stores are timed below
        align = world_align_config(world, Path(tmp))  # what build_and_prepare aligned with
        print(
            f"world: {world.truth['n_samples']} keyframes, {len(world.truth['roads'])} roads, built, aligned "
            f"in {time.perf_counter() - t:.0f} s"
        )
        print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
        gt_only(world)
        renderers(world)
        codecs(world)
        breakdown(world, align, Path(tmp))
        per_sample_cost(world, align, Path(tmp))
        end_to_end(align, Path(tmp))
    me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(f"peak RSS: this process {me:.0f} MB, largest worker {kids:.0f} MB")


def gt_only(world: World) -> None:
    """GT masks per sample: sdprep's TileRasterizer on every sample, the devkit's on about 150."""
    from nuscenes.map_expansion.map_api import NuScenesMap

    from sdprep.datasets import get_adapter
    from sdprep.frames import TileSpec
    from sdprep.raster.tiles import TileRasterizer

    adapter = get_adapter("nuscenes")
    samples = adapter.load_samples(world.dataroot, SPLIT, VERSION, None, 1)
    tile = TileSpec()
    nmap = NuScenesMap(dataroot=str(world.dataroot), map_name=world.city)
    layers = ["lane", "road_segment", "lane_divider", "road_divider"]
    print(f"HD map records: {sum(len(getattr(nmap, k)) for k in layers)} in the four layers")
    ours = TileRasterizer(tile, adapter.gt_layers(world.dataroot, world.city, 2.0).layers)
    poses = np.array([s.pose for s in samples])
    t = time.perf_counter()
    for s0 in range(0, len(poses), 64):  # a shard at a time, as a worker renders
        ours.render_many(poses[s0 : s0 + 64])
    ours_ms = (time.perf_counter() - t) / len(samples) * 1000
    sub = samples[:: max(1, len(samples) // 150)]
    failures = 0
    t = time.perf_counter()
    for s in sub:
        patch, angle = tile.devkit_patch(np.array(s.pose))
        try:
            nmap.get_map_mask(patch, angle, layers, canvas_size=tile.shape)
        except TypeError:
            failures += 1
    dev_ms = (time.perf_counter() - t) / len(sub) * 1000
    print(
        f"GT only, per sample: sdprep {ours_ms:.2f} ms ({len(samples)} samples), devkit get_map_mask "
        f"{dev_ms:.1f} ms ({len(sub)} samples, {failures} raised TypeError): {dev_ms / ours_ms:.0f}x"
    )


def renderers(world: World) -> None:
    """VectorRasterizer vs CityRasterizer: CPU ms per GT tile, and IoU against the devkit."""
    from nuscenes.map_expansion.map_api import NuScenesMap

    from sdprep.datasets import get_adapter
    from sdprep.frames import TileSpec
    from sdprep.raster.tiles import CityRasterizer, VectorRasterizer

    samples = get_adapter("nuscenes").load_samples(world.dataroot, SPLIT, VERSION, None, 1)
    tile = TileSpec()
    layers = get_adapter("nuscenes").gt_layers(world.dataroot, world.city, 2.0).layers
    nmap = NuScenesMap(dataroot=str(world.dataroot), map_name=world.city)
    reference = []
    for s in samples[:: max(1, len(samples) // 150)]:
        patch, angle = tile.devkit_patch(np.array(s.pose))
        try:
            dev = nmap.get_map_mask(patch, angle, ["lane", "road_segment"], canvas_size=tile.shape)
        except TypeError:
            continue
        reference.append((s.pose, dev.astype(bool)))
    print(
        f"{'GT renderer':<14}{'build s':>9}{'ms/tile':>9}{'IoU lane':>10}{'IoU road':>10}"
        f"{'min/tile':>10}{'MB':>6}"
    )
    for name, make in (("vector", VectorRasterizer), ("city raster", CityRasterizer)):
        t = time.process_time()
        r = make(tile, layers)
        build = time.process_time() - t
        poses = np.array([s.pose for s in samples])
        t = time.process_time()
        for s0 in range(0, len(poses), 64):
            r.render_many(poses[s0 : s0 + 64])
        ms = (time.process_time() - t) / len(samples) * 1e3
        inter, union, per = np.zeros(2), np.zeros(2), []
        for pose, dev in reference:
            ours = r.render(pose)[:2].astype(bool)
            i, u = (ours & dev).reshape(2, -1).sum(1), (ours | dev).reshape(2, -1).sum(1)
            inter, union = inter + i, union + u
            per += [a / b for a, b, d in zip(i, u, dev.reshape(2, -1).sum(1), strict=True) if d > 500]
        mb = getattr(r, "raster", np.zeros(0)).nbytes / 1e6
        iou = inter / union
        print(f"{name:<14}{build:>9.2f}{ms:>9.3f}{iou[0]:>10.4f}{iou[1]:>10.4f}{min(per):>10.4f}{mb:>6.0f}")


def codecs(world: World) -> None:
    """Tile chunk codecs on this world's tiles (SD + GT of 320 samples, chunks of 8): CPU per sample."""
    import numcodecs

    from sdprep.datasets import get_adapter
    from sdprep.frames import TileSpec
    from sdprep.raster.tiles import TileRasterizer

    adapter = get_adapter("nuscenes")
    samples = adapter.load_samples(world.dataroot, SPLIT, VERSION, None, 1)[:320]
    poses = np.array([s.pose for s in samples])
    layers = adapter.gt_layers(world.dataroot, world.city, 2.0).layers
    gt = TileRasterizer(TileSpec(), layers).render_many(poses)
    chunks = [np.ascontiguousarray(gt[i : i + 8]) for i in range(0, len(gt), 8)]
    n = len(gt)
    options = [
        ("Blosc zstd 5, no shuffle (before)", numcodecs.Blosc("zstd", 5, numcodecs.Blosc.NOSHUFFLE)),
        ("Blosc zstd 2, no shuffle", numcodecs.Blosc("zstd", 2, numcodecs.Blosc.NOSHUFFLE)),
        ("zstd 1", numcodecs.Zstd(1)),
        ("zstd 3 (chosen)", numcodecs.Zstd(3)),
        ("zstd 5", numcodecs.Zstd(5)),
        ("Blosc lz4, no shuffle", numcodecs.Blosc("lz4", 5, numcodecs.Blosc.NOSHUFFLE)),
    ]
    print(f"{'GT chunk codec (4 channels)':<36}{'B/sample':>10}{'encode ms':>11}{'decode ms':>11}")
    for name, codec in options:
        enc, dec = [], []
        for _ in range(3):  # best of three: the machine is shared
            t = time.process_time()
            encoded = [codec.encode(c) for c in chunks]
            enc.append(time.process_time() - t)
            t = time.process_time()
            for e in encoded:
                codec.decode(e)
            dec.append(time.process_time() - t)
        size = sum(len(e) for e in encoded) / n
        print(f"{name:<36}{size:>10.0f}{min(enc) / n * 1e3:>11.3f}{min(dec) / n * 1e3:>11.3f}")


def breakdown(world: World, align: AlignConfig, tmp: Path) -> None:
    """One worker's time per sample by part, over the store's shards (CPU time, one process)."""
    from sdprep.align.io import read_alignments
    from sdprep.datasets import get_adapter
    from sdprep.raster import RasterConfig
    from sdprep.raster.config import RenderJob
    from sdprep.raster.job import build_payload
    from sdprep.raster.manifest import build_manifest
    from sdprep.raster.worker import RenderContext, render_by_city
    from sdprep.store.location import StoreLocation
    from sdprep.store.zarr_store import create_store

    adapter_samples = get_adapter("nuscenes")
    cfg = RasterConfig(
        dataset="nuscenes",
        dataroot=world.dataroot,
        version=VERSION,
        split=SPLIT,
        align_dir=align.out,
        store=tmp / "breakdown.zarr",
    )
    t = time.process_time()
    samples = adapter_samples.load_samples(cfg.dataroot, SPLIT, VERSION, None, 1)
    t_samples = time.process_time() - t
    alignments, missing = read_alignments(cfg.align_dir, (s.city for s in samples), False)
    manifest = build_manifest(cfg, samples, alignments, missing)
    create_store(
        StoreLocation.parse(cfg.store),
        manifest,
        samples,
        (1, *manifest.sd_tile.shape),
        (4, *manifest.tile.shape),
        64,
    )
    job = RenderJob.for_run(cfg, manifest.config_hash, None)
    payload, _ = build_payload(job, manifest)
    ctx = RenderContext(job, payload)  # what render_shard does, part by part
    parts = dict.fromkeys(("read pose/city", "SD", "GT", "empty", "compress + write"), 0.0)
    n = len(samples)
    for s0 in range(0, n, 64):
        s1 = min(s0 + 64, n)
        t0 = time.process_time()
        poses, cities = ctx.poses_and_cities(s0, s1)
        t1 = time.process_time()
        sd_a = render_by_city(ctx.sd, poses, cities)
        t2 = time.process_time()
        gt_a = render_by_city(ctx.gt, poses, cities)
        t3 = time.process_time()
        empty = np.asarray(~gt_a.reshape(len(gt_a), -1).any(axis=1), dtype=bool)
        t4 = time.process_time()
        ctx.writer.write(s0, sd_a, gt_a, empty)
        t5 = time.process_time()
        for k, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4), strict=True):
            parts[k] += dt
    total = sum(parts.values())
    print(
        f"per sample in a worker (CPU ms, {n} samples): "
        + ", ".join(f"{k} {v / n * 1e3:.3f}" for k, v in parts.items())
        + f"; total {total / n * 1e3:.3f}; driver: load_samples {t_samples / n * 1e3:.3f}"
    )


def per_sample_cost(world: World, align: AlignConfig, tmp: Path, repeats: int = 3) -> None:
    """(t_b - t_a) / (n_b - n_a) of serial rasterize runs of half and all scenes, without camera cache.

    Each size runs ``repeats`` times and keeps its fastest run: a run's start-up (the HD map's JSON,
    the STRtrees) varies by seconds on a shared machine, as much as the difference itself.
    """
    from sdprep.raster import RasterConfig, rasterize

    scenes = sorted(world.truth["scenes"])
    runs = []
    for k in (len(scenes) // 2, len(scenes)):
        split_file = tmp / f"scenes_{k}.json"
        split_file.write_text(json.dumps({"part": scenes[:k]}))
        best: tuple[int, float, float] | None = None
        for r in range(repeats):
            store = tmp / f"cost_{k}_{r}.zarr"
            cfg = RasterConfig(
                dataset="nuscenes",
                dataroot=world.dataroot,
                version=VERSION,
                split="part",
                split_file=split_file,
                align_dir=align.out,
                store=store,
                workers=1,
                camera_cache=False,  # tables, GT, SD, compression, write: the per-sample cost
            )
            t = time.perf_counter()
            summary = rasterize(cfg)
            run = (summary.n_samples, time.perf_counter() - t, summary.seconds)
            best = run if best is None else (run[0], min(best[1], run[1]), min(best[2], run[2]))
        assert best is not None
        runs.append(best)
    (na, ta, ra), (nb, tb, rb) = runs
    print(
        f"per-sample cost, one core (serial runs of {na} and {nb} samples, best of {repeats}): "
        f"{(tb - ta) / (nb - na) * 1e3:.2f} ms whole run, {(rb - ra) / (nb - na) * 1e3:.2f} ms render phase"
    )


def end_to_end(align: AlignConfig, tmp: Path) -> None:
    """The split from ``align``'s folder into a store with 1 and then 2 worker processes."""
    from sdprep.pipeline import rasterize_splits

    print(
        f"{'end to end':<22}{'samples':>8}{'total s':>9}{'samples/s':>11}{'render s':>10}{'render/s':>10}"
        f"{'KB/sample':>11}{'files':>7}"
    )
    for workers in (1, 2):
        t = time.perf_counter()
        (summary,) = rasterize_splits(
            align, [SPLIT], tmp / f"w{workers}", version=VERSION, workers=workers, shard_size=64
        ).values()
        total = time.perf_counter() - t
        n = summary.n_samples
        print(
            f"{f'--workers {workers}':<22}{n:>8}{total:>9.1f}{n / total:>11.0f}{summary.seconds:>10.1f}"
            f"{n / summary.seconds:>10.0f}{summary.bytes_per_sample / 1024:>11.1f}{summary.n_files:>7}"
        )


if __name__ == "__main__":
    main()

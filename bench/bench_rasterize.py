"""Benchmark: sdprep rasterize against the nuScenes devkit, measured in one run (make bench).

World: a generated city-sized boston-seaport map (3 x 2 districts, 2.7 km x 1.4 km, the size of the
real map's core) with 40 scenes of 50 keyframes (v1.0-trainval scene names). Reports:
- GT only, per sample, four layers: sdprep's TileRasterizer vs NuScenesMap.get_map_mask on the same
  patches (the devkit scans every record per call), and the ratio;
- end to end (samples -> SD + GT -> sharded zarr store) with 1 and 2 worker processes: samples/s
  over the whole run and over the rendering phase, bytes/sample, files, peak RSS.
"""

from __future__ import annotations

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
    from sdprep.pipeline import build_and_prepare, world_align_config
    from sdprep.synthetic import Misalignment, WorldConfig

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
        gt_only(world)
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
    t = time.perf_counter()
    for s in samples:
        ours.render(s.pose)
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

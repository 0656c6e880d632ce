"""Benchmark: the camera cache at the real size, how it decodes and how it stores (make bench).

Three tables, all in one process so that the ratios hold on a loaded machine (times are CPU seconds
of this process, ``time.process_time``, so other processes sharing the cores do not count; OpenCV
and Blosc are held to one thread: one core):

1. **decode**: each decode mode of ``sdprep.raster.cameras.read_camera`` (libjpeg-turbo's scaled
   decode through OpenCV, then INTER_AREA to 128 x 352, or for ``scaled`` INTER_LINEAR to twice
   that and a 2 x 2 INTER_AREA) on the real nuScenes keyframe of
   ``../shared/data/nuscenes-cameras`` (six 1600 x 900 JPEGs; ``--cameras DIR`` for another folder
   of JPEGs): ms per sample of six images (median of interleaved rounds), mean / max absolute
   grey-level difference to the reference (full decode + INTER_AREA). Without that folder it says
   so and uses the generated world's images instead.
2. **storage**: a generated world with 1600 x 900 cameras (rendered at 400 px and upscaled with
   sensor-like grain) rasterized with the cache stored as raw pixels in zstd and as JPEG q95:
   camera bytes per sample, ``StoreDataset(cameras=True)`` + ``make_loader(batch 8, 2 workers)``
   samples/s (second epoch), and the stored images' difference to the reference; the choice is the
   fewest bytes that keeps >= 250 samples/s. The real keyframe's six images are encoded both ways too.
3. **rasterize**: what the cache costs per sample on one worker (rasterize with it minus without
   it, best of interleaved runs) for each decode / storage pair, against the reference decode of
   the same JPEGs timed here.

docs/model.md holds a run of it.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

TARGET_SAMPLES_PER_S = 250.0
SHARED_CAMERAS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "nuscenes-cameras"


def _one_core() -> None:
    """OpenCV and Blosc on one thread: every time below is one core's."""
    import cv2
    import numcodecs

    cv2.setNumThreads(1)
    numcodecs.blosc.set_nthreads(1)


def _loader_rate(store: Path, **kw: Any) -> float:
    """Samples/s of the second epoch of make_loader(batch 8, 2 workers) over ``store`` with cameras."""
    from sdprep.bev.dataset import StoreDataset
    from sdprep.bev.loader import make_loader

    loader = make_loader(StoreDataset(store, cameras=True, **kw), batch_size=8, num_workers=2)
    loader.set_epoch(0)
    sum(len(b["gt"]) for b in loader)  # epoch 0 starts the workers
    loader.set_epoch(1)
    t = time.perf_counter()
    n = sum(len(b["gt"]) for b in loader)
    return n / (time.perf_counter() - t)


def _batch_cpu_ms(store: Path, rounds: int = 3) -> float:
    """CPU ms per sample of ``StoreDataset.batch`` (cameras, batches of 8) in this process, best of rounds.

    One core's cost of what a loader worker does per sample: 2 workers on 2 idle cores serve about
    2000 / this samples/s, whatever else the machine runs now.
    """
    from sdprep.bev.dataset import StoreDataset

    ds = StoreDataset(store, cameras=True, cache_shards=1)
    n = len(ds)
    best = float("inf")
    for _ in range(rounds):
        ds._cache.clear()
        t = time.process_time()
        for b0 in range(0, n, 8):
            ds.batch(list(range(b0, min(b0 + 8, n))))
        best = min(best, (time.process_time() - t) / n * 1e3)
    return best


def _reference(paths: list[Path]) -> dict[Path, np.ndarray]:
    from sdprep.raster.cameras import read_camera

    return {p: read_camera(p, "full")[0].astype(np.int16) for p in paths}


def decode_table(
    paths: list[Path], rounds: int = 7, best: bool = False
) -> dict[str, tuple[float, float, float, str]]:
    """Per decode mode: (CPU ms per 6 images, mean / max abs grey-level diff to the reference, scale).

    The time is the median of the rounds, or with ``best`` their minimum (as the rasterize runs).
    """
    from sdprep.raster.cameras import decode_factor, image_size, read_camera
    from sdprep.raster.config import CAMERA_DECODES

    ref = _reference(paths)
    modes = list(CAMERA_DECODES)
    times: dict[str, list[float]] = {m: [] for m in modes}
    for _ in range(rounds):  # interleaved: a burst of load hits every mode alike
        for mode in modes:
            t = time.process_time()
            for p in paths:
                read_camera(p, mode)
            times[mode].append((time.process_time() - t) / len(paths) * 6e3)
    out = {}
    for mode in modes:
        diff = np.stack([np.abs(read_camera(p, mode)[0].astype(np.int16) - ref[p]) for p in paths])
        scales = sorted({decode_factor(image_size(p), mode) for p in paths})
        out[mode] = (
            float(np.min(times[mode]) if best else np.median(times[mode])),
            float(diff.mean()),
            float(diff.max()),
            "/".join(f"1/{f}" if f > 1 else "1" for f in scales),
        )
    return out


def _store_diff(store: Path, dataroot: Path, n: int = 16) -> float:
    """Mean abs grey-level difference of the store's cached images (first ``n`` samples) to the reference."""
    from sdprep.bev.dataset import StoreDataset
    from sdprep.store import open_store

    root = open_store(store).root
    paths = [dataroot / str(p) for p in np.asarray(root["cam_path"][:n]).ravel()]
    ref = _reference(paths)
    ds = StoreDataset(store, cameras=True)
    diffs = []
    for i in range(n):
        bgr = ds.sample_cameras(i).images_bgr
        assert bgr is not None
        for c in range(len(bgr)):
            diffs.append(np.abs(bgr[c].astype(np.int16) - ref[paths[i * len(bgr) + c]]).mean())
    return float(np.mean(diffs))


def _camera_bytes(store: Path) -> int:
    return sum(
        p.stat().st_size
        for name in ("cam_image", "cam_jpeg")
        if (store / name).exists()
        for p in (store / name).rglob("*")
        if p.is_file()
    )


def _encoded_bytes(paths: list[Path]) -> dict[str, float]:
    """Bytes per sample of six images resized (scaled decode) and stored each way, without a store."""
    import numcodecs

    from sdprep.raster.cameras import encode_jpeg, read_camera

    images = np.stack([read_camera(p, "scaled")[0] for p in paths])[None]
    blosc = numcodecs.Blosc("zstd", 5, numcodecs.Blosc.NOSHUFFLE)
    per = 6 / len(paths)
    return {
        "zstd": len(blosc.encode(images)) * per,
        "jpeg95": sum(len(encode_jpeg(im)) for im in images[0]) * per,
    }


def _upscale(dataroot: Path, width_px: int, seed: int = 0) -> int:
    """Every camera JPEG under ``dataroot`` resized to ``width_px`` (16:9) with grain; how many."""
    import cv2

    rng = np.random.default_rng(seed)
    paths = sorted(dataroot.glob("samples/CAM_*/*.jpg"))
    for p in paths:
        src = cv2.imread(str(p))
        if src is None:
            raise SystemExit(f"{p}: OpenCV cannot read this camera image of the generated world")
        img = cv2.resize(src, (width_px, width_px * 9 // 16), interpolation=cv2.INTER_CUBIC)
        grain = rng.normal(0.0, 3.0, img.shape)
        cv2.imwrite(str(p), np.clip(img + grain, 0, 255).astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 90])
    return len(paths)


def _rasterize(world: Any, align: Path, store: Path, **kw: Any) -> float:
    """CPU seconds per sample of rasterize (one worker, in this process) of the world's mini_train."""
    from sdprep.raster.job import RasterConfig, rasterize

    cfg = RasterConfig(dataset="nuscenes", dataroot=world.dataroot, align_dir=align, store=store, **kw)
    t = time.process_time()
    summary = rasterize(cfg)
    return (time.process_time() - t) / summary.n_samples


#: RasterConfig's camera options of each store of the rasterize table
COST_CONFIGS: dict[str, dict[str, bool | str]] = {
    "none": dict(camera_cache=False),
    "scaled + jpeg95 (default)": dict(camera_decode="scaled", camera_storage="jpeg95"),
    "reduced_2 + jpeg95": dict(camera_decode="reduced_2", camera_storage="jpeg95"),
    "scaled + zstd": dict(camera_decode="scaled", camera_storage="zstd"),
    "full + zstd (before)": dict(camera_decode="full", camera_storage="zstd"),
}


def _cost_table(
    world: Any, align: Path, folder: Path, rounds: int
) -> tuple[dict[str, Path], dict[str, float], float]:
    """The stores of each COST_CONFIGS entry, their rasterize costs and the reference decode.

    Stores: the first round's; costs: CPU s per sample, best of ``rounds`` interleaved runs; the
    reference: full decode + INTER_AREA of the stores' JPEGs, CPU ms per sample (best of 3).
    """
    from sdprep.store import open_store

    folder.mkdir(parents=True)
    names = list(COST_CONFIGS)
    stores = {name: folder / f"s{i}.zarr" for i, name in enumerate(names)}
    cost = dict.fromkeys(names, float("inf"))
    for r in range(rounds):  # interleaved: a burst of load hits every store alike
        for i, (name, kw) in enumerate(COST_CONFIGS.items()):
            store = stores[name] if r == 0 else folder / f"r{r}_{i}.zarr"
            cost[name] = min(cost[name], _rasterize(world, align, store, **kw))
    root, _ = open_store(stores["scaled + zstd"])
    paths = [world.dataroot / str(p) for p in np.asarray(root["cam_path"][:24]).ravel()]
    return stores, cost, decode_table(paths, rounds=3, best=True)["full"][0]


def _print_costs(what: str, cost: dict[str, float], ref_ms: float) -> None:
    print(f"   {what}; reference decode of the same JPEGs: {ref_ms:.1f} ms")
    for name, c in cost.items():
        extra = (c - cost["none"]) * 1e3
        line = f"   {name:26s} {c * 1e3:6.1f}"
        if name != "none":
            line += f"   cache cost {extra:6.1f} ms = {extra / ref_ms:.2f} of the reference decode"
        print(line)


def _use_real_jpegs(dataroot: Path, real: list[Path]) -> int:
    """Every camera JPEG of the world replaced by the real one of its channel (CAM_FRONT, ...); how many.

    The pictures then match neither the world's poses nor its calibration: for timing the cache on
    real JPEG statistics only. Without nuScenes file names the files are taken in turn.
    """
    import shutil

    by_channel = {p.name.split("__")[1]: p for p in real if p.name.count("__") >= 2}  # nuScenes names
    paths = sorted(dataroot.glob("samples/CAM_*/*.jpg"))
    for i, p in enumerate(paths):  # another folder of JPEGs (--cameras): taken in turn
        shutil.copyfile(by_channel.get(p.parent.name, real[i % len(real)]), p)
    return len(paths)


def _real_paths(folder: Path | None) -> list[Path]:
    if folder is None or not folder.is_dir():
        return []
    return sorted(folder.rglob("*.jpg"))


def main(keyframes: int, width_px: int, cameras: Path | None, rounds: int = 2) -> None:
    """Build the world and the stores, print the three tables."""
    from sdprep.store import open_store
    from sdprep.synthetic import WorldConfig, build_world
    from sdprep.synthetic.prepare import prepare_world

    _one_core()
    real = _real_paths(cameras)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        t = time.perf_counter()
        world = build_world(WorldConfig(keyframes_per_scene=keyframes, image_width_px=400), out / "w")
        n_img = _upscale(world.dataroot, width_px) if width_px != 400 else 0
        align = prepare_world(world, out, []).align_dir
        dt = time.perf_counter() - t
        print(f"world built ({n_img} images upscaled to {width_px} px) and aligned in {dt:.0f} s")
        print(f"os.getloadavg() at start: {os.getloadavg()[0]:.1f} (the machine's other work)")

        if real:
            print(f"\n1. decode: {len(real)} real JPEGs of {cameras} (nuScenes, 1600 x 900)")
            decode_paths = real
        else:
            print(f"\n1. decode: no real JPEGs at {cameras}: the generated world's images instead")
            decode_paths = sorted(world.dataroot.glob("samples/CAM_*/*.jpg"))[:12]
        table = decode_table(decode_paths)
        ref_ms = table["full"][0]
        print("   decode | libjpeg scale | CPU ms / sample (6 images) | vs full | mean / max abs diff")
        for mode, (ms, mean, mx, scale) in table.items():
            print(f"   {mode:9s} | {scale:5s} | {ms:6.1f} | {ref_ms / ms:4.1f}x | {mean:.2f} / {mx:.0f}")

        stores, cost, world_ref = _cost_table(world, align, out / "gen", rounds)
        root, manifest = open_store(stores["scaled + zstd"])
        n, k = manifest.n_samples, len(manifest.camera_channels)

        print(f"\n2. storage: {n} samples x {k} cameras of the generated world ({width_px} px)")
        rows = {}
        for name, storage in (("scaled + zstd", "zstd"), ("scaled + jpeg95 (default)", "jpeg95")):
            rows[storage] = (
                _camera_bytes(stores[name]) / n,
                _loader_rate(stores[name]),
                _store_diff(stores[name], world.dataroot),
                _batch_cpu_ms(stores[name]),
            )
        print("   storage | camera bytes / sample | make_loader samples/s (2 workers) | diff to reference")
        for storage, (b, rate, diff, cpu) in rows.items():
            print(
                f"   {storage:7s} | {b / 1e3:7.1f} kB | {rate:6.0f} | {diff:.2f} | "
                f"{cpu:.2f} CPU ms / sample in a worker: {2e3 / cpu:.0f} samples/s on 2 idle cores"
            )
        if real:
            enc = _encoded_bytes(real)
            print(
                "   the real keyframe's six images, bytes / sample: "
                + ", ".join(f"{s} {b / 1e3:.1f} kB" for s, b in enc.items())
            )
        # the rule on the CPU cost (2 workers on 2 idle cores), not on the wall rate of a loaded machine
        keep = [s for s, row in rows.items() if 2e3 / row[3] >= TARGET_SAMPLES_PER_S]
        choice = min(keep, key=lambda s: rows[s][0]) if keep else min(rows, key=lambda s: rows[s][3])
        print(
            f"   choice (fewest bytes with >= {TARGET_SAMPLES_PER_S:.0f} samples/s): {choice}"
            + ("" if keep else " (none reached the target: the fastest)")
        )

        print(f"\n3. rasterize, one worker, CPU ms / sample (best of {rounds} interleaved runs)")
        _print_costs("the generated world's images", cost, world_ref)
        if real:
            n_real = _use_real_jpegs(world.dataroot, real)
            _, cost, world_ref = _cost_table(world, align, out / "real", rounds)
            _print_costs(f"the real keyframe's JPEGs in all {n_real} camera files", cost, world_ref)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keyframes", type=int, default=20, help="keyframes per scene (8 train scenes)")
    parser.add_argument("--width", type=int, default=1600, help="camera image width of the world, px")
    parser.add_argument("--cameras", type=Path, default=SHARED_CAMERAS, help="a folder of real camera JPEGs")
    parser.add_argument("--rounds", type=int, default=2, help="interleaved rasterize runs per store (best)")
    args = parser.parse_args()
    main(args.keyframes, args.width, args.cameras.resolve() if args.cameras else None, args.rounds)

"""Benchmark: camera input at the real size, the store's camera cache against decoding JPEGs (make bench).

A generated world with 1600 x 900 cameras (nuScenes' size: rendered at 400 px and upscaled, with
sensor-like noise, since rendering 1600-px images costs ~0.7 s each), ``sdprep rasterize`` with its defaults
(camera cache on) and with ``--no-camera-cache``; then StoreDataset(cameras=True) through
make_loader(batch_size=8, num_workers=2), samples/s of the second epoch: (a) the cache, (b) JPEGs,
full decode + INTER_AREA (the reference), (c) JPEGs, half-size decode first. Plus the pixel
difference of the reduced decode to the reference, the cache's bytes per sample and its compressor
choices, and what the cache costs rasterize. All in one process, so the ratios hold on a loaded
machine. docs/model.md holds a run of it.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def _loader_rate(store: Path, **kw: Any) -> float:
    """Samples/s of the second epoch of make_loader(batch 8, 2 workers) over ``store`` with cameras."""
    from sdprep.bev.dataset import StoreDataset, make_loader

    loader = make_loader(StoreDataset(store, cameras=True, **kw), batch_size=8, num_workers=2)
    loader.set_epoch(0)
    sum(len(b["gt"]) for b in loader)  # epoch 0 starts the workers
    loader.set_epoch(1)
    t = time.perf_counter()
    n = sum(len(b["gt"]) for b in loader)
    return n / (time.perf_counter() - t)


def _decode_costs(paths: list[Path]) -> dict[str, tuple[float, float, float]]:
    """Per decode mode: (ms per image, mean and max abs grey-level difference to the full decode)."""
    from sdprep.raster.cameras import read_camera

    ref = {p: read_camera(p, "full")[0].astype(np.int16) for p in paths}
    out = {}
    for mode in ("full", "reduced_2"):
        t = time.perf_counter()
        imgs = {p: read_camera(p, mode)[0].astype(np.int16) for p in paths}
        ms = (time.perf_counter() - t) / len(paths) * 1e3
        diff = np.stack([np.abs(imgs[p] - ref[p]) for p in paths])
        out[mode] = (ms, float(diff.mean()), float(diff.max()))
    return out


def _compressors(images: np.ndarray) -> list[tuple[str, float, float]]:
    """(compressor, kB per sample, ms to decode a sample) of ``images`` (n, K, H, W, 3) uint8."""
    import cv2
    import numcodecs

    out = []
    n = len(images)
    for name, codec in (
        ("blosc zstd 1", numcodecs.Blosc("zstd", 1, numcodecs.Blosc.NOSHUFFLE)),
        ("blosc zstd 3", numcodecs.Blosc("zstd", 3, numcodecs.Blosc.NOSHUFFLE)),
        ("blosc zstd 5 (chosen)", numcodecs.Blosc("zstd", 5, numcodecs.Blosc.NOSHUFFLE)),
        ("blosc zstd 3 bitshuffle", numcodecs.Blosc("zstd", 3, numcodecs.Blosc.BITSHUFFLE)),
        ("blosc lz4 5", numcodecs.Blosc("lz4", 5, numcodecs.Blosc.NOSHUFFLE)),
    ):
        chunks = [codec.encode(images[i : i + 2]) for i in range(0, n, 2)]
        t = time.perf_counter()
        for c in chunks:
            codec.decode(c)
        out.append((name, sum(len(c) for c in chunks) / n / 1e3, (time.perf_counter() - t) / n * 1e3))
    flat = images.reshape(-1, *images.shape[2:])
    jpgs = [cv2.imencode(".jpg", im, [cv2.IMWRITE_JPEG_QUALITY, 95])[1] for im in flat]
    t = time.perf_counter()
    for j in jpgs:
        cv2.imdecode(j, cv2.IMREAD_COLOR)
    out.append(("JPEG q95 (lossy)", sum(len(j) for j in jpgs) / n / 1e3, (time.perf_counter() - t) / n * 1e3))
    return out


def _upscale(dataroot: Path, width_px: int, seed: int = 0) -> int:
    """Every camera JPEG under ``dataroot`` resized to ``width_px`` (16:9) with grain; how many."""
    import cv2

    rng = np.random.default_rng(seed)
    paths = sorted(dataroot.glob("samples/CAM_*/*.jpg"))
    for p in paths:
        img = cv2.resize(cv2.imread(str(p)), (width_px, width_px * 9 // 16), interpolation=cv2.INTER_CUBIC)
        grain = rng.normal(0.0, 3.0, img.shape)
        cv2.imwrite(str(p), np.clip(img + grain, 0, 255).astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 90])
    return len(paths)


def _rasterize(world: Any, align: Path, store: Path, **kw: Any) -> float:
    """Seconds per sample of rasterize (one worker) of the world's mini_train into ``store``."""
    from sdprep.raster.job import RasterConfig, rasterize

    cfg = RasterConfig(dataset="nuscenes", dataroot=world.dataroot, align_dir=align, store=store, **kw)
    t = time.perf_counter()
    summary = rasterize(cfg)
    return (time.perf_counter() - t) / summary.n_samples


def main(keyframes: int, width_px: int) -> None:
    """Build the world, the stores, and print the tables."""
    from sdprep.store import open_store
    from sdprep.synthetic import WorldConfig, build_world
    from sdprep.synthetic.prepare import prepare_world

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        t = time.perf_counter()
        world = build_world(WorldConfig(keyframes_per_scene=keyframes, image_width_px=400), out / "w")
        n_img = _upscale(world.dataroot, width_px) if width_px != 400 else 0
        align = prepare_world(world, out, []).align_dir
        dt = time.perf_counter() - t
        print(f"world built ({n_img} images upscaled to {width_px} px) and aligned in {dt:.0f} s")
        stores = {m: out / f"{m}.zarr" for m in ("cache", "plain", "reduced")}
        cost = {
            "cache": _rasterize(world, align, stores["cache"]),  # the defaults
            "plain": _rasterize(world, align, stores["plain"], camera_cache=False),
            "reduced": _rasterize(world, align, stores["reduced"], camera_decode="reduced_2"),
        }
        root, manifest = open_store(stores["cache"])
        n = manifest.n_samples
        cam = Path(stores["cache"]) / "cam_image"
        cache_bytes = sum(p.stat().st_size for p in cam.rglob("*") if p.is_file())
        k = len(manifest.camera_channels)
        print(f"{n} samples x {k} cameras; camera cache {cache_bytes / n / 1e3:.0f} kB/sample")
        print("rasterize, 1 worker, ms/sample: " + ", ".join(f"{k} {v * 1e3:.0f}" for k, v in cost.items()))
        paths = [world.dataroot / str(p) for p in np.asarray(root["cam_path"][:12]).ravel()]
        print("decode + INTER_AREA to 128 x 352 | ms/image | mean abs diff | max abs diff (grey levels)")
        for mode, (ms, mean, mx) in _decode_costs(paths).items():
            print(f"  {mode:9s} | {ms:6.1f} | {mean:.2f} | {mx:.0f}")
        print("cam_image compressor | kB/sample | decode ms/sample")
        for name, kb, ms in _compressors(np.asarray(root["cam_image"][:16])):
            print(f"  {name:24s} | {kb:7.0f} | {ms:.2f}")
        rates = {
            "(a) camera cache (default store)": _loader_rate(stores["cache"]),
            "(b) no cache, full decode (the reference)": _loader_rate(stores["plain"]),
            "(c) no cache, reduced_2 decode": _loader_rate(stores["plain"], decode="reduced_2"),
        }
        print("make_loader(batch 8, 2 workers), second epoch, cameras=True")
        for name, rate in rates.items():
            print(f"  {name:42s} {rate:7.0f} samples/s")
        a, b = rates["(a) camera cache (default store)"], rates["(b) no cache, full decode (the reference)"]
        print(f"  cache / reference: {a / b:.1f}x")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keyframes", type=int, default=20, help="keyframes per scene (8 train scenes)")
    parser.add_argument("--width", type=int, default=1600, help="camera image width, px")
    args = parser.parse_args()
    main(args.keyframes, args.width)

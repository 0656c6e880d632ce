"""Benchmark: a store on S3 (a local moto server) against the same store on local disk (docs/scale.md).

Builds a generated world with cameras, then in one process: ``rasterize`` (defaults, camera cache
on, 2 workers) into a local folder and into ``s3://bench/train.zarr`` on moto's S3 server
(``moto_server``, its own process on localhost, reached over HTTP as AWS is), checks that the two
stores hold equal arrays, and times StoreDataset through make_loader(batch_size=8, num_workers=2),
epochs after the first, on both: SD + GT only, and with cameras (from the store's camera cache). Also
the bytes and the objects per sample. Usage: python bench/bench_s3.py [--keyframes 40]
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def loader_rate(store: str, timed_epochs: int, **kw: Any) -> float:
    """Samples/s of make_loader(batch 8, 2 workers) over ``store``, epochs 1 .. ``timed_epochs``.

    Epoch 0 (workers starting, each opening the store) is not timed.
    """
    from sdprep.bev.dataset import StoreDataset
    from sdprep.bev.loader import make_loader

    loader = make_loader(StoreDataset(store, **kw), batch_size=8, num_workers=2)
    loader.set_epoch(0)
    sum(len(b["gt"]) for b in loader)
    n, t = 0, time.perf_counter()
    for epoch in range(1, timed_epochs + 1):
        loader.set_epoch(epoch)
        n += sum(len(b["gt"]) for b in loader)
    return n / (time.perf_counter() - t)


def start_server() -> tuple[subprocess.Popen[bytes], str]:
    """Moto's S3 server in its own process on a free localhost port; (process, endpoint URL)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = shutil.which("moto_server") or str(Path(sys.executable).parent / "moto_server")
    proc = subprocess.Popen([server, "-H", "127.0.0.1", "-p", str(port)], stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    deadline = time.time() + 30
    while time.time() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return proc, url
        except OSError:
            time.sleep(0.2)
    proc.kill()
    raise SystemExit("moto_server did not start")


def main() -> None:
    """Build the world and both stores, print the table."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--keyframes", type=int, default=40, help="keyframes per scene (10 scenes)")
    args = parser.parse_args()
    os.environ.update(
        AWS_ACCESS_KEY_ID="bench", AWS_SECRET_ACCESS_KEY="bench", AWS_DEFAULT_REGION="us-east-1"
    )
    from sdprep.raster.job import RasterConfig, rasterize
    from sdprep.store import open_store
    from sdprep.synthetic import WorldConfig, build_world
    from sdprep.synthetic.prepare import prepare_world

    proc, endpoint = start_server()
    os.environ["AWS_ENDPOINT_URL"] = endpoint
    try:
        import boto3  # type: ignore[import-untyped]  # no stubs installed

        boto3.client("s3").create_bucket(Bucket="bench")
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp)
            world = build_world(
                WorldConfig(n_scenes=10, keyframes_per_scene=args.keyframes, image_width_px=400), out / "w"
            )
            align = prepare_world(world, out, []).align_dir
            stores = {"local disk": str(out / "train.zarr"), "S3 (moto, localhost)": "s3://bench/train.zarr"}
            write = {}
            for name, store in stores.items():
                cfg = RasterConfig(
                    dataset="nuscenes", dataroot=world.dataroot, align_dir=align, store=store, workers=2
                )
                t = time.perf_counter()
                summary = rasterize(cfg)
                write[name] = (summary.n_samples / (time.perf_counter() - t), summary)
            a, b = (open_store(s).root for s in stores.values())
            for key in ("sd", "gt", "cam_image" if "cam_image" in a else "cam_jpeg"):
                assert np.array_equal(np.asarray(a[key][:]), np.asarray(b[key][:])), key
            n = write["local disk"][1].n_samples
            print(f"{n} samples, 6 cameras each (camera cache in the store); both stores hold equal arrays")
            print(f"{'store':<22} {'rasterize/s':>12} {'objects':>8} {'KB/sample':>10} "
                  f"{'Dataset SD+GT/s':>16} {'with cameras/s':>15}")  # fmt: skip
            for name, store in stores.items():
                rate, s = write[name]
                plain, cams = loader_rate(store, 10), loader_rate(store, 2, cameras=True)
                kb = (s.bytes_per_sample + s.camera_bytes_per_sample) / 1024
                print(f"{name:<22} {rate:>12.0f} {s.n_files:>8} {kb:>10.0f} {plain:>16.0f} {cams:>15.0f}")
    finally:
        proc.terminate()
        proc.wait()


if __name__ == "__main__":
    main()

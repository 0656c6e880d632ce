"""Benchmark: zarr v3's two object-storage backends on a local S3 server (docs/scale.md).

Starts moto's S3 server on localhost (the HTTP API of AWS S3), writes a store-shaped array (the
tile layout of ``sdprep rasterize``: shards of 64 samples, chunks of 8, Blosc zstd) through
``zarr.storage.FsspecStore`` (s3fs) and through ``zarr.storage.ObjectStore`` (obstore), then reads
it back shard by shard, and prints shards/s for each. Both talk to the same server, so the ratio is
what the backend costs, not the network. Usage: python bench/bench_store_backends.py [--shards 64]
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import numpy as np


def main() -> None:
    """Start the server, time both backends, print the table."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--shards", type=int, default=64, help="shards of 64 samples written and read")
    parser.add_argument("--repeat", type=int, default=3, help="timed passes; the best is reported")
    args = parser.parse_args()
    os.environ.setdefault("AWS_ACCESS_KEY_ID", "bench")
    os.environ.setdefault("AWS_SECRET_ACCESS_KEY", "bench")
    os.environ.setdefault("AWS_DEFAULT_REGION", "us-east-1")
    import logging

    import boto3  # type: ignore[import-untyped]  # no stubs installed
    from moto.server import ThreadedMotoServer

    logging.getLogger("werkzeug").setLevel(logging.WARNING)  # a line per request otherwise

    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    os.environ["AWS_ENDPOINT_URL"] = f"http://{host}:{port}"
    boto3.client("s3").create_bucket(Bucket="bench")
    rng = np.random.default_rng(0)
    # a default tile store's content: sparse 0/1 masks (8 channels of 96 x 400 for sd + gt)
    data = (rng.random((args.shards * 64, 5, 96, 400)) < 0.02).astype(np.uint8)
    print(f"{args.shards} shards of 64 samples ({data.nbytes / 2**20:.0f} MB raw), moto S3 at {host}:{port}")
    print(f"{'backend':<28} {'write shards/s':>15} {'read shards/s':>14}")
    try:
        for name, make in (("FsspecStore (s3fs)", fsspec_store), ("ObjectStore (obstore)", obstore_store)):
            w, r = best(
                lambda i, m=make, tag=name[:6]: time_backend(m(f"s3://bench/{tag}-{i}.zarr"), data),
                args.repeat,
            )
            print(f"{name:<28} {args.shards / w:>15.1f} {args.shards / r:>14.1f}")
    finally:
        server.stop()


def fsspec_store(url: str) -> Any:
    """Zarr's fsspec store over s3fs (endpoint and keys from the environment)."""
    from zarr.storage import FsspecStore

    return FsspecStore.from_url(url, read_only=False)


def obstore_store(url: str) -> Any:
    """Zarr's obstore store (endpoint and keys from the environment; plain HTTP to localhost)."""
    import obstore.store
    from zarr.storage import ObjectStore

    return ObjectStore(obstore.store.from_url(url, client_options={"allow_http": True}), read_only=False)


def best(run: Any, repeat: int) -> tuple[float, float]:
    """The fastest (write, read) seconds of ``repeat`` runs."""
    times = [run(i) for i in range(repeat)]
    return min(t[0] for t in times), min(t[1] for t in times)


def time_backend(store: Any, data: np.ndarray) -> tuple[float, float]:
    """Seconds to write ``data`` shard by shard, then to read it back shard by shard."""
    import zarr

    from sdprep.store.zarr_store import tile_compressors

    root = zarr.open_group(store, mode="w", zarr_format=3)
    arr = root.create_array(
        "tiles",
        shape=data.shape,
        dtype="uint8",
        chunks=(8, *data.shape[1:]),
        shards=(64, *data.shape[1:]),
        compressors=tile_compressors(),
    )
    t0 = time.perf_counter()
    for s0 in range(0, len(data), 64):
        arr[s0 : s0 + 64] = data[s0 : s0 + 64]
    t1 = time.perf_counter()
    for s0 in range(0, len(data), 64):
        got = arr[s0 : s0 + 64]
    t2 = time.perf_counter()
    assert np.array_equal(got, data[-64:])
    return t1 - t0, t2 - t1


if __name__ == "__main__":
    main()

"""Benchmark: S3 outages in the middle of ``sdprep rasterize``, then ``--resume`` (docs/scale.md).

Builds the tests' small Boston world (24 keyframes; ``mini_train`` is 18 samples, shards of 4, so 5
shards), rasterizes it once into a local folder (the reference), then runs the CLI ``--runs`` times
into ``s3://outage/run-<i>.zarr`` on moto's S3 server in this process (``ThreadedMotoServer``, HTTP
on 127.0.0.1). Each run stops the server at a different point: after the k-th PUT of an array's
shard objects (``sd``, ``gt`` or ``done``, k from 1 to 4), with one process (``--workers 1``), a
local pool (``--workers 2``) or a dask cluster (``--scheduler``, a scheduler and two worker
processes started here, their stderr kept and checked too). The outage is total: the listening
socket closes and every open connection is cut, as when an endpoint goes down. Each run must
exit with status 2 and print exactly one line on stderr (no traceback, no asyncio log), naming the
write that failed; then the server is started again on the same port and the run is resumed
(``rasterize(..., resume=True)`` in this process, which must take over the lock the dead run left)
and must end with arrays equal to the local store. ``AWS_MAX_ATTEMPTS=2`` (botocore's default is 5,
with backoff between them) keeps a run's wait for the dead endpoint short; ``--attempts`` sets it.
Prints a line per run and a summary; exits 1 when any run breaks these.
Usage: python bench/bench_s3_outage.py [--runs 20] [--no-dask] [--attempts 2]
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

BUCKET = "outage"
KEYS = {"AWS_ACCESS_KEY_ID": "bench", "AWS_SECRET_ACCESS_KEY": "bench", "AWS_DEFAULT_REGION": "us-east-1"}


class OutageServer:
    """moto's S3 server on a fixed port that goes down after the n-th PUT under a path prefix."""

    def __init__(self, port: int) -> None:
        self.port = port
        self._rule: tuple[str, int] | None = None
        self._puts = 0
        self._sockets: set[socket.socket] = set()
        self._server: Any = None
        self._thread: threading.Thread | None = None
        self.down = threading.Event()
        self._stopping = threading.Lock()

    def start(self) -> None:
        """Serve (again) on the port; the bucket's objects live on in moto's backend in this process."""
        from moto.moto_server.werkzeug_app import (
            DomainDispatcherApplication,
            MotoRequestHandler,
            create_backend_app,
        )
        from werkzeug.serving import make_server

        app = DomainDispatcherApplication(create_backend_app)

        def counting(environ: dict[str, Any], start_response: Any) -> Any:
            sock = environ.get("werkzeug.socket")
            if sock is not None:
                self._sockets.add(sock)
            if self.down.is_set():  # gone: this request gets no answer, its connection is cut
                _cut(sock)
                start_response("503 Service Unavailable", [("Content-Length", "0")])
                return [b""]
            response = app(environ, start_response)
            rule, path = self._rule, environ.get("PATH_INFO", "")
            if rule and environ["REQUEST_METHOD"] == "PUT" and path.startswith(rule[0]):
                self._puts += 1
                if self._puts == rule[1]:  # answered; everything after it fails
                    self._rule = None
                    self.down.set()
                    threading.Thread(target=self.stop, daemon=True).start()
            return response

        self.down.clear()
        self._server = make_server("127.0.0.1", self.port, counting, True, request_handler=MotoRequestHandler)
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)
        self._thread.start()

    def stop_after_puts(self, prefix: str, n: int) -> None:
        """Go down once ``n`` PUTs under the path ``prefix`` have been answered."""
        self._rule, self._puts = (prefix, n), 0

    def stop(self) -> None:
        """Close the listening socket and cut every open connection."""
        self.down.set()
        with self._stopping:
            if self._server is None:
                return
            self._server.shutdown()
            self._server.server_close()
            for sock in list(self._sockets):
                _cut(sock)
            self._sockets.clear()
            assert self._thread is not None
            self._thread.join()
            self._server = None


def _cut(sock: socket.socket | None) -> None:
    if sock is None:
        return
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass


def free_port() -> int:
    """A free TCP port on localhost."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def arrays(store: str | Path) -> dict[str, np.ndarray]:
    """Every array of the store, whole."""
    from sdprep.store import open_store

    root = open_store(store).root
    return {name: np.asarray(root[name][:]) for name in sorted(root.array_keys())}


def start_dask(env: dict[str, str], log: Path) -> tuple[list[subprocess.Popen[bytes]], str]:
    """A dask scheduler and a worker of two processes on localhost; stderr of each into ``log``."""
    bin_dir = Path(sys.executable).parent
    dask = shutil.which("dask", path=str(bin_dir)) or "dask"
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    out = log.open("ab")
    procs = [
        subprocess.Popen(
            [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--dashboard-address", ":0"],
            stdout=out,
            stderr=out,
            env=env,
        )
    ]
    time.sleep(2)
    procs.append(
        subprocess.Popen(
            [dask, "worker", address, "--nworkers", "2", "--nthreads", "1", "--dashboard-address", ":0"],
            stdout=out,
            stderr=out,
            env=env,
        )
    )
    from distributed import Client

    with Client(address, timeout=60) as client:  # type: ignore[no-untyped-call]
        client.wait_for_workers(2, timeout=120)
    return procs, address


def main() -> None:
    """The reference store, then the outage runs; a line per run and the summary."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--no-dask", action="store_true", help="leave out the dask runs")
    parser.add_argument("--attempts", default="2", help="AWS_MAX_ATTEMPTS of the runs")
    parser.add_argument("--first", type=int, default=0, help="the index of the first run (its outage point)")
    parser.add_argument(
        "--reuse", type=Path, default=None, help="the folder of an earlier run's world, align and local store"
    )
    args = parser.parse_args()
    logging.getLogger("werkzeug").setLevel(logging.CRITICAL)  # its log of each cut request
    port = free_port()
    endpoint = {"AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}", "AWS_MAX_ATTEMPTS": args.attempts}
    env = {**os.environ, **KEYS, **endpoint}
    for var in ("AWS_PROFILE", "AWS_SESSION_TOKEN", "AWS_ENDPOINT_URL_S3"):
        env.pop(var, None)
    os.environ.clear()
    os.environ.update(env)

    from sdprep.raster import RasterConfig, rasterize
    from sdprep.synthetic import Misalignment, WorldConfig, build_world
    from sdprep.synthetic.prepare import prepare_world

    server = OutageServer(port)
    server.start()
    import boto3  # type: ignore[import-untyped]  # no stubs installed

    boto3.client("s3").create_bucket(Bucket=BUCKET)
    executors: list[tuple[str, list[str]]] = [("serial", ["--workers", "1"]), ("pool", ["--workers", "2"])]
    dask_procs: list[subprocess.Popen[bytes]] = []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        dask_log = out / "dask.log"
        world = (
            _reused_world(args.reuse)
            if args.reuse
            else build_world(
                WorldConfig(
                    city="boston",
                    seed=3,
                    n_scenes=4,
                    keyframes_per_scene=6,
                    misalignment=Misalignment(6.0, -4.0, 0.4, 1.0),
                    image_width_px=200,
                ),
                out / "world",
            )
        )
        base = args.reuse or out
        align = base / "align" / "align" if args.reuse else prepare_world(world, out / "align", ()).align_dir
        local = base / "local.zarr"
        common = dict(dataset="nuscenes", dataroot=world.dataroot, align_dir=align, version="v1.0-mini")

        def run_config(store: str | Path, resume: bool = False) -> RasterConfig:
            return RasterConfig(**common, store=store, split="mini_train", shard_size=4, resume=resume)  # type: ignore[arg-type]

        if not args.reuse:
            rasterize(run_config(local))
        reference = arrays(local)
        n_shards = -(-len(reference["done"]) // 4)
        if not args.no_dask:
            dask_procs, address = start_dask(env, dask_log)
            executors.append(("dask", ["--scheduler", address]))
        points = [(name, k) for k in range(1, n_shards) for name in ("gt", "done", "sd")]
        results = []
        try:
            for i in range(args.first, args.first + args.runs):
                array, k = points[i % len(points)]
                executor, options = executors[i % len(executors)]
                url = f"s3://{BUCKET}/run-{i}.zarr"
                cmd = [
                    sys.executable, "-m", "sdprep_cli.main", "rasterize", "--dataroot", str(world.dataroot),
                    "--split", "mini_train", "--align", str(align), "--shard-size", "4", "--store", url,
                    *options,
                ]  # fmt: skip
                logged = dask_log.stat().st_size if dask_log.exists() else 0
                server.stop_after_puts(f"/{BUCKET}/run-{i}.zarr/{array}/c/", k)
                t0 = time.perf_counter()
                failed = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
                seconds = time.perf_counter() - t0
                went_down = server.down.is_set()
                server.stop()
                server.start()
                worker_log = ""
                if executor == "dask":
                    time.sleep(1)
                    worker_log = dask_log.read_bytes()[logged:].decode(errors="replace")
                try:
                    notes = rasterize(run_config(url, resume=True)).notes
                    resumed, took_over = "ok", any("stale writer lock" in n for n in notes)
                except Exception as exc:  # noqa: BLE001 - reported as this run's failure
                    resumed, took_over = f"{type(exc).__name__}: {exc}", False
                lines = [line for line in failed.stderr.splitlines() if line.strip()]
                equal = resumed == "ok" and _equal(arrays(url), reference)
                noisy_workers = any(w in worker_log for w in ("Traceback (most recent", "never retrieved"))
                ok = (
                    went_down
                    and failed.returncode == 2
                    and len(lines) == 1
                    and lines[0].startswith("sdprep: error: ")
                    and equal
                    and took_over
                    and not noisy_workers
                )
                results.append(ok)
                print(
                    f"run {i:2d} {executor:<6} down after {array} PUT {k}: exit {failed.returncode}, "
                    f"{len(lines)} stderr line(s), {seconds:.1f} s; resume {resumed}, lock taken over "
                    f"{took_over}, equal {equal}{', worker log has errors' if noisy_workers else ''} "
                    f"{'ok' if ok else 'FAILED'}",
                    flush=True,
                )
                print(f"        {lines[0] if len(lines) == 1 else failed.stderr!r}", flush=True)
                if noisy_workers:
                    print(f"        worker log: {worker_log!r}", flush=True)
        finally:
            for proc in reversed(dask_procs):
                proc.terminate()
                proc.wait()
            server.stop()
    print(f"{sum(results)} of {len(results)} outage runs: exit 2, one stderr line, resume equal to local")
    if not all(results):
        raise SystemExit(1)


def _reused_world(folder: Path) -> Any:
    """The world an earlier run of this benchmark built in ``folder`` (its dataroot)."""
    from types import SimpleNamespace

    return SimpleNamespace(dataroot=folder / "world" / "nuscenes")


def _equal(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


if __name__ == "__main__":
    main()

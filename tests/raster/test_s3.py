"""Stores on object storage, against a real S3 endpoint on localhost (moto's server mode).

The server runs in this process (``ThreadedMotoServer``, HTTP on 127.0.0.1); sdprep reaches it over
the network exactly as it reaches AWS, the endpoint from ``AWS_ENDPOINT_URL`` and the keys from the
environment. A WSGI wrapper around the server counts the requests and can stop the server after
a given number of shard writes (the fault a real outage causes), so nothing of sdprep is mocked.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import socket
import subprocess
import sys
import threading
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("moto.server", reason="moto's server extra is not installed (pip install 'moto[server]')")
pytest.importorskip("s3fs", reason="s3fs is not installed (pip install 'sdprep[s3]')")

from moto.server import ThreadedMotoServer  # noqa: E402
from werkzeug.serving import make_server  # noqa: E402

from sdprep.errors import InputFileError, StoreAccessError  # noqa: E402
from sdprep.raster import RasterConfig, rasterize  # noqa: E402
from sdprep.store import open_store, read_done  # noqa: E402
from sdprep.store.location import StoreLocation  # noqa: E402
from sdprep.store.shard_codec import ShardReader  # noqa: E402
from sdprep.store.zarr_store import writer_lock  # noqa: E402

pytestmark = pytest.mark.slow  # run first (tests/conftest.py)
BUCKET = "sdprep-test"
KEYS = {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing", "AWS_DEFAULT_REGION": "us-east-1"}


class S3Server(ThreadedMotoServer):
    """moto's S3 server on a fixed localhost port, counting requests; it can stop itself after N PUTs.

    ``stop_after_puts(prefix, n)``: once ``n`` PUTs whose path starts with ``prefix`` have been served,
    the server goes down as an endpoint does: every later request, on a new connection or an open
    one, has its connection cut without an answer, and the listening socket closes.
    """

    def __init__(self, port: int) -> None:
        super().__init__(ip_address="127.0.0.1", port=port, verbose=False)
        self.requests: list[tuple[str, str]] = []
        self._stop_rule: tuple[str, int] | None = None
        self._puts = 0
        self._down = threading.Event()
        self._sockets: set[socket.socket] = set()

    def _server_entry(self) -> None:
        from moto.moto_server.werkzeug_app import (
            DomainDispatcherApplication,
            MotoRequestHandler,
            create_backend_app,
        )

        app = DomainDispatcherApplication(create_backend_app)

        def counting(environ: dict[str, Any], start_response: Any) -> Any:
            method, path = environ["REQUEST_METHOD"], environ.get("PATH_INFO", "")
            sock = environ.get("werkzeug.socket")
            self._sockets.add(sock)
            if self._down.is_set():  # gone: no answer, the connection is cut
                _cut(sock)
                start_response("503 Service Unavailable", [("Content-Length", "0")])
                return [b""]
            self.requests.append((method, path))
            response = app(environ, start_response)
            if self._stop_rule and method == "PUT" and path.startswith(self._stop_rule[0]):
                self._puts += 1
                if self._puts == self._stop_rule[1]:
                    self._stop_rule = None
                    self._down.set()
                    threading.Thread(target=self.stop, daemon=True).start()
            return response

        self._server = make_server(
            self._ip_address, self._port, counting, True, request_handler=MotoRequestHandler
        )
        self._server_ready_event.set()
        self._server.serve_forever()

    def stop_after_puts(self, prefix: str, n: int) -> None:
        self._stop_rule, self._puts = (prefix, n), 0

    def stop(self) -> None:
        self._down.set()
        super().stop()
        for sock in list(self._sockets):
            _cut(sock)

    @property
    def down(self) -> bool:
        return self._down.is_set()

    def gets(self, prefix: str) -> int:
        return sum(1 for m, p in self.requests if m == "GET" and p.startswith(prefix))


def _cut(sock: socket.socket | None) -> None:
    if sock is not None:
        with contextlib.suppress(OSError):
            sock.shutdown(socket.SHUT_RDWR)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def s3():
    """A running S3 endpoint with the bucket ``sdprep-test``; the environment points sdprep at it."""
    port = _free_port()
    env = {**KEYS, "AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}"}
    with pytest.MonkeyPatch.context() as mp:
        for k, v in env.items():
            mp.setenv(k, v)
        for k in ("AWS_PROFILE", "AWS_SESSION_TOKEN", "AWS_ENDPOINT_URL_S3"):
            mp.delenv(k, raising=False)
        logging.getLogger("werkzeug").setLevel(logging.WARNING)  # one line per request otherwise
        server = S3Server(port)
        server.start()
        import boto3

        boto3.client("s3").create_bucket(Bucket=BUCKET)
        holder = {"server": server, "port": port, "env": env}
        yield holder
        holder["server"].stop()


def restart(s3: dict[str, Any]) -> S3Server:
    """A new server on the same port (moto's backend, so the bucket's objects, lives in this process)."""
    server = S3Server(s3["port"])
    server.start()
    s3["server"] = server
    return server


def config(world, align, store, **kw):
    return RasterConfig(
        dataset="nuscenes",
        dataroot=world.dataroot,
        align_dir=align,
        store=store,
        version="v1.0-mini",
        split="mini_train",
        shard_size=4,
        **kw,
    )


def arrays(store) -> dict[str, np.ndarray]:
    root = open_store(store).root
    return {name: np.asarray(root[name][:]) for name in sorted(root.array_keys())}


def assert_same_arrays(a, b) -> None:
    x, y = arrays(a), arrays(b)
    assert x.keys() == y.keys()
    for name in x:
        assert np.array_equal(x[name], y[name]), name


@pytest.fixture(scope="module")
def local_store(boston_world, boston_align, tmp_path_factory):
    store = tmp_path_factory.mktemp("local") / "serial.zarr"
    rasterize(config(boston_world, boston_align, store))
    return store


@pytest.fixture(scope="module")
def s3_store(s3, boston_world, boston_align, local_store):
    url = f"s3://{BUCKET}/runs/serial.zarr"
    summary = rasterize(config(boston_world, boston_align, url))
    assert summary.store == url and summary.rendered == summary.n_samples == 18
    return url


def _cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sdprep_cli.main", *args],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        timeout=300,
    )


def _one_line_error(proc: subprocess.CompletedProcess[str], *words: str) -> str:
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [line for line in proc.stderr.replace("\r", "\n").splitlines() if line.startswith("sdprep:")]
    assert len(lines) == 1, proc.stderr
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def test_rasterize_writes_the_bucket_not_a_local_folder(s3_store, local_store, s3):
    import boto3

    keys = {o["Key"] for o in boto3.client("s3").list_objects_v2(Bucket=BUCKET, Prefix="runs/")["Contents"]}
    assert "runs/serial.zarr/zarr.json" in keys and "runs/serial.zarr/sd/c/0/0/0/0" in keys
    assert not any(k.endswith(".sdprep-writer.lock") for k in keys)  # released
    assert not Path("s3:").exists()
    assert_same_arrays(s3_store, local_store)
    # the shards are the same bytes as the local files
    body = boto3.client("s3").get_object(Bucket=BUCKET, Key="runs/serial.zarr/gt/c/1/0/0/0")["Body"].read()
    assert body == (local_store / "gt" / "c" / "1" / "0" / "0" / "0").read_bytes()


def test_reading_an_s3_store_reads_whole_shards(s3_store, local_store, s3):
    from sdprep.bev.dataset import StoreDataset

    server = s3["server"]
    remote = open_store(s3_store).root
    reader = ShardReader(remote["gt"])
    assert reader.direct
    assert np.array_equal(reader.read(2), ShardReader(open_store(local_store).root["gt"]).read(2))
    ds, ref = StoreDataset(s3_store), StoreDataset(local_store)
    start = len(server.requests)
    for i in range(len(ds)):
        a, b = ds[i], ref[i]
        assert all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in ("sd", "gt", "pose"))
    made = server.requests[start:]
    tiles = [
        (m, p)
        for m, p in made
        if p.startswith(("/sdprep-test/runs/serial.zarr/sd/c/", "/sdprep-test/runs/serial.zarr/gt/c/"))
    ]
    assert sorted(tiles) == sorted({("GET", p) for _, p in tiles}), tiles  # one GET per shard, nothing else
    assert len(tiles) == 2 * 5  # 18 samples in shards of 4, two tile arrays


def test_train_and_evaluate_read_the_s3_store(s3_store, local_store, tmp_path):
    from sdprep.bev.config import TrainConfig
    from sdprep.bev.train import evaluate, train

    train(TrainConfig(store=s3_store, out=tmp_path, variant="sd_only", epochs=1, width=4, workers=2))
    remote = evaluate(s3_store, tmp_path / "checkpoint.pt")
    assert remote["store"] == s3_store
    assert remote["iou"] == evaluate(local_store, tmp_path / "checkpoint.pt")["iou"]


def test_verify_reads_the_s3_store(s3_store, local_store, tmp_path):
    from sdprep.verify import verify_store

    remote = verify_store(s3_store, tmp_path / "r", samples=2).document
    local = verify_store(local_store, tmp_path / "l", draw=False).document
    assert remote["store"] == s3_store
    assert (tmp_path / "r" / "contact_sheet.png").is_file()
    assert [(c["name"], c["passed"], c["value"]) for c in remote["checks"]] == [
        (c["name"], c["passed"], c["value"]) for c in local["checks"]
    ]


def test_the_page_of_an_s3_store_is_written_locally_and_fetches_nothing(s3_store, tmp_path):
    from sdprep.verify import verify_store

    doc = verify_store(s3_store, tmp_path / "r", samples=2).document
    text = (tmp_path / "r" / "index.html").read_text()
    assert f"<code>{s3_store}</code>" in text and ("PASS: all" in text) == doc["passed"]
    assert "http" not in text.lower()  # the endpoint (AWS_ENDPOINT_URL) never reaches the page
    for src in re.findall(r'<img src="([^"]+)"', text):
        assert (tmp_path / "r" / src).is_file()
    assert 'src="samples/' in text and 'src="overview_boston-seaport.png"' in text


def test_lock_and_config_refusals_hold_on_s3(s3_store, boston_world, boston_align):
    with pytest.raises(InputFileError, match="exists: pass --resume"):
        rasterize(config(boston_world, boston_align, s3_store))
    with pytest.raises(InputFileError, match="another configuration"):
        rasterize(config(boston_world, boston_align, s3_store, divider_width_m=3.0, resume=True))
    with writer_lock(StoreLocation.parse(s3_store)):  # another writer holds the store
        with pytest.raises(InputFileError, match="is being written by"):
            rasterize(config(boston_world, boston_align, s3_store, resume=True))
        proc = _cli(
            "rasterize", "--dataroot", str(boston_world.dataroot), "--split", "mini_train",
            "--align", str(boston_align), "--shard-size", "4", "--store", s3_store, "--resume",
        )  # fmt: skip
        _one_line_error(proc, "is being written by", s3_store)
    with writer_lock(StoreLocation.parse(s3_store)) as note:  # released: taken again without a note
        assert note is None


# Where the server goes down: after the k-th shard object of an array was stored, with --workers.
OUTAGES = [("done", 1, 1), ("gt", 2, 2), ("sd", 3, 1)]
# botocore retries a refused connection up to 4 times with backoff (seconds each); once is enough here
FAST_RETRIES = {"AWS_MAX_ATTEMPTS": "2"}


@pytest.mark.parametrize(("array", "k", "workers"), OUTAGES, ids=[f"{a}{k}-w{w}" for a, k, w in OUTAGES])
def test_server_stopped_mid_rasterize_then_resume_equals_local(
    s3, local_store, boston_world, boston_align, array, k, workers
):
    name = f"outage-{array}{k}-w{workers}.zarr"
    url = f"s3://{BUCKET}/runs/{name}"
    args = [
        "rasterize", "--dataroot", str(boston_world.dataroot), "--split", "mini_train",
        "--align", str(boston_align), "--shard-size", "4", "--store", url, "--workers", str(workers),
    ]  # fmt: skip
    s3["server"].stop_after_puts(f"/{BUCKET}/runs/{name}/{array}/c/", k)
    proc = _cli(*args, env=FAST_RETRIES)
    assert s3["server"].down
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr  # no asyncio log, no traceback, no second error
    line = lines[0]
    # the failed store call first (an array of a shard, its object), then the state and the fix
    assert re.match(
        rf"sdprep: error: cannot (write|read|open) store {re.escape(url)} \(.*samples \d+\.\.\d+", line
    )
    assert "Could not connect to the endpoint URL" in line and "AWS_ENDPOINT_URL" in line
    assert "the store is incomplete" in line and "--resume" in line
    assert f"the writer lock {url}/.sdprep-writer.lock is left behind" in line
    assert "unlock" not in line
    restart(s3)
    done = read_done(open_store(url).root)
    assert (k if array == "done" else 0) <= done.sum() < len(done)
    proc = _cli(*args, "--resume", env=FAST_RETRIES)
    assert proc.returncode == 0, proc.stderr
    assert "already done" in proc.stdout and "stale writer lock" in proc.stdout
    assert_same_arrays(url, local_store)


def test_a_run_that_failed_in_this_process_is_resumed_by_it(s3, local_store, boston_world, boston_align):
    """The library: the error names the failure and the lock left behind; this process takes it over."""
    url = f"s3://{BUCKET}/runs/outage-api.zarr"
    s3["server"].stop_after_puts(f"/{BUCKET}/runs/outage-api.zarr/done/c/", 2)
    with pytest.raises(StoreAccessError) as failed:
        rasterize(config(boston_world, boston_align, url))
    message = str(failed.value)
    assert message.startswith("cannot ") and "(array " in message and "the store is incomplete" in message
    assert "left behind" in message
    restart(s3)
    summary = rasterize(config(boston_world, boston_align, url, resume=True))
    assert any("a failed run of this process left it" in note for note in summary.notes), summary.notes
    assert 0 < summary.rendered < summary.n_samples
    assert_same_arrays(url, local_store)


def test_a_failed_requests_leftover_task_goes_to_the_debug_log(caplog):
    """aiohttp's body task of a request cut by an outage fails unawaited: debug log, not an asyncio ERROR."""
    import asyncio
    import gc

    from aiohttp.client_exceptions import ClientConnectionResetError
    from zarr.core.sync import sync

    from sdprep.store.loops import install_storage_handlers

    install_storage_handlers()

    async def body(exc: Exception) -> None:
        raise exc

    async def unawaited(exc: Exception) -> None:
        task = asyncio.get_running_loop().create_task(body(exc))
        await asyncio.sleep(0.01)
        assert task.done()
        del task  # collected: asyncio reports "Task exception was never retrieved"
        gc.collect()

    with caplog.at_level(logging.DEBUG):
        sync(unawaited(ClientConnectionResetError("Cannot write to closing transport")))
        leftover = [r for r in caplog.records if r.name == "sdprep.store"]
        assert not [r for r in caplog.records if r.name == "asyncio"]
        assert leftover and "Cannot write to closing transport" in leftover[0].getMessage()
        caplog.clear()
        sync(unawaited(ValueError("a bug")))  # anything else still reaches asyncio's handler
        errors = [r for r in caplog.records if r.name == "asyncio" and r.levelno == logging.ERROR]
        assert errors and "never retrieved" in errors[0].getMessage()


def set_auth(s3: dict[str, Any], free_requests: str) -> None:
    """moto's switch: after ``free_requests`` more requests every request's keys are checked (inf: never)."""
    url = f"{s3['env']['AWS_ENDPOINT_URL']}/moto-api/reset-auth"
    request = urllib.request.Request(
        url, free_requests.encode(), {"Content-Type": "text/plain"}, method="POST"
    )
    with urllib.request.urlopen(request) as response:
        assert response.status == 200


def test_missing_bucket_and_wrong_credentials_are_one_line_each(s3, s3_store, tmp_path):
    proc = _cli("verify", "--store", "s3://no-such-bucket-sdprep/x.zarr", "--out", str(tmp_path / "v"))
    _one_line_error(proc, "bucket no-such-bucket-sdprep does not exist")
    set_auth(s3, "0")
    try:  # moto now checks every request's keys against its (empty) IAM
        proc = _cli(
            "verify", "--store", s3_store, "--out", str(tmp_path / "w"), env={"AWS_ACCESS_KEY_ID": "wrong"}
        )
    finally:
        set_auth(s3, "inf")
    _one_line_error(proc, s3_store, "credentials")


def test_open_store_errors_name_the_url(s3):
    with pytest.raises(InputFileError, match="not found"):
        open_store(f"s3://{BUCKET}/nothing-here.zarr")
    with pytest.raises(InputFileError, match="bucket no-such-bucket-sdprep does not exist"):
        open_store("s3://no-such-bucket-sdprep/x.zarr")
    with (
        pytest.raises(StoreAccessError, match="bucket does not exist"),
        writer_lock(StoreLocation.parse("s3://no-such-bucket-sdprep/x.zarr")),
    ):
        pass


def test_dask_workers_without_a_shared_disk_write_one_s3_store(s3, local_store, boston_world, boston_align):
    """Two worker processes each open the S3 store themselves; the arrays equal the serial local run."""
    from distributed import Client, LocalCluster

    from sdprep.raster.worker import cached_runs

    url = f"s3://{BUCKET}/runs/dask.zarr"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        summary = rasterize(config(boston_world, boston_align, url, scheduler=cluster.scheduler_address))
        with Client(cluster) as client:
            opened = client.run(lambda: [key.store for key in cached_runs()])
    assert summary.rendered == 18
    assert len(opened) == 2 and all(stores == [url] for stores in opened.values()), opened
    assert_same_arrays(url, local_store)

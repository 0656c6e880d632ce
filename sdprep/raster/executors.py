"""Where the shards of a run are rendered: in this process, a local process pool, or a dask cluster.

Each executor calls :func:`sdprep.raster.worker.render_shard` once per shard and returns its
(samples, empty GT tiles) results; rendering is deterministic, so the store's bytes do not depend on
which executor ran or how many workers it had.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from sdprep.errors import InputFileError, MissingDependencyError, SdprepError
from sdprep.raster.config import RasterConfig, RenderJob
from sdprep.raster.worker import Payload, install_context, render_shard

Shard = tuple[int, int]  # samples s0 .. s1
ShardResult = tuple[int, int]  # (samples rendered, empty GT tiles)
Report = Callable[[ShardResult], ShardResult]


def execute(
    cfg: RasterConfig,
    job: RenderJob,
    payload: Payload,
    todo: list[Shard],
    progress: Callable[[int], None] | None = None,
) -> list[ShardResult]:
    """Render the shards ``todo`` with the executor ``cfg`` asks for; ``progress`` gets each shard's count.

    The serial path and the driver's share of the local pool need this process's context of ``job``
    (:func:`sdprep.raster.worker.install_context`).
    """

    def report(res: ShardResult) -> ShardResult:
        if progress is not None:
            progress(res[0])
        return res

    if cfg.scheduler is not None:
        return run_dask(cfg.scheduler, job, payload, todo, report)
    if cfg.workers > 1 and len(todo) > 1:
        return run_local_pool(cfg.workers, job, payload, todo, report)
    return run_serial(job, todo, report)


def run_serial(job: RenderJob, todo: list[Shard], report: Report) -> list[ShardResult]:
    """Every shard in this process, in order."""
    return [report(render_shard(job, s0, s1)) for s0, s1 in todo]


# A pool helper's failure to build its context (the store unreachable): raised by its first shard,
# so it reaches the driver as that shard's error (an initializer that raises breaks the pool, and
# concurrent.futures prints its traceback).
_INIT_ERROR: list[SdprepError] = []


def _init_worker(job: RenderJob, payload: Payload) -> None:
    try:
        install_context(job, payload)
    except SdprepError as exc:
        _INIT_ERROR.append(exc)


def _pool_shard(job: RenderJob, s0: int, s1: int) -> ShardResult:
    if _INIT_ERROR:
        raise _INIT_ERROR[0]
    return render_shard(job, s0, s1)


def run_local_pool(
    workers: int, job: RenderJob, payload: Payload, todo: list[Shard], report: Report
) -> list[ShardResult]:
    """``workers`` processes in all: the driver renders too while ``workers - 1`` spawned helpers start.

    Helpers get the layers once (initializer) and are kept two shards busy each; whenever they are,
    the driver renders the next shard itself, so start-up costs no idle core. The first shard that
    fails stops the run: shards not started are cancelled, those running are waited for (their
    errors retrieved, none printed), and the first error is raised.
    """
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

    results: list[ShardResult] = []
    queue = list(todo)
    pending: set[Future[ShardResult]] = set()
    # spawn: zarr runs an event-loop thread, which a fork would copy mid-flight
    with ProcessPoolExecutor(
        max_workers=workers - 1,
        mp_context=mp.get_context("spawn"),
        initializer=_init_worker,
        initargs=(job, payload),
    ) as pool:
        try:
            while queue or pending:
                while queue and len(pending) < 2 * (workers - 1):
                    s0, s1 = queue.pop()
                    pending.add(pool.submit(_pool_shard, job, s0, s1))
                if queue:
                    s0, s1 = queue.pop(0)
                    results.append(report(render_shard(job, s0, s1)))
                finished, pending = wait(pending, timeout=0 if queue else None, return_when=FIRST_COMPLETED)
                results.extend(report(f.result()) for f in finished)
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            for f in pending:  # the helpers' later failures of the same outage: retrieved, not raised
                if not f.cancelled():
                    f.exception()
            raise
    return results


def run_dask(
    scheduler: str, job: RenderJob, payload: Payload, todo: list[Shard], report: Report
) -> list[ShardResult]:
    """Every shard as a task on the dask.distributed cluster at ``scheduler``.

    The layers are scattered to every worker once; a worker builds its context of the run on its
    first shard and keeps it (keyed by the run) for the others.
    """
    distributed = _distributed()
    try:
        client = distributed.Client(scheduler, timeout=30)
    except OSError as exc:
        raise InputFileError(
            f"no dask scheduler at {scheduler} ({exc}): start one, or check the --scheduler address"
        ) from exc
    try:
        shared = client.scatter(payload, broadcast=True)
        futures = [client.submit(render_shard, job, s0, s1, shared, pure=False) for s0, s1 in todo]
        try:
            return [report(f.result()) for f in distributed.as_completed(futures)]
        except BaseException:
            client.cancel(futures)  # the first failure stops the run: no shard is started after it
            raise
    finally:
        client.close()


def _distributed() -> Any:
    try:
        return importlib.import_module("distributed")
    except ImportError as exc:
        raise MissingDependencyError(
            "--scheduler needs dask.distributed: pip install 'sdprep[distributed]'"
        ) from exc


__all__ = ["execute", "run_dask", "run_local_pool", "run_serial"]

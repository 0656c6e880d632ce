"""What the event loops of a remote store report after an outage: the failed requests, to the debug log.

A URL store's requests run on event-loop threads, not in the calling thread: zarr's
(``zarr.core.sync``, every ``FsspecStore`` call: shard writes, the ``done`` flags, metadata) and
fsspec's (``fsspec.asyn``, the synchronous s3fs calls: the writer lock, listings). aiohttp sends a
request's body in a task of its own (``ClientRequest.write_bytes``) beside the task that reads the
response. When the endpoint goes down during an upload, the response side fails first: botocore
raises ``EndpointConnectionError`` / ``ConnectionClosedError`` to the store call, which sdprep turns
into its one error line (:mod:`sdprep.store.location`). The body task then fails too ("Cannot
write to closing transport"), but nothing awaits it any more (aiohttp dropped it with the
response), so when it is collected asyncio hands "Task exception was never retrieved" to the
loop's exception handler, whose default logs it on the ``asyncio`` logger at ERROR with the
traceback: on the terminal, after or before sdprep's line, in whichever process made the request
(the driver, a pool helper, a dask worker).

:func:`install_storage_handlers` gives both loops, in this process, a handler that retrieves
exactly those leftovers (a task whose exception is a storage error: ``OSError``, botocore's or
aiohttp's; a request task still pending when the loop is torn down at exit) and logs them on
``sdprep.store`` at DEBUG (``sdprep -vv`` shows them); every other report goes to the handler
that was there before (asyncio's default), unchanged. The failure itself is never hidden: the
store call that started the request raised it already. Every opening of a URL store
(:meth:`sdprep.store.location.StoreLocation.zarr_store` and ``.fs``) installs the handlers, so
each process that talks to a store has them before its first request.
"""

from __future__ import annotations

import asyncio
import importlib
import logging
import threading
import weakref
from typing import Any, Final

log = logging.getLogger("sdprep.store")

# Modules whose tasks are a store's requests (a leftover of one is not a failure of its own).
_REQUEST_MODULES: Final[tuple[str, ...]] = ("aiohttp", "aiobotocore", "botocore", "s3fs", "fsspec", "zarr")
_installed: weakref.WeakSet[asyncio.AbstractEventLoop] = weakref.WeakSet()
_lock = threading.Lock()


def _storage_loops() -> list[asyncio.AbstractEventLoop]:
    """The I/O loops of zarr and fsspec in this process (each started if it is not yet)."""
    loops = []
    try:
        from zarr.core.sync import _get_loop

        loops.append(_get_loop())
    except ImportError:  # another zarr layout: its loop keeps asyncio's default handler
        pass
    try:
        from fsspec.asyn import get_loop

        loops.append(get_loop())
    except ImportError:
        pass
    return loops


def install_storage_handlers() -> None:
    """Give zarr's and fsspec's I/O loops of this process the handler of the module docstring (once)."""
    for loop in _storage_loops():
        with _lock:
            if loop in _installed:
                continue
            _installed.add(loop)
            previous = loop.get_exception_handler()
        loop.set_exception_handler(_handler(previous))


def _handler(previous: Any) -> Any:
    def handle(loop: asyncio.AbstractEventLoop, context: dict[str, Any]) -> None:
        leftover = request_leftover(context)
        if leftover is not None:
            log.debug("a request of a failed store call: %s", leftover)
        elif previous is not None:
            previous(loop, context)
        else:
            loop.default_exception_handler(context)

    return handle


def request_leftover(context: dict[str, Any]) -> str | None:
    """What ``context`` (asyncio's exception-handler context) reports, when it is a failed request's leftover.

    That is: a task or future whose exception is a storage error (the store call it belonged to
    has raised already), or a task of the storage libraries still pending when it was destroyed
    (the loop stopped at exit with a request in flight). None for anything else.
    """
    exc = context.get("exception")
    message = str(context.get("message", ""))
    task = context.get("task") or context.get("future")
    if isinstance(exc, storage_errors()):
        return f"{message}: {type(exc).__name__}: {exc} ({_name(task)})"
    if exc is None and message.startswith("Task was destroyed but it is pending") and _from_requests(task):
        return f"{message} ({_name(task)})"
    return None


def _coroutine(task: Any) -> Any:
    get_coro = getattr(task, "get_coro", None)
    return get_coro() if callable(get_coro) else None


def _from_requests(task: Any) -> bool:
    code = getattr(_coroutine(task), "cr_code", None)
    path = str(getattr(code, "co_filename", "")).replace("\\", "/")
    return any(f"/{name}/" in path for name in _REQUEST_MODULES)


def _name(task: Any) -> str:
    coro = _coroutine(task)
    return getattr(coro, "__qualname__", None) or type(task).__name__


# Packages whose exceptions mean "the store could not be reached or written" (besides OSError).
_STORAGE_ERROR_MODULES = (
    ("botocore.exceptions", ("BotoCoreError", "ClientError")),
    ("aiohttp", ("ClientError",)),
)


def storage_errors() -> tuple[type[BaseException], ...]:
    """The exception types that mean a store could not be reached, read or written."""
    found: list[type[BaseException]] = [OSError]
    for module, names in _STORAGE_ERROR_MODULES:
        try:
            mod = importlib.import_module(module)
        except ImportError:
            continue
        found += [getattr(mod, name) for name in names]
    return tuple(found)


__all__ = ["install_storage_handlers", "request_leftover"]

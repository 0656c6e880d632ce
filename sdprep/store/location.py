"""Where a store lives: a local folder or an object-store URL (docs/scale.md), and its I/O errors.

``--store`` takes a path (``runs/train.zarr``) or a URL with a scheme fsspec knows
(``s3://bucket/prefix/train.zarr``, ``gs://...``, ``memory://...``); ``file://`` URLs are local
paths. A URL store is opened through zarr's :class:`zarr.storage.FsspecStore` (for ``s3://``:
s3fs over botocore), chosen over zarr's obstore-based store by measurement and for its credential
chain (docs/scale.md): keys, endpoint and region come from botocore's standard chain (environment
such as ``AWS_ENDPOINT_URL`` / ``AWS_PROFILE``, ``~/.aws/config`` and ``credentials``, instance
roles), never from the command line or the manifest.

:func:`store_errors` turns what the network or the object store raises (no endpoint, no bucket,
denied, a local disk full) into one :class:`sdprep.errors.StoreAccessError` line naming the store
and the fix; it pickles, so a worker process's failure reaches the driver whole.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Final

from sdprep.errors import MissingDependencyError, SdprepError, StoreAccessError
from sdprep.store.loops import install_storage_handlers, storage_errors

#: The writer lock's file (object) name inside a store.
LOCK_NAME: Final[str] = ".sdprep-writer.lock"
# s3fs reads a whole object with a HEAD (its size) and then parallel ranged GETs; a shard is a few
# hundred kB to a few MB, so one plain GET per shard is both fewer requests and faster.
_STORAGE_OPTIONS: dict[str, dict[str, Any]] = {"s3": {"max_concurrency": 1}, "s3a": {"max_concurrency": 1}}
# fsspec implementations by scheme, for a one-line install hint when one is missing.
_PROTOCOL_PACKAGES = {
    "s3": "s3fs",
    "s3a": "s3fs",
    "gs": "gcsfs",
    "gcs": "gcsfs",
    "az": "adlfs",
    "abfs": "adlfs",
}


@dataclass(frozen=True)
class StoreLocation:
    """A store's location: ``url`` as given (a local path or a URL); ``local`` its folder when local."""

    url: str
    local: Path | None

    @classmethod
    def parse(cls, location: str | Path) -> StoreLocation:
        """A location from ``--store``'s value (paths and ``file://`` URLs are local).

        Parsed once where a location enters (a config, an ``open_store`` call, a worker's job);
        everything below takes the :class:`StoreLocation`.
        """
        text = str(location)
        if isinstance(location, Path) or "://" not in text:
            return cls(text, Path(text))
        scheme = text.split("://", 1)[0].lower()
        if scheme == "file":
            return cls(text, Path(text.split("://", 1)[1]))
        return cls(text.rstrip("/"), None)

    @property
    def remote(self) -> bool:
        """Whether the store is at a URL (object storage), not in a local folder."""
        return self.local is None

    @property
    def scheme(self) -> str:
        """The URL's scheme (``s3``), ``file`` for a local folder."""
        return "file" if self.local is not None else self.url.split("://", 1)[0].lower()

    def __str__(self) -> str:
        return self.url

    def resolved(self) -> str:
        """The location for a report: the absolute folder, or the URL."""
        return self.url if self.local is None else str(self.local.resolve())

    def zarr_store(self, read_only: bool) -> Any:
        """A zarr v3 store at this location: a folder path for zarr's LocalStore, else an FsspecStore."""
        if self.local is not None:
            return str(self.local)
        from zarr.storage import FsspecStore

        self._check_protocol()
        install_storage_handlers()  # a failed request's leftovers go to the debug log (loops.py)
        return FsspecStore.from_url(
            self.url, storage_options=_STORAGE_OPTIONS.get(self.scheme), read_only=read_only
        )

    @cached_property
    def fs(self) -> Any:
        """A synchronous fsspec filesystem of a URL store (the lock, sizes, existence checks)."""
        import fsspec.core

        self._check_protocol()
        install_storage_handlers()
        fs, _ = fsspec.core.url_to_fs(self.url, **_STORAGE_OPTIONS.get(self.scheme, {}))
        return fs

    def key(self, name: str) -> str:
        """The full path (fsspec) of the object ``name`` under a URL store."""
        import fsspec.core

        _, root = fsspec.core.url_to_fs(self.url)
        return f"{root.rstrip('/')}/{name}"

    def exists(self) -> bool:
        """Whether anything (a store, a lock) is at this location."""
        if self.local is not None:
            return self.local.exists()
        with store_errors(self, "reach"):
            return bool(self.fs.exists(self.key("zarr.json")) or self.fs.exists(self.key(LOCK_NAME)))

    def has_group(self) -> bool:
        """Whether a zarr group (``zarr.json``) is at this location."""
        if self.local is not None:
            return (self.local / "zarr.json").exists()
        with store_errors(self, "reach"):
            return bool(self.fs.exists(self.key("zarr.json")))

    def why_missing(self) -> str:
        """Why no store is at this URL: its bucket (the URL's first path part) is absent, or it is."""
        import fsspec.core

        _, root = fsspec.core.url_to_fs(self.url)
        bucket = root.split("/", 1)[0]
        with store_errors(self, "reach"):
            if bucket and bucket != root and not self.fs.exists(bucket):
                return f"bucket {bucket} does not exist (create it, or fix the URL)"
        return "no zarr.json there (written by `sdprep rasterize`?)"

    def sizes(self) -> dict[str, int]:
        """Every object of the store (path relative to the store -> bytes)."""
        if self.local is not None:
            return {
                str(p.relative_to(self.local)): p.stat().st_size for p in self.local.rglob("*") if p.is_file()
            }
        with store_errors(self, "list"):
            root = self.key("").rstrip("/")
            found = self.fs.find(root, detail=True)
        return {name[len(root) + 1 :]: int(info["size"]) for name, info in found.items()}

    def _check_protocol(self) -> None:
        import fsspec

        try:
            fsspec.get_filesystem_class(self.scheme)
        except (ImportError, ValueError) as exc:
            package = _PROTOCOL_PACKAGES.get(self.scheme)
            hint = (
                "pip install 'sdprep[s3]'"
                if package == "s3fs"
                else f"install {package or 'its fsspec package'}"
            )
            raise MissingDependencyError(
                f"store {self.url}: no fsspec implementation of {self.scheme}:// is installed ({hint})"
            ) from exc


def describe(location: StoreLocation, action: str, exc: BaseException, what: str | None = None) -> str:
    """One line: what failed on which store (``what``: the object, when known), why, and what to do."""
    reason = " ".join(str(exc).split()) or type(exc).__name__
    target = f"store {location.url}" + (f" ({what})" if what else "")
    name = type(exc).__name__
    if location.remote:
        if isinstance(exc, (ConnectionError, TimeoutError)) or name in (
            "EndpointConnectionError",
            "ConnectTimeoutError",
            "ConnectionClosedError",
            "ReadTimeoutError",
            "ClientConnectorError",
            "ServerDisconnectedError",
            "ConnectionError",
        ):
            fix = "check AWS_ENDPOINT_URL (or the store's endpoint) and the network"
        elif isinstance(exc, PermissionError) or "AccessDenied" in reason or "InvalidAccessKeyId" in reason:
            fix = "check the credentials (AWS_ACCESS_KEY_ID / AWS_SECRET_ACCESS_KEY, AWS_PROFILE or ~/.aws)"
        elif isinstance(exc, FileNotFoundError) or "NoSuchBucket" in reason:
            fix = "the bucket does not exist: create it or fix the URL"
        else:
            fix = "check the store URL, the endpoint and the credentials"
        return f"cannot {action} {target}: {reason} ({fix})"
    return f"cannot {action} {target}: {reason}"


@contextmanager
def store_errors(location: StoreLocation, action: str, what: str | None = None) -> Iterator[None]:
    """Turn a storage failure inside the block into a one-line :class:`StoreAccessError`.

    ``action`` is the verb of the message ("write", "read", "open"); ``what`` names the part of the
    store (an array's shard and its object). Errors of sdprep itself pass.
    """
    try:
        yield
    except SdprepError:
        raise
    except storage_errors() as exc:
        raise StoreAccessError(describe(location, action, exc, what)) from exc


__all__ = ["LOCK_NAME", "StoreLocation", "describe", "storage_errors", "store_errors"]

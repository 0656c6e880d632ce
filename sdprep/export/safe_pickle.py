"""Info files as pickles that run no code when loaded: a writer portable across numpy 1 and 2, a safe reader.

MapTRv2's loader reads its info file with ``pickle.load`` (mmcv's ``load``), so the file sdprep
writes is a pickle; it holds only dicts, lists, strings, numbers and numpy arrays. Such a pickle names
three globals: numpy's ``_reconstruct``, ``ndarray`` and ``dtype``. numpy 2 writes the first as
``numpy._core.multiarray._reconstruct``, a module numpy 1 (MapTR's environments) does not have;
:func:`dump` writes the numpy 1 name ``numpy.core.multiarray._reconstruct``, which both load.

:class:`SafeUnpickler` resolves only those numpy names (both spellings, and numpy's scalar and
frombuffer helpers) and a few inert builtins; any other global, such as ``os.system`` or
``builtins.eval``, is refused with :class:`UnsafePickleError` before anything is called.
"""

from __future__ import annotations

import importlib
import io
import pickle
from pathlib import Path
from typing import IO, Any, Final

import numpy as np

from sdprep.atomic import atomic_path
from sdprep.errors import InputFileError

#: The pickle protocol written: 4 (Python >= 3.4; MapTR's environments run 3.7 / 3.8).
PROTOCOL: Final[int] = 4
# numpy globals a pickle of arrays may name (numpy 1 and numpy 2 module paths) -> where they live now
_NUMPY_GLOBALS: Final[dict[tuple[str, str], tuple[str, str]]] = {
    ("numpy", "ndarray"): ("numpy", "ndarray"),
    ("numpy", "dtype"): ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"): ("multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"): ("multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"): ("multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"): ("multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"): ("numeric", "_frombuffer"),
    ("numpy._core.numeric", "_frombuffer"): ("numeric", "_frombuffer"),
}
# builtins that construct inert values (never a callable that runs code: no eval, getattr, __import__)
_BUILTINS: Final[frozenset[str]] = frozenset({"complex", "set", "frozenset", "bytearray", "slice", "range"})


class UnsafePickleError(InputFileError, pickle.UnpicklingError):
    """A pickle names a global other than numpy's array reconstruction and inert builtins."""


def _numpy_core(name: str) -> Any:
    """The module ``numpy._core.<name>`` (numpy 2) or ``core.<name>`` (numpy 1), whichever this numpy has."""
    try:
        return importlib.import_module(f"numpy._core.{name}")
    except ImportError:  # numpy 1
        return importlib.import_module(f"numpy.core.{name}")


class SafeUnpickler(pickle.Unpickler):
    """An unpickler that resolves only numpy's array globals and inert builtins (see the module doc)."""

    source = "pickle"

    def find_class(self, module: str, name: str) -> Any:
        """The global ``module.name`` if it is allowed; :class:`UnsafePickleError` otherwise."""
        if module == "builtins" and name in _BUILTINS:
            return getattr(importlib.import_module("builtins"), name)
        where = _NUMPY_GLOBALS.get((module, name))
        if where is not None:
            mod, attr = where
            return getattr(np if mod == "numpy" else _numpy_core(mod), attr)
        raise UnsafePickleError(
            f"{self.source} names the global {module}.{name}, which the safe reader does not load (only "
            "numpy arrays and plain values are allowed): it was not written by `sdprep export`; export again"
        )


def safe_load(fh: IO[bytes], source: str = "pickle") -> Any:
    """Unpickle ``fh`` with :class:`SafeUnpickler`; ``source`` names the file in errors."""
    unpickler = SafeUnpickler(fh)
    unpickler.source = source
    return unpickler.load()


def safe_load_path(path: Path) -> Any:
    """:func:`safe_load` of the file ``path``; one error line for a missing, truncated or unsafe file."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path} not found: write it with `sdprep export maptrv2 --out {path}`")
    try:
        with open(path, "rb") as fh:
            return safe_load(fh, str(path))
    except UnsafePickleError:
        raise
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, IndexError) as exc:
        raise InputFileError(f"{path} is not a readable info pickle ({exc}): export it again") from None


class _PortablePickler(pickle._Pickler):
    """The pure-Python pickler, writing numpy 2's ``numpy._core`` globals under numpy 1's ``numpy.core``.

    numpy 2 keeps ``numpy.core`` as an alias of ``numpy._core``, so the names load under both.
    """

    def save_global(self, obj: Any, name: str | None = None) -> None:  # noqa: D102 (pickle's hook)
        me: Any = self  # the pure-Python pickler's internals (save, write, memoize) are not in typeshed
        module = getattr(obj, "__module__", None) or ""
        if module.startswith("numpy._core") and me.proto >= 4:
            me.save(module.replace("numpy._core", "numpy.core", 1))
            me.save(name or obj.__qualname__)
            me.write(pickle.STACK_GLOBAL)
            me.memoize(obj)
            return
        base: Any = pickle._Pickler
        base.save_global(self, obj, name)


def dumps(document: Any) -> bytes:
    """``document`` pickled with numpy 1's module names (:class:`_PortablePickler`, protocol 4)."""
    buf = io.BytesIO()
    _PortablePickler(buf, protocol=PROTOCOL).dump(document)
    return buf.getvalue()


def dump(document: Any, path: Path) -> None:
    """Write :func:`dumps` of ``document`` to ``path`` atomically."""
    data = dumps(document)
    with atomic_path(Path(path)) as tmp:
        tmp.write_bytes(data)


__all__ = ["PROTOCOL", "SafeUnpickler", "UnsafePickleError", "dump", "dumps", "safe_load", "safe_load_path"]

"""Torch files read as data: :func:`read_state` loads with ``weights_only=True``, or one clear error.

Below both the model (:meth:`sdprep.bev.model.BlosBev.load_weights`) and the checkpoints
(:mod:`sdprep.bev.checkpoint`), so that neither imports the other's reader. A file that would build
any object other than tensors and plain values (a pickle whose ``__reduce__`` runs a function, say)
is refused before anything in it runs (docs/model.md, "Checkpoints").
"""

from __future__ import annotations

import pickle
import re
import warnings
import zipfile
from pathlib import Path
from typing import Any

import torch

from sdprep.errors import InputFileError

# What torch's weights-only unpickler says when a file asks for a global it does not allow.
_UNSAFE_MARK = "Unsupported global"


def read_state(path: Path, what: str, map_location: str | torch.device = "cpu") -> Any:
    """The plain data in the torch file ``path``, loaded with ``weights_only=True``.

    ``what`` names the option the file came from (``--resume``, ``evaluate --checkpoint`` ...) in
    the one-line :class:`InputFileError` raised for a missing, unreadable, damaged or unsafe file.
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{what}: {path} not found")
    try:
        with warnings.catch_warnings():  # torch warns about pickle protocols it did not write
            warnings.filterwarnings("ignore", message="Detected pickle protocol")
            return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        if _UNSAFE_MARK in str(exc):
            raise InputFileError(
                f"{what}: {path} holds pickled code or objects other than tensors and plain values; "
                "refused unread (sdprep loads checkpoints as data only): use a checkpoint written by "
                "`sdprep train`, or re-save the weights as a plain state dict"
            ) from None
        raise _damaged(what, path, exc) from None
    except (RuntimeError, EOFError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise _damaged(what, path, exc) from None
    except OSError as exc:
        raise InputFileError(f"{what}: {path} cannot be read ({exc.strerror or exc})") from None


def _damaged(what: str, path: Path, exc: Exception) -> InputFileError:
    return InputFileError(
        f"{what}: {path} is damaged or not a torch checkpoint ({path.stat().st_size} bytes; torch: "
        f"{_torch_reason(exc)}); use an intact copy (train again, or copy the file again)"
    )


def _torch_reason(exc: Exception) -> str:
    """The informative part of torch's (long, multi-line) load error, on one short line."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(exc))
    _, mark, rest = text.partition("WeightsUnpickler error:")
    lines = [ln.strip() for ln in (rest if mark else text).splitlines() if ln.strip()]
    if not lines:
        return type(exc).__name__
    first = lines[0].split(". ")[0].rstrip(".")
    return first if len(first) <= 100 else first[:97] + "..."

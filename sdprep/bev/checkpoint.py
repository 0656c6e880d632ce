"""Checkpoints as data: written by ``sdprep train``, read by ``--resume``, ``--init-weights``, ``evaluate``.

A checkpoint is a ``torch.save`` file of plain data only: tensors, and dicts / lists of str, int,
float, bool and None (the model's and the optimizer's state dicts as torch gives them, the epoch,
both configs as JSON-able dicts). Every read goes through :func:`read_state`, which loads with
``weights_only=True``: a file that would build any other object (a pickle whose ``__reduce__`` runs
a function, say) is refused before anything in it runs. A damaged file (truncated, garbage bytes)
and a file of the wrong shape are one :class:`InputFileError` naming the file (docs/model.md,
"Checkpoints").
"""

from __future__ import annotations

import pickle
import re
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from sdprep.atomic import atomic_path
from sdprep.bev.config import ModelConfig, TrainConfig
from sdprep.bev.model import BlosBev
from sdprep.errors import ConfigError, InputFileError

CHECKPOINT_NAME = "checkpoint.pt"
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


@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint of :func:`save_checkpoint`, checked for the keys its use needs.

    ``optimizer_state`` and ``epoch`` are None in a file that holds only the model (what
    ``evaluate`` needs); ``--resume`` asks for them with :meth:`training_state`.
    """

    path: Path
    model_state: dict[str, Any]
    model_config: ModelConfig
    optimizer_state: dict[str, Any] | None = None
    epoch: int | None = None

    @classmethod
    def read(cls, path: Path, what: str, map_location: str | torch.device = "cpu") -> Checkpoint:
        """Read and check ``path``; errors name ``what``, the file and the missing or bad key."""
        doc = read_state(path, what, map_location)
        need = ("model", "model_config")
        missing = [k for k in need if k not in doc] if isinstance(doc, dict) else list(need)
        if missing:
            raise InputFileError(
                f"{what}: {path} is not a checkpoint of `sdprep train` (no {', '.join(missing)}); "
                "pass the checkpoint.pt a training run wrote"
            )
        kinds = {"model": dict, "model_config": dict, "optimizer": dict, "epoch": int}
        bad = [
            f"{k} is a {type(doc[k]).__name__}"
            for k, kind in kinds.items()
            if not isinstance(doc.get(k, kind()), kind)
        ]
        if bad:
            raise InputFileError(
                f"{what}: {path} is not a checkpoint of `sdprep train` ({', '.join(bad)}); "
                "pass the checkpoint.pt a training run wrote"
            )
        try:
            model_config = ModelConfig.from_dict(dict(doc["model_config"]))
        except ConfigError as exc:
            raise InputFileError(f"{what}: {path} has a bad model_config: {exc}") from None
        return cls(Path(path), doc["model"], model_config, doc.get("optimizer"), doc.get("epoch"))

    def training_state(self, what: str) -> tuple[dict[str, Any], int]:
        """(optimizer state, epoch) for resuming; a file without them is an error naming ``what``."""
        if self.optimizer_state is None or self.epoch is None:
            raise InputFileError(
                f"{what}: {self.path} holds no optimizer state / epoch (a weights-only file); "
                "resume from the checkpoint.pt a training run wrote, or start with --init-weights"
            )
        return self.optimizer_state, self.epoch


def save_checkpoint(
    path: Path, model: BlosBev, optimizer: torch.optim.Optimizer, epoch: int, cfg: TrainConfig
) -> None:
    """Write the checkpoint of ``epoch`` atomically: plain tensors and JSON-able values only."""
    with atomic_path(path) as tmp:
        torch.save(
            {
                "model": model.state_dict(),
                "optimizer": optimizer.state_dict(),
                "epoch": epoch,
                "model_config": model.cfg.to_dict(),
                "train_config": cfg.to_dict(),
            },
            tmp,
        )


def load_weights_into(model: BlosBev, path: Path, what: str, state: dict[str, Any]) -> None:
    """A checkpoint's weights into ``model``, exactly, or one clear error."""
    try:
        model.load_state_dict(state)
    except (RuntimeError, TypeError, AttributeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(
            f"{what}: {path} does not fit a {model.cfg.variant} model of width {model.cfg.width} "
            f"on this store ({first}); use the --model / --width it was trained with"
        ) from None


def resume_into(
    model: BlosBev, optimizer: torch.optim.Optimizer, path: Path, device: str | torch.device
) -> int:
    """Restore model and optimizer from the checkpoint at ``path``; returns the epoch to start at."""
    ckpt = Checkpoint.read(path, "--resume", map_location=device)
    optimizer_state, epoch = ckpt.training_state("--resume")
    load_weights_into(model, path, "--resume", ckpt.model_state)
    try:
        optimizer.load_state_dict(optimizer_state)
    except (ValueError, KeyError, TypeError) as exc:
        raise InputFileError(
            f"--resume: the optimizer state in {path} does not fit this model ({exc}); "
            "resume with the --model / --width it was trained with"
        ) from None
    return epoch + 1


def init_from(model: BlosBev, path: Path) -> tuple[int, int]:
    """Copy every tensor of a local checkpoint (or state dict) whose name and shape ``model`` shares.

    So a fused model can start from an ``lss`` run's camera branch and an ``sd_only`` run's SD
    branch (one file after the other; later files win). Returns (tensors copied, tensors in
    ``model``); a file of which less than half fits (another width, other channels) is an error.
    """
    raw = read_state(Path(path), "--init-weights")
    state = raw["model"] if isinstance(raw, dict) and "model" in raw else raw
    if not isinstance(state, dict):
        raise InputFileError(
            f"--init-weights: {path} holds a {type(state).__name__}, not a state dict or a checkpoint "
            "of `sdprep train`"
        )
    own = model.state_dict()
    fits = {
        k: v for k, v in state.items() if k in own and isinstance(v, torch.Tensor) and v.shape == own[k].shape
    }
    copied = sum(1 for v in fits.values() if v.dim() > 0)  # batch-norm counters fit anything
    held = sum(1 for v in state.values() if isinstance(v, torch.Tensor) and v.dim() > 0)
    if 2 * copied < held:  # e.g. another --width: only a bias or two happen to share a shape
        raise ConfigError(
            f"--init-weights: only {copied} of the {held} tensors of {path} fit a {model.cfg.variant} "
            f"model of width {model.cfg.width} on this store; use the --width (and SD channels) it was "
            "trained with"
        )
    own.update(fits)
    model.load_state_dict(own)
    return copied, sum(1 for v in own.values() if v.dim() > 0)


def load_checkpoint(path: Path, what: str = "checkpoint") -> BlosBev:
    """The model stored in a checkpoint written by ``sdprep train`` (``what``: the option, for errors)."""
    ckpt = Checkpoint.read(Path(path), what)
    model = BlosBev(ckpt.model_config)
    try:
        model.load_state_dict(ckpt.model_state)
    except (RuntimeError, TypeError, AttributeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputFileError(
            f"{what}: the weights in {path} do not fit the model its model_config describes ({first}); "
            "the file is damaged or was edited: use the checkpoint.pt a training run wrote"
        ) from None
    return model


__all__ = [
    "CHECKPOINT_NAME",
    "Checkpoint",
    "init_from",
    "load_checkpoint",
    "load_weights_into",
    "read_state",
    "resume_into",
    "save_checkpoint",
]

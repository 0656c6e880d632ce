"""Checkpoints as data: written by ``sdprep train``, read by ``--resume``, ``--init-weights``, ``evaluate``.

A checkpoint is a ``torch.save`` file of plain data only: tensors, and dicts / lists of str, int,
float, bool and None (the model's and the optimizer's state dicts as torch gives them, the epoch,
both configs as JSON-able dicts). Every read goes through :func:`read_state`, which loads with
``weights_only=True``: a file that would build any other object (a pickle whose ``__reduce__`` runs
a function, say) is refused before anything in it runs. A damaged file (truncated, garbage bytes)
and a file of the wrong shape are one :class:`InputFileError` naming the file (docs/model.md,
"Checkpoints"). A checkpoint records the model layout it was written for (``layout``); one of
another layout (the channel plan before the paper's) is refused in one line naming the mismatch.

Every weight loader (:func:`load_image_weights`, :func:`init_from`, :func:`load_checkpoint`) logs
how many tensors it copied of how many, and fails in one line when nothing fits or a tensor the
model needs is missing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from sdprep.atomic import atomic_path, sha256_of
from sdprep.bev.config import B0_IMAGENET_FILE, B0_IMAGENET_SHA256_PREFIX, ModelConfig, TrainConfig
from sdprep.bev.model import B0_UNUSED, BlosBev, load_weights_into
from sdprep.bev.weights import read_state
from sdprep.errors import ConfigError, InputFileError

CHECKPOINT_NAME = "checkpoint.pt"
# The model layout this sdprep builds. 1 (no ``layout`` key): H/2 with C and H/8 with 4C, a 3-block
# SD encoder, the small trunk only. 2: the paper's channel plan (2C at H/2, 8C at H/8, VGG-16's
# blocks 1-4) and the image trunk in the model config.
MODEL_LAYOUT = 2
_LAYOUTS = {
    1: "C at H/2, 4C at H/8, a 3-block SD encoder, the small image trunk",
    2: "the paper's channel plan: 2C at H/2, 8C at H/8, VGG-16 blocks 1-4, the image trunk named",
}
Log = Callable[[str], object]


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
    step: int | None = None  # the global step after ``epoch`` (None in files before step budgets)
    rng: dict[str, Any] | None = None  # torch's generator states (drop-connect draws from them)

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
        _check_layout(doc, path, what)
        kinds = {"model": dict, "model_config": dict, "optimizer": dict, "epoch": int, "rng": dict}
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
        return cls(
            Path(path),
            doc["model"],
            model_config,
            doc.get("optimizer"),
            doc.get("epoch"),
            doc.get("step"),
            doc.get("rng"),
        )

    def training_state(self, what: str) -> tuple[dict[str, Any], int]:
        """(optimizer state, epoch) for resuming; a file without them is an error naming ``what``."""
        if self.optimizer_state is None or self.epoch is None:
            raise InputFileError(
                f"{what}: {self.path} holds no optimizer state / epoch (a weights-only file); "
                "resume from the checkpoint.pt a training run wrote, or start with --init-weights"
            )
        return self.optimizer_state, self.epoch


def _check_layout(doc: dict[str, Any], path: Path, what: str) -> None:
    """A checkpoint of another model layout: one line naming both layouts."""
    layout = doc.get("layout", 1)
    if layout != MODEL_LAYOUT:
        was = _LAYOUTS.get(layout, "unknown") if isinstance(layout, int) else "unknown"
        raise InputFileError(
            f"{what}: {path} holds model layout {layout} ({was}); this sdprep builds layout "
            f"{MODEL_LAYOUT} ({_LAYOUTS[MODEL_LAYOUT]}): train the model again (docs/model.md, "
            '"Checkpoints")'
        )


def rng_state(device: str | torch.device) -> dict[str, torch.Tensor]:
    """The generator states of torch (CPU, and the CUDA device's): B0's drop-connect draws from them."""
    state = {"cpu": torch.get_rng_state()}
    if torch.device(device).type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state


def save_checkpoint(
    path: Path,
    model: BlosBev,
    optimizer: torch.optim.Optimizer,
    epoch: int,
    cfg: TrainConfig,
    step: int | None = None,
) -> None:
    """Write the checkpoint of ``epoch`` atomically: plain tensors and JSON-able values only."""
    device = next(model.parameters()).device
    with atomic_path(path) as tmp:
        torch.save(
            {
                "layout": MODEL_LAYOUT,
                "model": model.state_dict(),
                "optimizer": optimizer.state_dict(),
                "epoch": epoch,
                "step": step,
                "rng": rng_state(device),
                "model_config": model.cfg.to_dict(),
                "train_config": cfg.to_dict(),
            },
            tmp,
        )


def resume_into(
    model: BlosBev, optimizer: torch.optim.Optimizer, path: Path, device: str | torch.device
) -> tuple[int, int | None]:
    """Restore model, optimizer and torch's generators from the checkpoint at ``path``.

    Returns (the epoch to start at, the global step reached, or None in a file without it).
    """
    ckpt = Checkpoint.read(path, "--resume", map_location="cpu")
    optimizer_state, epoch = ckpt.training_state("--resume")
    load_weights_into(model, path, "--resume", ckpt.model_state)
    try:
        optimizer.load_state_dict(optimizer_state)
    except (ValueError, KeyError, TypeError) as exc:
        raise InputFileError(
            f"--resume: the optimizer state in {path} does not fit this model ({exc}); "
            "resume with the --model / --width it was trained with"
        ) from None
    rng = ckpt.rng or {}
    if isinstance(rng.get("cpu"), torch.Tensor):
        torch.set_rng_state(rng["cpu"])
    if isinstance(rng.get("cuda"), torch.Tensor) and torch.device(device).type == "cuda":
        torch.cuda.set_rng_state(rng["cuda"], device)
    return epoch + 1, ckpt.step


def _tensors(state: dict[str, Any]) -> dict[str, torch.Tensor]:
    """The weights of a state dict: its tensors but batch norm's counters (0-d, they fit anything)."""
    return {k: v for k, v in state.items() if isinstance(v, torch.Tensor) and v.dim() > 0}


def init_from(model: BlosBev, path: Path, log: Log | None = None) -> tuple[int, int]:
    """Copy every tensor of a local checkpoint (or state dict) whose name and shape ``model`` shares.

    So a fused model can start from an ``lss`` run's camera branch and an ``sd_only`` run's SD
    branch (one file after the other; later files win). Returns (tensors copied, tensors in
    ``model``), also logged; a file of which nothing or less than half fits (another width, other
    channels, another layout) is an error.
    """
    raw = read_state(Path(path), "--init-weights")
    if isinstance(raw, dict) and "model" in raw and "model_config" in raw:
        _check_layout(raw, Path(path), "--init-weights")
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
    copied, held, total = len(_tensors(fits)), len(_tensors(state)), len(_tensors(own))
    if copied == 0 or 2 * copied < held:  # e.g. another --width: only a bias or two share a shape
        raise ConfigError(
            f"--init-weights: only {copied} of the {held} tensors of {path} fit a {model.cfg.variant} "
            f"model of width {model.cfg.width} with the {model.cfg.image_trunk} trunk on this store; "
            "use the --width / --image-trunk (and SD channels) it was trained with"
        )
    own.update(fits)
    model.load_state_dict(own)
    if log is not None:
        log(f"--init-weights {path}: copied {copied} of the model's {total} tensors ({held} in the file)")
    return copied, total


def load_image_weights(model: BlosBev, path: Path, log: Log | None = None) -> tuple[int, int]:
    """efficientnet-pytorch's ImageNet B0 state dict (a local file) into the model's B0 trunk.

    Every trunk tensor must be in the file under efficientnet-pytorch's name with its shape (a
    missing or misshapen one is a one-line error naming it); the file's unused tensors (the
    classifier head LSS drops, :data:`~sdprep.bev.model.B0_UNUSED`) are counted, not copied.
    Returns (tensors copied, tensors in the trunk), logged with the file's sha256.
    """
    what = "--image-weights"
    if model.lift is None or model.cfg.image_trunk != "efficientnet-b0":
        raise ConfigError(f"{what} {path}: the model has no efficientnet-b0 image trunk to load it into")
    raw = read_state(Path(path), what)
    if not isinstance(raw, dict):
        raise InputFileError(f"{what}: {path} holds a {type(raw).__name__}, not a state dict")
    trunk = model.lift.trunk
    own = trunk.state_dict()
    need = _tensors(own)
    file_tensors = _tensors(raw)
    missing = [k for k in need if k not in file_tensors]
    if len(missing) == len(need):
        raise ConfigError(
            f"{what}: none of the {len(file_tensors)} tensors of {path} fits the efficientnet-b0 trunk "
            f"(it needs efficientnet-pytorch's names, e.g. {next(iter(need))}); pass efficientnet-pytorch's "
            f"ImageNet file {B0_IMAGENET_FILE}"
        )
    if missing:
        raise ConfigError(
            f"{what}: {path} lacks {len(missing)} of the trunk's {len(need)} tensors (first: {missing[0]}); "
            f"pass the complete B0 state dict ({B0_IMAGENET_FILE})"
        )
    bad = [k for k, v in need.items() if file_tensors[k].shape != v.shape]
    if bad:
        raise ConfigError(
            f"{what}: {path} has {bad[0]} of shape {tuple(file_tensors[bad[0]].shape)} where the B0 trunk "
            f"needs {tuple(need[bad[0]].shape)}; it is not an EfficientNet-B0 file"
        )
    own.update({k: v for k, v in raw.items() if k in own and isinstance(v, torch.Tensor)})
    trunk.load_state_dict(own)
    unused = [k for k in file_tensors if k not in own]
    dropped = sum(1 for k in unused if k.split(".")[0] in B0_UNUSED)
    digest = sha256_of(Path(path))
    prefix = "matches" if digest.startswith(B0_IMAGENET_SHA256_PREFIX) else "differs from"
    if log is not None:
        log(
            f"{what} {path}: copied {len(need)} of the trunk's {len(need)} tensors; {len(unused)} file "
            f"tensors unused ({dropped} of them the head LSS drops: {', '.join(B0_UNUSED)}); sha256 "
            f"{digest} ({prefix} the {B0_IMAGENET_SHA256_PREFIX} of the published file's name)"
        )
    return len(need), len(need)


def load_checkpoint(path: Path, what: str = "checkpoint", log: Log | None = print) -> BlosBev:
    """The model stored in a checkpoint written by ``sdprep train`` (``what``: the option, for errors).

    Every tensor of the model must come from the file (a missing one is an error); the count is
    logged.
    """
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
    if log is not None:
        n = len(_tensors(model.state_dict()))
        log(f"{what} {path}: copied {n} of the model's {n} tensors")
    return model


__all__ = [
    "CHECKPOINT_NAME",
    "MODEL_LAYOUT",
    "Checkpoint",
    "init_from",
    "load_checkpoint",
    "load_image_weights",
    "load_weights_into",
    "read_state",
    "resume_into",
    "rng_state",
    "save_checkpoint",
]

"""Training and evaluation of BLOS-BEV from sdprep stores (``sdprep train`` / ``sdprep evaluate``).

Training: AdamW (cosine learning-rate decay by default), BCE, one checkpoint per epoch (written
atomically, with optimizer state, so ``resume`` continues), a JSON-lines log of loss and validation
IoU. Mixed precision on CUDA; DistributedDataParallel when started by torchrun (WORLD_SIZE > 1).
Evaluation: IoU per class and distance band, as the paper's tables, optionally with the seeded
SD-position noise (reproducible).
"""

from __future__ import annotations

import json
import math
import os
import time
from contextlib import nullcontext
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from torch.distributed.algorithms.join import Join

from sdprep.atomic import atomic_path
from sdprep.bev.dataset import EpochBatches, StoreDataset, make_loader
from sdprep.bev.metrics import IouMeter
from sdprep.bev.model import BlosBev, ModelConfig, Variant
from sdprep.bev.noise import SdNoise
from sdprep.errors import ConfigError, InputFileError


@dataclass(frozen=True)
class TrainConfig:
    """One training run."""

    store: Path
    out: Path
    variant: Variant = "concat"
    val_store: Path | None = None
    epochs: int = 10
    batch_size: int = 4
    lr: float = 1e-3
    weight_decay: float = 1e-4
    device: str = "cpu"
    workers: int = 2
    noise: bool = False
    seed: int = 0
    resume: bool = False
    max_minutes: float | None = None
    width: int = 64
    init_weights: tuple[Path, ...] = ()
    schedule: str = "cosine"

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or self.lr <= 0:
            raise ConfigError("epochs and batch size must be >= 1 and lr > 0")
        if self.schedule not in ("cosine", "constant"):
            raise ConfigError(f"schedule must be cosine or constant, got {self.schedule!r}")
        if self.width < 4 or self.width % 4:
            raise ConfigError(f"--width must be a multiple of 4 (>= 4), got {self.width}")
        if self.device not in ("cpu", "cuda"):
            raise ConfigError(f"device must be cpu or cuda, got {self.device!r}")
        if self.device == "cuda" and not torch.cuda.is_available():
            raise ConfigError("--device cuda: no CUDA device is available to torch here")


def model_config_for(store: StoreDataset, variant: Variant, width: int = 64) -> ModelConfig:
    """The model that fits a store's tile and channels (``width``: BEV / SD encoder channels)."""
    m = store.manifest
    return ModelConfig(
        variant=variant,
        width=width,
        n_classes=len(m["gt_channels"]),
        sd_channels=len(m["sd_channels"]),
        bev_hw=store.hw,
        res_m=store.res,
        x_min_m=store.tile.x_min_m,
        y_min_m=store.tile.y_min_m,
    )


def _to(batch: dict[str, torch.Tensor], device: str) -> dict[str, torch.Tensor]:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def evaluate_model(
    model: BlosBev, ds: StoreDataset, batch_size: int = 4, workers: int = 0, device: str = "cpu"
) -> dict[str, dict[str, float | None]]:
    """IoU table of ``model`` on every sample of ``ds``."""
    meter = IouMeter(list(ds.manifest["gt_channels"]), ds.tile.column_centres_x_m())
    model.eval()
    with torch.no_grad():
        for batch in make_loader(ds, batch_size, workers, shuffle=False):
            batch = _to(batch, device)
            meter.update(model(batch), batch["gt"])
    return meter.table()


def learning_rate(cfg: TrainConfig, progress: float, elapsed_s: float) -> float:
    """The step's learning rate: ``cfg.lr``, or cosine decay to 2 % of it over the run.

    The run's progress is the fraction of its steps done or, with ``max_minutes``, of its time
    budget used, whichever is further, so a time-capped run still ends at the low rate.
    """
    if cfg.schedule == "constant":
        return cfg.lr
    if cfg.max_minutes is not None:
        progress = max(progress, elapsed_s / (60.0 * cfg.max_minutes))
    return cfg.lr * (0.02 + 0.98 * 0.5 * (1.0 + math.cos(math.pi * min(progress, 1.0))))


def _needs_cameras(variant: Variant) -> bool:
    return variant != "sd_only"


def train(cfg: TrainConfig, log: Any = print) -> dict[str, Any]:
    """Train; returns the last epoch's record (loss, validation table)."""
    distributed = int(os.environ.get("WORLD_SIZE", "1")) > 1
    rank = int(os.environ.get("RANK", "0"))
    if distributed:
        torch.distributed.init_process_group("nccl" if cfg.device == "cuda" else "gloo")
    device = f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}" if cfg.device == "cuda" else "cpu"
    torch.manual_seed(cfg.seed)
    cams = _needs_cameras(cfg.variant)
    ds = StoreDataset(cfg.store, cameras=cams, noise=SdNoise(seed=cfg.seed) if cfg.noise else None)
    if distributed:  # each rank takes every WORLD_SIZE-th shard
        world = int(os.environ["WORLD_SIZE"])
        ds.indices = [i for i in ds.indices if (i // ds.shard) % world == rank]
    val = StoreDataset(cfg.val_store, cameras=cams) if cfg.val_store else None
    model = BlosBev(model_config_for(ds, cfg.variant, cfg.width))
    if cfg.init_weights and not cfg.resume:
        for path in cfg.init_weights:
            copied, of = init_from(model, Path(path))
            log(f"--init-weights {path}: {copied} of {of} tensors")
    model = model.to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    ckpt = Path(cfg.out) / "checkpoint.pt"
    start = 0
    if cfg.resume:
        if not ckpt.is_file():
            raise InputFileError(f"--resume: {ckpt} not found")
        state = torch.load(ckpt, map_location=device, weights_only=False)
        _load(model, ckpt, "--resume", state["model"])
        opt.load_state_dict(state["optimizer"])
        start = int(state["epoch"]) + 1
    ddp = torch.nn.parallel.DistributedDataParallel(model) if distributed else None
    net: torch.nn.Module = model if ddp is None else ddp
    scaler = torch.amp.GradScaler("cuda", enabled=cfg.device == "cuda")
    loader = make_loader(
        ds, cfg.batch_size, cfg.workers, shuffle=True, seed=cfg.seed, pin_memory=cfg.device == "cuda"
    )
    Path(cfg.out).mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    record: dict[str, Any] = {}
    steps_per_epoch = max(1, len(loader))
    step = start * steps_per_epoch
    for epoch in range(start, cfg.epochs):
        assert isinstance(loader.sampler, EpochBatches)
        loader.sampler.set_epoch(epoch)
        model.train()
        total, n = 0.0, 0
        # ranks hold different shard counts: Join lets a rank that ran out shadow the others' collectives
        with Join([ddp]) if ddp is not None else nullcontext():
            for batch in loader:
                lr = learning_rate(cfg, step / (cfg.epochs * steps_per_epoch), time.perf_counter() - t0)
                for group in opt.param_groups:
                    group["lr"] = lr
                step += 1
                batch = _to(batch, device)
                with torch.autocast("cuda", enabled=cfg.device == "cuda"):
                    loss = model.loss(net(batch), batch["gt"])
                opt.zero_grad(set_to_none=True)
                scaler.scale(loss).backward()  # type: ignore[no-untyped-call]
                scaler.step(opt)
                scaler.update()
                total += float(loss.detach()) * len(batch["gt"])
                n += len(batch["gt"])
                if cfg.max_minutes is not None and time.perf_counter() - t0 > 60 * cfg.max_minutes:
                    break
        record = {
            "epoch": epoch,
            "loss": total / max(n, 1),
            "lr": opt.param_groups[0]["lr"],
            "seconds": time.perf_counter() - t0,
        }
        if val is not None and rank == 0:
            record["val"] = evaluate_model(model, val, cfg.batch_size, 0, device)
        if rank == 0:
            with atomic_path(ckpt) as tmp:
                torch.save(
                    {
                        "model": model.state_dict(),
                        "optimizer": opt.state_dict(),
                        "epoch": epoch,
                        "model_config": asdict(model.cfg),
                        "train_config": {k: str(v) for k, v in asdict(cfg).items()},
                    },
                    tmp,
                )
            with open(Path(cfg.out) / "log.jsonl", "a") as fh:
                fh.write(json.dumps(record) + "\n")
            log(
                f"epoch {epoch}: loss {record['loss']:.4f}"
                + (
                    f", val mean IoU {100 * (record['val']['mean']['all'] or 0):.1f}"
                    if "val" in record
                    else ""
                )
            )
        out_of_time = cfg.max_minutes is not None and time.perf_counter() - t0 > 60 * cfg.max_minutes
        if distributed:  # every rank stops after the same epoch (rank clocks differ)
            flag = torch.tensor([float(out_of_time)], device=device)
            torch.distributed.all_reduce(flag, op=torch.distributed.ReduceOp.MAX)
            out_of_time = bool(flag.item())
        if out_of_time:
            break
    if distributed:
        torch.distributed.destroy_process_group()
    return record


def _load(model: BlosBev, path: Path, what: str, state: dict[str, Any]) -> None:
    """A checkpoint's weights into ``model``, exactly, or one clear error."""
    try:
        model.load_state_dict(state)
    except (RuntimeError, TypeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(
            f"{what}: {path} does not fit a {model.cfg.variant} model of width {model.cfg.width} "
            f"on this store ({first}); use the --model / --width it was trained with"
        ) from exc


def init_from(model: BlosBev, path: Path) -> tuple[int, int]:
    """Copy every tensor of a local checkpoint (or state dict) whose name and shape ``model`` shares.

    So a fused model can start from an ``lss`` run's camera branch and an ``sd_only`` run's SD
    branch (one file after the other; later files win). Returns (tensors copied, tensors in
    ``model``); a file of which less than half fits (another width, other channels) is an error.
    """
    if not path.is_file():
        raise InputFileError(f"--init-weights: {path} not found")
    raw = torch.load(path, map_location="cpu", weights_only=False)
    state = raw["model"] if isinstance(raw, dict) and "model" in raw else raw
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


def load_checkpoint(path: Path) -> BlosBev:
    """The model stored in a checkpoint written by :func:`train`."""
    if not Path(path).is_file():
        raise InputFileError(f"checkpoint {path} not found")
    state = torch.load(path, map_location="cpu", weights_only=False)
    cfg = state["model_config"]
    cfg["bev_hw"] = tuple(cfg["bev_hw"])
    cfg["image_hw"] = tuple(cfg["image_hw"])
    cfg["depth_m"] = tuple(cfg["depth_m"])
    model = BlosBev(ModelConfig(**cfg))
    model.load_state_dict(state["model"])
    return model


def evaluate(
    store: Path,
    checkpoint: Path,
    out: Path | None = None,
    noise: bool = False,
    seed: int = 0,
    batch_size: int = 4,
) -> dict[str, Any]:
    """IoU table of a checkpoint on a store (with the fixed per-sample SD noise when ``noise``)."""
    model = load_checkpoint(checkpoint)
    ds = StoreDataset(store, cameras=model.cfg.uses_cameras, noise=SdNoise(seed=seed) if noise else None)
    table = evaluate_model(model, ds, batch_size)
    result = {
        "store": str(store),
        "checkpoint": str(checkpoint),
        "variant": model.cfg.variant,
        "noise": noise,
        "seed": seed,
        "iou": table,
    }
    if out is not None:
        from sdprep.atomic import write_json_atomic

        write_json_atomic(Path(out), result)
    return result

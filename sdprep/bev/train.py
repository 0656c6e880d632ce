"""Training of BLOS-BEV from sdprep stores (``sdprep train``); evaluation is :mod:`sdprep.bev.evaluate`.

Adam or AdamW as the recipe says (docs/model.md, "Recipes"), BCE, an epoch / step / time budget, one
checkpoint per epoch (written atomically, with optimizer state, so ``resume`` continues; plain data
only, see :mod:`sdprep.bev.checkpoint`), a JSON-lines log of loss and validation IoU. Mixed
precision on CUDA; under torchrun (WORLD_SIZE > 1) DistributedDataParallel, each rank on its share
of the shards (:mod:`sdprep.bev.distributed`), ``--batch-size`` and ``--workers`` per rank, ``--lr``
as given; rank 0 validates and writes.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch.distributed.algorithms.join import Join
from torch.nn.parallel import DistributedDataParallel

from sdprep.bev.checkpoint import (
    CHECKPOINT_NAME,
    init_from,
    load_checkpoint,
    load_image_weights,
    resume_into,
    save_checkpoint,
)
from sdprep.bev.config import FINAL_LR_FRACTION, ImageTrunkName, ModelConfig, TrainConfig, Variant
from sdprep.bev.dataset import StoreDataset
from sdprep.bev.distributed import Ranks, rank_share, shares_of
from sdprep.bev.evaluate import evaluate, evaluate_model
from sdprep.bev.loader import StoreLoader, make_loader
from sdprep.bev.model import BlosBev
from sdprep.bev.noise import SdNoise, sd_margin_warning
from sdprep.sdprior import parse_corruption_spec

Log = Callable[[str], object]
LOG_NAME = "log.jsonl"


def model_config_for(
    store: StoreDataset,
    variant: Variant,
    width: int = ModelConfig.width,
    image_trunk: ImageTrunkName = ModelConfig.image_trunk,
) -> ModelConfig:
    """The model that fits a store's tile and channels (``width``: C of the channel plan)."""
    m = store.manifest
    return ModelConfig(
        variant=variant,
        width=width,
        image_trunk=image_trunk,
        n_classes=len(m.gt_channels),
        sd_channels=len(m.sd_channels),
        bev_hw=store.hw,
        res_m=store.res,
        x_min_m=store.tile.x_min_m,
        y_min_m=store.tile.y_min_m,
    )


def _to(batch: dict[str, torch.Tensor], device: str) -> dict[str, torch.Tensor]:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def learning_rate(cfg: TrainConfig, progress: float, elapsed_s: float) -> float:
    """The step's learning rate: ``cfg.lr``, or cosine decay to ``FINAL_LR_FRACTION`` of it over the run.

    The run's progress is the fraction of its steps done or, with ``max_minutes``, of its time
    budget used, whichever is further, so a time-capped run still ends at the low rate.
    """
    if cfg.schedule == "constant":
        return cfg.lr
    if cfg.max_minutes is not None:
        progress = max(progress, elapsed_s / (60.0 * cfg.max_minutes))
    progress = max(progress, 0.0)
    cosine = 1.0 + math.cos(math.pi * min(progress, 1.0))
    return cfg.lr * (FINAL_LR_FRACTION + (1.0 - FINAL_LR_FRACTION) * 0.5 * cosine)


def run_summary(cfg: TrainConfig, ranks: Ranks, shares: list[int], shard: int) -> str:
    """The line ``train`` prints at start: world size, per-rank and global batch, lr, workers, samples."""
    ws = ranks.world_size
    launch = f"torchrun, {ranks.backend}" if ranks.distributed else "one process"
    deal = f" (rank r takes shards r, r+{ws}, ... of {shard} samples)" if ranks.distributed else ""
    return (
        f"world size {ws} ({launch}, {cfg.device}): --batch-size {cfg.batch_size} per rank = global batch "
        f"{cfg.batch_size * ws} per step; --lr {cfg.lr:g} as given (not scaled with the world size); "
        f"--workers {cfg.workers} per rank; samples per rank {shares} of {sum(shares)}{deal}"
    )


def _needs_cameras(variant: Variant) -> bool:
    return variant != "sd_only"


@dataclass
class _Run:
    """The parts of one training run, as :func:`_prepare` builds them."""

    cfg: TrainConfig
    ranks: Ranks
    val: StoreDataset | None
    step: TrainStep
    ddp: DistributedDataParallel | None
    loader: StoreLoader
    start_epoch: int
    start_step: int
    steps_per_epoch: int
    t0: float
    epoch_samples: int = 0  # samples this rank trained on in the epoch just ended

    @property
    def model(self) -> BlosBev:
        """The model being trained."""
        return self.step.model

    @property
    def opt(self) -> torch.optim.Optimizer:
        """Its optimizer."""
        return self.step.opt

    def elapsed_s(self) -> float:
        """Seconds since training started."""
        return time.perf_counter() - self.t0

    def past_time_budget(self) -> bool:
        """Whether this rank has used up ``--max-minutes``."""
        return self.cfg.max_minutes is not None and self.elapsed_s() > 60 * self.cfg.max_minutes

    def total_steps(self) -> float:
        """The run's step budget: ``--steps`` or ``--epochs`` worth of steps, whichever is fewer."""
        by_epochs = math.inf if self.cfg.epochs is None else self.cfg.epochs * self.steps_per_epoch
        return min(by_epochs, math.inf if self.cfg.steps is None else self.cfg.steps)

    def progress(self, step: int) -> float:
        """Fraction of the step budget done (0 without one: then only the time budget counts)."""
        total = self.total_steps()
        return step / total if math.isfinite(total) else 0.0

    def past_step_budget(self, step: int) -> bool:
        """Whether ``--steps`` is used up."""
        return self.cfg.steps is not None and step >= self.cfg.steps


def optimizer_for(cfg: TrainConfig, model: BlosBev) -> torch.optim.Optimizer:
    """Adam (the paper's, weight decay as an L2 term, as LSS) or AdamW (decoupled weight decay).

    The recipe's ``lr`` and ``weight_decay``; the schedule sets each step's rate in :func:`train`.
    """
    kind = torch.optim.Adam if cfg.optimizer == "adam" else torch.optim.AdamW
    return kind(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)


@dataclass
class TrainStep:
    """One optimizer step of training, as :func:`train` runs it for every batch.

    Forward and loss under autocast on CUDA (mixed precision), the backward through the GradScaler,
    the recipe's gradient clipping (``max_grad_norm``, on the unscaled gradients), the optimizer's
    step. ``bench/gpu_check.py`` times this object, so the throughput it reports is the library's.
    """

    model: BlosBev
    opt: torch.optim.Optimizer
    device: str  # where batches go: cpu, cuda:N
    amp: bool  # autocast + loss scaling (CUDA)
    max_grad_norm: float | None
    net: torch.nn.Module | None = None  # the DDP wrapper the forward runs through, if any
    scaler: torch.amp.GradScaler = field(init=False)

    def __post_init__(self) -> None:
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.amp)

    @classmethod
    def of(cls, cfg: TrainConfig, model: BlosBev, device: str) -> TrainStep:
        """The step of ``cfg`` (its optimizer, lr, weight decay, clipping, AMP on CUDA) for ``model``."""
        return cls(model, optimizer_for(cfg, model), device, cfg.device == "cuda", cfg.max_grad_norm)

    def __call__(self, batch: dict[str, torch.Tensor]) -> tuple[float, int]:
        """One step on ``batch``: (its mean loss, its size)."""
        batch = _to(batch, self.device)
        net = self.model if self.net is None else self.net
        with torch.autocast("cuda", enabled=self.amp):
            loss = self.model.loss(net(batch), batch["gt"])
        self.opt.zero_grad(set_to_none=True)
        self.scaler.scale(loss).backward()  # type: ignore[no-untyped-call]
        if self.max_grad_norm is not None:
            self.scaler.unscale_(self.opt)
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.max_grad_norm)
        self.scaler.step(self.opt)
        self.scaler.update()
        return float(loss.detach()), len(batch["gt"])


def model_and_step(cfg: TrainConfig, ds: StoreDataset, device: str, log: Log) -> tuple[TrainStep, int, int]:
    """The model (ImageNet trunk, ``--init-weights``, or resumed), its training step, first epoch and step.

    The step is -1 for a resumed checkpoint that predates step budgets (whole epochs then).
    """
    model = BlosBev(model_config_for(ds, cfg.variant, cfg.width, cfg.image_trunk))
    if not cfg.resume:
        if cfg.image_weights is not None:
            load_image_weights(model, Path(cfg.image_weights), log)
        for path in cfg.init_weights:
            init_from(model, Path(path), log)
    model = model.to(device)
    stepper = TrainStep.of(cfg, model, device)
    start, step = 0, 0
    if cfg.resume:
        start, resumed_step = resume_into(model, stepper.opt, Path(cfg.out) / CHECKPOINT_NAME, device)
        step = -1 if resumed_step is None else resumed_step
    return stepper, start, step


def settings(run: _Run) -> dict[str, Any]:
    """The run's resolved settings, as the first log line of each run records them.

    Every training option (the recipe's and the explicit ones) and the model's config.
    """
    return {
        "train": run.cfg.to_dict(),
        "model": run.model.cfg.to_dict(),
        "world_size": run.ranks.world_size,
        "steps_per_epoch": run.steps_per_epoch,
    }


def _settings_line(run: _Run) -> str:
    cfg, m = run.cfg, run.model.cfg
    budget = ", ".join(
        f"{name} {value}"
        for name, value in (("epochs", cfg.epochs), ("steps", cfg.steps), ("minutes", cfg.max_minutes))
        if value is not None
    )
    clip = "none" if cfg.max_grad_norm is None else f"{cfg.max_grad_norm:g}"
    wd = f"{cfg.weight_decay:g}"
    return (
        f"settings (recipe {cfg.recipe}, explicit options win): {cfg.variant}, {m.image_trunk} trunk, "
        f"C {m.width}, images {m.image_hw[0]}x{m.image_hw[1]}; {cfg.optimizer} lr {cfg.lr:g} wd {wd}, "
        f"{cfg.schedule} schedule, grad clip {clip}, batch {cfg.batch_size}; budget {budget}"
    )


def _prepare(cfg: TrainConfig, ranks: Ranks, log: Log) -> _Run:
    """Datasets (each rank takes every WORLD_SIZE-th shard), model, optimizer and loader of a run."""
    cams = _needs_cameras(cfg.variant)
    noise = SdNoise(seed=cfg.seed) if cfg.noise else None
    corruption = (
        None if cfg.sd_corruption is None else parse_corruption_spec(cfg.sd_corruption, seed=cfg.seed)
    )
    ds = StoreDataset(cfg.store, cameras=cams, noise=noise, sd_corruption=corruption)
    shares = shares_of(ds.indices, ds.shard, ranks.world_size)
    ds.indices = rank_share(ds.indices, ds.shard, ranks.rank, ranks.world_size)
    val = StoreDataset(cfg.val_store, cameras=cams) if cfg.val_store else None
    stepper, start, step = model_and_step(cfg, ds, ranks.device, log)
    if ranks.writes:  # once the inputs have been read: a bad one is the only line printed
        if noise is not None and (warning := sd_margin_warning(ds.manifest, cfg.store, noise)) is not None:
            log(warning)
        log(run_summary(cfg, ranks, shares, ds.shard))
    ddp = None
    if ranks.distributed:
        ddp = DistributedDataParallel(
            stepper.model, device_ids=[torch.device(ranks.device)] if cfg.device == "cuda" else None
        )
        stepper.net = ddp
    loader = make_loader(
        ds, cfg.batch_size, cfg.workers, shuffle=True, seed=cfg.seed, pin_memory=cfg.device == "cuda"
    )
    Path(cfg.out).mkdir(parents=True, exist_ok=True)
    steps_per_epoch = max(1, len(loader))
    if step < 0:  # a checkpoint from before step budgets: whole epochs
        step = start * steps_per_epoch
    t0 = time.perf_counter()
    return _Run(cfg, ranks, val, stepper, ddp, loader, start, step, steps_per_epoch, t0)


def _train_epoch(run: _Run, epoch: int, step: int) -> tuple[float, int]:
    """Train one epoch from global step ``step``: (mean loss over its samples, the next step)."""
    cfg = run.cfg
    run.loader.set_epoch(epoch)
    run.model.train()
    total, n = 0.0, 0
    # ranks hold different shard counts: Join lets a rank that ran out shadow the others' collectives
    with Join([run.ddp]) if run.ddp is not None else nullcontext():
        for batch in run.loader:
            lr = learning_rate(cfg, run.progress(step), run.elapsed_s())
            for group in run.opt.param_groups:
                group["lr"] = lr
            step += 1
            loss, size = run.step(batch)
            total += loss * size
            n += size
            if run.past_time_budget() or run.past_step_budget(step):
                break
    run.epoch_samples = n
    return total / max(n, 1), step


def _end_epoch(run: _Run, epoch: int, step: int, loss: float, log: Log) -> dict[str, Any]:
    """The epoch's log entry; rank 0 adds the validation table and writes checkpoint and log line.

    Every rank reports its sample count and loss sum (all_reduce), so the entry's loss is the mean over
    all ranks' samples and ``samples_per_rank`` shows what each rank trained on. The first entry of a
    run (and of each resume) also carries the resolved ``settings``.
    """
    samples = run.ranks.per_rank(run.epoch_samples)
    loss_sums = run.ranks.per_rank(loss * run.epoch_samples)
    entry: dict[str, Any] = {
        "epoch": epoch,
        "step": step,
        "loss": sum(loss_sums) / max(sum(samples), 1),
        "lr": run.opt.param_groups[0]["lr"],
        "seconds": run.elapsed_s(),
        "world_size": run.ranks.world_size,
        "global_batch": run.cfg.batch_size * run.ranks.world_size,
        "samples_per_rank": [int(n) for n in samples],
    }
    if epoch == run.start_epoch:
        entry["settings"] = settings(run)
    if not run.ranks.writes:
        return entry
    if run.val is not None:
        entry["val"] = evaluate_model(run.model, run.val, run.cfg.batch_size, 0, run.ranks.device)
    save_checkpoint(Path(run.cfg.out) / CHECKPOINT_NAME, run.model, run.opt, epoch, run.cfg, step)
    with open(Path(run.cfg.out) / LOG_NAME, "a") as fh:
        fh.write(json.dumps(entry) + "\n")
    val = f", val mean IoU {100 * (entry['val']['mean']['all'] or 0):.1f}" if "val" in entry else ""
    log(f"epoch {epoch}: loss {entry['loss']:.4f}{val}")
    return entry


def _budget_used(run: _Run, step: int) -> bool:
    """Whether ``--max-minutes`` or ``--steps`` ends the run now; every rank gets the same answer.

    Clocks differ, and so do the ranks' step counts when shards split unevenly.
    """
    out_of_time = run.past_time_budget() or run.past_step_budget(step)
    if run.ranks.distributed:
        flag = torch.tensor([float(out_of_time)], device=run.ranks.device)
        torch.distributed.all_reduce(flag, op=torch.distributed.ReduceOp.MAX)
        out_of_time = bool(flag.item())
    return out_of_time


def train(cfg: TrainConfig, log: Log = print) -> dict[str, Any]:
    """Train; returns the last epoch's log entry (loss, learning rate, seconds, validation table).

    Rank 0 alone logs (``log``): a warning when the store's SD margin is smaller than ``--noise``
    needs (:func:`sdprep.bev.noise.sd_margin_warning`), the run's summary and settings, each epoch,
    and the files written.
    """
    ranks = Ranks.start(cfg.device)
    torch.manual_seed(cfg.seed)
    run = _prepare(cfg, ranks, log)
    if ranks.writes:
        log(_settings_line(run))
    last: dict[str, Any] = {}
    step = run.start_step
    epoch = run.start_epoch
    ended = run.past_step_budget(step)  # a resumed run that had used up its steps
    while not ended and (cfg.epochs is None or epoch < cfg.epochs):
        loss, step = _train_epoch(run, epoch, step)
        last = _end_epoch(run, epoch, step, loss, log)
        epoch += 1
        ended = _budget_used(run, step)
    ranks.close()
    if ranks.writes:
        log(f"wrote {Path(cfg.out) / CHECKPOINT_NAME} and {Path(cfg.out) / LOG_NAME}")
    return last


__all__ = [
    "Ranks",
    "TrainConfig",
    "TrainStep",
    "run_summary",
    "evaluate",
    "evaluate_model",
    "init_from",
    "learning_rate",
    "load_checkpoint",
    "model_and_step",
    "model_config_for",
    "optimizer_for",
    "settings",
    "train",
]

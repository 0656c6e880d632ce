"""One process or several under torchrun: ranks, the shard each rank takes, and summing across ranks.

Training and evaluation share this: under ``torchrun`` (WORLD_SIZE > 1) every rank joins one process
group (NCCL on CUDA, gloo on CPU), takes every WORLD_SIZE-th shard of the store (:func:`rank_share`:
whole shards, so each shard is decoded by one rank only, no sample twice, none left out), and the
per-rank results are summed with an all_reduce. docs/model.md ("One GPU and many").
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class Ranks:
    """The place of this process in a run: torchrun's rank and world size (0 and 1 without), its device."""

    rank: int
    world_size: int
    device: str
    owns_group: bool = False  # whether this process joined the group here (and so leaves it in close())

    @classmethod
    def start(cls, device: str) -> Ranks:
        """Read torchrun's environment; join the process group when there are several ranks.

        ``device`` is ``cpu`` or ``cuda``; on CUDA each rank takes the GPU of its LOCAL_RANK (set as the
        current device before NCCL starts, so no two ranks' communicators land on GPU 0). A process
        group that the caller already started is used as it is.
        """
        world_size = int(os.environ.get("WORLD_SIZE", "1"))
        local = int(os.environ.get("LOCAL_RANK", "0"))
        where = f"cuda:{local}" if device == "cuda" else "cpu"
        if device == "cuda":
            torch.cuda.set_device(local)
        owns = False
        if world_size > 1 and not torch.distributed.is_initialized():
            torch.distributed.init_process_group("nccl" if device == "cuda" else "gloo")
            owns = True
        return cls(int(os.environ.get("RANK", "0")), world_size, where, owns)

    @property
    def distributed(self) -> bool:
        """Whether torchrun started several ranks."""
        return self.world_size > 1

    @property
    def writes(self) -> bool:
        """Whether this rank writes files and prints (rank 0 alone does)."""
        return self.rank == 0

    @property
    def backend(self) -> str:
        """The process group's backend, or ``none`` for a single process."""
        return str(torch.distributed.get_backend()) if self.distributed else "none"

    def sum(self, values: torch.Tensor) -> torch.Tensor:
        """``values`` summed over the ranks (itself for one process); int64 stays exact."""
        if not self.distributed:
            return values
        summed = values.to(self.device).clone()
        torch.distributed.all_reduce(summed, op=torch.distributed.ReduceOp.SUM)
        return summed.cpu()

    def per_rank(self, value: float) -> list[float]:
        """Every rank's ``value``, in rank order (one all_reduce of a one-hot vector)."""
        slots = torch.zeros(self.world_size, dtype=torch.float64)
        slots[self.rank] = value
        return [float(v) for v in self.sum(slots)]

    def close(self) -> None:
        """Leave the process group this process joined in :meth:`start`."""
        if self.owns_group:
            torch.distributed.destroy_process_group()


def rank_share(indices: list[int], shard: int, rank: int, world_size: int) -> list[int]:
    """The sample indices rank ``rank`` of ``world_size`` takes: those in every world_size-th shard.

    Shard s (samples s*shard .. s*shard+shard-1) goes to rank s % world_size, the same in every epoch.
    The shares are disjoint and together hold every index once; they differ in size by up to a shard.
    """
    return [i for i in indices if (i // shard) % world_size == rank]


def shares_of(indices: list[int], shard: int, world_size: int) -> list[int]:
    """The number of samples each rank takes (:func:`rank_share`), in rank order."""
    return [len(rank_share(indices, shard, r, world_size)) for r in range(world_size)]


__all__ = ["Ranks", "rank_share", "shares_of"]

"""The loader of a :class:`sdprep.bev.dataset.StoreDataset`: whole-shard batches, epochs, workers.

``ShardSampler`` visits samples shard by shard in a shuffled order; ``ShardBatchSampler`` deals
whole-shard batches so that each shard reaches one loader worker only. :func:`make_loader` loads
batch by batch: a worker builds a batch with :meth:`StoreDataset.batch`, which slices it out of the
decoded shard straight into shared memory, instead of building one dict per sample for
``default_collate`` to copy again (measured in ``make bench``); its workers run one BLAS thread
(:func:`one_blas_thread`) and its errors stay one line (:class:`StoreLoader`).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from sdprep.bev.dataset import StoreDataset
from sdprep.errors import SdprepError


class _Batches(Dataset[dict[str, torch.Tensor]]):
    """A StoreDataset indexed by (epoch, positions) keys (the loader's ``batch_size=None`` mode)."""

    def __init__(self, dataset: StoreDataset) -> None:
        self.dataset = dataset

    def __getitem__(self, key: tuple[int, list[int]]) -> dict[str, torch.Tensor]:
        return self.dataset.batch(key[1], epoch=key[0])


class EpochBatches(Sampler[tuple[int, list[int]]]):
    """A ShardBatchSampler's batches tagged with its epoch.

    Persistent loader workers hold their own copy of the dataset, so an epoch set in the main
    process would never reach them; the tag carries it with every batch.
    """

    def __init__(self, batches: ShardBatchSampler) -> None:
        self.batches = batches

    def set_epoch(self, epoch: int) -> None:
        """Reshuffle and change the augmentation draw for ``epoch``."""
        self.batches.set_epoch(epoch)

    def __iter__(self) -> Iterator[tuple[int, list[int]]]:
        epoch = self.batches.epoch
        return ((epoch, b) for b in self.batches)

    def __len__(self) -> int:
        return len(self.batches)


class StoreLoader(DataLoader[Any]):
    """The DataLoader of :func:`make_loader`: epoch-tagged batches, and sdprep errors kept to one line.

    A DataLoader re-raises a worker's exception in the main process as the same class with the
    worker's whole traceback as its message; an :class:`SdprepError` (a missing camera image, a
    damaged shard) is turned back into its own one-line message here, so the CLI can print it.
    """

    epoch_batches: EpochBatches

    def set_epoch(self, epoch: int) -> None:
        """Reshuffle and change the augmentation draw for ``epoch`` (as ``loader.sampler.set_epoch``)."""
        self.epoch_batches.set_epoch(epoch)

    def __iter__(self) -> Iterator[Any]:  # type: ignore[override]  # a generator, not torch's iterator
        batches = super().__iter__()
        while True:
            try:
                batch = next(batches)
            except StopIteration:
                return
            except SdprepError as exc:
                raise worker_error_unwrapped(exc) from None
            yield batch


def worker_error_unwrapped(exc: SdprepError) -> SdprepError:
    """``exc`` with its own message when a DataLoader re-raised it from a worker (else ``exc``).

    The re-raised message is "Caught X in DataLoader worker process n." and the worker's traceback,
    whose last line is "module.X: <the worker's message>".
    """
    text = str(exc)
    if "in DataLoader worker process" not in text:
        return exc
    last = text.rstrip().splitlines()[-1]
    prefix = f"{type(exc).__module__}.{type(exc).__qualname__}: "
    return type(exc)(last[len(prefix) :] if last.startswith(prefix) else last)


def make_loader(
    dataset: StoreDataset,
    batch_size: int,
    num_workers: int = 2,
    shuffle: bool = True,
    seed: int = 0,
    pin_memory: bool = False,
) -> StoreLoader:
    """A DataLoader of whole batches over ``dataset``; call ``loader.set_epoch(e)`` each epoch.

    Batches come from :class:`ShardBatchSampler` (``set_epoch`` reshuffles them and changes the
    augmentation draw, also in persistent workers) and are built by :meth:`StoreDataset.batch`.
    """
    sampler = EpochBatches(
        ShardBatchSampler(dataset, batch_size, num_workers=num_workers, shuffle=shuffle, seed=seed)
    )
    loader = StoreLoader(
        _Batches(dataset),
        batch_size=None,
        sampler=sampler,
        num_workers=num_workers,
        persistent_workers=num_workers > 0,
        pin_memory=pin_memory,
        worker_init_fn=one_blas_thread,
    )
    loader.epoch_batches = sampler
    return loader


def one_blas_thread(worker_id: int) -> None:
    """A loader worker's numpy BLAS (OpenBLAS) limited to one thread, as torch limits its own there.

    OpenBLAS starts a thread per core and its idle threads spin: with two workers and the main
    process on two cores, the SD corruptions' small matrix products (the warp field) ran 2x slower
    with them (bench/bench_corrupt.py).
    """
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


def _shard_groups(dataset: StoreDataset, shuffle: bool, seed: int, epoch: int) -> list[list[int]]:
    """Dataset positions grouped by shard; shards and positions within each shuffled per (seed, epoch)."""
    rng = np.random.default_rng([seed, epoch])
    by_shard: dict[int, list[int]] = {}
    for pos, i in enumerate(dataset.indices):
        by_shard.setdefault(i // dataset.shard, []).append(pos)
    shards = list(by_shard)
    if shuffle:
        rng.shuffle(shards)
    groups = [by_shard[s] for s in shards]
    if shuffle:
        for members in groups:
            rng.shuffle(members)
    return groups


class ShardSampler(Sampler[int]):
    """Dataset positions shard by shard, shards and samples within each shuffled (seeded per epoch)."""

    def __init__(self, dataset: StoreDataset, shuffle: bool = True, seed: int = 0) -> None:
        self.dataset, self.shuffle, self.seed, self.epoch = dataset, shuffle, seed, 0

    def set_epoch(self, epoch: int) -> None:
        """Change the order and the dataset's augmentation draw for ``epoch``.

        The draw reaches loader workers only if they start after this call (not persistent ones:
        use :func:`make_loader` there).
        """
        self.epoch = epoch
        self.dataset.epoch = epoch

    def __iter__(self) -> Iterator[int]:
        for members in _shard_groups(self.dataset, self.shuffle, self.seed, self.epoch):
            yield from members

    def __len__(self) -> int:
        return len(self.dataset)


class ShardBatchSampler(Sampler[list[int]]):
    """Batches that never span shards, dealt so that each shard is decoded by one loader worker only.

    A DataLoader hands batch i to worker i % num_workers; with plain batches a shard's samples would
    reach every worker and each would decode it. Here worker w's batches come from shards w,
    w + num_workers, ... (shuffled per epoch with ``set_epoch``).
    """

    def __init__(
        self,
        dataset: StoreDataset,
        batch_size: int,
        num_workers: int = 0,
        shuffle: bool = True,
        seed: int = 0,
    ) -> None:
        self.dataset, self.batch_size, self.shuffle, self.seed, self.epoch = (
            dataset,
            batch_size,
            shuffle,
            seed,
            0,
        )
        self.lanes = max(1, num_workers)

    def set_epoch(self, epoch: int) -> None:
        """Change the order (and the dataset's augmentation draw) for ``epoch``."""
        self.epoch = epoch
        self.dataset.epoch = epoch

    def _batches(self) -> list[list[list[int]]]:
        lanes: list[list[list[int]]] = [[] for _ in range(self.lanes)]
        for k, members in enumerate(_shard_groups(self.dataset, self.shuffle, self.seed, self.epoch)):
            lanes[k % self.lanes].extend(
                members[j : j + self.batch_size] for j in range(0, len(members), self.batch_size)
            )
        return lanes

    def __iter__(self) -> Iterator[list[int]]:
        lanes = self._batches()
        for j in range(max((len(lane) for lane in lanes), default=0)):
            for lane in lanes:
                if j < len(lane):
                    yield lane[j]

    def __len__(self) -> int:
        return sum(len(lane) for lane in self._batches())

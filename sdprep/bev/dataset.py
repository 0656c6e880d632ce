"""A torch Dataset over an sdprep store: SD, GT, pose and, when asked, the six camera images.

Each worker process opens the store lazily (zarr handles are not shared across forks). Reading is
by shard: a worker decodes the whole shard a sample lies in once (:class:`ShardReader`, which skips
zarr's ~1 ms per read call) and keeps the last few decoded. ``ShardSampler`` visits samples shard by
shard in a shuffled order; ``ShardBatchSampler`` deals whole-shard batches so each shard reaches one
loader worker only. :func:`make_loader` loads batch by batch: a worker slices a batch out of the
decoded shard straight into shared memory, instead of building one dict per sample for
``default_collate`` to copy again (measured in ``make bench``).
"""

from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler, get_worker_info

from sdprep.bev.noise import SdNoise, perturb_sd
from sdprep.errors import InputFileError
from sdprep.store.shard_read import ShardReader
from sdprep.store.zarr_store import tile_spec

IMAGE_SIZE = (128, 352)  # (H, W) of LSS's camera input
IMAGE_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGE_STD = np.array([0.229, 0.224, 0.225], np.float32)


class StoreDataset(Dataset[dict[str, torch.Tensor]]):
    """Samples of a store as dicts of tensors.

    Keys: ``sd`` uint8 0/1 (C_sd, H, W) (noise applied when ``noise``), ``gt`` uint8 0/1 (C_gt, H, W)
    (4x less to move between worker processes than float32; the model casts),
    ``pose`` float64 (3,), ``index`` int64; with ``cameras``: ``images`` float32 (K, 3, 128, 352)
    normalised, ``intrinsics`` float32 (K, 3, 3) for the resized images, ``sensor_to_ego`` float32
    (K, 4, 4). ``dataroot`` is where the camera paths are relative to (default: the store's source).
    """

    def __init__(
        self,
        store: Path,
        indices: list[int] | None = None,
        cameras: bool = False,
        noise: SdNoise | None = None,
        dataroot: Path | None = None,
        cache_shards: int = 4,
    ) -> None:
        import zarr

        self.store = str(store)
        root: Any = zarr.open_group(self.store, mode="r", zarr_format=3)
        self.manifest: dict[str, Any] = dict(root.attrs["sdprep"])
        n = self.manifest["n_samples"]
        self.indices = list(range(n)) if indices is None else list(indices)
        self.cameras = cameras
        if cameras and "cam_path" not in root:
            raise InputFileError(
                f"{store} holds no camera paths (its samples had no cameras): use cameras=False"
            )
        self.noise = noise
        self.epoch = 0
        self.shard = int(root["gt"].shards[0]) if root["gt"].shards else int(root["gt"].chunks[0])
        self.dataroot = Path(dataroot or (self.manifest.get("sources") or {}).get("dataroot", "."))
        self.tile = tile_spec(self.manifest)
        self.res = self.tile.res_m_per_px
        self.hw = self.tile.shape
        self.ego_px = (-self.tile.x_min_m / self.res, -self.tile.y_min_m / self.res)
        self.margin = int(self.manifest["sd_margin_px"])
        self._cache_size = cache_shards
        self._pid = -1
        self._root: Any = None
        self._readers: dict[str, ShardReader] = {}
        self._pose: np.ndarray | None = None
        self._cache: OrderedDict[int, dict[str, np.ndarray]] = OrderedDict()

    def __len__(self) -> int:
        return len(self.indices)

    def _open(self) -> Any:
        if self._root is None or self._pid != os.getpid():
            import zarr

            self._root = zarr.open_group(self.store, mode="r", zarr_format=3)
            self._readers = {name: ShardReader(self._root[name]) for name in ("sd", "gt")}
            self._pose = np.asarray(self._root["pose"][:])  # (N, 3) float64: 24 MB per million samples
            self._pid = os.getpid()
            self._cache.clear()
        return self._root

    @property
    def direct_reads(self) -> bool:
        """Whether the tile arrays are decoded shard-wise directly (the store's own layout)."""
        self._open()
        return all(r.direct for r in self._readers.values())

    def _shard(self, s: int) -> dict[str, np.ndarray]:
        if s in self._cache:
            self._cache.move_to_end(s)
            return self._cache[s]
        self._open()
        assert self._pose is not None
        lo, hi = s * self.shard, min((s + 1) * self.shard, self.manifest["n_samples"])
        block = {
            "sd": self._readers["sd"].read(s),
            "gt": self._readers["gt"].read(s),
            "pose": self._pose[lo:hi],
        }
        if self.cameras:  # one read per shard, not three per sample
            root = self._open()
            block["cam_path"] = np.asarray(root["cam_path"][lo:hi])
            block["cam_intrinsics"] = np.asarray(root["cam_intrinsics"][lo:hi], dtype=np.float32)
            block["cam_sensor_to_ego"] = np.asarray(root["cam_sensor_to_ego"][lo:hi], dtype=np.float32)
        self._cache[s] = block
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return block

    def _sd(self, block: dict[str, np.ndarray], j: int, i: int, epoch: int) -> np.ndarray:
        sd: np.ndarray = block["sd"][j]
        if self.noise is not None:
            return perturb_sd(sd, self.margin, self.res, self.noise.draw(i, epoch), self.hw, self.ego_px)
        m = self.margin
        return sd[:, m : m + self.hw[0], m : m + self.hw[1]] if m else sd

    def __getitem__(self, k: int) -> dict[str, torch.Tensor]:
        i = self.indices[k]
        block = self._shard(i // self.shard)
        j = i % self.shard
        out = {
            "sd": torch.from_numpy(np.ascontiguousarray(self._sd(block, j, i, self.epoch))),
            "gt": torch.from_numpy(np.ascontiguousarray(block["gt"][j])),
            "pose": torch.from_numpy(block["pose"][j].copy()),
            "index": torch.tensor(i),
        }
        if self.cameras:
            out.update(self._cameras(i))
        return out

    def batch(self, positions: list[int], epoch: int | None = None) -> dict[str, torch.Tensor]:
        """The samples at dataset ``positions`` as one batch: the dict ``default_collate`` would build.

        ``epoch`` (default ``self.epoch``) selects the augmentation draw. In a loader worker the tile
        tensors are allocated in shared memory and filled in place, so a batch crosses to the main
        process without another copy.
        """
        epoch = self.epoch if epoch is None else epoch
        ids = [self.indices[k] for k in positions]
        n_sd, n_gt = len(self.manifest["sd_channels"]), len(self.manifest["gt_channels"])
        shared = get_worker_info() is not None
        sd, gt = _empty((len(ids), n_sd, *self.hw), shared), _empty((len(ids), n_gt, *self.hw), shared)
        sd_np, gt_np = sd.numpy(), gt.numpy()
        pose = np.empty((len(ids), 3))
        for k, i in enumerate(ids):
            block = self._shard(i // self.shard)
            j = i % self.shard
            sd_np[k] = self._sd(block, j, i, epoch)
            gt_np[k] = block["gt"][j]
            pose[k] = block["pose"][j]
        out = {"sd": sd, "gt": gt, "pose": torch.from_numpy(pose), "index": torch.tensor(ids)}
        if self.cameras:
            cams = [self._cameras(i) for i in ids]
            out.update({key: torch.stack([c[key] for c in cams]) for key in cams[0]})
        return out

    def _cameras(self, i: int) -> dict[str, torch.Tensor]:
        block, j = self._shard(i // self.shard), i % self.shard
        paths = [str(p) for p in block["cam_path"][j].tolist()]
        intr = block["cam_intrinsics"][j]
        ext = block["cam_sensor_to_ego"][j].copy()
        h, w = IMAGE_SIZE
        images = np.zeros((len(paths), 3, h, w), np.float32)
        k_out = intr.copy()
        for c, rel in enumerate(paths):
            img = cv2.imread(str(self.dataroot / rel))
            if img is None:
                raise FileNotFoundError(f"camera image {self.dataroot / rel} not found (pass dataroot=)")
            sy, sx = h / img.shape[0], w / img.shape[1]
            img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)[:, :, ::-1].astype(np.float32) / 255.0
            images[c] = ((img - IMAGE_MEAN) / IMAGE_STD).transpose(2, 0, 1)
            k_out[c, 0] *= sx
            k_out[c, 1] *= sy
        return {
            "images": torch.from_numpy(images),
            "intrinsics": torch.from_numpy(k_out),
            "sensor_to_ego": torch.from_numpy(ext),
        }


def _empty(shape: tuple[int, ...], shared: bool) -> torch.Tensor:
    """An uninitialised uint8 tensor, in shared memory when ``shared`` (as default_collate does)."""
    if not shared:
        return torch.empty(shape, dtype=torch.uint8)
    storage: torch.UntypedStorage = torch.UntypedStorage._new_shared(  # type: ignore[no-untyped-call]
        int(np.prod(shape))
    )
    return torch.empty(0, dtype=torch.uint8).set_(storage).view(shape)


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


def make_loader(
    dataset: StoreDataset,
    batch_size: int,
    num_workers: int = 2,
    shuffle: bool = True,
    seed: int = 0,
    pin_memory: bool = False,
) -> DataLoader[Any]:
    """A DataLoader of whole batches over ``dataset``; call ``loader.sampler.set_epoch(e)`` each epoch.

    Batches come from :class:`ShardBatchSampler` (``set_epoch`` reshuffles them and changes the
    augmentation draw, also in persistent workers) and are built by :meth:`StoreDataset.batch`.
    """
    sampler = EpochBatches(
        ShardBatchSampler(dataset, batch_size, num_workers=num_workers, shuffle=shuffle, seed=seed)
    )
    return DataLoader(
        _Batches(dataset),
        batch_size=None,
        sampler=sampler,
        num_workers=num_workers,
        persistent_workers=num_workers > 0,
        pin_memory=pin_memory,
    )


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

"""A torch Dataset over an sdprep store: SD, GT, pose and, when asked, the six camera images.

Each worker process opens the store lazily (zarr handles are not shared across forks). Reading is
by shard: a worker decodes the whole shard a sample lies in once (:class:`ShardReader`, which skips
zarr's ~1 ms per read call) and keeps the last few decoded. :meth:`StoreDataset.batch` slices a
batch out of the decoded shard straight into shared memory when it runs in a loader worker; the
loader, its samplers and its workers' set-up are in :mod:`sdprep.bev.loader`.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset, get_worker_info

from sdprep.bev.noise import SdNoise, perturb_sd
from sdprep.bev.polylines import ATTRIBUTES, SamplePolylines, pack, sample_polylines
from sdprep.core.arrays import (
    CAM_IMAGE,
    CAM_IMAGE_SRC_HW,
    CAM_INTRINSICS,
    CAM_PATH,
    CAM_SENSOR_TO_EGO,
    CITY,
    GT,
    POSE,
    SAMPLE_TOKEN,
    SD,
)
from sdprep.errors import ConfigError, InputFileError
from sdprep.raster.cameras import (
    CAMERA_INPUT_HW,
    cameras_present,
    decode_jpeg,
    image_size,
    normalised_lut,
    read_camera,
    resized_intrinsics,
    shown_aspect,
)
from sdprep.raster.config import check_camera_choice
from sdprep.raster.vectors import PolylineShard, decode_shard
from sdprep.records import StoreManifest
from sdprep.sdprior import CorruptedSd, CorruptionSpec, SdBatch, corrupt_and_draw, parse_corruption_spec
from sdprep.sdprior.corrupt import then_shift
from sdprep.sdprior.draw import needs_polylines
from sdprep.store import open_store
from sdprep.store.shard_codec import RecordReader, ShardReader
from sdprep.store.zarr_store import vlen_bytes_quiet

IMAGE_SIZE = CAMERA_INPUT_HW  # (H, W) of LSS's camera input; the store's camera cache uses the same
IMAGE_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGE_STD = np.array([0.229, 0.224, 0.225], np.float32)


@dataclass(frozen=True)
class SampleCameras:
    """One sample's cameras as :class:`StoreDataset` hands them to the model (its ``sample_cameras``).

    ``images_bgr`` uint8 (K, H, W, 3) BGR, before normalisation (None when not read); ``intrinsics``
    float32 (K, 3, 3) for those images; ``sensor_to_ego`` float32 (K, 4, 4); ``source_hw`` int64
    (K, 2), each source image's (h, w), 0 where absent; ``present`` bool (K,): the slots that hold a
    camera; ``fit``: the store's ``camera_fit``.
    """

    images_bgr: np.ndarray | None
    intrinsics: np.ndarray
    sensor_to_ego: np.ndarray
    source_hw: np.ndarray
    present: np.ndarray
    fit: str

    @property
    def shown_aspects(self) -> list[float | None]:
        """Per camera, the h / w (in the source's proportions) of what its input shows; None if absent."""
        return [shown_aspect((int(h), int(w)), self.fit) for h, w in self.source_hw.tolist()]


class StoreDataset(Dataset[dict[str, torch.Tensor]]):
    """Samples of a store as dicts of tensors.

    Keys: ``sd`` uint8 0/1 (C_sd, H, W) (noise applied when ``noise``), ``gt`` uint8 0/1 (C_gt, H, W)
    (4x less to move between worker processes than float32; the model casts),
    ``pose`` float64 (3,), ``index`` int64; with ``vectors`` (True, or N points per polyline) the
    sample's SD polylines (:mod:`sdprep.bev.polylines`): ``sd_polylines``, a list of float32 (n_i, 2)
    tensors (ego frame, metres; (N, 2) each with ``vectors=N``) clipped to the tile and moved by the
    same SD noise as ``sd``, and int64 (L,) ``sd_polyline_class`` (index into the manifest's
    ``sd_vectors.classes``), ``sd_polyline_osm_id``, ``sd_polyline_oneway``, ``sd_polyline_lanes``;
    batches (:meth:`batch`, :func:`sdprep.bev.loader.make_loader`, :func:`collate`) pack them
    (packed vertices plus offsets). With ``cameras``: ``images`` float32 (K, 3, 128, 352) normalised,
    ``intrinsics`` float32 (K, 3, 3) for the resized images, ``sensor_to_ego`` float32 (K, 4, 4).
    Images come from the store's camera cache when it has one (``use_camera_cache``), else
    from the JPEGs: ``dataroot`` is where their paths are relative to (default: the store's source),
    ``decode`` ``full`` (the reference resize) or a scaled decode (``scaled``, ``reduced_2``, ...:
    faster, docs/model.md's tolerance). A cache stored as JPEG (``jpeg95``) is decoded per sample.
    The store is opened with :func:`sdprep.store.open_store` (errors name it); a missing camera image
    is an :class:`InputFileError` naming the file, also from a loader worker
    (:class:`sdprep.bev.loader.StoreLoader`).

    ``sd_corruption``: a SPEC (``"delete:2,offset:1,seed=3"``) or a
    :class:`sdprep.sdprior.CorruptionSpec`: each sample's stored polylines are corrupted
    (:func:`sdprep.sdprior.corrupt_polylines`, keyed by its token, city, pose and the epoch; a batch's
    samples at once, :func:`sdprep.sdprior.corrupt_and_draw`) and its ``sd`` tile is drawn from them
    (:func:`sdprep.sdprior.draw_sd`, the rasterizer's line drawing), so
    that ``sd`` and ``sd_polylines`` show the same corrupted map; ``noise`` then moves both. GT is
    never touched. It needs a store with SD polylines; a spec whose levels are all 0 leaves the stored
    tiles as they are (docs/model.md, "SD corruptions").
    """

    def __init__(
        self,
        store: str | Path,
        indices: list[int] | None = None,
        cameras: bool = False,
        noise: SdNoise | None = None,
        dataroot: Path | None = None,
        cache_shards: int = 4,
        use_camera_cache: bool = True,
        decode: str = "full",
        vectors: bool | int = False,
        sd_corruption: str | CorruptionSpec | None = None,
    ) -> None:
        self.store = str(store)
        root, manifest = open_store(store)
        self.manifest: StoreManifest = manifest
        self.vectors, self.points = _vector_option(vectors, manifest, self.store)
        self.corruption = _corruption_option(sd_corruption, manifest, self.store)
        n = self.manifest.n_samples
        self.indices = list(range(n)) if indices is None else list(indices)
        self.cameras = cameras
        if cameras and (not self.manifest.camera_channels or CAM_PATH not in root):
            raise InputFileError(
                f"{store} holds no camera paths (its samples had no cameras): use cameras=False, "
                "or a model without cameras (sd_only)"
            )
        check_camera_choice("camera_decode", decode)
        cache = self.manifest.camera_cache
        self._jpeg_cache = cache is not None and cache.storage == "jpeg95"
        self.cached = (
            cameras
            and use_camera_cache
            and cache is not None
            and (cache.height_px, cache.width_px) == IMAGE_SIZE
            and ("cam_jpeg" if self._jpeg_cache else "cam_image") in root
        )
        self.decode = decode
        self.fit = self.manifest.camera_fit
        self._lut = normalised_lut(IMAGE_MEAN, IMAGE_STD)
        self.noise = noise
        self.epoch = 0
        self.shard = int(root[GT].shards[0]) if root[GT].shards else int(root[GT].chunks[0])
        self.dataroot = Path(dataroot or self.manifest.dataroot or ".")
        self._dataroot_given = dataroot is not None
        self.tile = self.manifest.tile
        self.res = self.tile.res_m_per_px
        self.hw = self.tile.shape
        self.ego_px = (-self.tile.x_min_m / self.res, -self.tile.y_min_m / self.res)
        self.margin = self.manifest.sd_margin_px
        self._cache_size = cache_shards
        self._pid = -1
        self._root: Any = None
        self._readers: dict[str, ShardReader] = {}
        self._records: RecordReader | None = None
        self._pose: np.ndarray | None = None
        self._token: np.ndarray | None = None
        self._city: np.ndarray | None = None
        self.sd_tile = self.tile.with_margin(self.margin)
        self._sd_width_m = float(self.manifest.line_widths_m["sd"])
        self._jpegs: Any = None
        self._cache: OrderedDict[int, dict[str, Any]] = OrderedDict()
        self._scratch: np.ndarray | None = None  # _canvas

    def __len__(self) -> int:
        return len(self.indices)

    def _open(self) -> Any:
        if self._root is None or self._pid != os.getpid():
            self._root = open_store(self.store).root
            names = (SD, GT, CAM_IMAGE) if self.cached and not self._jpeg_cache else (SD, GT)
            self._readers = {name: ShardReader(self._root[name]) for name in names}
            if self._reads_polylines:
                with vlen_bytes_quiet():
                    self._records = RecordReader(self._root["sd_polylines"])
            self._pose = np.asarray(self._root[POSE][:])  # (N, 3) float64: 24 MB per million samples
            if self.corruption is not None:  # what the corruptions are keyed by
                self._token = np.array([str(t) for t in self._root[SAMPLE_TOKEN][:]])
                self._city = np.array([str(c) for c in self._root[CITY][:]])
            if self.cached and self._jpeg_cache:
                with vlen_bytes_quiet():
                    self._jpegs = self._root["cam_jpeg"]
            self._pid = os.getpid()
            self._cache.clear()
        return self._root

    @property
    def direct_reads(self) -> bool:
        """Whether the tile arrays are decoded shard-wise directly (the store's own layout)."""
        self._open()
        return all(r.direct for r in self._readers.values())

    @property
    def _reads_polylines(self) -> bool:
        """Whether the items need the stored polylines: vectors asked for, or a corruption drawing lines."""
        if self.vectors:
            return True
        c = self.corruption
        return c is not None and needs_polylines(c, self.manifest.sd_channels, False)

    def _shard(self, s: int) -> dict[str, Any]:
        if s in self._cache:
            self._cache.move_to_end(s)
            return self._cache[s]
        self._open()
        assert self._pose is not None
        lo, hi = s * self.shard, min((s + 1) * self.shard, self.manifest.n_samples)
        block: dict[str, Any] = {
            "sd": self._readers[SD].read(s),
            "gt": self._readers[GT].read(s),
            "pose": self._pose[lo:hi],
        }
        if self._reads_polylines:  # one read per shard, like the tiles
            assert self._records is not None  # opened with the readers whenever polylines are read
            record = self._records.read(s)  # one direct read (RecordReader), not zarr's 0.8 ms path
            block["sd_vectors"] = decode_shard(record, f"store {self.store}, sd_polylines shard {s}")
        if self.cameras:  # one read per shard, not three per sample
            root = self._open()
            if self.cached and self._jpeg_cache:  # JPEG bytes: each decoded when its sample is read
                try:
                    block["cam_jpeg"] = np.asarray(self._jpegs[lo:hi])
                except Exception as exc:  # zarr's codec errors have no common class
                    raise InputFileError(
                        f"store {self.store}: array cam_jpeg, samples {lo}..{hi - 1} does not decode "
                        f"({type(exc).__name__}: {exc}): rasterize the store again"
                    ) from None
                block["cam_image_src_hw"] = np.asarray(root[CAM_IMAGE_SRC_HW][lo:hi])
            elif self.cached:
                block["cam_image"] = self._readers[CAM_IMAGE].read(s)
                block["cam_image_src_hw"] = np.asarray(root[CAM_IMAGE_SRC_HW][lo:hi])
            block["cam_path"] = np.asarray(root[CAM_PATH][lo:hi])
            block["cam_intrinsics"] = np.asarray(root[CAM_INTRINSICS][lo:hi], dtype=np.float32)
            block["cam_sensor_to_ego"] = np.asarray(root[CAM_SENSOR_TO_EGO][lo:hi], dtype=np.float32)
        self._cache[s] = block
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return block

    def _corrupted(self, ids: list[int], epoch: int, reuse: bool = False) -> list[CorruptedSd | None]:
        """Per sample of ``ids``: its corrupted tile (margin included) and polylines, or None.

        None where the spec leaves the sample alone (:func:`sdprep.sdprior.corrupt_and_draw`, the
        whole batch at once). ``reuse``: the tiles are drawn into this process's kept buffer
        (:meth:`_canvas`), views the caller copies out before it draws again.
        """
        assert self.corruption is not None
        self._open()
        assert self._pose is not None and self._token is not None and self._city is not None
        by_shard: dict[int, list[int]] = {}
        for k, i in enumerate(ids):
            by_shard.setdefault(i // self.shard, []).append(k)
        read = self._reads_polylines
        parts, order = [], []
        stored: list[np.ndarray] = [np.empty(0, np.uint8)] * len(ids)
        for s, ks in by_shard.items():
            block = self._shard(s)
            rows = [ids[k] % self.shard for k in ks]
            if read:
                parts.append(SdBatch.from_shard(block["sd_vectors"], rows))
            for k, j in zip(ks, rows, strict=True):
                stored[k] = block["sd"][j]
            order.extend(ks)
        if not read:  # the tiles follow from the stored ones and the draws (needs_polylines)
            clean = SdBatch.empty(len(ids))
        elif len(parts) > 1:  # a batch across shards: back to the order of ids
            clean = SdBatch.concat(parts).take_samples(np.argsort(np.asarray(order)))
        else:
            clean = parts[0]
        at = np.asarray(ids)
        return corrupt_and_draw(
            clean,
            self.corruption,
            stored=stored,
            tokens=self._token[at].tolist(),
            cities=self._city[at].tolist(),
            poses=self._pose[at],
            tile=self.sd_tile,
            channels=self.manifest.sd_channels,
            width_m=self._sd_width_m,
            epoch=epoch,
            with_shard=bool(self.vectors),
            out=self._canvas(len(ids)) if reuse else None,
            inner_px=self.margin if self.noise is None else 0,  # the noise moves the whole tile
        )

    def _canvas(self, n: int) -> np.ndarray:
        """A (n, C, H, W) uint8 buffer of the margin tile the corrupted tiles are drawn into.

        Kept from batch to batch (this process's; grown when a batch is larger): a fresh one would
        fault in new zero pages every batch. Its tiles are copied out before the next batch draws.
        """
        if self._scratch is None or len(self._scratch) < n:
            self._scratch = np.zeros((n, len(self.manifest.sd_channels), *self.sd_tile.shape), np.uint8)
        return self._scratch[:n]

    def _sample_sd(
        self, block: dict[str, Any], j: int, i: int, epoch: int, bad: CorruptedSd | None = None
    ) -> tuple[np.ndarray, SamplePolylines | None]:
        """Row ``j``'s (``i``'s) SD tile and, with ``vectors``, polylines, moved by the noise.

        ``bad``'s when the sample is corrupted (:meth:`_corrupted`), else the stored ones.
        """
        sd: np.ndarray = block["sd"][j]
        shard: PolylineShard | None = block.get("sd_vectors")
        row, moved = j, False
        shift = None if self.noise is None else self.noise.draw(i, epoch)
        move = shift  # the tile's: the corruption's pose first (its polylines hold it already)
        if bad is not None:
            sd = sd if bad.tile is None else bad.tile
            shard, row, moved = bad.shard, bad.row, True
            if bad.pose is not None:
                move = bad.pose if shift is None else then_shift(bad.pose, shift)
        m = self.margin
        if move is not None:
            sd = perturb_sd(sd, m, self.res, move, self.hw, self.ego_px)
        elif m:
            sd = sd[:, m : m + self.hw[0], m : m + self.hw[1]]
        lines = None
        if self.vectors:
            assert shard is not None  # read with the shard's tiles whenever vectors is set
            lines = sample_polylines(shard, row, self.tile, m > 0 or moved, shift, self.points)
        return sd, lines

    def __getitem__(self, k: int) -> dict[str, Any]:
        i = self.indices[k]
        block = self._shard(i // self.shard)
        j = i % self.shard
        bad = self._corrupted([i], self.epoch)[0] if self.corruption is not None else None
        sd, lines = self._sample_sd(block, j, i, self.epoch, bad)
        out: dict[str, Any] = {
            "sd": torch.from_numpy(np.ascontiguousarray(sd)),
            "gt": torch.from_numpy(np.ascontiguousarray(block["gt"][j])),
            "pose": torch.from_numpy(block["pose"][j].copy()),
            "index": torch.tensor(i),
        }
        if lines is not None:
            out["sd_polylines"] = [torch.from_numpy(line) for line in lines.lines]
            out.update({f"sd_polyline_{a}": torch.from_numpy(v) for a, v in lines.attrs.items()})
        if self.cameras:
            out.update(self._cameras(i))
        return out

    def collate(self, items: list[dict[str, Any]]) -> dict[str, Any]:
        """``default_collate`` of this Dataset's items, SD polylines packed as :meth:`batch` packs them.

        For a plain DataLoader over the items (``collate_fn=ds.collate``);
        :func:`sdprep.bev.loader.make_loader` builds the same batches without it.
        """
        from torch.utils.data import default_collate

        keys = [k for k in items[0] if not k.startswith("sd_polyline")]
        out: dict[str, Any] = default_collate([{k: it[k] for k in keys} for it in items])
        if self.vectors:
            samples = [
                SamplePolylines(
                    [t.numpy() for t in it["sd_polylines"]],
                    {a: it[f"sd_polyline_{a}"].numpy() for a in ATTRIBUTES},
                )
                for it in items
            ]
            out.update({k: torch.from_numpy(v) for k, v in pack(samples, self.points).items()})
        return out

    def batch(self, positions: list[int], epoch: int | None = None) -> dict[str, torch.Tensor]:
        """The samples at dataset ``positions`` as one batch: the dict ``default_collate`` would build.

        ``epoch`` (default ``self.epoch``) selects the augmentation draw. In a loader worker the tile
        tensors are allocated in shared memory and filled in place, so a batch crosses to the main
        process without another copy.
        """
        epoch = self.epoch if epoch is None else epoch
        ids = [self.indices[k] for k in positions]
        n_sd, n_gt = len(self.manifest.sd_channels), len(self.manifest.gt_channels)
        shared = get_worker_info() is not None
        sd, gt = _empty((len(ids), n_sd, *self.hw), shared), _empty((len(ids), n_gt, *self.hw), shared)
        sd_np, gt_np = sd.numpy(), gt.numpy()
        pose = np.empty((len(ids), 3))
        lines: list[SamplePolylines] = []
        bad = self._corrupted(ids, epoch, reuse=True) if self.corruption is not None else [None] * len(ids)
        for k, i in enumerate(ids):
            block = self._shard(i // self.shard)
            j = i % self.shard
            sd_np[k], sample_lines = self._sample_sd(block, j, i, epoch, bad[k])
            gt_np[k] = block["gt"][j]
            pose[k] = block["pose"][j]
            if sample_lines is not None:
                lines.append(sample_lines)
        out = {"sd": sd, "gt": gt, "pose": torch.from_numpy(pose), "index": torch.tensor(ids)}
        if self.vectors:
            out.update({key: torch.from_numpy(v) for key, v in pack(lines, self.points).items()})
        if self.cameras:
            out.update(self._batch_cameras(ids, shared))
        return out

    def _batch_cameras(self, ids: list[int], shared: bool) -> dict[str, torch.Tensor]:
        """The cameras of samples ``ids``, the images written in place (shared memory in a worker)."""
        k = len(self.manifest.camera_channels)
        images = _empty((len(ids), k, 3, *IMAGE_SIZE), shared, torch.float32)
        images_np = images.numpy()
        intr, ext = np.empty((len(ids), k, 3, 3), np.float32), np.empty((len(ids), k, 4, 4), np.float32)
        for b, i in enumerate(ids):
            intr[b], ext[b] = self._cameras_into(i, images_np[b])
        return {
            "images": images,
            "intrinsics": torch.from_numpy(intr),
            "sensor_to_ego": torch.from_numpy(ext),
        }

    def _cameras(self, i: int) -> dict[str, torch.Tensor]:
        h, w = IMAGE_SIZE
        images = np.empty((len(self.manifest.camera_channels), 3, h, w), np.float32)
        intr, ext = self._cameras_into(i, images)
        return {
            "images": torch.from_numpy(images),
            "intrinsics": torch.from_numpy(intr),
            "sensor_to_ego": torch.from_numpy(ext),
        }

    def _cameras_into(self, i: int, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sample ``i``'s images, normalised, into ``images`` (K, 3, H, W); (intrinsics, sensor_to_ego)."""
        cams = self.sample_cameras(i)
        assert cams.images_bgr is not None
        for c in range(len(cams.images_bgr)):
            for rgb in range(3):  # BGR -> RGB, then the table of the float32 normalisation
                np.take(self._lut[:, rgb], cams.images_bgr[c, :, :, 2 - rgb], out=images[c, rgb], mode="clip")
        return cams.intrinsics, cams.sensor_to_ego

    def sample_cameras(self, i: int, images: bool = True) -> SampleCameras:
        """Sample ``i``'s cameras as its item carries them (``images`` False: the calibration alone).

        From the store's camera cache when it has one (no JPEG decoded), else each JPEG decoded and
        fitted per the store's ``camera_fit`` (:func:`sdprep.raster.cameras.read_camera`). Without
        ``images`` and without a cache the source sizes come from each JPEG's header (the size a
        decode gives). A slot without a camera (:func:`sdprep.raster.cameras.cameras_present`)
        holds a black image (zero BGR), source size 0 and its matrices as stored (unscaled: there is
        no image to scale them to; all zero where the dataset had no such camera). A missing or
        unreadable image, or a cache entry missing for a camera the sample has, is an
        :class:`InputFileError` naming it.
        """
        block, j = self._shard(i // self.shard), i % self.shard
        present = cameras_present(block["cam_path"][j])
        bgr: np.ndarray | None = None
        if self.cached:
            src_hw = np.where(present[:, None], np.asarray(block["cam_image_src_hw"][j], np.int64), 0)
            if images:
                if self._jpeg_cache:
                    bgr = self._cached_jpegs(block["cam_jpeg"][j], present, i)
                else:  # a slot without a camera is black, whatever the cache holds there
                    bgr = block["cam_image"][j]
                    if not present.all():
                        bgr = np.where(present[:, None, None, None], bgr, np.uint8(0))
            # a zarr chunk that is absent reads as its fill value: a zero size, an all-zero image
            blank = np.zeros(len(present), bool) if bgr is None else ~bgr.reshape(len(bgr), -1).any(axis=1)
            for c in np.flatnonzero(present & ((src_hw <= 0).any(axis=1) | blank)):
                raise InputFileError(
                    f"the cached camera image {self.manifest.camera_channels[c]} of sample {i} in store "
                    f"{self.store} is missing (its shard or chunk is absent): rasterize the store again"
                )
        elif images:
            bgr, src_hw = self._decode(block, j, i, present)
        else:
            src_hw = np.zeros((len(present), 2), np.int64)
            for c in np.flatnonzero(present):
                path = self.dataroot / str(block["cam_path"][j][c])
                try:
                    src_hw[c] = image_size(path)
                except OSError:  # PIL: missing, unreadable or not an image
                    raise self._camera_error(path, i) from None
        return SampleCameras(
            images_bgr=bgr,
            intrinsics=resized_intrinsics(block["cam_intrinsics"][j], src_hw, self.fit),
            sensor_to_ego=block["cam_sensor_to_ego"][j].copy(),
            source_hw=src_hw,
            present=present,
            fit=self.fit,
        )

    def camera_paths(self, i: int) -> list[Path | None]:
        """Where sample ``i``'s camera images are read from without a cache, one per slot.

        Paths under :attr:`dataroot`; None where the slot holds no camera.
        """
        paths = self._shard(i // self.shard)["cam_path"][i % self.shard]
        present = cameras_present(paths)
        return [self.dataroot / str(r) if on else None for r, on in zip(paths.tolist(), present, strict=True)]

    def calibration(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Sample ``i``'s (``intrinsics`` (K, 3, 3), ``sensor_to_ego`` (K, 4, 4)), as its item carries them.

        Without decoding an image (:meth:`sample_cameras` with ``images=False``).
        """
        cams = self.sample_cameras(i, images=False)
        return cams.intrinsics, cams.sensor_to_ego

    def _cached_jpegs(self, jpegs: np.ndarray, present: np.ndarray, i: int) -> np.ndarray:
        """Sample ``i``'s cached JPEGs (K,) decoded: (K, H, W, 3) BGR, zero where a camera is absent."""
        bgr = np.zeros((len(jpegs), *IMAGE_SIZE, 3), np.uint8)
        for c in np.flatnonzero(present):
            data = jpegs[c]
            channel = self.manifest.camera_channels[c]
            where = f"the cached camera image {channel} of sample {i} in store {self.store}"
            if not data:
                raise InputFileError(f"{where} is missing (empty in cam_jpeg): rasterize the store again")
            bgr[c] = decode_jpeg(data, where)
        return bgr

    def _decode(
        self, block: dict[str, np.ndarray], j: int, i: int, present: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The JPEGs of sample ``i`` (row ``j`` of ``block``) fitted: (K, H, W, 3) BGR, source (K, 2)."""
        paths = [str(p) for p in block["cam_path"][j].tolist()]
        bgr = np.zeros((len(paths), *IMAGE_SIZE, 3), np.uint8)
        src_hw = np.zeros((len(paths), 2), np.int64)
        for c in np.flatnonzero(present):
            path = self.dataroot / paths[c]
            try:
                bgr[c], src_hw[c] = read_camera(path, self.decode, self.fit)
            except InputFileError:
                raise self._camera_error(path, i) from None
        return bgr, src_hw

    def _camera_error(self, path: Path, i: int) -> InputFileError:
        where = f"camera image {path} (sample {i} of store {self.store})"
        if not path.is_file():
            source = "the dataroot given" if self._dataroot_given else "the dataroot it was rasterized from"
            return InputFileError(
                f"{where} not found: the store reads its images under {self.dataroot}, {source}; "
                "put the dataset back there (or pass StoreDataset(dataroot=...))"
            )
        return InputFileError(f"{where} cannot be decoded (damaged or not an image): restore the file")


def _vector_option(vectors: bool | int, manifest: StoreManifest, store: str) -> tuple[bool, int | None]:
    """(whether to read polylines, points per polyline or None) of ``StoreDataset(vectors=...)``."""
    if vectors is False:
        return False, None
    points = None if vectors is True else int(vectors)
    if points is not None and points < 2:
        raise ConfigError(f"vectors={vectors!r}: give True, or a number of points per polyline >= 2")
    if manifest.sd_vectors is None:
        raise InputFileError(
            f"{store} holds no SD polylines (written without them, or before they existed): "
            "rasterize it again without --no-sd-vectors, or use vectors=False"
        )
    return True, points


def _corruption_option(
    spec: str | CorruptionSpec | None, manifest: StoreManifest, store: str
) -> CorruptionSpec | None:
    """The parsed ``StoreDataset(sd_corruption=...)``: None for none (or one of level 0 only)."""
    if spec is None:
        return None
    parsed = spec if isinstance(spec, CorruptionSpec) else parse_corruption_spec(spec)
    if parsed.is_identity:
        return None
    if manifest.sd_vectors is None:
        raise InputFileError(
            f"{store} holds no SD polylines, which --sd-corruption corrupts and draws the sd tile from: "
            "rasterize it again without --no-sd-vectors (docs/rasterize.md)"
        )
    return parsed


def _empty(shape: tuple[int, ...], shared: bool, dtype: torch.dtype = torch.uint8) -> torch.Tensor:
    """An uninitialised tensor, in shared memory when ``shared`` (as default_collate does)."""
    if not shared:
        return torch.empty(shape, dtype=dtype)
    storage: torch.UntypedStorage = torch.UntypedStorage._new_shared(  # type: ignore[no-untyped-call]
        int(np.prod(shape)) * torch.empty(0, dtype=dtype).element_size()
    )
    return torch.empty(0, dtype=dtype).set_(storage).view(shape)

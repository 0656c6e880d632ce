"""StoreDataset(vectors=...): the SD polylines of a sample, moved with its tile, and their batches."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from sdprep.bev.dataset import StoreDataset
from sdprep.bev.loader import make_loader
from sdprep.bev.noise import SdNoise
from sdprep.errors import ConfigError


def draw(lines, tile, width_px: int = 2) -> np.ndarray:
    img = np.zeros(tile.shape, np.uint8)
    pts = [
        np.round(((np.asarray(line) - [tile.x_min_m, tile.y_min_m]) / tile.res_m_per_px - 0.5) * 16).astype(
            np.int32
        )
        for line in lines
    ]
    cv2.polylines(img, pts, False, 1, width_px, cv2.LINE_8, 4)
    return img


def mean_distance_px(a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance (pixels) from the lit pixels of ``a`` to the nearest lit pixel of ``b``."""
    d = cv2.distanceTransform((1 - b).astype(np.uint8), cv2.DIST_L2, 5)
    return float(d[a > 0].mean())


def test_items_hold_the_polylines_of_the_tile_clipped_to_it(bev_stores):
    ds = StoreDataset(bev_stores["mini_train"], vectors=True)
    assert ds.margin > 0  # the stored polylines reach into the margin; the items are cut to the tile
    t = ds.tile
    for k in range(len(ds)):
        item = ds[k]
        lines = item["sd_polylines"]
        assert isinstance(lines, list) and all(x.dtype == torch.float32 and x.shape[1] == 2 for x in lines)
        cls = item["sd_polyline_class"]
        assert cls.dtype == torch.int64 and cls.shape == (len(lines),)
        assert all(item[f"sd_polyline_{a}"].shape == (len(lines),) for a in ("osm_id", "oneway", "lanes"))
        xy = torch.cat(lines).numpy()
        assert xy[:, 0].min() >= t.x_min_m - 1e-3 and xy[:, 0].max() <= t.x_max_m + 1e-3
        assert xy[:, 1].min() >= t.y_min_m - 1e-3 and xy[:, 1].max() <= t.y_max_m + 1e-3
        sd = item["sd"].numpy().max(axis=0)
        drawn = draw(lines, t)
        assert (drawn & sd).sum() / (drawn | sd).sum() >= 0.95


def test_sd_noise_moves_the_polylines_with_the_tile(bev_stores):
    """With SdNoise the drawn polylines lie on the perturbed tile (mean distance < 0.5 px both ways).

    The tile is resampled with nearest neighbour, which frays a 2-px line; the clean polylines
    drawn without the shift are metres off (checked too, so the test can fail).
    """
    noisy = StoreDataset(bev_stores["mini_train"], vectors=True, noise=SdNoise(seed=3))
    clean = StoreDataset(bev_stores["mini_train"], vectors=True)
    t = noisy.tile
    for k in range(0, len(noisy), 3):
        item = noisy[k]
        sd = item["sd"].numpy().max(axis=0)
        drawn = draw(item["sd_polylines"], t)
        assert mean_distance_px(sd, drawn) < 0.5 and mean_distance_px(drawn, sd) < 0.5
        unmoved = draw(clean[k]["sd_polylines"], t)
        assert mean_distance_px(sd, unmoved) > 1.0


def test_batches_pack_the_polylines_as_the_items_collate(bev_stores):
    for vectors in (True, 12):
        ds = StoreDataset(bev_stores["mini_train"], vectors=vectors, noise=SdNoise(seed=1))
        positions = [0, 1, 2, 5]
        batch = ds.batch(positions)
        items = [ds[k] for k in positions]
        assert all(torch.equal(batch[k], v) for k, v in ds.collate(items).items())
        per = batch["sd_polyline_batch"]
        assert per.tolist() == np.cumsum([0] + [len(it["sd_polylines"]) for it in items]).tolist()
        off = batch["sd_polyline_offsets"]
        n_lines = int(per[-1])
        assert off.shape == (n_lines + 1,) and batch["sd_polyline_class"].shape == (n_lines,)
        flat = [line for it in items for line in it["sd_polylines"]]
        if vectors is True:
            assert batch["sd_polylines"].shape == (int(off[-1]), 2)
            assert all(
                torch.equal(batch["sd_polylines"][off[i] : off[i + 1]], flat[i]) for i in range(n_lines)
            )
        else:
            assert batch["sd_polylines"].shape == (n_lines, 12, 2) and off.tolist() == list(
                range(0, 12 * n_lines + 1, 12)
            )
            assert all(line.shape == (12, 2) for line in flat)


def test_make_loader_carries_the_polylines(bev_stores):
    ds = StoreDataset(bev_stores["mini_train"], vectors=8)
    loader = make_loader(ds, batch_size=4, num_workers=0, shuffle=False)
    loader.set_epoch(0)
    total = sum(int(b["sd_polyline_batch"][-1]) for b in loader)
    assert total == sum(len(ds[k]["sd_polylines"]) for k in range(len(ds)))


def test_bad_vector_options_are_refused(bev_stores):
    with pytest.raises(ConfigError, match="points per polyline"):
        StoreDataset(bev_stores["mini_train"], vectors=1)

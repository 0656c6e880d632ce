"""The torch side: Dataset over the store, seeded SD noise, the BLOS-BEV variants at the paper's settings."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from sdprep.bev.dataset import StoreDataset  # noqa: E402
from sdprep.bev.loader import ShardBatchSampler, ShardSampler, make_loader  # noqa: E402
from sdprep.bev.model import VARIANTS, BlosBev, ModelConfig  # noqa: E402
from sdprep.bev.noise import SdNoise, perturb_sd  # noqa: E402
from sdprep.store import open_store  # noqa: E402


@pytest.fixture(scope="module")
def store(bev_stores):
    return bev_stores["mini_train"]  # SD margin 10 px, shards of 4 samples (tests/bev/conftest.py)


def test_dataset_returns_the_store_and_the_cameras(store, boston_world):
    ds = StoreDataset(store, cameras=True)
    root, manifest = open_store(store)
    assert manifest.gt_channels == ("lane", "road_segment", "lane_divider", "road_divider")
    item = ds[5]
    assert item["sd"].shape == (1, 96, 400) and item["gt"].shape == (4, 96, 400)
    assert item["gt"].dtype == torch.uint8 and torch.equal(item["gt"], torch.from_numpy(root["gt"][5]))
    # the 96 x 400 tile inside the 10-px margin the fixture asked for
    assert torch.equal(item["sd"], torch.from_numpy(np.ascontiguousarray(root["sd"][5][:, 10:106, 10:410])))
    assert item["images"].shape == (6, 3, 128, 352)
    k = item["intrinsics"][1]
    assert k[0, 2] == pytest.approx(352 / 2, abs=1) and k[1, 2] == pytest.approx(128 / 2, abs=1)
    assert item["sensor_to_ego"].shape == (6, 4, 4)


def test_noise_is_seeded_bounded_and_never_touches_gt(store):
    clean = StoreDataset(store)
    noisy = StoreDataset(store, noise=SdNoise(seed=3))
    again = StoreDataset(store, noise=SdNoise(seed=3))
    for i in range(len(clean)):
        a, b, c = clean[i], noisy[i], again[i]
        assert torch.equal(a["gt"], b["gt"])
        assert torch.equal(b["sd"], c["sd"])
    dx, dy, yaw = SdNoise(seed=3).draw(7)
    assert math.hypot(dx, dy) <= 10.0 and abs(yaw) <= math.radians(10.0)
    assert SdNoise(seed=3).draw(7) != SdNoise(seed=4).draw(7)


def test_perturb_moves_the_sd_content_as_an_ego_displacement_would():
    sd = np.zeros((1, 96 + 20, 400 + 20), np.uint8)
    sd[0, 10 + 48, 10 + 250] = 1  # a point 50.5 m ahead, 0.5 m left of the ego
    out = perturb_sd(sd, 10, 1.0, (5.0, 0.0, 0.0), (96, 400), (200.0, 48.0))
    assert np.argwhere(out[0]).tolist() == [[48, 245]]  # the ego moved 5 m forward: the point is 5 m closer
    rot = perturb_sd(sd, 10, 1.0, (0.0, 0.0, math.pi / 2), (96, 400), (200.0, 48.0))
    assert rot.sum() == 0  # 50 m ahead turns to 50 m right of a 90-deg-left ego: outside the 48 m tile


def test_shard_sampler_visits_every_sample_once_per_epoch_shard_by_shard(store):
    ds = StoreDataset(store)
    sampler = ShardSampler(ds, seed=1)
    order = list(sampler)
    assert sorted(order) == list(range(len(ds)))
    shards = [ds.indices[p] // ds.shard for p in order]
    assert sum(1 for a, b in zip(shards, shards[1:], strict=False) if a != b) == len(set(shards)) - 1
    sampler.set_epoch(1)
    assert list(sampler) != order


def test_lift_geometry_puts_the_front_camera_ahead(store):
    ds = StoreDataset(store, cameras=True)
    item = ds[0]
    model = BlosBev(ModelConfig(variant="lss", image_trunk="small"))
    pts = model.lift.geometry(item["intrinsics"][None], item["sensor_to_ego"][None])  # (1, 6, D, fh, fw, 3)
    front = pts[0, 1]  # CAM_FRONT in the store's camera order
    centre = front[:, 4, 11]
    assert (centre[:, 0] > 4.0).all() and centre[:, 1].abs().max() < 3.0
    back = pts[0, 4, :, 4, 11]
    assert (back[:, 0] < -3.0).all()


@pytest.mark.parametrize("variant", VARIANTS)
def test_every_variant_runs_forward_and_backward_at_the_papers_settings(store, variant):
    """The paper's model (B0 trunk, C 64) on real store batches: every parameter gets a gradient."""
    ds = StoreDataset(store, cameras=True)
    batch = torch.utils.data.default_collate([ds[0]])
    model = BlosBev(ModelConfig(variant=variant))
    logits = model(batch)
    assert logits.shape == (1, 4, 96, 400)
    loss = model.loss(logits, batch["gt"])
    loss.backward()
    assert torch.isfinite(loss)
    missing = [n for n, p in model.named_parameters() if p.grad is None]
    assert not missing, missing[:3]
    if model.lift is not None:  # the gradient reaches the trunk's first layer through lift and splat
        assert model.lift.trunk._conv_stem.weight.grad.abs().sum() > 0


# --- behaviour of the variants on a tiny model (small trunk, C 4, a 16 x 48 grid) ----------------

TINY = {"width": 4, "image_trunk": "small", "bev_hw": (16, 48), "x_min_m": 0.0, "y_min_m": -8.0,
        "image_hw": (32, 64), "depth_m": (4.0, 45.0, 4.0)}  # fmt: skip


def tiny_batch(seed: int = 1, b: int = 2) -> dict:
    """Two forward-looking cameras whose frusta land in the tiny grid; SD and GT of a fixed pattern."""
    g = torch.Generator().manual_seed(seed)
    k, (h, w), bev = 2, TINY["image_hw"], TINY["bev_hw"]
    intr = torch.tensor([[40.0, 0, w / 2], [0, 40, h / 2], [0, 0, 1]]).repeat(b, k, 1, 1)
    s2e = torch.eye(4).repeat(b, k, 1, 1)
    s2e[..., :3, :3] = torch.tensor([[0, 0, 1.0], [-1, 0, 0], [0, -1, 0]])  # camera z -> ego x
    sd = (torch.rand(b, 1, *bev, generator=g) > 0.7).to(torch.uint8)
    gt = torch.zeros(b, 4, *bev, dtype=torch.uint8)
    gt[:, 0], gt[:, 1, :, :24], gt[:, 2], gt[:, 3, ::2] = sd[:, 0], 1, 1 - sd[:, 0], 1
    images = torch.randn(b, k, 3, h, w, generator=g)
    return {"images": images, "intrinsics": intr, "sensor_to_ego": s2e, "sd": sd, "gt": gt}


def tiny_model(variant: str, seed: int = 0) -> BlosBev:
    torch.manual_seed(seed)
    return BlosBev(ModelConfig(variant=variant, **TINY)).eval()


def _with(batch: dict, **changed) -> dict:
    return {**batch, **changed}


def test_what_each_variant_reads():
    """sd_only reads the SD tile and not the images; lss the images and not the SD; a fusion both."""
    batch = tiny_batch()
    other_sd = _with(batch, sd=1 - batch["sd"])
    other_images = _with(
        batch, images=torch.randn(batch["images"].shape, generator=torch.Generator().manual_seed(9))
    )
    with torch.no_grad():
        for variant in VARIANTS:
            model = tiny_model(variant)
            out = model(batch)
            sd_matters = not torch.equal(out, model(other_sd))
            images_matter = not torch.equal(out, model(other_images))
            assert sd_matters == (variant != "lss"), variant
            assert images_matter == (variant != "sd_only"), variant


def test_the_three_fusions_are_different_functions():
    batch = tiny_batch()
    with torch.no_grad():
        outs = {v: tiny_model(v)(batch) for v in ("add", "concat", "cross_attn")}
    assert not torch.allclose(outs["add"], outs["concat"])
    assert not torch.allclose(outs["add"], outs["cross_attn"])
    assert not torch.allclose(outs["concat"], outs["cross_attn"])


def test_the_channel_plan_is_the_papers():
    """C = --width: F_v2 / F_sd2 at H/2 with 2C and F_v4 / F_sd4 at H/8 with 8C."""
    model = tiny_model("concat")
    c, (h, w) = TINY["width"], TINY["bev_hw"]
    grid = torch.zeros(1, model.cfg.lifted_channels, h, w)
    v2, v4 = model.bev(grid)
    sd2, sd4 = model.sd(torch.zeros(1, 1, h, w))
    assert v2.shape == sd2.shape == (1, 2 * c, h // 2, w // 2)
    assert v4.shape == sd4.shape == (1, 8 * c, h // 8, w // 8)
    convs = [m for m in model.sd.modules() if isinstance(m, torch.nn.Conv2d)]
    assert len(convs) == 2 + 2 + 3 + 3  # VGG-16's blocks 1-4


@pytest.mark.parametrize("variant", VARIANTS)
def test_each_variant_fits_one_fixed_batch(variant):
    """30 Adam steps on one batch: the loss falls below 0.85 of its start and below 0.9 of the best
    constant prediction's (per-class biases alone cannot get there: the model learned the layout)."""
    torch.manual_seed(0)
    model = BlosBev(ModelConfig(variant=variant, **TINY))
    batch = tiny_batch()
    p = batch["gt"].float().mean(dim=(0, 2, 3)).clamp(1e-6, 1 - 1e-6)
    constant = float((-(p * p.log() + (1 - p) * (1 - p).log())).mean())  # 0.65 for this pattern
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    losses = []
    for _ in range(30):
        loss = model.loss(model(batch), batch["gt"])
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.85 * losses[0] and losses[-1] < 0.9 * constant, (losses[0], losses[-1], constant)


def test_shard_batches_never_span_shards_and_each_shard_goes_to_one_worker(store):
    ds = StoreDataset(store)
    sampler = ShardBatchSampler(ds, batch_size=3, num_workers=2, seed=2)
    batches = list(sampler)
    assert sorted(p for b in batches for p in b) == list(range(len(ds)))
    worker_of_shard = {}
    for k, b in enumerate(batches):
        shards = {ds.indices[p] // ds.shard for p in b}
        assert len(shards) == 1
        worker_of_shard.setdefault(shards.pop(), set()).add(k % 2)
    assert sum(len(w) > 1 for w in worker_of_shard.values()) <= 1  # only where one lane ran out first
    loader = torch.utils.data.DataLoader(ds, batch_sampler=sampler, num_workers=2)
    assert sum(len(b["gt"]) for b in loader) == len(ds)


def test_batches_equal_collated_items_and_reach_workers_with_their_epoch(store):
    ds = StoreDataset(store, cameras=True, noise=SdNoise(seed=5))
    assert ds.direct_reads
    positions = [6, 2, 7]
    batch = ds.batch(positions, epoch=1)
    ds.epoch = 1
    expected = torch.utils.data.default_collate([ds[p] for p in positions])
    assert batch.keys() == expected.keys()
    for key in batch:
        assert batch[key].dtype == expected[key].dtype and torch.equal(batch[key], expected[key]), key

    tiles = StoreDataset(store, noise=SdNoise(seed=5))
    loader = make_loader(tiles, batch_size=3, num_workers=2, seed=4)
    seen = {}
    for epoch in (0, 1):
        loader.sampler.set_epoch(epoch)
        for b in loader:  # persistent workers: the epoch travels with each batch
            for k, i in enumerate(b["index"].tolist()):
                seen[epoch, i] = b["sd"][k]
                assert torch.equal(b["sd"][k], tiles.batch([i], epoch=epoch)["sd"][0])
    assert {i for _, i in seen} == set(range(len(tiles)))
    assert any(not torch.equal(seen[0, i], seen[1, i]) for i in range(len(tiles)))

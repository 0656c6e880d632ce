"""A batch corrupted and drawn at once is each sample corrupted and drawn alone (the Dataset's path)."""

from __future__ import annotations

import numpy as np
import pytest

from sdprep.sdprior import (
    NAMES,
    SdBatch,
    corrupt_batch,
    corrupt_polylines,
    draw_sd,
    draw_sd_batch,
    parse_corruption_spec,
)
from sdprep.sdprior.warp import WARP_BLOCK_CELLS, WARP_GRID_M, warp_displacement, warp_field

SPECS = [*(f"{n}:2" for n in NAMES), "suite:3,mix", "delete:1,offset:2.5,mask:1,pose:1"]
#: samples from two cities (the second half renamed), so that city-level draws differ inside a batch
CITIES = ("boston-seaport", "singapore-onenorth")


def batch_of(cs, ks):
    cities = [CITIES[int(k >= 500)] for k in ks]
    return SdBatch.of([cs.clean[k] for k in ks]), [cs.tokens[k] for k in ks], cities, cs.poses[ks]


@pytest.mark.parametrize("text", SPECS)
def test_a_batch_is_each_sample_alone(city_samples, text):
    cs = city_samples
    spec = parse_corruption_spec(text, seed=3)
    ks = list(range(480, 520))  # 40 samples, 20 of each city
    batch, tokens, cities, poses = batch_of(cs, ks)
    for epoch in (0, 4):
        bad, changed, _ = corrupt_batch(
            batch, spec, tokens=tokens, cities=cities, poses=poses, tile=cs.tile, epoch=epoch
        )
        assert bad.n_samples == len(ks)
        for r, k in enumerate(ks):
            alone = corrupt_polylines(
                cs.clean[k],
                spec,
                token=tokens[r],
                city=cities[r],
                pose=tuple(poses[r]),
                tile=cs.tile,
                epoch=epoch,
            )
            mine = bad.sample(r)
            assert bool(changed[r]) == (alone is not cs.clean[k])
            assert np.array_equal(mine.offsets, alone.offsets)
            for field in ("road_class", "osm_id", "oneway", "lanes"):
                assert np.array_equal(getattr(mine, field), getattr(alone, field)), field
            assert np.array_equal(mine.xy_m, alone.xy_m)  # the same arithmetic: bit for bit


def test_city_level_draws_differ_between_cities_and_sample_draws_between_tokens(city_samples):
    cs = city_samples
    ks = list(range(40))
    clean, tokens, _, poses = batch_of(cs, ks)
    spec = parse_corruption_spec("delete:3")
    one, _, _ = corrupt_batch(clean, spec, tokens=tokens, cities=[CITIES[0]] * 40, poses=poses, tile=cs.tile)
    two, _, _ = corrupt_batch(clean, spec, tokens=tokens, cities=[CITIES[1]] * 40, poses=poses, tile=cs.tile)
    assert not np.array_equal(one.polys.osm_id, two.polys.osm_id)  # another city: other ways deleted
    pose = parse_corruption_spec("pose:3")
    kw = {"cities": [CITIES[0]] * 40, "poses": poses, "tile": cs.tile, "clip": False}
    a, _, _ = corrupt_batch(clean, pose, tokens=tokens, **kw)
    b, _, _ = corrupt_batch(clean, pose, tokens=[t + "x" for t in tokens], **kw)
    moved = [not np.allclose(a.sample(r).xy_m, b.sample(r).xy_m) for r in range(40)]
    assert sum(moved) == 40  # another token: another shift


def test_a_batch_drawn_at_once_is_each_tile_drawn_alone(city_samples):
    cs = city_samples
    ks = list(range(0, 1000, 25))
    batch, tokens, cities, poses = batch_of(cs, ks)
    bad, _, _ = corrupt_batch(
        batch,
        parse_corruption_spec("outdated:2,offset:1"),
        tokens=tokens,
        cities=cities,
        poses=poses,
        tile=cs.tile,
    )
    tiles = draw_sd_batch(bad, cs.tile, ("road", "primary", "minor"), 2.0)
    for r in range(len(ks)):
        assert (
            tiles[r].tobytes() == draw_sd(bad.sample(r), cs.tile, ("road", "primary", "minor"), 2.0).tobytes()
        )


def test_the_warp_grid_is_the_field_within_half_a_percent():
    rng = np.random.default_rng(4)
    span = 3 * WARP_BLOCK_CELLS * WARP_GRID_M  # several blocks, negative coordinates included
    p = rng.uniform(-span, span, size=(20000, 2))
    for key in (1, 99):
        exact, grid = warp_field(key)(p), warp_displacement(key, p)
        rms = float(np.sqrt(np.mean(np.sum(exact**2, axis=1))))
        err = float(np.sqrt(np.mean(np.sum((exact - grid) ** 2, axis=1))))
        assert err <= 0.005 * rms and np.abs(exact - grid).max() <= 0.02 * rms


def test_then_shift_is_the_two_ego_displacements_in_turn():
    """The pose member's move then the SD noise's is one move (the Dataset resamples the tile once)."""
    from sdprep.sdprior.corrupt import moved_by, then_shift

    rng = np.random.default_rng(4)
    xy = rng.normal(0.0, 60.0, (200, 2))
    batch = SdBatch.of([one_polyline(xy)])
    for _ in range(20):
        a = (*rng.normal(0.0, 5.0, 2).tolist(), float(rng.uniform(-0.2, 0.2)))
        b = (*rng.normal(0.0, 5.0, 2).tolist(), float(rng.uniform(-0.2, 0.2)))
        twice = moved_by(moved_by(batch, np.array([a])), np.array([b])).polys.xy_m
        once = moved_by(batch, np.array([then_shift(a, b)])).polys.xy_m
        assert np.abs(twice - once).max() < 1e-9
        assert np.abs(twice - moved_by(batch, np.array([a])).polys.xy_m).max() > 0.1  # b moved them


def one_polyline(xy: np.ndarray):
    """One polyline through ``xy``."""
    from sdprep.sdprior import SdPolylines

    return SdPolylines.from_lines([xy], np.zeros(1, np.int8), np.ones(1, np.int64))

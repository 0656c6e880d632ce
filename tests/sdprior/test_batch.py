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


def corrupted_every_25th(cs, text: str) -> SdBatch:
    """Every 25th sample of the city, corrupted by ``text`` as one batch."""
    batch, tokens, cities, poses = batch_of(cs, list(range(0, 1000, 25)))
    bad, _, _ = corrupt_batch(
        batch, parse_corruption_spec(text), tokens=tokens, cities=cities, poses=poses, tile=cs.tile
    )
    return bad


def test_a_batch_drawn_at_once_is_each_tile_drawn_alone(city_samples):
    cs = city_samples
    bad = corrupted_every_25th(cs, "outdated:2,offset:1")
    tiles = draw_sd_batch(bad, cs.tile, ("road", "primary", "minor"), 2.0)
    for r in range(bad.n_samples):
        assert (
            tiles[r].tobytes() == draw_sd(bad.sample(r), cs.tile, ("road", "primary", "minor"), 2.0).tobytes()
        )


@pytest.mark.parametrize("inner", [1, 16, 40])
def test_lines_outside_the_wanted_window_are_skipped_and_the_window_is_the_whole_drawing(city_samples, inner):
    """``inner_px``: the tile less that many pixels a side is the full drawing's, bit for bit, while the
    lines that cannot reach it are not drawn (the band outside it then differs), per sample."""
    cs = city_samples
    bad = corrupted_every_25th(cs, "offset:3,pose:3")
    channels = ("road", "primary", "minor")
    full = draw_sd_batch(bad, cs.tile, channels, 2.0)
    widths = np.where(np.arange(bad.n_samples) % 3 == 0, 0, inner)  # some samples want all of their tile
    part = draw_sd_batch(bad, cs.tile, channels, 2.0, inner_px=widths)
    h, w = cs.tile.shape
    for r, m in enumerate(widths.tolist()):
        assert part[r, :, m : h - m, m : w - m].tobytes() == full[r, :, m : h - m, m : w - m].tobytes()
        if m == 0:
            assert part[r].tobytes() == full[r].tobytes()
    if inner >= 16:  # a band this wide holds whole lines, which were skipped
        assert int(part.sum()) < int(full.sum())


def test_some_samples_of_a_batch_drawn_are_those_tiles_of_the_whole(city_samples):
    """``samples``: the tiles of those samples only, in that order, with or without a window."""
    cs = city_samples
    bad = corrupted_every_25th(cs, "outdated:2,warp:3")
    channels = ("road", "primary", "minor")
    full = draw_sd_batch(bad, cs.tile, channels, 2.0)
    some = np.array([7, 2, 30, 31, 0])
    assert draw_sd_batch(bad, cs.tile, channels, 2.0, samples=some).tobytes() == full[some].tobytes()
    part = draw_sd_batch(bad, cs.tile, channels, 2.0, inner_px=np.full(5, 16), samples=some)
    h, w = cs.tile.shape
    assert (
        part[:, :, 16 : h - 16, 16 : w - 16].tobytes() == full[some][:, :, 16 : h - 16, 16 : w - 16].tobytes()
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

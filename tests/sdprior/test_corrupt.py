"""Each corruption does what it says, measured over 1,000 samples of a generated city (conftest.py)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from sdprep.errors import ConfigError
from sdprep.frames.tile import TileSpec
from sdprep.raster.vectors import VECTOR_CLASSES
from sdprep.sdprior import NAMES, CorruptionSpec, SdPolylines, corrupt_polylines, parse_corruption_spec
from sdprep.sdprior.corrupt import PHANTOM_DISTANCE_M, mask_cells
from sdprep.sdprior.keys import BatchContext
from sdprep.sdprior.polylines import douglas_peucker
from sdprep.sdprior.spec import BY_NAME

# a range no corruption leaves, for measuring what a member does before the clip to the tile
UNBOUNDED = TileSpec(-5000.0, 5000.0, -5000.0, 5000.0, 1.0)


def run(cs, text: str, k: int, tile: TileSpec | None = None, seed: int | None = None) -> SdPolylines:
    return corrupt_polylines(
        cs.clean[k],
        parse_corruption_spec(text),
        token=cs.tokens[k],
        city=cs.city,
        pose=tuple(cs.poses[k]),
        tile=cs.tile if tile is None else tile,
        seed=seed,
    )


def same(a: SdPolylines, b: SdPolylines) -> bool:
    return all(
        np.array_equal(getattr(a, f), getattr(b, f))
        for f in ("xy_m", "offsets", "road_class", "osm_id", "oneway", "lanes")
    )


# -- the SPEC -------------------------------------------------------------------------------------


def test_spec_parses_levels_seed_mix_and_the_suite_in_the_suites_order():
    spec = parse_corruption_spec("offset:2.5, delete:1,seed=7")
    assert spec.levels == (("delete", 1.0), ("offset", 2.5)) and spec.seed == 7 and not spec.mix
    assert parse_corruption_spec(spec.to_text()) == spec
    suite = parse_corruption_spec("suite:3,mix", seed=4)
    assert [n for n, _ in suite.levels] == list(NAMES) and suite.mix and suite.seed == 4
    assert parse_corruption_spec("delete:0").is_identity


@pytest.mark.parametrize(
    ("text", "names"),
    [
        ("delte:1", "'delte'"),
        ("delete:4", "outside [0, 3]"),
        ("delete", "no level"),
        ("delete:x", "'x'"),
        ("seed=x", "seed=INTEGER"),
        ("delete:1,delete:2", "more than once"),
        ("", "empty"),
    ],
)
def test_a_bad_spec_is_one_line_naming_the_bad_part(text, names):
    with pytest.raises(ConfigError) as err:
        parse_corruption_spec(text)
    assert names in str(err.value) and "\n" not in str(err.value)


def test_levels_interpolate_between_the_severities():
    m = BY_NAME["offset"]
    assert [m.magnitude(x) for x in (0, 1, 2, 3)] == [0.0, 1.0, 3.0, 5.0]
    assert m.magnitude(1.5) == pytest.approx(2.0) and m.magnitude(0.5) == pytest.approx(0.5)


# -- identity and seeds ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_level_0_is_the_identity(city_samples, name):
    for k in range(0, 1000, 50):
        assert run(city_samples, f"{name}:0", k) is city_samples.clean[k]


@pytest.mark.parametrize("name", [n for n in NAMES if n != "simplify"])
def test_same_seed_and_token_give_the_same_output_another_seed_another(city_samples, name):
    cs = city_samples
    differ = 0
    for k in range(0, 1000, 10):  # 100 samples
        a, b = run(cs, f"{name}:2", k, seed=1), run(cs, f"{name}:2", k, seed=1)
        assert same(a, b)
        differ += not same(a, run(cs, f"{name}:2", k, seed=2))
    assert differ >= 50  # of 100 samples (a draw may leave a sample alone at either seed)


def test_simplify_draws_nothing(city_samples):
    cs = city_samples
    for k in range(0, 1000, 100):
        assert same(run(cs, "simplify:2", k, seed=1), run(cs, "simplify:2", k, seed=2))


# -- what each member does ------------------------------------------------------------------------


def way_pairs(cs, text: str, tile: TileSpec | None = None):
    """Per sample: the clean ways' ids and the corrupted polylines."""
    for k in range(len(cs.clean)):
        yield k, np.unique(cs.clean[k].osm_id), run(cs, text, k, tile)


@pytest.mark.parametrize("level", [1, 2, 3])
def test_deleted_share_is_the_level_and_a_deleted_way_is_gone_from_every_sample(city_samples, level):
    cs = city_samples
    share = BY_NAME["delete"].magnitude(level)
    seen = deleted = 0
    fate: dict[int, bool] = {}
    for _, ids, bad in way_pairs(cs, f"delete:{level}"):
        gone = ~np.isin(ids, bad.osm_id)
        seen += len(ids)
        deleted += int(gone.sum())
        for i, g in zip(ids.tolist(), gone.tolist(), strict=True):
            assert fate.setdefault(i, g) == g  # city-level: the same fate in every sample
    assert len(fate) > 2000
    assert abs(deleted / seen - share) <= 0.02


@pytest.mark.parametrize("level", [1, 2, 3])
def test_outdated_deletes_and_adds_phantoms_at_the_share_and_distance(city_samples, level):
    cs = city_samples
    share = BY_NAME["outdated"].magnitude(level)
    seen = deleted = phantoms = 0
    distances, gaps = [], []
    for k, ids, bad in way_pairs(cs, f"outdated:{level}", UNBOUNDED):
        real = bad.osm_id[bad.osm_id > 0]
        seen += len(ids)
        deleted += int((~np.isin(ids, real)).sum())
        fake = bad.take(bad.osm_id < 0)
        phantoms += len(np.unique(fake.osm_id))
        # the phantoms are the copies, in order, of the pieces of the ways they negate
        src = cs.clean[k].take(np.isin(cs.clean[k].osm_id, -fake.osm_id))
        assert np.array_equal(src.osm_id, -fake.osm_id) and np.array_equal(src.lengths, fake.lengths)
        move = fake.xy_m - src.xy_m  # each a copy moved as a whole
        first = move[fake.offsets[:-1]]
        assert np.allclose(move, first[fake.line_of_vertex], atol=1e-6)
        distances.extend(np.hypot(first[:, 0], first[:, 1]).tolist())
        gaps.extend(shapely.hausdorff_distance(fake.geometries(), src.geometries()).tolist())
    assert abs(deleted / seen - share) <= 0.02
    assert abs(phantoms / seen - share) <= 0.02
    lo, hi = PHANTOM_DISTANCE_M
    assert lo - 1e-9 <= min(distances) and max(distances) <= hi + 1e-9
    assert abs(np.mean(distances) - (lo + hi) / 2) <= 2.0
    assert min(gaps) >= lo - 1e-6  # moved sideways: at least that far from the way it copies


@pytest.mark.parametrize("level", [1, 2, 3])
def test_reclassified_share_is_the_level_one_class_step_off(city_samples, level):
    cs = city_samples
    share = BY_NAME["reclass"].magnitude(level)
    seen = changed = 0
    for k in range(1000):
        clean, bad = cs.clean[k], run(cs, f"reclass:{level}", k)
        assert same(clean.with_xy(bad.xy_m), clean) and np.array_equal(bad.osm_id, clean.osm_id)
        step = bad.road_class.astype(int) - clean.road_class.astype(int)
        assert set(np.abs(step).tolist()) <= {0, 1}
        assert ((bad.road_class >= 0) & (bad.road_class < len(VECTOR_CLASSES))).all()
        ids, first = np.unique(clean.osm_id, return_index=True)
        seen += len(ids)
        changed += int((step[first] != 0).sum())
    assert abs(changed / seen - share) <= 0.02


@pytest.mark.parametrize("level", [1, 2, 3])
def test_offsets_rms_is_sigma_within_10_percent(city_samples, level):
    cs = city_samples
    sigma = BY_NAME["offset"].magnitude(level)
    lateral = []
    for k in range(1000):
        clean, bad = cs.clean[k], run(cs, f"offset:{level}", k, UNBOUNDED)
        line = clean.line_of_vertex
        inner = np.ones(len(line), bool)
        inner[clean.offsets[:-1]] = inner[clean.offsets[1:] - 1] = False
        d = shapely.distance(shapely.points(bad.xy_m[inner]), clean.geometries()[line[inner]])
        # per polyline: the median distance of its moved inner vertices to its clean line
        per = [np.median(d[line[inner] == i]) for i in np.unique(line[inner])]
        lateral.extend(per)
    rms = float(np.sqrt(np.mean(np.square(lateral))))
    assert abs(rms - sigma) <= 0.1 * sigma, rms


@pytest.mark.parametrize("level", [1, 2, 3])
def test_warp_moves_the_map_by_its_rms_smoothly(city_samples, level):
    cs = city_samples
    rms_m = BY_NAME["warp"].magnitude(level)
    moves, rough = [], []
    for k in range(1000):
        clean, bad = cs.clean[k], run(cs, f"warp:{level}", k, UNBOUNDED)
        d = bad.xy_m - clean.xy_m
        moves.append(d)
        step = np.hypot(*np.diff(clean.xy_m, axis=0).T)
        near = (step > 0) & (step < 10) & (np.diff(clean.line_of_vertex) == 0)
        rough.append(np.hypot(*np.diff(d, axis=0).T)[near])
    d = np.concatenate(moves)
    measured = float(np.sqrt(np.mean(np.sum(d**2, axis=1))))
    assert abs(measured - rms_m) <= 0.1 * rms_m, measured
    # smooth at the 100 m scale: vertices < 10 m apart move alike (a field of scale L changes by
    # about rms * dist / L between them)
    assert float(np.mean(np.concatenate(rough))) <= 0.1 * rms_m


@pytest.mark.parametrize("level", [1, 2, 3])
def test_simplified_lines_stay_within_the_tolerance_of_the_clean_ones(city_samples, level):
    cs = city_samples
    tol = BY_NAME["simplify"].magnitude(level)
    before = after = 0
    for k in range(1000):
        clean, bad = cs.clean[k], run(cs, f"simplify:{level}", k)
        assert bad.n_lines == clean.n_lines
        gap = shapely.hausdorff_distance(clean.geometries(), bad.geometries())
        assert (gap <= tol + 1e-6).all()
        before += len(clean.xy_m)
        after += len(bad.xy_m)
    assert after < 0.5 * before  # the generated roads are sampled every 4 m: far fewer vertices


def _awkward_lines(n: int) -> SdPolylines:
    """Random walks of 2 to 40 vertices at three scales, with closed, repeated and collapsed ones."""
    rng = np.random.default_rng(7)
    lines = []
    for k in range(n):
        pts = np.cumsum(rng.normal(0.0, rng.choice([0.5, 3.0, 10.0]), size=(int(rng.integers(2, 40)), 2)), 0)
        if k % 7 == 0:
            pts[-1] = pts[0]  # closed
        if k % 11 == 0 and len(pts) > 3:
            pts[2] = pts[1]  # a repeated vertex: a zero-length section end
        if k % 13 == 0:
            pts[:] = pts[0]  # every vertex at one point
        lines.append(pts)
    return SdPolylines.from_lines(lines, np.zeros(n, np.int64), np.arange(n))


@pytest.mark.parametrize("tol", [0.5, 2.0, 5.0, 10.0])
def test_douglas_peucker_keeps_the_vertices_shapely_keeps(city_samples, tol):
    """The vectorised simplification is GEOS's, vertex for vertex (real-looking and awkward lines)."""
    city = SdPolylines.concat([city_samples.clean[k] for k in range(0, 1000, 10)])
    for polys in (city, _awkward_lines(1500)):
        got = polys.with_vertices(douglas_peucker(polys, np.full(polys.n_lines, tol)))
        ref = shapely.simplify(polys.geometries(), tol, preserve_topology=False)
        xy, owner = shapely.get_coordinates(ref, return_index=True)
        assert np.array_equal(got.xy_m, xy)
        assert np.array_equal(got.lengths, np.bincount(owner, minlength=polys.n_lines))
    tols = np.where(np.arange(city.n_lines) % 2 == 0, tol, 0.0)  # tolerance 0: the line as it was
    got = city.with_vertices(douglas_peucker(city, tols))
    for k in range(1, city.n_lines, 2):
        assert np.array_equal(got.lines[k], city.lines[k])


@pytest.mark.parametrize("level", [1, 2, 3])
def test_mask_removes_the_lines_in_the_masked_patches(city_samples, level):
    cs = city_samples
    ratio = BY_NAME["mask"].magnitude(level)
    total = left = 0.0
    mine = theirs = 0.0
    compared = 0
    for k in range(1000):
        clean, bad = cs.clean[k], run(cs, f"mask:{level}", k)
        total += float(shapely.length(clean.geometries()).sum())
        left += float(shapely.length(bad.geometries()).sum()) if bad.n_lines else 0.0
        if k % 4:
            continue
        ctx = BatchContext.create(0, 0, (cs.tokens[k],), (cs.city,), cs.poses[k : k + 1], cs.tile)
        mask = mask_cells(ctx, np.array([ratio]))[0]
        assert mask is not None
        grid, boxes = mask.grid, mask.boxes()
        assert grid in (25, 20, 10, 8) and len(boxes) == round(ratio * grid * grid)
        if bad.n_lines:  # what is left lies outside the masked cells' interiors
            interiors = shapely.union_all(shapely.buffer(boxes, -1e-3, join_style="mitre"))
            assert float(shapely.length(shapely.intersection(bad.geometries(), interiors)).sum()) <= 1e-6
        # and it is what a shapely difference with the cells leaves, where no line runs along a cell
        # edge (which cell owns it is a convention; the ego's own road runs along y = 0)
        near = [
            np.isclose(clean.xy_m[:, k : k + 1], e, atol=1e-6).any(axis=1)
            for k, e in enumerate((mask.xs_m, mask.ys_m))
        ]
        joined = np.diff(clean.line_of_vertex) == 0
        on_edge = any(bool((n[1:] & n[:-1] & joined).any()) for n in near)
        if not on_edge:
            compared += 1
            mine += float(shapely.length(bad.geometries()).sum()) if bad.n_lines else 0.0
            theirs += float(
                shapely.length(shapely.difference(clean.geometries(), shapely.union_all(boxes))).sum()
            )
    assert compared >= 40 and mine == pytest.approx(theirs, rel=1e-9)  # of the 250 samples looked at
    assert abs((1 - left / total) - ratio) <= 0.03


def test_pose_moves_the_prior_rigidly_within_its_bounds(city_samples):
    cs = city_samples
    bound = BY_NAME["pose"].magnitude(3)
    for k in range(0, 1000, 5):
        clean, bad = cs.clean[k], run(cs, "pose:3", k, UNBOUNDED)
        a, b = clean.xy_m, bad.xy_m
        # b = R^T (a - t): fit the rigid transform and check its size and residual
        ca, cb = a.mean(axis=0), b.mean(axis=0)
        u, _, vt = np.linalg.svd((b - cb).T @ (a - ca))
        rot = u @ vt  # b - cb = rot (a - ca)
        yaw = -np.degrees(np.arctan2(rot[1, 0], rot[0, 0]))
        assert np.abs((a - ca) @ rot.T - (b - cb)).max() < 1e-6
        t = ca - rot.T @ cb  # a = R b + t
        assert abs(yaw) <= bound + 1e-6 and np.hypot(*t) <= bound + 1e-6


def test_mix_applies_one_member_per_sample(city_samples):
    cs = city_samples
    spec = parse_corruption_spec("delete:3,offset:3,mix", seed=5)
    kinds = set()
    for k in range(200):
        bad = corrupt_polylines(
            cs.clean[k], spec, token=cs.tokens[k], city=cs.city, pose=tuple(cs.poses[k]), tile=UNBOUNDED
        )
        moved = bad.n_lines == cs.clean[k].n_lines and not np.array_equal(bad.xy_m, cs.clean[k].xy_m)
        deleted = bad.n_lines < cs.clean[k].n_lines and np.isin(bad.osm_id, cs.clean[k].osm_id).all()
        if moved:  # an offset never deletes; a deletion never moves
            kinds.add("offset")
        elif deleted:
            kinds.add("delete")
    assert kinds == {"delete", "offset"}


def test_a_spec_out_of_order_is_refused_by_the_dataclass():
    with pytest.raises(ConfigError, match="order"):
        CorruptionSpec((("offset", 1.0), ("delete", 1.0)))


def test_the_clip_to_the_tile_is_shapelys_clip_by_rect(city_samples):
    cs = city_samples
    t = cs.tile
    for k in range(0, 1000, 5):
        moved = run(cs, "pose:3,offset:3", k, UNBOUNDED)  # vertices beyond the tile
        mine = moved.clipped(t)
        theirs = shapely.clip_by_rect(moved.geometries(), t.x_min_m, t.y_min_m, t.x_max_m, t.y_max_m)
        parts = shapely.get_parts(theirs)
        parts = parts[shapely.length(parts) > 0]
        assert mine.n_lines == len(parts)
        assert float(shapely.length(mine.geometries()).sum()) == pytest.approx(
            float(shapely.length(parts).sum()), rel=1e-12
        )
        assert (
            shapely.hausdorff_distance(shapely.union_all(mine.geometries()), shapely.union_all(parts)) < 1e-9
        )

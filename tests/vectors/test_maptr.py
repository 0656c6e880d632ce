"""sdprep.vectors.maptr_vectors equals MapTRv2's geometry (the oracle port in maptrv2_oracle.py).

On the real nuScenes HD-map excerpts of ../shared/data (both maps, every keyframe there) and on
the generated demo world: the same number of instances of each class in every sample, and each
instance within 0.01 m (symmetric Hausdorff) of its counterpart (0.05 m for centerline), the
instances matched one to one (Hungarian assignment on the Hausdorff distances).
"""

from __future__ import annotations

import gzip
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from maptrv2_oracle import keyframe_infos, obtain_lidar2global, oracle_for
from scipy.optimize import linear_sum_assignment

from sdprep.datasets.nuscenes import vector_map_records_of
from sdprep.vectors import MAPTR_CLASSES, CityVectorMap, lidar2global, maptr_vectors

TOLERANCE_M = {"divider": 0.01, "ped_crossing": 0.01, "boundary": 0.01, "centerline": 0.05}
REAL_MAPS = ("boston-seaport", "singapore-onenorth")


def _geom(a: np.ndarray) -> shapely.Geometry:
    return shapely.LineString(a) if len(a) > 1 else shapely.Point(a[0])


def match_worst_m(ours: list[np.ndarray], theirs: list[np.ndarray]) -> float:
    """The largest Hausdorff distance of a one-to-one assignment of equally many instances."""
    if not ours:
        return 0.0
    a = np.array([_geom(x) for x in ours], dtype=object)
    b = np.array([_geom(x) for x in theirs], dtype=object)
    cost = shapely.hausdorff_distance(a[:, None], b[None, :])
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].max())


def same_in_order(ours: list[np.ndarray], theirs: list[np.ndarray]) -> bool:
    """The same instances in the same order, each with the same vertices in the same direction (1 nm).

    Stronger than the acceptance's matching (Hausdorff is blind to direction and order): MapTRv2's
    rings run clockwise round a surface, and its models read the vertex order.
    """
    return len(ours) == len(theirs) and all(
        a.shape == b.shape and np.allclose(a, b, rtol=0.0, atol=1e-9)
        for a, b in zip(ours, theirs, strict=True)
    )


def compare(dataroot: Path, version: str, maps: tuple[str, ...]) -> dict[str, Any]:
    """Ours against the oracle on every keyframe: per-class instance totals, worst distances, timings."""
    from nuscenes.map_expansion.map_api import NuScenesMap

    devkit = {m: NuScenesMap(dataroot=str(dataroot), map_name=m) for m in maps}
    ours_maps = {m: CityVectorMap.from_records(vector_map_records_of(devkit[m], m)) for m in maps}
    oracles = {m: oracle_for(devkit[m], cache_records=True) for m in maps}
    totals = dict.fromkeys(MAPTR_CLASSES, 0)
    worst = dict.fromkeys(MAPTR_CLASSES, 0.0)
    t_ours = t_theirs = 0.0
    infos = [i for i in keyframe_infos(dataroot, version) if i["map_location"] in maps]
    for info in infos:
        translation, rotation = obtain_lidar2global(info)
        ours_t, ours_q = lidar2global(
            info["lidar2ego_translation"],
            info["lidar2ego_rotation"],
            info["ego2global_translation"],
            info["ego2global_rotation"],
        )
        np.testing.assert_array_equal(ours_t, translation)
        np.testing.assert_array_equal(ours_q, rotation)
        t0 = time.perf_counter()
        ours = maptr_vectors(ours_maps[info["map_location"]], ours_t, ours_q)
        t1 = time.perf_counter()
        theirs = oracles[info["map_location"]].gen_vectorized_samples(translation, rotation)
        t2 = time.perf_counter()
        t_ours, t_theirs = t_ours + t1 - t0, t_theirs + t2 - t1
        for cls in MAPTR_CLASSES:
            assert len(ours[cls]) == len(theirs[cls]), (info["token"], cls, len(ours[cls]), len(theirs[cls]))
            for a in ours[cls]:
                assert a.dtype == np.float64 and a.ndim == 2 and a.shape[1] == 2
            worst[cls] = max(worst[cls], match_worst_m(ours[cls], theirs[cls]))
            assert worst[cls] <= TOLERANCE_M[cls], (info["token"], cls, worst[cls])
            assert same_in_order(ours[cls], theirs[cls]), (info["token"], cls)
            totals[cls] += len(ours[cls])
    return {"keyframes": len(infos), "totals": totals, "worst": worst, "ours_s": t_ours, "theirs_s": t_theirs}


@pytest.fixture(scope="module")
def real_dataroot(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A dataroot of the real nuScenes HD-map excerpts (the expansions gunzipped)."""
    src = shared_data / "nuscenes-real-subset"
    if not src.is_dir():
        pytest.skip("../shared/data has no nuscenes-real-subset")
    root = tmp_path_factory.mktemp("real_vectors")
    shutil.copytree(src / "v1.0-mini", root / "v1.0-mini")
    (root / "maps" / "expansion").mkdir(parents=True)
    for png in (src / "maps").glob("*.png"):  # the devkit's NuScenes opens the map masks
        (root / "maps" / png.name).symlink_to(png)
    for name in REAL_MAPS:
        with gzip.open(src / "maps" / "expansion" / f"{name}.json.gz") as fh:
            (root / "maps" / "expansion" / f"{name}.json").write_bytes(fh.read())
    return root


@pytest.mark.slow
def test_real_maps_equal_maptrv2(real_dataroot: Path) -> None:
    out = compare(real_dataroot, "v1.0-mini", REAL_MAPS)
    assert out["keyframes"] == 163 + 39  # every keyframe of both maps (the subset's README)
    # the excerpts hold lanes and dividers only: no crossings, no road_segment, no lane_connector
    assert out["totals"]["divider"] > 0 and out["totals"]["boundary"] > 0 and out["totals"]["centerline"] > 0
    assert out["totals"]["ped_crossing"] == 0


def test_demo_world_equals_maptrv2(boston_world: Any) -> None:
    out = compare(boston_world.dataroot, boston_world.truth["version"], (boston_world.city,))
    assert out["keyframes"] == 4 * 6
    for cls in MAPTR_CLASSES:  # the generated map holds every class
        assert out["totals"][cls] > 0, cls

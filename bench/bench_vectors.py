"""GT vectors the MapTRv2 way (sdprep.vectors) against MapTRv2's own per-record loop, and at trainval size.

Part ``loop`` (per keyframe, one core, the same keyframes in the same run): ``maptr_vectors`` on a
prepared map against the oracle port of MapTRv2's converter geometry (tests/vectors/maptrv2_oracle.py:
every record of every layer walked through the devkit per keyframe), on the real nuScenes HD-map
excerpts of ../shared/data (every keyframe there) and on the four maps generated at their real
extents (``--oracle-keyframes`` keyframes spread over them). The instance counts of both are checked
equal on every keyframe compared.

Part ``trainval``: ``--keyframes`` keyframes (default 34,149, v1.0-trainval's sample count) driven
round-robin over the four real-size maps (scenes of 41 keyframes, sdprep.synthetic.trajectories),
in ``--workers`` processes, each preparing the maps of its keyframes once (``CityVectorMap``) and
making every keyframe's four classes: wall time (preparation included) and each process's peak RSS.
A run of a fraction of trainval is scaled to 34,149 keyframes and says so.

    python bench/bench_vectors.py [--workdir DIR] [--keyframes 34149] [--workers 2] [--oracle-keyframes 24]
"""

from __future__ import annotations

import argparse
import gzip
import json
import multiprocessing as mp
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "vectors"))  # the oracle lives beside its test

from maptrv2_oracle import keyframe_infos, obtain_lidar2global, oracle_for  # type: ignore[import-not-found]  # noqa: E402

from sdprep.datasets.nuscenes import vector_map_records_of  # noqa: E402
from sdprep.frames.cities import NUSCENES_CITIES  # noqa: E402
from sdprep.frames.poses import quaternion_from_yaw  # noqa: E402
from sdprep.synthetic.nuscenes_db import LIDAR_ROTATION, LIDAR_TRANSLATION  # noqa: E402
from sdprep.vectors import MAPTR_CLASSES, CityVectorMap, lidar2global, maptr_vectors  # noqa: E402

TRAINVAL_KEYFRAMES = 34_149
KEYFRAMES_PER_SCENE = 41
REAL_SUBSET = ROOT.parent / "shared" / "data" / "nuscenes-real-subset"


def build_maps(dataroot: Path, n_keyframes: int, seed: int = 0) -> dict[str, np.ndarray]:
    """The four maps at real extent (expansion JSON) under ``dataroot``; keyframe ego poses per map."""
    from sdprep.synthetic.hdmap import build_hd_geometry, nuscenes_map_json
    from sdprep.synthetic.scale import city_network
    from sdprep.synthetic.trajectories import plan_drives

    rng = np.random.default_rng(seed)
    expansion = dataroot / "maps" / "expansion"
    cached = dataroot / f"poses_{seed}.npz"
    if cached.is_file():  # written by an earlier run of the same seed: the same maps and poses
        with np.load(cached) as z:
            print(f"  maps and poses of {cached}", flush=True)
            full = {k: z[k] for k in z.files}
        return _first(full, n_keyframes)
    expansion.mkdir(parents=True, exist_ok=True)
    # trainval's drives always (so the maps do not depend on n_keyframes), cut to n_keyframes after
    n_scenes = -(-TRAINVAL_KEYFRAMES // KEYFRAMES_PER_SCENE)
    poses: dict[str, np.ndarray] = {}
    for c, city in enumerate(NUSCENES_CITIES):
        t = time.perf_counter()
        geom = build_hd_geometry(city_network(city, rng, 900.0))
        doc = nuscenes_map_json(geom, city.extent_m, rng)
        (expansion / f"{city.name}.json").write_text(json.dumps(doc))
        n_city = len(range(c, n_scenes, len(NUSCENES_CITIES)))
        drives = plan_drives(geom.lane_paths, n_city, KEYFRAMES_PER_SCENE, rng)
        poses[city.name] = np.concatenate([d.poses for d in drives])
        counts = {k: len(doc[k]) for k in ("lane", "lane_connector", "road_segment", "ped_crossing", "node")}
        print(
            f"  map {city.name} {city.extent_m[0]:.0f} x {city.extent_m[1]:.0f} m: {counts} "
            f"({time.perf_counter() - t:.1f} s)",
            flush=True,
        )
    np.savez(cached, **poses)  # type: ignore[arg-type]  # numpy types the keywords as savez's allow_pickle
    return _first(poses, n_keyframes)


def _first(poses: dict[str, np.ndarray], n_keyframes: int) -> dict[str, np.ndarray]:
    """The same fraction of every map's keyframes (scenes in order), ``n_keyframes`` in all."""
    scale = n_keyframes / sum(len(p) for p in poses.values())
    return {k: v[: max(1, round(len(v) * scale))] for k, v in poses.items()}


def lidar_pose(ego_xyyaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """lidar2global (translation, quaternion) of an ego pose (x, y, yaw) with the generated mount."""
    x, y, yaw = (float(v) for v in ego_xyyaw)
    return lidar2global(LIDAR_TRANSLATION, LIDAR_ROTATION, [x, y, 0.0], quaternion_from_yaw(yaw))


def compare_loop(nmaps: dict[str, Any], infos: list[dict[str, Any]]) -> dict[str, Any]:
    """Per keyframe, ours vs the oracle on the same keyframes; counts checked equal."""
    ours_maps = {m: CityVectorMap.from_records(vector_map_records_of(n, m)) for m, n in nmaps.items()}
    oracles = {m: oracle_for(n) for m, n in nmaps.items()}
    t_ours = t_theirs = 0.0
    instances = 0
    for info in infos:
        translation, rotation = obtain_lidar2global(info)
        t0 = time.perf_counter()
        ours = maptr_vectors(ours_maps[info["map_location"]], translation, rotation)
        t1 = time.perf_counter()
        theirs = oracles[info["map_location"]].gen_vectorized_samples(translation, rotation)
        t2 = time.perf_counter()
        t_ours, t_theirs = t_ours + t1 - t0, t_theirs + t2 - t1
        for cls in MAPTR_CLASSES:
            if len(ours[cls]) != len(theirs[cls]):
                raise SystemExit(
                    f"{info['token']} {cls}: {len(ours[cls])} instances, MapTRv2 {len(theirs[cls])}"
                )
            instances += len(ours[cls])
    n = len(infos)
    return {
        "keyframes": n,
        "instances": instances,
        "ours_ms": 1e3 * t_ours / n,
        "maptrv2_ms": 1e3 * t_theirs / n,
        "speedup": t_theirs / t_ours,
    }


def info_of(city: str, token: str, ego_xyyaw: np.ndarray) -> dict[str, Any]:
    """A MapTRv2 info's pose keys for an ego pose (x, y, yaw) with the generated LiDAR mount."""
    x, y, yaw = (float(v) for v in ego_xyyaw)
    return {
        "token": token,
        "map_location": city,
        "lidar2ego_translation": list(LIDAR_TRANSLATION),
        "lidar2ego_rotation": list(LIDAR_ROTATION),
        "ego2global_translation": [x, y, 0.0],
        "ego2global_rotation": quaternion_from_yaw(yaw).tolist(),
    }


def part_real(work: Path) -> dict[str, Any] | None:
    """The loop comparison on every keyframe of the real excerpts (../shared/data), where present."""
    if not REAL_SUBSET.is_dir():
        print("  real: ../shared/data/nuscenes-real-subset absent, skipped")
        return None
    from nuscenes.map_expansion.map_api import NuScenesMap

    root = work / "real"
    if not (root / "v1.0-mini").is_dir():
        shutil.copytree(REAL_SUBSET / "v1.0-mini", root / "v1.0-mini")
        (root / "maps" / "expansion").mkdir(parents=True)
        for png in (REAL_SUBSET / "maps").glob("*.png"):
            (root / "maps" / png.name).symlink_to(png)
        for gz in (REAL_SUBSET / "maps" / "expansion").glob("*.json.gz"):
            with gzip.open(gz) as fh:
                (root / "maps" / "expansion" / gz.name[: -len(".gz")]).write_bytes(fh.read())
    infos = keyframe_infos(root, "v1.0-mini")
    maps = sorted({i["map_location"] for i in infos})
    nmaps = {m: NuScenesMap(dataroot=str(root), map_name=m) for m in maps}
    return compare_loop(nmaps, infos)


def _worker(job: tuple[str, list[tuple[str, np.ndarray]]]) -> dict[str, Any]:
    """One process's share: prepare each of its maps once, make every keyframe's vectors."""
    dataroot, work = Path(job[0]), job[1]
    t = time.perf_counter()
    counts = dict.fromkeys(MAPTR_CLASSES, 0)
    vertices = 0
    prep_s = keyframes_s = 0.0
    n = 0
    for city, poses in work:
        t0 = time.perf_counter()
        cmap = CityVectorMap.from_dataroot(dataroot, city)
        prep_s += time.perf_counter() - t0
        t0 = time.perf_counter()
        for p in poses:
            out = maptr_vectors(cmap, *lidar_pose(p))
            for cls, arrs in out.items():
                counts[cls] += len(arrs)
                vertices += sum(len(a) for a in arrs)
            n += 1
        keyframes_s += time.perf_counter() - t0
        del cmap
    return {
        "keyframes": n,
        "counts": counts,
        "vertices": vertices,
        "prep_s": prep_s,
        "keyframes_s": keyframes_s,
        "wall_s": time.perf_counter() - t,
        "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def part_trainval(dataroot: Path, poses: dict[str, np.ndarray], workers: int) -> dict[str, Any]:
    """All keyframes in ``workers`` processes, each preparing only the maps of its keyframes.

    With at least as many maps as processes, whole maps are dealt to the processes (largest share of
    keyframes first, each to the least loaded process), so that each map is prepared once; else
    every map's keyframes are split between the processes.
    """
    jobs: list[tuple[str, list[tuple[str, np.ndarray]]]] = [(str(dataroot), []) for _ in range(workers)]
    if len(poses) >= workers:
        load = [0] * workers
        for city, p in sorted(poses.items(), key=lambda kv: -len(kv[1])):
            w = load.index(min(load))
            jobs[w][1].append((city, p))
            load[w] += len(p)
    else:
        for w in range(workers):
            jobs[w][1].extend((city, np.array_split(p, workers)[w]) for city, p in poses.items())
    t = time.perf_counter()
    with mp.get_context("spawn").Pool(workers) as pool:
        results = pool.map(_worker, jobs)
    wall = time.perf_counter() - t
    n = sum(r["keyframes"] for r in results)
    counts = {c: sum(r["counts"][c] for r in results) for c in MAPTR_CLASSES}
    return {
        "keyframes": n,
        "workers": workers,
        "wall_s": wall,
        "counts": counts,
        "prep_s": [round(r["prep_s"], 1) for r in results],
        "worker_rss_mb": [round(r["rss_mb"]) for r in results],
        "ms_per_keyframe_per_core": 1e3 * sum(r["keyframes_s"] for r in results) / n,
        # each process at trainval size: its maps' preparation, its keyframes scaled; plus the pool's start
        "trainval_s": wall
        - max(r["wall_s"] for r in results)
        + max(r["wall_s"] - r["keyframes_s"] + r["keyframes_s"] * TRAINVAL_KEYFRAMES / n for r in results),
    }


def main() -> None:
    """Run the parts asked for and print their figures (JSON at the end)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--workdir",
        type=Path,
        default=None,
        help="where the maps are written and kept for later runs (default: a temporary folder, removed)",
    )
    ap.add_argument("--keyframes", type=int, default=TRAINVAL_KEYFRAMES, help="keyframes of part trainval")
    ap.add_argument("--workers", type=int, default=2, help="processes of part trainval")
    ap.add_argument(
        "--oracle-keyframes",
        type=int,
        default=24,
        help="keyframes of the real-size maps that part loop runs the MapTRv2 loop on",
    )
    ap.add_argument("--parts", default="real,loop,trainval", help="comma-separated: real, loop, trainval")
    ns = ap.parse_args()
    parts = set(ns.parts.split(","))
    work = ns.workdir or Path(tempfile.mkdtemp(prefix="bench_vectors_"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"bench_vectors: workdir {work}, {os.cpu_count()} cpus, load {os.getloadavg()[0]:.1f}", flush=True)
    report: dict[str, Any] = {}
    if "real" in parts:
        report["real"] = part_real(work)
        print("  real excerpts:", report["real"], flush=True)
    if parts & {"loop", "trainval"}:
        dataroot = work / "scale"
        t = time.perf_counter()
        poses = build_maps(dataroot, ns.keyframes)
        print(f"  maps written in {time.perf_counter() - t:.0f} s", flush=True)
        if "loop" in parts:
            from nuscenes.map_expansion.map_api import NuScenesMap

            nmaps = {c: NuScenesMap(dataroot=str(dataroot), map_name=c) for c in poses}
            per_city = max(1, ns.oracle_keyframes // len(poses))
            infos = []
            for city, p in poses.items():
                for k in np.linspace(0, len(p) - 1, per_city).astype(int):
                    infos.append(info_of(city, f"{city}/{k}", p[k]))
            report["loop"] = compare_loop(nmaps, infos)
            print("  real-size maps, per keyframe:", report["loop"], flush=True)
            del nmaps
        if "trainval" in parts:
            tv = part_trainval(dataroot, poses, ns.workers)
            tv["extrapolated"] = tv["keyframes"] != TRAINVAL_KEYFRAMES
            report["trainval"] = tv
            print("  trainval:", tv, flush=True)
    report["load_after"] = os.getloadavg()[0]
    print(json.dumps(report, indent=1, default=float))
    if ns.workdir is None:  # a temporary folder of ~150 MB of maps: not left behind
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()

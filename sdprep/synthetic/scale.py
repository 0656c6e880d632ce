"""Full-size generated inputs for ``make bench-scale``: real map extents, trainval-sized tables.

Every nuScenes map at its real extent, a trainval-sized table set, a big OSM PBF and an av2 city
of hundreds of logs.

Cheap where the benchmark does not look: no camera images, no lidar files, no annotations. What it
does look at is real in format and size:

- a nuScenes dataroot (``<root>/nuscenes``) with the four maps' expansion files, each network
  filling its map's canvas (``NuScenesCity.extent_m``), and ``v1.0-trainval`` tables of
  ``n_scenes`` scenes (round-robin over the maps) of ``keyframes_per_scene`` keyframes, each with
  LIDAR_TOP and (``cameras``) six camera keyframe rows whose images are not written, plus
  ``sweeps_per_keyframe`` non-keyframe LIDAR_TOP sample_data rows (each with its ego_pose, as real
  tables hold: v1.0-trainval has 2,631,083 sample_data rows for 34,149 samples); split files
  (``splits.json``) select a fraction of the scenes so that a run's sample count can change while
  the tables stay the same;
- one OSM PBF with every city's streets (nuScenes maps and the av2 city, each through its own
  projection) and ``osm_padding_nodes`` nodes of far-away streets (ways of 200 nodes around
  50 N 10 E), so that the cities are a small part of the file;
- an av2 sensor root (``<root>/av2``) of ``av2_logs`` logs in one city, each log's map archive cut
  to the surroundings of its drive (as av2 ships them, overlapping between logs).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, TextIO

import numpy as np

from sdprep.errors import ConfigError
from sdprep.frames.cities import NUSCENES_CITIES, Av2City, NuScenesCity, get_city
from sdprep.frames.poses import quaternion_from_yaw
from sdprep.frames.projection import projection_for
from sdprep.synthetic.av2_log import write_av2_log
from sdprep.synthetic.cameras import Camera, camera_rig
from sdprep.synthetic.hdmap import HdGeometry, av2_map_archive, build_hd_geometry, nuscenes_map_json
from sdprep.synthetic.network import RoadNetwork, make_city_network
from sdprep.synthetic.nuscenes_db import LIDAR_ROTATION, LIDAR_TRANSLATION, START_US, _write_semantic_prior
from sdprep.synthetic.osm import OsmDraft, draft_osm
from sdprep.synthetic.trajectories import Drive, plan_drives

#: Where each network starts inside its canvas, and the run-on margin kept free at the far edges.
NETWORK_MARGIN_M: Final[float] = 100.0
#: The av2 city's network: blocks of make_city_network, and how far around a drive a log's archive reaches.
AV2_BLOCKS: Final[tuple[int, int]] = (4, 4)
AV2_ARCHIVE_MARGIN_M: Final[float] = 150.0
#: Far-away padding streets of the PBF: nodes per way, spacing (degrees), and where they lie.
PADDING_NODES_PER_WAY: Final[int] = 200
PADDING_ORIGIN_LATLON: Final[tuple[float, float]] = (50.0, 10.0)
SPLIT_FRACTIONS: Final[dict[str, float]] = {"quarter": 0.25, "half": 0.5, "all": 1.0}


@dataclass(frozen=True)
class ScaleConfig:
    """Sizes of the generated inputs (defaults: the real nuScenes trainval and av2 sizes)."""

    n_scenes: int = 850
    keyframes_per_scene: int = 41
    sweeps_per_keyframe: int = 0
    cameras: bool = True
    osm_padding_nodes: int = 10_000_000
    av2_city: str = "PIT"
    av2_logs: int = 700
    av2_frames_per_log: int = 150
    block_size_m: float = 900.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not 4 <= self.n_scenes <= 850:
            raise ConfigError(
                f"n_scenes must be in [4, 850] (the v1.0-trainval scene names), got {self.n_scenes}"
            )
        if self.keyframes_per_scene < 2:
            raise ConfigError(f"keyframes_per_scene must be >= 2, got {self.keyframes_per_scene}")
        for name in ("sweeps_per_keyframe", "osm_padding_nodes", "av2_logs"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.av2_frames_per_log < 2:
            raise ConfigError(f"av2_frames_per_log must be >= 2, got {self.av2_frames_per_log}")
        get_city("av2", self.av2_city)

    @property
    def n_keyframes(self) -> int:
        """Keyframes (samples) in the tables."""
        return self.n_scenes * self.keyframes_per_scene


@dataclass(frozen=True)
class ScaleInputs:
    """What :func:`build_scale_inputs` wrote."""

    root: Path
    nuscenes_root: Path
    version: str
    split_file: Path
    osm_pbf: Path
    av2_root: Path | None
    n_keyframes: int
    n_sample_data: int
    osm_nodes: int
    av2_logs: int

    def split_names(self) -> tuple[str, ...]:
        """The splits of :attr:`split_file` (fractions of the scenes), smallest first."""
        return tuple(SPLIT_FRACTIONS)


def city_network(city: NuScenesCity, rng: np.random.Generator, block_size_m: float) -> RoadNetwork:
    """A network of :func:`make_city_network` districts that fills ``city``'s canvas."""
    w, h = city.extent_m
    usable_x, usable_y = w - 2 * NETWORK_MARGIN_M, h - 2 * NETWORK_MARGIN_M
    bx = max(1, round(usable_x / block_size_m))
    size = usable_x / bx
    by = max(1, math.floor(usable_y / (0.8 * size)))
    return make_city_network((NETWORK_MARGIN_M, NETWORK_MARGIN_M), rng, (bx, by), size)


class _Tok:
    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng

    def __call__(self) -> str:
        return self._rng.bytes(16).hex()


class _JsonArray:
    """Writes a JSON array one row at a time (tables of millions of rows without holding them)."""

    def __init__(self, fh: TextIO) -> None:
        self._fh = fh
        self._first = True
        fh.write("[\n")

    def add(self, row: dict[str, Any]) -> None:
        self._fh.write(("" if self._first else ",\n") + json.dumps(row))
        self._first = False

    def close(self) -> None:
        self._fh.write("\n]\n")


def _nuscenes_tables(
    table_dir: Path,
    cities: list[str],
    drives: list[tuple[str, Drive]],
    names: list[str],
    sweeps: int,
    rig: list[Camera],
    tok: _Tok,
) -> int:
    """Write the 13 tables; returns the number of sample_data rows."""
    table_dir.mkdir(parents=True, exist_ok=True)
    static: dict[str, list[dict[str, Any]]] = {
        k: [] for k in ("attribute", "category", "instance", "sample_annotation", "visibility", "sensor")
    }
    static["category"] = [{"token": tok(), "name": "vehicle.car", "description": "car", "index": 0}]
    static["visibility"] = [{"token": "1", "level": "v0-40", "description": "visibility 0-40"}]
    lidar_sensor = tok()
    static["sensor"] = [{"token": lidar_sensor, "channel": "LIDAR_TOP", "modality": "lidar"}]
    cam_sensor = {cam.channel: tok() for cam in rig}
    static["sensor"] += [{"token": t, "channel": c, "modality": "camera"} for c, t in cam_sensor.items()]
    for name, rows in static.items():
        (table_dir / f"{name}.json").write_text(json.dumps(rows))
    logs: list[dict[str, Any]] = []
    scenes: list[dict[str, Any]] = []
    calibs: list[dict[str, Any]] = []
    n_sd = 0
    with (
        open(table_dir / "sample.json", "w") as f_sample,
        open(table_dir / "sample_data.json", "w") as f_sd,
        open(table_dir / "ego_pose.json", "w") as f_pose,
    ):
        samples, sample_data, poses = _JsonArray(f_sample), _JsonArray(f_sd), _JsonArray(f_pose)
        for k, ((city, drive), name) in enumerate(zip(drives, names, strict=True)):
            log, scene, calib = tok(), tok(), tok()
            vehicle = "n008" if city.startswith("boston") else "n015"
            logs.append(
                {
                    "token": log,
                    "logfile": f"{vehicle}-2018-08-{1 + k % 28:02d}-15-{k % 60:02d}-{k % 97:02d}-0400",
                    "vehicle": vehicle,
                    "date_captured": f"2018-08-{1 + k % 28:02d}",
                    "location": city,
                }
            )
            calibs.append(
                {
                    "token": calib,
                    "sensor_token": lidar_sensor,
                    "translation": list(LIDAR_TRANSLATION),
                    "rotation": list(LIDAR_ROTATION),
                    "camera_intrinsic": [],
                }
            )
            cam_calib = {cam.channel: tok() for cam in rig}
            calibs += [
                {
                    "token": cam_calib[cam.channel],
                    "sensor_token": cam_sensor[cam.channel],
                    "translation": cam.ego_T_cam.translation.tolist(),
                    "rotation": cam.ego_T_cam.quaternion.tolist(),
                    "camera_intrinsic": cam.intrinsics.tolist(),
                }
                for cam in rig
            ]
            n = len(drive.poses)
            sample_tokens = [tok() for _ in range(n)]
            t0 = START_US + k * 60_000_000
            for i, token in enumerate(sample_tokens):
                samples.add(
                    {
                        "token": token,
                        "timestamp": t0 + i * 500_000,
                        "scene_token": scene,
                        "prev": sample_tokens[i - 1] if i else "",
                        "next": sample_tokens[i + 1] if i + 1 < n else "",
                    }
                )
            lidar = list(_lidar_rows(drive.poses, sample_tokens, t0, calib, sweeps, tok))
            for i, (row, pose) in enumerate(lidar):
                row["prev"] = lidar[i - 1][0]["token"] if i else ""
                row["next"] = lidar[i + 1][0]["token"] if i + 1 < len(lidar) else ""
                sample_data.add(row)
                poses.add(pose)
            n_sd += len(lidar)
            for cam in rig:  # keyframes only; their images are not written
                shots = list(
                    _camera_rows(drive.poses, sample_tokens, t0, cam.channel, cam_calib[cam.channel], tok)
                )
                for i, (row, pose) in enumerate(shots):
                    row["prev"] = shots[i - 1][0]["token"] if i else ""
                    row["next"] = shots[i + 1][0]["token"] if i + 1 < len(shots) else ""
                    sample_data.add(row)
                    poses.add(pose)
                n_sd += len(shots)
            scenes.append(
                {
                    "token": scene,
                    "log_token": log,
                    "nbr_samples": n,
                    "first_sample_token": sample_tokens[0],
                    "last_sample_token": sample_tokens[-1],
                    "name": name,
                    "description": f"generated drive on {drive.road} in {city}",
                }
            )
        for arr in (samples, sample_data, poses):
            arr.close()
    maps = [
        {
            "token": tok(),
            "log_tokens": [lg["token"] for lg in logs if lg["location"] == city],
            "category": "semantic_prior",
            "filename": f"maps/{city}.png",
        }
        for city in cities
    ]
    for name, rows in (("log", logs), ("scene", scenes), ("calibrated_sensor", calibs), ("map", maps)):
        (table_dir / f"{name}.json").write_text(json.dumps(rows))
    return n_sd


def _lidar_rows(
    poses: np.ndarray, sample_tokens: list[str], t0: int, calib: str, sweeps: int, tok: _Tok
) -> Iterator[tuple[dict[str, Any], dict[str, Any]]]:
    """LIDAR_TOP sample_data rows (keyframes and ``sweeps`` sweeps after each) with their ego poses."""
    n = len(poses)
    for i in range(n):
        after = [(s / (sweeps + 1), False) for s in range(1, sweeps + 1)] if i + 1 < n else []
        steps = [(0.0, True), *after]
        for frac, key in steps:
            xy = poses[i, :2] + frac * (poses[min(i + 1, n - 1), :2] - poses[i, :2])
            ts = t0 + int((i + frac) * 500_000)
            token = tok()
            folder = "samples" if key else "sweeps"
            yield (
                {
                    "token": token,
                    "sample_token": sample_tokens[i],
                    "ego_pose_token": token,
                    "calibrated_sensor_token": calib,
                    "timestamp": ts,
                    "fileformat": "pcd",
                    "is_key_frame": key,
                    "height": 0,
                    "width": 0,
                    "filename": f"{folder}/LIDAR_TOP/n008__LIDAR_TOP__{ts}.pcd.bin",
                    "prev": "",
                    "next": "",
                },
                {
                    "token": token,
                    "timestamp": ts,
                    "rotation": quaternion_from_yaw(float(poses[i, 2])).tolist(),
                    "translation": [float(xy[0]), float(xy[1]), 0.0],
                },
            )


def _camera_rows(
    poses: np.ndarray, sample_tokens: list[str], t0: int, channel: str, calib: str, tok: _Tok
) -> Iterator[tuple[dict[str, Any], dict[str, Any]]]:
    """One camera's keyframe sample_data rows (images named, not written) with their ego poses."""
    for i, (x, y, yaw) in enumerate(poses.tolist()):
        ts = t0 + i * 500_000 + 8_000
        token = tok()
        yield (
            {
                "token": token,
                "sample_token": sample_tokens[i],
                "ego_pose_token": token,
                "calibrated_sensor_token": calib,
                "timestamp": ts,
                "fileformat": "jpg",
                "is_key_frame": True,
                "height": 900,
                "width": 1600,
                "filename": f"samples/{channel}/n008__{channel}__{ts}.jpg",
                "prev": "",
                "next": "",
            },
            {
                "token": token,
                "timestamp": ts,
                "rotation": quaternion_from_yaw(yaw).tolist(),
                "translation": [x, y, 0.0],
            },
        )


def write_nuscenes_scale(
    cfg: ScaleConfig, root: Path, rng: np.random.Generator
) -> tuple[Path, int, dict[str, OsmDraft]]:
    """The nuScenes dataroot of ``cfg`` under ``root``; returns (split file, sample_data rows, OSM drafts)."""
    from nuscenes.utils.splits import create_splits_scenes

    tok = _Tok(rng)
    splits = create_splits_scenes(verbose=False)
    names = (list(splits["train"]) + list(splits["val"]))[: cfg.n_scenes]
    cities = [c.name for c in NUSCENES_CITIES]
    expansion = root / "maps" / "expansion"
    expansion.mkdir(parents=True, exist_ok=True)
    per_city: dict[str, list[Drive]] = {}
    drafts: dict[str, OsmDraft] = {}
    for c, city in enumerate(NUSCENES_CITIES):
        network = city_network(city, rng, cfg.block_size_m)
        geom = build_hd_geometry(network)
        (expansion / f"{city.name}.json").write_text(json.dumps(nuscenes_map_json(geom, city.extent_m, rng)))
        _write_semantic_prior(root / "maps" / f"{city.name}.png", geom, city.extent_m)
        n_city = len(range(c, cfg.n_scenes, len(cities)))
        per_city[city.name] = plan_drives(geom.lane_paths, n_city, cfg.keyframes_per_scene, rng)
        drafts[city.name] = draft_osm(network, rng)
    drives = [(cities[k % 4], per_city[cities[k % 4]][k // 4]) for k in range(cfg.n_scenes)]
    rig = camera_rig(1600) if cfg.cameras else []
    n_sd = _nuscenes_tables(root / "v1.0-trainval", cities, drives, names, cfg.sweeps_per_keyframe, rig, tok)
    split_file = root / "splits.json"
    split_file.write_text(
        json.dumps({s: names[: max(1, round(f * len(names)))] for s, f in SPLIT_FRACTIONS.items()})
    )
    return split_file, n_sd, drafts


def crop_archive(archive: dict[str, Any], box_m: tuple[float, float, float, float]) -> dict[str, Any]:
    """The av2 map archive's lane segments and drivable areas with a vertex inside ``box_m``."""
    x0, y0, x1, y1 = box_m

    def inside(points: list[dict[str, float]]) -> bool:
        return any(x0 <= p["x"] <= x1 and y0 <= p["y"] <= y1 for p in points)

    lanes = {
        k: v
        for k, v in archive["lane_segments"].items()
        if inside(v["left_lane_boundary"]) or inside(v["right_lane_boundary"])
    }
    areas = {k: v for k, v in archive["drivable_areas"].items() if inside(v["area_boundary"])}
    return {"pedestrian_crossings": {}, "lane_segments": lanes, "drivable_areas": areas}


def write_av2_scale(cfg: ScaleConfig, root: Path, rng: np.random.Generator) -> tuple[int, OsmDraft]:
    """``cfg.av2_logs`` logs of ``cfg.av2_city`` under ``root``; returns (logs written, OSM draft)."""
    network = make_city_network((600.0, 1800.0), rng, AV2_BLOCKS, cfg.block_size_m)
    geom: HdGeometry = build_hd_geometry(network)
    archive = av2_map_archive(geom, rng)
    drives = plan_drives(geom.lane_paths, cfg.av2_logs, cfg.av2_frames_per_log, rng, keyframe_dt_s=0.1)
    n_train = round(0.8 * len(drives))
    m = AV2_ARCHIVE_MARGIN_M
    for k, drive in enumerate(drives):
        xy = drive.poses[:, :2]
        box = (xy[:, 0].min() - m, xy[:, 1].min() - m, xy[:, 0].max() + m, xy[:, 1].max() + m)
        split = "train" if k < n_train else "val"
        write_av2_log(root, split, cfg.av2_city, drive, crop_archive(archive, box), rng)
    return len(drives), draft_osm(network, rng)


def write_big_pbf(
    path: Path, drafts: list[tuple[OsmDraft, Any]], padding_nodes: int, rng: np.random.Generator
) -> int:
    """One PBF of every ``(draft, projection)`` plus ``padding_nodes`` far-away street nodes; node count.

    Node and way ids are renumbered so that they are unique and sorted (nodes, then ways), as
    osmium's location index expects of a PBF.
    """
    import osmium

    node_id, way_id, written = 1, 1, 0
    ways: list[tuple[int, list[int], dict[str, str]]] = []
    path.unlink(missing_ok=True)
    with osmium.SimpleWriter(str(path)) as writer:
        for draft, projection in drafts:
            ids = list(draft.nodes)
            lat, lon = projection.map_to_wgs84(np.stack([draft.nodes[i] for i in ids]))
            new_id = {}
            for old, la, lo in zip(ids, lat.tolist(), lon.tolist(), strict=True):
                new_id[old] = node_id
                writer.add_node(osmium.osm.mutable.Node(id=node_id, location=(lo, la)))
                node_id += 1
            written += len(ids)
            for _, nodes, tags in draft.ways:
                ways.append((way_id, [new_id[n] for n in nodes], tags))
                way_id += 1
        lat0, lon0 = PADDING_ORIGIN_LATLON
        n_ways = math.ceil(padding_nodes / PADDING_NODES_PER_WAY) if padding_nodes else 0
        per_row = max(1, int(math.sqrt(n_ways)))
        classes = ("residential", "residential", "service", "footway", "tertiary")
        for w in range(n_ways):
            row, col = divmod(w, per_row)
            count = min(PADDING_NODES_PER_WAY, padding_nodes - w * PADDING_NODES_PER_WAY)
            lat = lat0 + row * 0.004 + np.arange(count) * 2e-5
            lon = lon0 + col * 0.004 + rng.uniform(-2e-6, 2e-6, count)
            first = node_id
            for la, lo in zip(lat.tolist(), lon.tolist(), strict=True):
                writer.add_node(osmium.osm.mutable.Node(id=node_id, location=(lo, la)))
                node_id += 1
            ways.append((way_id, list(range(first, node_id)), {"highway": classes[w % len(classes)]}))
            way_id += 1
            written += count
        for wid, nodes, tags in ways:
            writer.add_way(osmium.osm.mutable.Way(id=wid, nodes=nodes, tags=tags))
    return written


def build_scale_inputs(cfg: ScaleConfig, out: Path) -> ScaleInputs:
    """Write every input of ``cfg`` under ``out`` (nuscenes/, av2/, osm/scale.osm.pbf)."""
    out = Path(out)
    rng = np.random.default_rng(cfg.seed)
    nus_root = out / "nuscenes"
    split_file, n_sd, drafts = write_nuscenes_scale(cfg, nus_root, rng)
    projected: list[tuple[OsmDraft, Any]] = [
        (drafts[c.name], projection_for(c, "mercator")) for c in NUSCENES_CITIES
    ]
    av2_root = None
    n_logs = 0
    if cfg.av2_logs:
        av2_root = out / "av2"
        n_logs, av2_draft = write_av2_scale(cfg, av2_root, rng)
        av2 = get_city("av2", cfg.av2_city)
        assert isinstance(av2, Av2City)
        projected.append((av2_draft, projection_for(av2, "mercator")))
    pbf = out / "osm" / "scale.osm.pbf"
    pbf.parent.mkdir(parents=True, exist_ok=True)
    nodes = write_big_pbf(pbf, projected, cfg.osm_padding_nodes, rng)
    return ScaleInputs(
        out, nus_root, "v1.0-trainval", split_file, pbf, av2_root, cfg.n_keyframes, n_sd, nodes, n_logs
    )

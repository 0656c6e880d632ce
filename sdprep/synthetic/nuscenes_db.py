"""Writes a nuScenes-format dataroot: the 13 tables, keyframe sensor files and the map expansion.

Layout (as the devkit expects it)::

    <dataroot>/<version>/{attribute,calibrated_sensor,category,ego_pose,instance,log,map,sample,
                          sample_annotation,sample_data,scene,sensor,visibility}.json
    <dataroot>/maps/<token>.png                      legacy semantic prior (1 m/px here, see docs)
    <dataroot>/maps/expansion/<map_name>.json        map expansion v1.3
    <dataroot>/samples/LIDAR_TOP/<log>__LIDAR_TOP__<ts>.pcd.bin
    <dataroot>/samples/CAM_*/<log>__CAM_*__<ts>.jpg

Only keyframes are written (no sweeps, no annotations): sdprep consumes poses, calibration, images.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from sdprep.frames.poses import Se3, quaternion_from_yaw
from sdprep.synthetic.cameras import Camera, GroundRenderer
from sdprep.synthetic.hdmap import HdGeometry
from sdprep.synthetic.trajectories import Drive

# Scene names of the devkit's splits (nuscenes.utils.splits), so that create_splits_scenes selects them.
MINI_TRAIN = (
    "scene-0061",
    "scene-0553",
    "scene-0655",
    "scene-0757",
    "scene-0796",
    "scene-1077",
    "scene-1094",
    "scene-1100",
)
MINI_VAL = ("scene-0103", "scene-0916")
# LIDAR_TOP extrinsics of nuScenes v1.0 (calibrated_sensor of n015 logs): 1.84 m up, rotated -90 deg.
LIDAR_TRANSLATION = (0.943713, 0.0, 1.84023)
LIDAR_ROTATION = (0.7077955119163518, -0.006492242056004365, 0.010646214713995808, -0.7063073142877817)
CATEGORIES = ("vehicle.car", "vehicle.truck", "human.pedestrian.adult", "movable_object.barrier")
VISIBILITY = (("v0-40", "1"), ("v40-60", "2"), ("v60-80", "3"), ("v80-100", "4"))
START_US = 1_532_402_927_000_000


@dataclass(frozen=True)
class NuScenesWorld:
    """Where a written nuScenes-format world lies and what it holds."""

    dataroot: Path
    version: str
    map_name: str
    scene_names: tuple[str, ...]
    n_samples: int


class _Tok:
    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng

    def __call__(self) -> str:
        return self._rng.bytes(16).hex()


def scene_names_for(version: str, n_scenes: int) -> tuple[list[str], list[str]]:
    """(train, val) scene names of ``version`` for a world of ``n_scenes`` (about 80 % train)."""
    if version == "v1.0-mini":
        if not 2 <= n_scenes <= 10:
            raise ValueError(
                "a v1.0-mini world holds 2 to 10 scenes (8 mini_train + 2 mini_val names), "
                f"got n_scenes {n_scenes}"
            )
        n_val = 2 if n_scenes >= 5 else 1
        return list(MINI_TRAIN[: n_scenes - n_val]), list(MINI_VAL[:n_val])
    if version == "v1.0-trainval":
        from nuscenes.utils.splits import create_splits_scenes

        splits = create_splits_scenes(verbose=False)
        n_val = max(1, n_scenes // 5)
        return list(splits["train"][: n_scenes - n_val]), list(splits["val"][:n_val])
    raise ValueError(f"unsupported nuScenes version {version!r}: use v1.0-mini or v1.0-trainval")


def write_nuscenes(
    dataroot: Path,
    version: str,
    map_name: str,
    map_json: dict[str, Any],
    geom: HdGeometry,
    drives: list[Drive],
    cameras: list[Camera],
    rng: np.random.Generator,
    progress: bool = False,
) -> NuScenesWorld:
    """Write the dataroot for ``drives`` (one scene and one log each) on map ``map_name``."""
    tok = _Tok(rng)
    train, val = scene_names_for(version, len(drives))
    names = train + val
    vehicle = "n008" if map_name.startswith("boston") else "n015"
    tables: dict[str, list[dict[str, Any]]] = {
        k: []
        for k in (
            "attribute",
            "calibrated_sensor",
            "category",
            "ego_pose",
            "instance",
            "log",
            "map",
            "sample",
            "sample_annotation",
            "sample_data",
            "scene",
            "sensor",
            "visibility",
        )
    }
    tables["category"] = [
        {"token": tok(), "name": n, "description": n, "index": i} for i, n in enumerate(CATEGORIES)
    ]
    tables["attribute"] = [
        {"token": tok(), "name": "vehicle.parked", "description": "Vehicle is stationary."}
    ]
    tables["visibility"] = [
        {"token": t, "level": lvl, "description": f"visibility {lvl}"} for lvl, t in VISIBILITY
    ]
    sensor_tokens: dict[str, str] = {}
    for channel, modality in [("LIDAR_TOP", "lidar")] + [(c.channel, "camera") for c in cameras]:
        sensor_tokens[channel] = tok()
        tables["sensor"].append({"token": sensor_tokens[channel], "channel": channel, "modality": modality})

    map_token = tok()
    # 0.1 m of ground texture per pixel at 400 px images; coarser for thumbnails (same look, less work)
    renderer = GroundRenderer(geom, texture_res_m=min(1.0, max(0.1, 40.0 / cameras[0].size[0])))
    lidar_T = Se3.from_quaternion(LIDAR_ROTATION, LIDAR_TRANSLATION)
    n_samples = 0
    iterator: Iterable[tuple[int, Drive]] = enumerate(drives)
    if progress:
        iterator = tqdm(iterator, total=len(drives), desc="nuScenes scenes", unit="scene")
    for k, drive in iterator:
        log_token, scene_token = tok(), tok()
        date = f"2018-08-{1 + k % 28:02d}"
        logfile = f"{vehicle}-{date}-15-{10 + k % 50:02d}-36-0400"
        tables["log"].append(
            {
                "token": log_token,
                "logfile": logfile,
                "vehicle": vehicle,
                "date_captured": date,
                "location": map_name,
            }
        )
        cs_tokens = {}
        cs_tokens["LIDAR_TOP"] = tok()
        tables["calibrated_sensor"].append(
            {
                "token": cs_tokens["LIDAR_TOP"],
                "sensor_token": sensor_tokens["LIDAR_TOP"],
                "translation": list(LIDAR_TRANSLATION),
                "rotation": list(LIDAR_ROTATION),
                "camera_intrinsic": [],
            }
        )
        for cam in cameras:
            cs_tokens[cam.channel] = tok()
            tables["calibrated_sensor"].append(
                {
                    "token": cs_tokens[cam.channel],
                    "sensor_token": sensor_tokens[cam.channel],
                    "translation": cam.ego_T_cam.translation.tolist(),
                    "rotation": cam.ego_T_cam.quaternion.tolist(),
                    "camera_intrinsic": cam.intrinsics.tolist(),
                }
            )
        sample_tokens = [tok() for _ in range(len(drive.poses))]
        t0 = START_US + k * 60_000_000
        prev_sd: dict[str, str] = {}
        sd_rows: dict[str, list[dict[str, Any]]] = {c: [] for c in cs_tokens}
        for i, (x, y, yaw) in enumerate(drive.poses):
            ts = t0 + i * 500_000
            tables["sample"].append(
                {
                    "token": sample_tokens[i],
                    "timestamp": ts,
                    "scene_token": scene_token,
                    "prev": sample_tokens[i - 1] if i else "",
                    "next": sample_tokens[i + 1] if i + 1 < len(sample_tokens) else "",
                }
            )
            q = quaternion_from_yaw(yaw).tolist()
            map_T_ego = Se3.from_quaternion(q, [x, y, 0.0])
            images = renderer.render(map_T_ego, cameras, rng)
            for channel in cs_tokens:
                sd_token = tok()
                cam_ts = ts + (
                    0 if channel == "LIDAR_TOP" else 8_000 + 4_000 * list(cs_tokens).index(channel)
                )
                # Each sample_data has its own ego_pose with the same token, as in nuScenes.
                tables["ego_pose"].append(
                    {
                        "token": sd_token,
                        "timestamp": cam_ts,
                        "rotation": q,
                        "translation": [float(x), float(y), 0.0],
                    }
                )
                if channel == "LIDAR_TOP":
                    rel = f"samples/LIDAR_TOP/{logfile}__LIDAR_TOP__{cam_ts}.pcd.bin"
                    _write_lidar(dataroot / rel, lidar_T, rng)
                    height = width = 0
                    fmt = "pcd"
                else:
                    rel = f"samples/{channel}/{logfile}__{channel}__{cam_ts}.jpg"
                    img = images[[c.channel for c in cameras].index(channel)]
                    _write_jpeg(dataroot / rel, img)
                    height, width = img.shape[:2]
                    fmt = "jpg"
                row = {
                    "token": sd_token,
                    "sample_token": sample_tokens[i],
                    "ego_pose_token": sd_token,
                    "calibrated_sensor_token": cs_tokens[channel],
                    "timestamp": cam_ts,
                    "fileformat": fmt,
                    "is_key_frame": True,
                    "height": height,
                    "width": width,
                    "filename": rel,
                    "prev": prev_sd.get(channel, ""),
                    "next": "",
                }
                if channel in prev_sd:
                    sd_rows[channel][-1]["next"] = sd_token
                prev_sd[channel] = sd_token
                sd_rows[channel].append(row)
            n_samples += 1
        for rows in sd_rows.values():
            tables["sample_data"].extend(rows)
        tables["scene"].append(
            {
                "token": scene_token,
                "log_token": log_token,
                "nbr_samples": len(sample_tokens),
                "first_sample_token": sample_tokens[0],
                "last_sample_token": sample_tokens[-1],
                "name": names[k],
                "description": f"synthetic drive on {drive.road}",
            }
        )
    tables["map"].append(
        {
            "token": map_token,
            "log_tokens": [r["token"] for r in tables["log"]],
            "category": "semantic_prior",
            "filename": f"maps/{map_token}.png",
        }
    )
    _write_semantic_prior(dataroot / f"maps/{map_token}.png", geom, tuple(map_json["canvas_edge"]))

    table_dir = dataroot / version
    table_dir.mkdir(parents=True, exist_ok=True)
    for name, rows in tables.items():
        (table_dir / f"{name}.json").write_text(json.dumps(rows, indent=0))
    expansion = dataroot / "maps" / "expansion"
    expansion.mkdir(parents=True, exist_ok=True)
    (expansion / f"{map_name}.json").write_text(json.dumps(map_json))
    return NuScenesWorld(dataroot, version, map_name, tuple(names), n_samples)


def _write_jpeg(path: Path, img: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])
    if not ok:
        raise OSError(f"could not encode {path}")
    path.write_bytes(buf.tobytes())


def _write_lidar(path: Path, ego_T_lidar: Se3, rng: np.random.Generator) -> None:
    """A sparse ground-return point cloud, float32 (x, y, z, intensity, ring) in the lidar frame."""
    path.parent.mkdir(parents=True, exist_ok=True)
    rings = np.arange(8)
    radius = 4.0 * 1.35**rings
    az = np.linspace(-np.pi, np.pi, 180, endpoint=False)
    rr, aa = np.meshgrid(radius, az, indexing="ij")
    ring_idx = np.broadcast_to(rings[:, None], rr.shape)
    pts_ego = np.stack([rr * np.cos(aa), rr * np.sin(aa), np.zeros_like(rr)], axis=-1).reshape(-1, 3)
    pts = ego_T_lidar.inverse().transform_points(pts_ego + rng.normal(0, 0.02, pts_ego.shape))
    intensity = rng.uniform(1.0, 30.0, size=(pts.shape[0], 1))
    data = np.hstack([pts, intensity, ring_idx.reshape(-1, 1)]).astype(np.float32)
    path.write_bytes(data.tobytes())


def _write_semantic_prior(path: Path, geom: HdGeometry, canvas_edge: tuple[float, float]) -> None:
    """The legacy ``map`` table mask: drivable area, 1 m/px, north up (nuScenes ships 0.1 m/px)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    w, h = int(np.ceil(canvas_edge[0])), int(np.ceil(canvas_edge[1]))
    mask = np.zeros((h, w), np.uint8)
    for poly in geom.drivable:
        ring = np.asarray(poly.exterior.coords)
        cv2.fillPoly(mask, [np.round(np.column_stack([ring[:, 0], h - ring[:, 1]])).astype(np.int32)], 255)
    cv2.imwrite(str(path), mask)

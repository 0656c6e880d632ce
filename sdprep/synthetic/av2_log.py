"""Writes Argoverse 2 sensor-log fragments: poses, calibration and the log map archive.

Layout (as ``av2.utils.io`` and ``ArgoverseStaticMap`` read it)::

    <root>/<split>/<log_id>/city_SE3_egovehicle.feather
    <root>/<split>/<log_id>/calibration/{egovehicle_SE3_sensor,intrinsics}.feather
    <root>/<split>/<log_id>/map/log_map_archive_<log_id>____<CITY>_city_<n>.json
    <root>/<split>/<log_id>/map/<log_id>___img_Sim2_city.json

No images or lidar sweeps are written.
"""

from __future__ import annotations

import json
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.feather as feather

from sdprep.frames.poses import Se3, quaternion_from_yaw
from sdprep.synthetic.cameras import Camera, camera_rig
from sdprep.synthetic.trajectories import Drive

# av2 ring cameras in the order of the nuScenes rig of sdprep.synthetic.cameras (yaw-wise).
AV2_CAMERA_NAMES = (
    "ring_front_center",
    "ring_front_right",
    "ring_rear_right",
    "ring_side_left",
    "ring_rear_left",
    "ring_front_left",
)
START_NS = 315_971_916_927_000_000


def write_av2_log(
    root: Path,
    split: str,
    city_code: str,
    drive: Drive,
    archive: dict[str, Any],
    rng: np.random.Generator,
    frame_dt_s: float = 0.1,
) -> Path:
    """Write one log for ``drive`` (poses at 1/``frame_dt_s`` Hz); returns the log directory."""
    log_id = str(uuid.UUID(bytes=rng.bytes(16), version=4))
    log_dir = root / split / log_id
    (log_dir / "map").mkdir(parents=True, exist_ok=True)
    (log_dir / "calibration").mkdir(parents=True, exist_ok=True)
    poses = drive.poses
    q = quaternion_from_yaw(poses[:, 2])
    ts = START_NS + np.arange(len(poses), dtype=np.int64) * int(frame_dt_s * 1e9)
    table = pa.table(
        {
            "timestamp_ns": pa.array(ts, pa.int64()),
            "qw": q[:, 0],
            "qx": q[:, 1],
            "qy": q[:, 2],
            "qz": q[:, 3],
            "tx_m": poses[:, 0],
            "ty_m": poses[:, 1],
            "tz_m": np.zeros(len(poses)),
        }
    )
    feather.write_feather(table, log_dir / "city_SE3_egovehicle.feather", compression="uncompressed")
    _write_calibration(log_dir / "calibration", camera_rig(2048))
    map_id = int(rng.integers(10_000, 99_999))
    archive_path = log_dir / "map" / f"log_map_archive_{log_id}____{city_code}_city_{map_id}.json"
    archive_path.write_text(json.dumps(archive))
    # img_Sim2_city of a 0.3 m/px ground raster anchored at the archive's south-west corner.
    xs = [p["x"] for a in archive["drivable_areas"].values() for p in a["area_boundary"]]
    ys = [p["y"] for a in archive["drivable_areas"].values() for p in a["area_boundary"]]
    sim2 = {
        "R": [1.0, 0.0, 0.0, 1.0],
        "t": [-float(np.floor(min(xs))), -float(np.floor(min(ys)))],
        "s": 1.0 / 0.3,
    }
    (log_dir / "map" / f"{log_id}___img_Sim2_city.json").write_text(json.dumps(sim2))
    return log_dir


def _write_calibration(calib_dir: Path, rig: list[Camera]) -> None:
    names, rows = [], []
    for name, cam in zip(AV2_CAMERA_NAMES, rig, strict=True):
        names.append(name)
        rows.append((cam.ego_T_cam, cam))
    lidar = Se3(np.eye(3), np.array([1.35, 0.0, 1.64]))
    ext_names = names + ["up_lidar"]
    ext_T = [r[0] for r in rows] + [lidar]
    qs = np.stack([t.quaternion for t in ext_T])
    ts = np.stack([t.translation for t in ext_T])
    feather.write_feather(
        pa.table(
            {
                "sensor_name": ext_names,
                "qw": qs[:, 0],
                "qx": qs[:, 1],
                "qy": qs[:, 2],
                "qz": qs[:, 3],
                "tx_m": ts[:, 0],
                "ty_m": ts[:, 1],
                "tz_m": ts[:, 2],
            }
        ),
        calib_dir / "egovehicle_SE3_sensor.feather",
        compression="uncompressed",
    )
    k = np.stack([r[1].intrinsics for r in rows])
    sizes = np.array([r[1].size for r in rows])
    feather.write_feather(
        pa.table(
            {
                "sensor_name": names,
                "fx_px": k[:, 0, 0],
                "fy_px": k[:, 1, 1],
                "cx_px": k[:, 0, 2],
                "cy_px": k[:, 1, 2],
                "k1": np.zeros(len(names)),
                "k2": np.zeros(len(names)),
                "k3": np.zeros(len(names)),
                "height_px": sizes[:, 1].astype(np.int64),
                "width_px": sizes[:, 0].astype(np.int64),
            }
        ),
        calib_dir / "intrinsics.feather",
        compression="uncompressed",
    )

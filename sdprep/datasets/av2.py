"""Argoverse 2 sensor logs through the real av2 API: frames of a split's logs, and their city."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from sdprep.datasets.samples import CameraCalib, Sample
from sdprep.errors import InputFileError

RING_CAMERAS = (
    "ring_front_left",
    "ring_front_center",
    "ring_front_right",
    "ring_side_left",
    "ring_rear_left",
    "ring_rear_right",
    "ring_side_right",
)
_ARCHIVE = re.compile(r"^log_map_archive_.*____(?P<city>[A-Z]{3})_city_\d+\.json$")


def log_city(log_dir: Path) -> str:
    """The city code of a log, from its map archive's name (``..____PIT_city_<n>.json``)."""
    for path in sorted((Path(log_dir) / "map").glob("log_map_archive_*.json")):
        m = _ARCHIVE.match(path.name)
        if m:
            return m.group("city")
    raise InputFileError(
        f"{log_dir}/map has no log_map_archive_*____<CITY>_city_<n>.json: not an av2 sensor log"
    )


def split_logs(dataroot: Path, split: str) -> list[Path]:
    """Log folders of ``<dataroot>/<split>/`` (each holding city_SE3_egovehicle.feather)."""
    root = Path(dataroot) / split
    if not root.is_dir():
        have = (
            sorted(p.name for p in Path(dataroot).iterdir() if p.is_dir()) if Path(dataroot).is_dir() else []
        )
        raise InputFileError(
            f"{root} not found: av2 splits are folders of the dataroot (found: {have or 'none'})"
        )
    logs = sorted(p for p in root.iterdir() if (p / "city_SE3_egovehicle.feather").is_file())
    if not logs:
        raise InputFileError(f"{root} holds no av2 log (no <log_id>/city_SE3_egovehicle.feather)")
    return logs


def load_samples(dataroot: Path, split: str, stride: int = 1) -> list[Sample]:
    """Every ``stride``-th pose of every log of the split (av2 poses are ~10 Hz lidar sweeps)."""
    from av2.utils.io import read_city_SE3_ego, read_feather

    if stride < 1:
        raise InputFileError(f"frame stride must be >= 1, got {stride}")
    out: list[Sample] = []
    for log_dir in split_logs(dataroot, split):
        city = log_city(log_dir)
        poses = read_city_SE3_ego(log_dir)
        cams = _cameras(log_dir, read_feather)
        for k, ts in enumerate(sorted(poses)):
            if k % stride:
                continue
            se3 = poses[ts]
            yaw = float(np.arctan2(se3.rotation[1, 0], se3.rotation[0, 0]))
            rel = log_dir.relative_to(dataroot)
            cam_rows = tuple(
                CameraCalib(name, f"{rel}/sensors/cameras/{name}/{ts}.jpg", k3, ext) for name, k3, ext in cams
            )
            out.append(
                Sample(
                    f"{log_dir.name}_{ts}",
                    city,
                    int(ts) // 1000,
                    (float(se3.translation[0]), float(se3.translation[1]), yaw),
                    cam_rows,
                )
            )
    return out


def _cameras(log_dir: Path, read_feather):  # type: ignore[no-untyped-def]
    calib = log_dir / "calibration"
    if (
        not (calib / "intrinsics.feather").is_file()
        or not (calib / "egovehicle_SE3_sensor.feather").is_file()
    ):
        return []
    intr = read_feather(calib / "intrinsics.feather").set_index("sensor_name")
    ext = read_feather(calib / "egovehicle_SE3_sensor.feather").set_index("sensor_name")
    from sdprep.frames.poses import Se3

    rows = []
    for name in RING_CAMERAS:
        if name not in intr.index or name not in ext.index:
            continue
        i, e = intr.loc[name], ext.loc[name]
        k3 = np.array([[i.fx_px, 0.0, i.cx_px], [0.0, i.fy_px, i.cy_px], [0.0, 0.0, 1.0]])
        t = Se3.from_quaternion([e.qw, e.qx, e.qy, e.qz], [e.tx_m, e.ty_m, e.tz_m]).matrix()
        rows.append((name, k3, t))
    return rows

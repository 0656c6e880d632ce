"""nuScenes through the real devkit: keyframe samples of a split, and the HD-map layers of a map."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from sdprep.datasets.samples import CameraCalib, Sample
from sdprep.errors import ConfigError, InputFileError
from sdprep.frames.poses import Se3, yaw_from_quaternion

CAMERA_CHANNELS = (
    "CAM_FRONT_LEFT",
    "CAM_FRONT",
    "CAM_FRONT_RIGHT",
    "CAM_BACK_LEFT",
    "CAM_BACK",
    "CAM_BACK_RIGHT",
)
# Which splits belong to which table version. The devkit's mini_train holds scenes that its full
# val split also holds (scene-0553, scene-0796): mixing versions and splits would leak val into train.
SPLITS_OF_VERSION = {
    "v1.0-mini": ("mini_train", "mini_val"),
    "v1.0-trainval": ("train", "val", "train_detect", "train_track"),
    "v1.0-test": ("test",),
}


def split_scenes(version: str, split: str, split_file: Path | None = None) -> list[str]:
    """Scene names of ``split`` (the devkit's ``create_splits_scenes``) or of a user split file.

    A split file is JSON ``{"<split>": ["scene-0001", ...]}`` or a text file with one name a line.
    """
    if split_file is not None:
        path = Path(split_file)
        if not path.is_file():
            raise InputFileError(f"split file {path} not found")
        text = path.read_text()
        try:
            doc = json.loads(text)
        except json.JSONDecodeError:
            return [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
        if not isinstance(doc, dict) or split not in doc:
            keys = sorted(doc) if isinstance(doc, dict) else "none"
            raise InputFileError(f"split file {path} has no split {split!r} (keys: {keys})")
        return [str(s) for s in doc[split]]
    if version not in SPLITS_OF_VERSION:
        raise ConfigError(f"unknown nuScenes version {version!r}; known: {', '.join(SPLITS_OF_VERSION)}")
    if split not in SPLITS_OF_VERSION[version]:
        raise ConfigError(
            f"split {split!r} does not belong to {version} (use {', '.join(SPLITS_OF_VERSION[version])}); "
            "the devkit's mini_train shares scenes with val, so splits are never mixed across versions"
        )
    from nuscenes.utils.splits import create_splits_scenes

    return list(create_splits_scenes(verbose=False)[split])


def load_samples(dataroot: Path, version: str, split: str, split_file: Path | None = None) -> list[Sample]:
    """Keyframes of the split's scenes in ``dataroot``: the LIDAR_TOP ego pose, six cameras each."""
    table_root = Path(dataroot) / version
    if not (table_root / "sample.json").is_file():
        raise InputFileError(
            f"{table_root} has no nuScenes tables (sample.json ...): check --dataroot and --version"
        )
    from nuscenes.nuscenes import NuScenes

    names = set(split_scenes(version, split, split_file))
    nusc = NuScenes(version=version, dataroot=str(dataroot), verbose=False)
    out: list[Sample] = []
    for scene in sorted(nusc.scene, key=lambda s: s["name"]):
        if scene["name"] not in names:
            continue
        city = nusc.get("log", scene["log_token"])["location"]
        token = scene["first_sample_token"]
        while token:
            sample = nusc.get("sample", token)
            out.append(_sample(nusc, sample, city))
            token = sample["next"]
    if not out:
        raise InputFileError(
            f"no scene of split {split!r} is in {table_root} ({len(nusc.scene)} scenes there)"
        )
    return out


def _sample(nusc: Any, sample: dict[str, Any], city: str) -> Sample:
    lidar = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
    pose = nusc.get("ego_pose", lidar["ego_pose_token"])
    yaw = float(yaw_from_quaternion(np.asarray(pose["rotation"])))
    cams = []
    for channel in CAMERA_CHANNELS:
        if channel not in sample["data"]:
            continue
        sd = nusc.get("sample_data", sample["data"][channel])
        cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        ext = Se3.from_quaternion(cs["rotation"], cs["translation"]).matrix()
        cams.append(
            CameraCalib(channel, sd["filename"], np.asarray(cs["camera_intrinsic"], dtype=np.float64), ext)
        )
    return Sample(
        sample["token"],
        city,
        int(sample["timestamp"]),
        (float(pose["translation"][0]), float(pose["translation"][1]), yaw),
        tuple(cams),
    )

"""The per-frame records of MapTRv2's info files, read from a nuScenes or av2 dataroot.

What MapTRv2's converters write for a frame apart from its map (hustvl/MapTR, branch ``maptrv2``,
``tools/maptrv2/custom_nusc_map_converter.py`` ``_fill_trainval_infos`` / ``obtain_sensor2top`` /
``_get_can_bus_info``, and ``custom_av2_map_converter.py`` ``get_data_from_logid``), with the same keys,
types and frames; the map part (``annotation``, ``sd_map``) is added by :mod:`sdprep.export`.

- nuScenes, through the devkit's ``NuScenes`` (the converter's reader): every sample of the split's
  scenes in the sample table's order, ``frame_idx`` counted as the converter counts it, six cameras
  (``CAM_FRONT``, ``CAM_FRONT_RIGHT``, ``CAM_FRONT_LEFT``, ``CAM_BACK``, ``CAM_BACK_LEFT``,
  ``CAM_BACK_RIGHT``), up to ``max_sweeps`` LIDAR_TOP sweeps, each sensor's ``sensor2lidar_*`` as
  the converter computes it, and ``can_bus`` from the CAN bus expansion (``<can_bus_root>/can_bus``),
  or 18 zeros where it is absent (:attr:`NuScenesFrames.can_bus_note` says which). Paths are the
  dataroot as given joined with the file name, as the devkit builds them; they are not checked to
  exist (the converter's ``check_file_exist`` is not repeated: the frames of a dataroot without
  sensor files still export).
- av2: every ``stride``-th pose of every log of the split (the converter takes each lidar sweep of
  the logs, 10 Hz); ``e2g_translation`` / ``e2g_rotation`` from ``city_SE3_egovehicle``, the ring
  cameras' ``img_fpath`` / ``intrinsics`` / ``extrinsics`` (ego -> camera, 4 x 4) where the log has
  calibration, ``timestamp`` as a string, ``token`` = ``<log_id>_<timestamp_ns>``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from sdprep.datasets.av2 import Av2Samples, log_city, ring_cameras
from sdprep.datasets.nuscenes import split_scenes
from sdprep.errors import InputFileError

F64 = NDArray[np.float64]

#: The converter's camera order (``camera_types`` of ``_fill_trainval_infos``).
NUSCENES_CAMERAS: Final[tuple[str, ...]] = (
    "CAM_FRONT",
    "CAM_FRONT_RIGHT",
    "CAM_FRONT_LEFT",
    "CAM_BACK",
    "CAM_BACK_LEFT",
    "CAM_BACK_RIGHT",
)
#: The av2 converter's camera order (``CAM_NAMES``).
AV2_CAMERAS: Final[tuple[str, ...]] = (
    "ring_front_center",
    "ring_front_right",
    "ring_front_left",
    "ring_rear_right",
    "ring_rear_left",
    "ring_side_right",
    "ring_side_left",
)
#: Length of the converter's ``can_bus``: pos 3, orientation 4, accel / rotation_rate / vel 9, 2 zeros.
CAN_BUS_LEN: Final[int] = 18


@dataclass(frozen=True)
class Frame:
    """One frame's info (the converter's keys, no map yet) and where its map frame sits.

    ``frame_R`` (3, 3) and ``frame_t`` (3,): the annotation frame's pose in the map / city frame
    (nuScenes: lidar2global; av2: city_SE3_egovehicle); ``frame_pose`` its planar (x_m, y_m, yaw_rad);
    ``ego_pose`` the planar ego pose a raster store's tile of this frame uses.
    """

    info: dict[str, Any]
    city: str
    frame_R: F64
    frame_t: F64
    frame_pose: tuple[float, float, float]
    ego_pose: tuple[float, float, float]


def _quat_matrix(q: Any) -> F64:
    from pyquaternion import Quaternion  # a nuscenes-devkit dependency (the nuscenes extra)

    out: F64 = np.asarray(Quaternion(q).rotation_matrix, np.float64)
    return out


def _planar(rot: F64, t: F64) -> tuple[float, float, float]:
    """(x, y, yaw) of a 3-D pose: yaw as the devkit's ``quaternion_yaw`` (the rotated x axis)."""
    return float(t[0]), float(t[1]), math.atan2(float(rot[1, 0]), float(rot[0, 0]))


class NuScenesFrames:
    """The frames of a nuScenes split as MapTRv2's converter fills them (see the module docstring)."""

    def __init__(
        self,
        dataroot: Path,
        version: str,
        split: str,
        split_file: Path | None = None,
        max_sweeps: int = 10,
        can_bus_root: Path | None = None,
    ) -> None:
        from nuscenes.nuscenes import NuScenes

        if not (Path(dataroot) / version / "sample.json").is_file():
            raise InputFileError(
                f"{Path(dataroot) / version} has no nuScenes tables (sample.json ...): "
                "check --dataroot and --version"
            )
        names = set(split_scenes(version, split, split_file))
        self.nusc = NuScenes(version=version, dataroot=str(dataroot), verbose=False)
        self.scene_tokens = {s["token"] for s in self.nusc.scene if s["name"] in names}
        if not self.scene_tokens:
            raise InputFileError(
                f"no scene of split {split!r} is in {Path(dataroot) / version} ({len(self.nusc.scene)} there)"
            )
        self.max_sweeps = max_sweeps
        root = Path(dataroot if can_bus_root is None else can_bus_root)
        self.can_bus: Any = None
        if (root / "can_bus").is_dir():
            from nuscenes.can_bus.can_bus_api import NuScenesCanBus

            self.can_bus = NuScenesCanBus(dataroot=str(root))
            self.can_bus_note = f"from the nuScenes CAN bus expansion at {root / 'can_bus'}"
        else:
            self.can_bus_note = (
                f"zeros: no CAN bus expansion at {root / 'can_bus'} (MapTRv2's converter writes zeros "
                "for scenes without CAN bus data too)"
            )

    def __len__(self) -> int:
        """Frames of the split."""
        return sum(1 for s in self.nusc.sample if s["scene_token"] in self.scene_tokens)

    def __iter__(self) -> Iterator[Frame]:
        """The split's frames in the sample table's order (the converter's loop over ``nusc.sample``)."""
        nusc = self.nusc
        frame_idx = 0
        for sample in nusc.sample:
            idx = frame_idx
            frame_idx = 0 if sample["next"] == "" else frame_idx + 1  # the converter's counter
            if sample["scene_token"] not in self.scene_tokens:
                continue
            yield self._frame(sample, idx)

    def _frame(self, sample: dict[str, Any], frame_idx: int) -> Frame:
        nusc = self.nusc
        scene = nusc.get("scene", sample["scene_token"])
        location = nusc.get("log", scene["log_token"])["location"]
        sd_rec = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
        cs = nusc.get("calibrated_sensor", sd_rec["calibrated_sensor_token"])
        pose = nusc.get("ego_pose", sd_rec["ego_pose_token"])
        info: dict[str, Any] = {
            "lidar_path": str(nusc.get_sample_data_path(sd_rec["token"])),
            "token": sample["token"],
            "prev": sample["prev"],
            "next": sample["next"],
            "can_bus": self._can_bus(scene["name"], sample["timestamp"]),
            "frame_idx": frame_idx,
            "sweeps": [],
            "cams": {},
            "map_location": location,
            "scene_token": sample["scene_token"],
            "lidar2ego_translation": list(cs["translation"]),
            "lidar2ego_rotation": list(cs["rotation"]),
            "ego2global_translation": list(pose["translation"]),
            "ego2global_rotation": list(pose["rotation"]),
            "timestamp": sample["timestamp"],
        }
        l2e_t, e2g_t = np.asarray(cs["translation"], np.float64), np.asarray(pose["translation"], np.float64)
        l2e_r, e2g_r = _quat_matrix(cs["rotation"]), _quat_matrix(pose["rotation"])
        for cam in NUSCENES_CAMERAS:
            if cam not in sample["data"]:
                continue
            cam_info = self._sensor2top(sample["data"][cam], l2e_t, l2e_r, e2g_t, e2g_r, cam)
            cam_cs = nusc.get(
                "calibrated_sensor", nusc.get("sample_data", sample["data"][cam])["calibrated_sensor_token"]
            )
            cam_info["cam_intrinsic"] = np.asarray(cam_cs["camera_intrinsic"], np.float64)
            info["cams"][cam] = cam_info
        prev = sd_rec["prev"]
        while len(info["sweeps"]) < self.max_sweeps and prev != "":
            info["sweeps"].append(self._sensor2top(prev, l2e_t, l2e_r, e2g_t, e2g_r, "lidar"))
            prev = nusc.get("sample_data", prev)["prev"]
        lidar2global_r, lidar2global_t = e2g_r @ l2e_r, e2g_r @ l2e_t + e2g_t
        return Frame(
            info,
            location,
            lidar2global_r,
            lidar2global_t,
            _planar(lidar2global_r, lidar2global_t),
            _planar(e2g_r, e2g_t),
        )

    def _sensor2top(
        self, token: str, l2e_t: F64, l2e_r: F64, e2g_t: F64, e2g_r: F64, sensor_type: str
    ) -> dict[str, Any]:
        """The converter's ``obtain_sensor2top``: a sensor's record and its sensor -> top-LiDAR transform."""
        nusc = self.nusc
        sd = nusc.get("sample_data", token)
        cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        pose = nusc.get("ego_pose", sd["ego_pose_token"])
        l2e_r_s, e2g_r_s = _quat_matrix(cs["rotation"]), _quat_matrix(pose["rotation"])
        l2e_t_s = np.asarray(cs["translation"], np.float64)
        e2g_t_s = np.asarray(pose["translation"], np.float64)
        inv = np.linalg.inv(e2g_r).T @ np.linalg.inv(l2e_r).T
        rot = (l2e_r_s.T @ e2g_r_s.T) @ inv
        trans = (l2e_t_s @ e2g_r_s.T + e2g_t_s) @ inv
        trans -= e2g_t @ inv + l2e_t @ np.linalg.inv(l2e_r).T
        return {
            "data_path": str(nusc.get_sample_data_path(sd["token"])),
            "type": sensor_type,
            "sample_data_token": sd["token"],
            "sensor2ego_translation": list(cs["translation"]),
            "sensor2ego_rotation": list(cs["rotation"]),
            "ego2global_translation": list(pose["translation"]),
            "ego2global_rotation": list(pose["rotation"]),
            "timestamp": sd["timestamp"],
            "sensor2lidar_rotation": rot.T,  # points @ R.T + T
            "sensor2lidar_translation": trans,
        }

    def _can_bus(self, scene_name: str, timestamp: int) -> F64:
        """The converter's ``_get_can_bus_info``: the last pose message at or before the sample."""
        if self.can_bus is None:
            return np.zeros(CAN_BUS_LEN)
        try:
            pose_list = self.can_bus.get_messages(scene_name, "pose", print_warnings=False)
        except Exception:  # the devkit raises bare Exception for scenes without CAN bus data
            return np.zeros(CAN_BUS_LEN)
        last, pose = pose_list[0], pose_list[0]
        for pose in pose_list:
            if pose["utime"] > timestamp:
                break
            last = pose
        out: list[float] = [*last["pos"], *last["orientation"]]
        for key in last:
            if key not in ("utime", "pos", "orientation"):
                # the converter reads these from the loop's message (the first one after the sample)
                out.extend(pose[key])
        out.extend([0.0, 0.0])
        return np.asarray(out, np.float64)


class Av2Frames:
    """The frames of an av2 split as MapTRv2's av2 converter fills them (see the module docstring)."""

    can_bus_note = "not written: MapTRv2's av2 converter has no can_bus"

    def __init__(self, dataroot: Path, split: str, stride: int = 1, split_file: Path | None = None) -> None:
        self.dataroot = Path(dataroot)
        self.source = Av2Samples(dataroot, split, stride, split_file)
        self.stride = stride

    def __len__(self) -> int:
        """Frames of the split."""
        from av2.utils.io import read_city_SE3_ego

        return sum(-(-len(read_city_SE3_ego(log)) // self.stride) for log in self.source.logs)

    def archive(self, log_dir: Path) -> Path:
        """The log's map archive (the converter requires exactly one)."""
        found = sorted((Path(log_dir) / "map").glob("log_map_archive_*.json"))
        if len(found) != 1:
            raise InputFileError(
                f"{Path(log_dir) / 'map'} holds {len(found)} log_map_archive_*.json files; an av2 log has one"
            )
        return found[0]

    def logs(self) -> list[Path]:
        """The split's log folders, in export order."""
        return list(self.source.logs)

    def frames(self, log_dir: Path) -> Iterator[Frame]:
        """The frames of one log, in timestamp order."""
        from av2.utils.io import read_city_SE3_ego

        city = log_city(log_dir)
        poses = read_city_SE3_ego(log_dir)
        cams = _av2_cameras(log_dir)
        for k, ts in enumerate(sorted(poses)):
            if k % self.stride:
                continue
            se3 = poses[ts]
            rot, t = np.asarray(se3.rotation, np.float64), np.asarray(se3.translation, np.float64)
            info: dict[str, Any] = {
                "e2g_translation": t,
                "e2g_rotation": rot,
                "cams": {
                    name: {
                        "img_fpath": str(log_dir / "sensors" / "cameras" / name / f"{ts}.jpg"),
                        "intrinsics": k3,
                        "extrinsics": ego_T_cam,
                        "e2g_translation": t,
                        "e2g_rotation": rot,
                    }
                    for name, k3, ego_T_cam in cams
                },
                "lidar_path": str(log_dir / "sensors" / "lidar" / f"{ts}.feather"),
                "timestamp": str(ts),
                "log_id": log_dir.name,
                "token": f"{log_dir.name}_{ts}",
            }
            pose = _planar(rot, t)
            yield Frame(info, city, rot, t, pose, pose)


def av2_static_map(archive: Path) -> Any:
    """The ``ArgoverseStaticMap`` of a log map archive (av2's reader); one error line if it is unreadable."""
    from av2.map.map_api import ArgoverseStaticMap  # av2 is an optional extra

    try:
        return ArgoverseStaticMap.from_json(Path(archive))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputFileError(f"{archive} could not be read as an av2 log map archive ({exc})") from None


def _av2_cameras(log_dir: Path) -> list[tuple[str, F64, F64]]:
    """(name, K (3, 3), ego -> camera (4, 4)) of the log's ring cameras, in MapTRv2's order.

    av2's PinholeCamera.extrinsics (ego -> cam), the inverse of the adapter's ego_T_cam
    (:func:`sdprep.datasets.av2.ring_cameras`); [] without calibration.
    """
    return [
        (name, k3, np.asarray(np.linalg.inv(ego_T_cam), np.float64))
        for name, k3, ego_T_cam in ring_cameras(Path(log_dir), AV2_CAMERAS)
    ]


__all__ = [
    "AV2_CAMERAS",
    "CAN_BUS_LEN",
    "NUSCENES_CAMERAS",
    "Av2Frames",
    "Frame",
    "NuScenesFrames",
    "av2_static_map",
]

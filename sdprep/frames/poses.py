"""SE(2) and SE(3) poses, vectorised over N poses, float64.

Names follow ``a_T_b``: the transform that maps points in frame b to frame a (av2's
``city_SE3_egovehicle``). Quaternions are (w, x, y, z) as nuScenes and av2 store them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


def yaw_from_quaternion(q_wxyz: ArrayLike) -> F64:
    """Heading (rotation about z) of unit quaternions (..., 4) (w, x, y, z) -> (...,) radians."""
    q = np.asarray(q_wxyz, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_from_yaw(yaw_rad: ArrayLike) -> F64:
    """Unit quaternions (..., 4) (w, x, y, z) of a pure rotation by ``yaw_rad`` about z."""
    half = 0.5 * np.asarray(yaw_rad, dtype=np.float64)
    zeros = np.zeros_like(half)
    return np.stack([np.cos(half), zeros, zeros, np.sin(half)], axis=-1)


def rotation_from_quaternion(q_wxyz: ArrayLike) -> F64:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) (w, x, y, z); normalises first."""
    q = np.asarray(q_wxyz, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def quaternion_from_rotation(rot: ArrayLike) -> F64:
    """Unit quaternion (4,) (w, x, y, z) with w >= 0 of one rotation matrix (3, 3)."""
    m = np.asarray(rot, dtype=np.float64)
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    out = np.asarray(q, dtype=np.float64)
    return out if out[0] >= 0 else -out


def rotation_2d(yaw_rad: ArrayLike) -> F64:
    """2-D rotation matrices (..., 2, 2) [[c, -s], [s, c]] for angles ``yaw_rad`` (...,).

    The one planar rotation of sdprep (poses, tiles, similarities, registration, SD noise).
    """
    yaw = np.asarray(yaw_rad, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


def wrap_angle(angle_rad: ArrayLike) -> F64:
    """Angles wrapped to [-pi, pi)."""
    a = np.asarray(angle_rad, dtype=np.float64)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class Se2:
    """A batch of planar poses ``map_T_ego``: (N, 3) = (x_m, y_m, yaw_rad) in the map frame."""

    xy_yaw: F64

    def __post_init__(self) -> None:
        arr = np.atleast_2d(np.asarray(self.xy_yaw, dtype=np.float64))
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise ValueError(f"Se2 expects (N, 3) (x, y, yaw), got shape {arr.shape}")
        object.__setattr__(self, "xy_yaw", arr)

    def __len__(self) -> int:
        return int(self.xy_yaw.shape[0])

    @property
    def translation(self) -> F64:
        """(N, 2) metres."""
        return self.xy_yaw[:, :2]

    @property
    def yaw_rad(self) -> F64:
        """(N,) radians."""
        return self.xy_yaw[:, 2]

    def matrices(self) -> F64:
        """Homogeneous matrices (N, 3, 3)."""
        n = len(self)
        out = np.zeros((n, 3, 3))
        out[:, :2, :2] = rotation_2d(self.yaw_rad)
        out[:, :2, 2] = self.translation
        out[:, 2, 2] = 1.0
        return out

    def inverse(self) -> Se2:
        """``ego_T_map`` of these ``map_T_ego`` poses."""
        rot_t = np.swapaxes(rotation_2d(self.yaw_rad), -1, -2)
        t = -np.einsum("nij,nj->ni", rot_t, self.translation)
        return Se2(np.column_stack([t, -self.yaw_rad]))

    def compose(self, other: Se2) -> Se2:
        """``self @ other`` (broadcast: one of the two may hold a single pose)."""
        rot = rotation_2d(self.yaw_rad)
        t = self.translation + np.einsum(
            "nij,nj->ni", rot, np.broadcast_to(other.translation, (max(len(self), len(other)), 2))
        )
        return Se2(np.column_stack([t, wrap_angle(self.yaw_rad + other.yaw_rad)]))

    def transform_points(self, points: ArrayLike, index: int = 0) -> F64:
        """Points (M, 2) in frame b -> frame a through pose ``index`` of the batch."""
        pts = np.asarray(points, dtype=np.float64)
        rot = rotation_2d(self.yaw_rad[index])
        out: F64 = pts @ rot.T + self.translation[index]
        return out


@dataclass(frozen=True)
class Se3:
    """One rigid transform ``a_T_b``: rotation (3, 3) and translation (3,), metres."""

    rotation: F64
    translation: F64

    def __post_init__(self) -> None:
        rot = np.asarray(self.rotation, dtype=np.float64).reshape(3, 3)
        t = np.asarray(self.translation, dtype=np.float64).reshape(3)
        if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6):
            err = float(np.abs(rot @ rot.T - np.eye(3)).max())
            raise ValueError(
                f"Se3 rotation must be orthonormal (R R^T = I to 1e-6), got max |R R^T - I| = {err:.3g}"
            )
        if np.linalg.det(rot) < 0:
            raise ValueError(
                f"Se3 rotation must have det +1 (a reflection has -1), got det {np.linalg.det(rot):.6g}"
            )
        object.__setattr__(self, "rotation", rot)
        object.__setattr__(self, "translation", t)

    @classmethod
    def from_quaternion(cls, q_wxyz: ArrayLike, translation: ArrayLike) -> Se3:
        """From a (w, x, y, z) quaternion and a translation, as nuScenes tables store poses."""
        return cls(rotation_from_quaternion(q_wxyz), np.asarray(translation, dtype=np.float64))

    @property
    def quaternion(self) -> F64:
        """(w, x, y, z), w >= 0."""
        return quaternion_from_rotation(self.rotation)

    def matrix(self) -> F64:
        """Homogeneous (4, 4)."""
        out = np.eye(4)
        out[:3, :3] = self.rotation
        out[:3, 3] = self.translation
        return out

    def inverse(self) -> Se3:
        """``b_T_a``."""
        rot_t = self.rotation.T
        return Se3(rot_t, -rot_t @ self.translation)

    def compose(self, other: Se3) -> Se3:
        """``self @ other``."""
        return Se3(self.rotation @ other.rotation, self.rotation @ other.translation + self.translation)

    def transform_points(self, points: ArrayLike) -> F64:
        """Points (M, 3) in frame b -> frame a."""
        return np.asarray(points, dtype=np.float64) @ self.rotation.T + self.translation

    def to_se2(self) -> Se2:
        """The planar part (x, y, yaw)."""
        yaw = float(np.arctan2(self.rotation[1, 0], self.rotation[0, 0]))
        return Se2(np.array([[self.translation[0], self.translation[1], yaw]]))

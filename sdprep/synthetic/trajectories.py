"""Ego trajectories along the lanes of a synthetic world: keyframes at 2 Hz, as nuScenes samples."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from shapely.geometry import LineString

from sdprep.synthetic.hdmap import LanePath

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Drive:
    """One scene's keyframe poses: (N, 3) (x_m, y_m, yaw_rad), map frame, and the road driven."""

    road: str
    poses: F64


def plan_drives(
    paths: list[LanePath],
    n_drives: int,
    n_keyframes: int,
    rng: np.random.Generator,
    keyframe_dt_s: float = 0.5,
) -> list[Drive]:
    """``n_drives`` drives of ``n_keyframes`` keyframes each, on lanes long enough, at 6-13 m/s.

    Drives cycle through the lanes so that every road and both directions are visited.
    """
    usable = [p for p in paths if LineString(p.points).length > 60.0]
    if not usable:
        raise ValueError("the world has no lane longer than 60 m to drive on")
    order = rng.permutation(len(usable))
    drives = []
    for k in range(n_drives):
        path = usable[int(order[k % len(usable)])]
        line = LineString(path.points)
        speed = rng.uniform(6.0, 13.0)
        span = min(speed * keyframe_dt_s * (n_keyframes - 1), line.length - 1.0)
        start = rng.uniform(0.0, line.length - span)
        s = start + np.linspace(0.0, span, n_keyframes)
        xy = np.array([[line.interpolate(d).x, line.interpolate(d).y] for d in s])
        ahead = np.array(
            [
                [line.interpolate(min(d + 1.0, line.length)).x, line.interpolate(min(d + 1.0, line.length)).y]
                for d in s
            ]
        )
        behind = np.array(
            [[line.interpolate(max(d - 1.0, 0.0)).x, line.interpolate(max(d - 1.0, 0.0)).y] for d in s]
        )
        d = ahead - behind
        yaw = np.arctan2(d[:, 1], d[:, 0])
        drives.append(Drive(path.road, np.column_stack([xy, yaw])))
    return drives

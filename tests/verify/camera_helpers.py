"""Helpers of the camera tests of verify (test_camera.py on a generated world, test_camera_real.py)."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import zarr


def camera_checks(report) -> dict[str, object]:
    """The report's camera checks by name."""
    return {c.name: c for c in report.checks if c.name.startswith("camera")}


def edited_copy(store: Path, tmp_path: Path, name: str, edit: Callable[[np.ndarray], np.ndarray]) -> Path:
    """A copy of ``store`` under ``tmp_path`` whose array ``name`` is ``edit`` of the original."""
    out = tmp_path / "edited.zarr"
    shutil.copytree(store, out)
    group = zarr.open_group(out, mode="r+", zarr_format=3)
    group[name][:] = edit(np.asarray(group[name][:]))
    return out


def scaled_intrinsics(factor: float) -> Callable[[np.ndarray], np.ndarray]:
    """An edit of ``cam_intrinsics`` (for :func:`edited_copy`): rows 0 and 1 times ``factor``, the
    intrinsics of an image ``factor`` times the size of the one stored (full-size K with a resized
    image, or the other way round)."""

    def scale(k: np.ndarray) -> np.ndarray:
        k = k.copy()
        k[..., :2, :] *= factor
        return k

    return scale

"""The ``warp`` member's smooth displacement field of a city's map frame, and its kept grid.

:func:`warp_field` is the field itself: random Fourier features of a Gaussian kernel of scale
:data:`WARP_SCALE_M`, drawn from a key. The suite moves vertices by :func:`warp_displacement`, its
bilinear interpolation on a grid of :data:`WARP_GRID_M` evaluated per block (two matrix products a
block, kept), so that a vertex costs an interpolation rather than 2 x 64 cosines. docs/model.md,
"SD corruptions".
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Final

import numpy as np

from sdprep.sdprior.polylines import F64

#: Correlation length of the ``warp`` field (its RBF kernel's scale), metres.
WARP_SCALE_M: Final[float] = 100.0
#: Random Fourier features of the warp field (per component).
WARP_FEATURES: Final[int] = 64
#: Spacing (metres) of the grid the warp field is evaluated on; a vertex moves by the field's bilinear
#: interpolation there (error ~ spacing^2 / (8 scale^2) of the RMS: 0.1 %; tests hold it under 0.5 %).
WARP_GRID_M: Final[float] = 8.0
#: Grid cells a side of one block of the warp grid, evaluated on first use and kept (LRU).
WARP_BLOCK_CELLS: Final[int] = 128


def _warp_features(key: int) -> tuple[F64, F64, float]:
    """(w (2, F, 2), phase (2, F), amplitude of unit RMS) of the warp field drawn from ``key``."""
    rng = np.random.default_rng(key)
    w = rng.normal(0.0, 1.0 / WARP_SCALE_M, size=(2, WARP_FEATURES, 2))
    phase = rng.uniform(0.0, 2.0 * math.pi, size=(2, WARP_FEATURES))
    return w, phase, 1.0 / math.sqrt(2.0) * math.sqrt(2.0 / WARP_FEATURES)


def warp_field(key: int, rms_m: float = 1.0) -> Callable[[F64], F64]:
    """A city's smooth displacement field (map frame -> (N, 2) metres) of RMS ``rms_m``, drawn from ``key``.

    Random Fourier features of a Gaussian kernel of scale :data:`WARP_SCALE_M`, independent per
    component: E|D|^2 = rms_m^2, and the mean of |D|^2 over an area much larger than the scale is
    rms_m^2 whatever the draw (the features' cross terms average out).
    """
    w, phase, unit = _warp_features(key)
    amp = rms_m * unit

    def field(p: F64) -> F64:
        out: F64 = np.stack([np.cos(p @ w[c].T + phase[c]).sum(axis=1) for c in range(2)], axis=1) * amp
        return out

    return field


@functools.lru_cache(maxsize=64)  # 64 blocks of 266 kB: 17 MB per process at most
def _warp_block(key: int, bx: int, by: int) -> F64:
    """(N + 1, N + 1, 2) the unit-RMS warp field of ``key`` at grid block (bx, by)'s nodes, [row, column].

    :func:`warp_field` on a grid, separably: cos(wx x + wy y + phase) = cos(a) cos(b) - sin(a) sin(b)
    with a of the column and b of the row, two matrix products per component.
    """
    n, h = WARP_BLOCK_CELLS, WARP_GRID_M
    xs = (bx * n + np.arange(n + 1)) * h
    ys = (by * n + np.arange(n + 1)) * h
    w, phase, unit = _warp_features(key)
    out = np.empty((n + 1, n + 1, 2))
    for c in range(2):
        a = xs[:, None] * w[c, :, 0][None, :]  # (columns, F)
        b = ys[:, None] * w[c, :, 1][None, :] + phase[c][None, :]  # (rows, F)
        out[:, :, c] = (np.cos(b) @ np.cos(a).T - np.sin(b) @ np.sin(a).T) * unit
    return out


def warp_displacement(key: int, p_map: F64) -> F64:
    """(V, 2) the unit-RMS warp field of ``key`` at map points ``p_map`` (V, 2), bilinear on its grid.

    The field (:func:`warp_field`) is evaluated once per block of :data:`WARP_BLOCK_CELLS` cells of
    :data:`WARP_GRID_M` and kept, so that a vertex costs an interpolation, not 2 x 64 cosines.
    """
    n = WARP_BLOCK_CELLS
    g = p_map / WARP_GRID_M
    cell = np.floor(g).astype(np.int64)
    frac = g - cell
    block = np.floor_divide(cell, n)
    local = cell - block * n
    out = np.empty_like(p_map)
    code = block[:, 0] * (1 << 32) + block[:, 1]  # one integer per block (1-D unique: 20x faster)
    codes, first, which = np.unique(code, return_index=True, return_inverse=True)
    for b in range(len(codes)):
        at = np.flatnonzero(which == b) if len(codes) > 1 else slice(None)
        bx, by = block[first[b]].tolist()
        grid = _warp_block(key, bx, by)
        lx, ly = local[at, 0], local[at, 1]
        fx, fy = frac[at, 0:1], frac[at, 1:2]
        top = grid[ly, lx] * (1 - fx) + grid[ly, lx + 1] * fx
        bottom = grid[ly + 1, lx] * (1 - fx) + grid[ly + 1, lx + 1] * fx
        out[at] = top * (1 - fy) + bottom * fy
    return out


__all__ = [
    "WARP_BLOCK_CELLS",
    "WARP_FEATURES",
    "WARP_GRID_M",
    "WARP_SCALE_M",
    "warp_displacement",
    "warp_field",
]

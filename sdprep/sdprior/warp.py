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
from numpy.typing import NDArray

from sdprep.sdprior.polylines import F64

C128 = NDArray[np.complex128]

#: Correlation length of the ``warp`` field (its RBF kernel's scale), metres.
WARP_SCALE_M: Final[float] = 100.0
#: Random Fourier features of the warp field (per component).
WARP_FEATURES: Final[int] = 64
#: Spacing (metres) of the grid the warp field is evaluated on; a vertex moves by the field's bilinear
#: interpolation there (error ~ spacing^2 / (8 scale^2) of the RMS: 0.1 %; tests hold it under 0.5 %).
WARP_GRID_M: Final[float] = 8.0
#: Grid cells a side of one block of the warp grid (256 m), evaluated on first use and kept (LRU): a
#: tile's polylines touch a few blocks, and training draws a new field every epoch, so a block is
#: about the size of what one sample needs (a 1 km block cost 14x more for the same samples).
WARP_BLOCK_CELLS: Final[int] = 32
_BLOCK_BITS: Final[int] = WARP_BLOCK_CELLS.bit_length() - 1
assert 1 << _BLOCK_BITS == WARP_BLOCK_CELLS  # a power of two


@functools.lru_cache(maxsize=64)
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


@functools.lru_cache(maxsize=64)
def _warp_steps(key: int) -> tuple[C128, C128, C128, float]:
    """(columns (N + 1, 2, F), rows (N + 1, 2, F), phase (2, F), unit) of ``key``'s field on a block.

    e^(i w_x k h) and e^(i w_y k h) for the nodes k = 0 .. N of a block, e^(i phase): a block's
    cosines are these turned by its corner (:func:`_warp_block`).
    """
    w, phase, unit = _warp_features(key)
    k = np.arange(WARP_BLOCK_CELLS + 1) * WARP_GRID_M
    cols = np.exp(1j * k[:, None, None] * w[None, :, :, 0])
    rows = np.exp(1j * k[:, None, None] * w[None, :, :, 1])
    return cols, rows, np.exp(1j * phase), unit


@functools.lru_cache(maxsize=1024)  # 1024 blocks of 17 kB: 18 MB per process at most
def _warp_block(key: int, bx: int, by: int) -> F64:
    """(N + 1, N + 1, 2) the unit-RMS warp field of ``key`` at grid block (bx, by)'s nodes, [row, column].

    :func:`warp_field` on a grid, separably: cos(a + b) = Re(e^(ia) e^(ib)) with a of the column and
    b (phase included) of the row, one complex matrix product per component; the nodes' exponentials
    are the block corner's times the kept steps (:func:`_warp_steps`), no cosine per node.
    """
    n, h = WARP_BLOCK_CELLS, WARP_GRID_M
    w, _, _ = _warp_features(key)
    cols, rows, phase, unit = _warp_steps(key)
    x0, y0 = bx * n * h, by * n * h
    ea = np.exp(1j * x0 * w[:, :, 0])[None] * cols  # (N + 1, 2, F): e^(i wx x) at the columns
    eb = (np.exp(1j * y0 * w[:, :, 1]) * phase)[None] * rows  # e^(i (wy y + phase)) at the rows
    out = np.empty((n + 1, n + 1, 2))
    for c in range(2):
        out[:, :, c] = (eb[:, c, :] @ ea[:, c, :].T).real * unit
    return out


def warp_displacement(key: int, p_map: F64) -> F64:
    """(V, 2) the unit-RMS warp field of ``key`` at map points ``p_map`` (V, 2), bilinear on its grid.

    The field (:func:`warp_field`) is evaluated once per block of :data:`WARP_BLOCK_CELLS` cells of
    :data:`WARP_GRID_M` and kept, so that a vertex costs an interpolation, not 2 x 64 cosines; the
    blocks the points touch are stacked and every point interpolated in one pass.
    """
    n = WARP_BLOCK_CELLS
    if len(p_map) == 0:
        return np.zeros((0, 2))
    g = p_map / WARP_GRID_M
    cell = np.floor(g).astype(np.int64)
    frac = g - cell
    block = cell >> _BLOCK_BITS  # floor division by n (an arithmetic shift)
    local = cell & (n - 1)
    low = np.array([block[:, 0].min(), block[:, 1].min()])
    span = np.array([block[:, 0].max(), block[:, 1].max()]) - low + 1
    dense = (block[:, 0] - low[0]) * span[1] + (block[:, 1] - low[1])  # the blocks' box, row by row
    if int(span[0]) * int(span[1]) <= 1 << 16:
        used = np.zeros(int(span[0]) * int(span[1]), bool)
        used[dense] = True
        codes = np.flatnonzero(used)
        which = (np.cumsum(used) - 1)[dense]
    else:  # points far apart: the blocks by a sort
        codes, which = np.unique(dense, return_inverse=True)
    bxs, bys = (codes // span[1] + low[0]).tolist(), (codes % span[1] + low[1]).tolist()
    grids = np.stack([_warp_block(key, bx, by) for bx, by in zip(bxs, bys, strict=True)])
    # a node's two components as one complex number: four 1-D takes (a (V, 2) row gather costs 10x more)
    flat = grids.reshape(-1, 2).view(np.complex128).ravel()  # (blocks * (n + 1)^2,)
    at = which * (n + 1) ** 2 + local[:, 1] * (n + 1) + local[:, 0]  # node (ly, lx) of its block
    fx, fy = frac[:, 0], frac[:, 1]
    a, b = flat.take(at), flat.take(at + 1)
    c, d = flat.take(at + n + 1), flat.take(at + n + 2)
    top, bottom = a + (b - a) * fx, c + (d - c) * fx
    z = top + (bottom - top) * fy
    out: F64 = z.view(np.float64).reshape(-1, 2)  # (re, im) pairs: the (V, 2) rows, not a copy
    return out


__all__ = [
    "WARP_BLOCK_CELLS",
    "WARP_FEATURES",
    "WARP_GRID_M",
    "WARP_SCALE_M",
    "warp_displacement",
    "warp_field",
]

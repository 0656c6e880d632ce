"""The local correction: a smooth displacement field composed after the city-wide similarity.

One similarity per city cannot follow an HD map's small non-linear deformations (docs/align.md). The
local model adds d, the bilinear interpolation of displacements at control points on a regular grid:
an OSM point p becomes p' = refinement(p), then p'' = p' + d(p') (docs/contract.md section 5).

Fit: the same centre-of-road objective as the city-wide refinement. Each OSM point p'_i with unit
normal n_i constrains the field across the road, n_i . d(p'_i) = offset_i, the signed offset of the
centre of the HD road-surface cross-section (``CentreField.cross_sections``). The control points D
minimise

    sum_i w_i (n_i . d(p'_i) - offset_i)^2 + s' |second differences of D|^2
        + OFF_MAP_WEIGHT sum_j |d(q_j)|^2 + WEAK_PULL sum_k |D_k|^2

with Huber weights w_i (IRLS), s' = smoothness x (100 m / cell)^2 in OSM-point units, q_j the OSM
points outside the HD map: where OSM roads leave the HD map (a cell with too little HD surface under
its roads) the field returns smoothly to the city-wide fit instead of extrapolating a shift there.
The border ring of control points is zero, so d is continuous and zero outside the grid. Offsets are
measured again after each solve (``iterations``).

The cell size and smoothness are chosen by measurement: the OSM points on the HD map are split into
two folds (alternate pieces of at most ``holdout_piece_m`` along the ways), each fold is predicted by
the fit on the other, and the candidate with the smallest held-out median residual wins. The field
is applied only when its held-out median is below ``ACCEPT_FRACTION`` of the city-wide fit's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import shapely
from numpy.typing import NDArray

from sdprep.align.config import LocalConfig
from sdprep.align.register import Residual, Samples, measure, residual_of
from sdprep.align.surface import CentreField
from sdprep.frames.similarity import Similarity
from sdprep.records import LocalCandidate, LocalCells, LocalCorrection, LocalGrid, ResidualStats

F64 = NDArray[np.float64]

MODEL: Final = "grid_bilinear"
WEAK_PULL: Final = 0.01  # a pull of every control point towards 0 (OSM-point units): bounds empty cells
OFF_MAP_WEIGHT: Final = 0.02  # weight of "d = 0" per component at each OSM point outside the HD map
REFERENCE_CELL_M: Final = 100.0  # smoothness is per cell of this size; scaled by (100 m / cell)^2
MARGIN_CELLS: Final = 2  # cells of grid beyond the measured points (the outer ring is zero)
START_TRIM_M: Final = 6.0  # offsets beyond this are not fitted in the first iteration (as the refinement)
# The field is applied only when its held-out median is below this fraction of the city-wide one: the
# best of a dozen candidates beats the city-wide fit by a few per cent by chance (real av2 data: PIT's
# best is 0.833 m against 0.850 m with 100 m pieces, and worse than 0.850 m with 200 m pieces).
ACCEPT_FRACTION: Final = 0.95


@dataclass(frozen=True)
class GridField:
    """Displacements ``dx`` / ``dy`` (ny, nx), metres, at control points (x0 + c cell, y0 + r cell)."""

    x0_m: float
    y0_m: float
    cell_m: float
    dx: F64
    dy: F64

    @classmethod
    def zeros(cls, points: F64, cell_m: float) -> GridField:
        """A zero field whose grid covers ``points`` (N, 2) plus ``MARGIN_CELLS``, snapped to ``cell_m``."""
        lo = np.floor(points.min(axis=0) / cell_m) - MARGIN_CELLS
        hi = np.ceil(points.max(axis=0) / cell_m) + MARGIN_CELLS
        nx, ny = (hi - lo + 1).astype(int)
        return cls(
            float(lo[0] * cell_m), float(lo[1] * cell_m), cell_m, np.zeros((ny, nx)), np.zeros((ny, nx))
        )

    @classmethod
    def from_record(cls, grid: LocalGrid) -> GridField:
        """The field an alignment record's ``local.grid`` holds."""
        shape = (grid.ny, grid.nx)
        dx = np.asarray(grid.dx_m, dtype=np.float64).reshape(shape)
        dy = np.asarray(grid.dy_m, dtype=np.float64).reshape(shape)
        return cls(grid.x0_m, grid.y0_m, grid.cell_m, dx, dy)

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx) control points."""
        return (int(self.dx.shape[0]), int(self.dx.shape[1]))

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """x_min, y_min, x_max, y_max of the grid (the field is zero outside)."""
        ny, nx = self.shape
        return (self.x0_m, self.y0_m, self.x0_m + (nx - 1) * self.cell_m, self.y0_m + (ny - 1) * self.cell_m)

    def weights(self, points: F64) -> tuple[NDArray[np.int64], F64]:
        """Flat control-point indices (N, 4) and bilinear weights (N, 4); weight 0 outside the grid."""
        ny, nx = self.shape
        u = (points[:, 0] - self.x0_m) / self.cell_m
        v = (points[:, 1] - self.y0_m) / self.cell_m
        inside = (u >= 0) & (v >= 0) & (u <= nx - 1) & (v <= ny - 1)
        c = np.clip(np.floor(u), 0, max(nx - 2, 0)).astype(np.int64)
        r = np.clip(np.floor(v), 0, max(ny - 2, 0)).astype(np.int64)
        fu, fv = np.clip(u - c, 0, 1), np.clip(v - r, 0, 1)
        k = r * nx + c
        idx = np.column_stack([k, k + 1, k + nx, k + nx + 1])
        w = np.column_stack([(1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv])
        return idx, w * inside[:, None]

    def displacement(self, points: F64) -> F64:
        """The displacement d at ``points`` (N, 2), metres, map frame (bilinear)."""
        if len(points) == 0 or min(self.shape) < 2:
            return np.zeros((len(points), 2))
        idx, w = self.weights(points)
        return np.column_stack(
            [(w * self.dx.ravel()[idx]).sum(axis=1), (w * self.dy.ravel()[idx]).sum(axis=1)]
        )

    def apply(self, points: F64) -> F64:
        """The corrected points p'' = p' + d(p') of ``points`` p' (N, 2)."""
        out: F64 = points + self.displacement(points)
        return out

    def apply_to_geometry(self, geometry: NDArray[np.object_], max_segment_m: float) -> NDArray[np.object_]:
        """Lines moved by the field; those crossing the grid first get a vertex every ``max_segment_m``."""
        geoms = np.asarray(geometry, dtype=object)
        out = geoms.copy()
        hit = shapely.intersects(geoms, shapely.box(*self.bounds))
        if hit.any():
            dense = shapely.segmentize(geoms[hit], max_segment_m)
            out[hit] = shapely.transform(dense, self.apply)
        return out

    def to_record(self) -> LocalGrid:
        """As the record stores it: displacements rounded to the millimetre."""
        ny, nx = self.shape

        def rows(a: F64) -> tuple[tuple[float, ...], ...]:
            return tuple(tuple(round(float(v), 3) + 0.0 for v in row) for row in a)

        return LocalGrid(self.x0_m, self.y0_m, self.cell_m, nx, ny, rows(self.dx), rows(self.dy))

    def rounded(self) -> GridField:
        """The field as its record holds it (mm), so that the skeleton matches the record exactly."""
        return GridField.from_record(self.to_record())


def _penalty(ny: int, nx: int) -> Any:
    """D^T D of the second differences of the control points (along x, along y, and the mixed one).

    Sparse (M, M), M = ny * nx. A thin-plate-like bending energy: zero for any affine field, so the
    penalty never pulls towards the city-wide fit by itself (the pull does).
    """
    from scipy import sparse  # type: ignore[import-untyped]

    def second(n: int) -> Any:
        return sparse.diags(
            [np.ones(n - 2), -2.0 * np.ones(n - 2), np.ones(n - 2)], [0, 1, 2], shape=(n - 2, n)
        )

    def first(n: int) -> Any:
        return sparse.diags([-np.ones(n - 1), np.ones(n - 1)], [0, 1], shape=(n - 1, n))

    dxx = sparse.kron(sparse.identity(ny), second(nx))
    dyy = sparse.kron(second(ny), sparse.identity(nx))
    dxy = sparse.kron(first(ny), first(nx))
    return (dxx.T @ dxx + dyy.T @ dyy + 2.0 * dxy.T @ dxy).tocsr()


def _rows(grid: GridField, pts: F64, nrm: F64) -> Any:
    """The (N, 2M) matrix of n_i . d(p_i) in the control points (x components first, then y)."""
    from scipy import sparse

    ny, nx = grid.shape
    m = ny * nx
    idx, bw = grid.weights(pts)
    rows = np.repeat(np.arange(len(pts)), 4)
    ax = sparse.csr_matrix(((bw * nrm[:, :1]).ravel(), (rows, idx.ravel())), shape=(len(pts), m))
    ay = sparse.csr_matrix(((bw * nrm[:, 1:]).ravel(), (rows, idx.ravel())), shape=(len(pts), m))
    return sparse.hstack([ax, ay]).tocsr()


def _solve(grid: GridField, obs: _Observations, smoothness: float, off_map: F64) -> GridField:
    """The control points minimising the weighted misfit along the normals plus the penalties.

    ``off_map`` (K, 2): OSM points with no HD surface across them, each pulling d towards 0 with weight
    ``OFF_MAP_WEIGHT`` per component: where OSM leaves the HD map the field returns to the city-wide fit.
    """
    from scipy import sparse
    from scipy.sparse.linalg import spsolve  # type: ignore[import-untyped]

    ny, nx = grid.shape
    m = ny * nx
    a = _rows(grid, obs.points, obs.normals)
    s = smoothness * (REFERENCE_CELL_M / grid.cell_m) ** 2
    k = a.T @ sparse.diags(obs.weights) @ a + s * sparse.block_diag([_penalty(ny, nx)] * 2)
    pull = np.full(m, WEAK_PULL)
    if len(off_map):
        idx, bw = grid.weights(off_map)
        pull += OFF_MAP_WEIGHT * np.bincount(idx.ravel(), weights=(bw**2).ravel(), minlength=m)
    k = k + sparse.diags(np.tile(pull, 2))
    rhs = a.T @ (obs.weights * obs.target)
    border = np.ones((ny, nx), bool)
    border[1:-1, 1:-1] = False
    free = np.flatnonzero(~np.tile(border.ravel(), 2))
    sol = np.zeros(2 * m)
    if free.size:
        sol[free] = spsolve(k.tocsr()[free][:, free].tocsc(), rhs[free])
    return GridField(grid.x0_m, grid.y0_m, grid.cell_m, sol[:m].reshape(ny, nx), sol[m:].reshape(ny, nx))


@dataclass(frozen=True)
class _Observations:
    """One IRLS step's data: points (N, 2), normals (N, 2), targets n . d (N,) and weights (N,)."""

    points: F64
    normals: F64
    target: F64
    weights: F64


def fit_field(
    field_: CentreField,
    pts: F64,
    nrm: F64,
    grid: GridField,
    smoothness: float,
    cfg: LocalConfig,
    off_map: F64,
) -> GridField:
    """IRLS on the centre-of-road offsets of ``pts`` (N, 2, after the similarity) along ``nrm`` (N, 2).

    ``grid`` is the (zero) field to start from; offsets are measured again after each solve.
    ``off_map``: OSM points outside the HD map (see :func:`_solve`).
    """
    trim = START_TRIM_M
    for _ in range(cfg.iterations):
        d = grid.displacement(pts)
        sec = field_.cross_sections(pts + d, nrm)
        ok = sec.valid & (np.abs(sec.offset_m) < trim)
        if ok.sum() < 20:
            break
        r = sec.offset_m[ok]
        # Huber's k = 1.345 sigma (sigma from the MAD), never below huber_m: metre-sized offsets before
        # the first solve are signal here, not outliers
        k = max(cfg.huber_m, 1.345 * 1.4826 * float(np.median(np.abs(r - np.median(r)))))
        w = k / np.maximum(np.abs(r), k)
        target = np.sum(nrm[ok] * d[ok], axis=1) + r
        grid = _solve(grid, _Observations(pts[ok], nrm[ok], target, w), smoothness, off_map)
        trim = max(1.5, min(trim, 4.0 * float(np.median(np.abs(r))) + 1.0))
    return grid


def holdout_folds(samples: Samples, piece_m: float) -> NDArray[np.int64]:
    """Fold 0 / 1 of each sample: alternate pieces of at most ``piece_m`` along each line part, in order."""
    if len(samples.points) == 0:
        return np.zeros(0, np.int64)
    key = samples.part * (1 << 20) + np.floor(samples.along_m / piece_m).astype(np.int64)
    _, piece = np.unique(key, return_inverse=True)
    folds: NDArray[np.int64] = (piece % 2).astype(np.int64)
    return folds


def _held_out(
    field_: CentreField, obs: _Points, folds: NDArray[np.int64], cell_m: float, s: float, cfg: LocalConfig
) -> Residual:
    """Residual of each fold's points under the field fitted on the other fold."""
    pts, nrm = obs.points, obs.normals
    zero = GridField.zeros(pts, cell_m)
    offsets = []
    for f in (0, 1):
        train, test = folds != f, folds == f
        g = fit_field(field_, pts[train], nrm[train], zero, s, cfg, obs.off_map)
        _, sec = measure(field_, g.apply(pts[test]), nrm[test])
        offsets.append(sec.offset_m[sec.valid])
    return residual_of(np.concatenate(offsets))


@dataclass(frozen=True)
class _Points:
    """OSM points on the HD map (N, 2) after the similarity, their normals, and the points off it (K, 2)."""

    points: F64
    normals: F64
    off_map: F64


@dataclass(frozen=True)
class LocalFit:
    """The local correction's record and the field to apply (None when it was not accepted)."""

    record: LocalCorrection
    field: GridField | None


def skipped(reason: str, cfg: LocalConfig) -> LocalFit:
    """The record of a local correction that was not attempted, and why."""
    empty = ResidualStats(None, None, 0)
    grid = LocalGrid(0.0, 0.0, cfg.cell_sizes_m[0], 0, 0, (), ())
    rec = LocalCorrection(
        MODEL, False, reason, grid, cfg.smoothness[0], OFF_MAP_WEIGHT, cfg.iterations, cfg.huber_m,
        0.0, 0.0, empty, empty, cfg.holdout_piece_m, empty, empty, (), LocalCells(),
    )  # fmt: skip
    return LocalFit(rec, None)


def fit_local(field_: CentreField, samples: Samples, similarity: Similarity, cfg: LocalConfig) -> LocalFit:
    """Choose (cell, smoothness) on held-out points, fit the field on all points, decide to apply it."""
    pts_all = similarity.apply(samples.points)
    nrm_all = similarity.rotate(samples.normals)
    before, sec0 = measure(field_, pts_all, nrm_all)
    if before.n < cfg.min_points:
        return skipped(f"only {before.n} measured OSM points (need {cfg.min_points})", cfg)
    on = sec0.reached
    obs = _Points(pts_all[on], nrm_all[on], pts_all[~on])
    pts, nrm = obs.points, obs.normals
    folds = holdout_folds(samples.subset(on), cfg.holdout_piece_m)
    candidates = tuple(
        LocalCandidate(c, s, _held_out(field_, obs, folds, c, s, cfg).stats())
        for c in cfg.cell_sizes_m
        for s in cfg.smoothness
    )
    best = min(candidates, key=lambda c: math.inf if c.held_out_m.median is None else c.held_out_m.median)
    zero = GridField.zeros(pts, best.cell_m)
    grid = fit_field(field_, pts, nrm, zero, best.smoothness, cfg, obs.off_map).rounded()
    # measured as the pipeline measures the skeleton: every OSM point, with the field
    after, sec1 = measure(field_, grid.apply(pts_all), nrm_all)
    both = sec0.valid & sec1.valid
    shift = np.linalg.norm(grid.displacement(pts_all[sec1.valid]), axis=1)
    everywhere = np.linalg.norm(grid.displacement(np.vstack([pts, obs.off_map])), axis=1)
    max_shift = float(everywhere.max())
    held = best.held_out_m
    accepted, reason = _verdict(held.median, before.median, max_shift, cfg.max_shift_m)
    rec = LocalCorrection(
        model=MODEL,
        accepted=accepted,
        reason=reason,
        grid=grid.to_record(),
        smoothness=best.smoothness,
        off_map_weight=OFF_MAP_WEIGHT,
        iterations=cfg.iterations,
        huber_m=cfg.huber_m,
        max_shift_m=round(max_shift, 3),
        median_shift_m=round(float(np.median(shift)), 3) if shift.size else 0.0,
        residual_before_m=before.stats(),
        residual_after_m=after.stats(),
        holdout_piece_m=cfg.holdout_piece_m,
        held_out_city_wide_m=before.stats(),
        held_out_local_m=held,
        candidates=candidates,
        cells=cell_stats(grid, pts_all[both], sec0.offset_m[both], sec1.offset_m[both]),
    )
    return LocalFit(rec, grid if rec.accepted else None)


def _verdict(held: float | None, city_wide: float, max_shift: float, bound: float) -> tuple[bool, str]:
    """Whether the field is applied, and why (not)."""
    alone = "the city-wide fit alone is applied"
    if held is None:
        return False, f"no candidate could be measured on held-out points; {alone}"
    if max_shift > bound:
        return False, f"field shifts OSM by up to {max_shift:.1f} m > {bound} m; {alone}"
    if not held < ACCEPT_FRACTION * city_wide:
        gain = 100 * (1 - ACCEPT_FRACTION)
        return False, (
            f"field does not improve the held-out residual by {gain:.0f} % (median {held:.3f} m vs the "
            f"city-wide {city_wide:.3f} m); {alone}"
        )
    return True, f"held-out median residual {city_wide:.3f} m (city-wide) -> {held:.3f} m (local)"


def cell_stats(grid: GridField, pts: F64, before_m: F64, after_m: F64) -> LocalCells:
    """Per cell holding some of ``pts`` (N, 2): count, |d| at its centre, median |offset| before / after."""
    ny, nx = grid.shape
    if len(pts) == 0 or min(ny, nx) < 2:
        return LocalCells()
    c = np.clip(np.floor((pts[:, 0] - grid.x0_m) / grid.cell_m), 0, nx - 2).astype(np.int64)
    r = np.clip(np.floor((pts[:, 1] - grid.y0_m) / grid.cell_m), 0, ny - 2).astype(np.int64)
    key = r * nx + c
    cells, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    rows, cols = cells // nx, cells % nx
    centres = np.column_stack(
        [grid.x0_m + (cols + 0.5) * grid.cell_m, grid.y0_m + (rows + 0.5) * grid.cell_m]
    )
    shift = np.linalg.norm(grid.displacement(centres), axis=1)
    order = np.argsort(inverse, kind="stable")
    split = np.cumsum(counts)[:-1]
    med_b = [float(np.median(np.abs(g))) for g in np.split(before_m[order], split)]
    med_a = [float(np.median(np.abs(g))) for g in np.split(after_m[order], split)]
    return LocalCells(
        tuple(int(v) for v in rows),
        tuple(int(v) for v in cols),
        tuple(int(v) for v in counts),
        tuple(round(float(v), 3) for v in shift),
        tuple(round(v, 3) for v in med_b),
        tuple(round(v, 3) for v in med_a),
    )

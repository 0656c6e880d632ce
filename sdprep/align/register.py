"""Registration of OSM centrelines to the HD road surface: residuals, coarse search, robust refinement.

The correction is a similarity about the map frame's origin (docs/contract.md section 5):
p' = scale * R(yaw) * p + (dx_m, dy_m). Its objective is the offset of each OSM point from the
centre of the road surface across it (``CentreField.cross_sections``): zero at the true alignment
on roads of any width, robust to OSM roads the HD map lacks (no section: ignored) and to HD roads
OSM lacks (never queried). A coarse grid search over translation and yaw on the surface depth
finds the basin; Gauss-Newton on the point-to-centre offsets with Huber weights converges in it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray

from sdprep.align.config import Bounds
from sdprep.align.surface import CentreField, CrossSections
from sdprep.frames.poses import rotation_2d
from sdprep.frames.similarity import Similarity
from sdprep.records import ResidualStats

F64 = NDArray[np.float64]


IDENTITY = Similarity()


@dataclass(frozen=True)
class Residual:
    """Distance of OSM centreline points to the centre of the road surface: median, p90 (m), n."""

    median: float
    p90: float
    n: int

    def stats(self) -> ResidualStats:
        """As the alignment record stores it (median and p90 None when nothing was measured)."""
        if self.n == 0 or not math.isfinite(self.median):
            return ResidualStats(None, None, 0)
        return ResidualStats(self.median, self.p90, self.n)


@dataclass(frozen=True)
class Samples:
    """Points along the OSM centrelines (N, 2) with unit normals (N, 2), map frame.

    ``part`` (N,): which line part (of the geometries' parts, in order) each point lies on;
    ``along_m`` (N,): its distance along that part. The local correction holds out pieces of parts.
    """

    points: F64
    normals: F64
    part: NDArray[np.int64] = dataclasses.field(default_factory=lambda: np.zeros(0, np.int64))
    along_m: F64 = dataclasses.field(default_factory=lambda: np.zeros(0))

    def subset(self, mask: NDArray[np.bool_]) -> Samples:
        """The samples where ``mask`` (N,) is True."""
        return Samples(self.points[mask], self.normals[mask], self.part[mask], self.along_m[mask])


def sample_lines(geometry: NDArray[np.object_], spacing_m: float = 2.0) -> Samples:
    """Points every ``spacing_m`` along each (multi)line, with the unit normal of the line there."""
    parts = shapely.get_parts(np.asarray(geometry, dtype=object))
    parts = parts[shapely.length(parts) > spacing_m]
    if len(parts) == 0:
        return Samples(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, np.int64), np.zeros(0))
    lengths = shapely.length(parts)
    counts = np.maximum(1, np.floor(lengths / spacing_m).astype(int))
    owner = np.repeat(np.arange(len(parts)), counts)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    offsets = (np.arange(counts.sum()) - np.repeat(start, counts) + 0.5) * spacing_m
    offsets = np.minimum(offsets, np.repeat(lengths, counts))
    geoms = parts[owner]
    pts = shapely.get_coordinates(shapely.line_interpolate_point(geoms, offsets))
    ahead = shapely.get_coordinates(shapely.line_interpolate_point(geoms, offsets + 0.5))
    behind = shapely.get_coordinates(shapely.line_interpolate_point(geoms, np.maximum(offsets - 0.5, 0.0)))
    tangent = ahead - behind
    norm = np.linalg.norm(tangent, axis=1, keepdims=True)
    keep = norm[:, 0] > 1e-6
    tangent = tangent[keep] / norm[keep]
    normals = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    return Samples(pts[keep], normals, owner[keep].astype(np.int64), offsets[keep])


def residual(
    field: CentreField, samples: Samples, transform: Similarity = IDENTITY, search_m: float = 30.0
) -> tuple[Residual, NDArray[np.float64], NDArray[np.bool_]]:
    """Residual statistics of ``samples`` moved by ``transform``, plus per-point offsets and validity."""
    res, sec = measure(field, transform.apply(samples.points), transform.rotate(samples.normals), search_m)
    return res, sec.offset_m, sec.valid


def measure(
    field: CentreField, points: F64, normals: F64, search_m: float = 30.0
) -> tuple[Residual, CrossSections]:
    """Residual statistics of OSM ``points`` (N, 2) with unit ``normals`` (N, 2), and their cross-sections."""
    sec = field.cross_sections(points, normals, search_m=search_m)
    return residual_of(sec.offset_m[sec.valid]), sec


def residual_of(offsets_m: F64) -> Residual:
    """Median, p90 and n of the absolute ``offsets_m`` (nan, nan, 0 when there are none)."""
    d = np.abs(offsets_m)
    if d.size == 0:
        return Residual(float("nan"), float("nan"), 0)
    return Residual(float(np.median(d)), float(np.percentile(d, 90)), int(d.size))


def coarse_search(
    field: CentreField,
    samples: Samples,
    bounds: Bounds,
    max_points: int = 3000,
    step_m: float = 1.0,
    yaw_step_deg: float = 0.25,
) -> Similarity:
    """Best (shift, yaw) on a grid, rotating about the points' centroid, by mean surface depth.

    Depth inside the surface peaks at the centre of every carriageway, so its mean over the OSM
    points is largest at the alignment that puts them on the centres. The shift range covers the
    bound on |t| plus what a yaw about the far-away map origin can displace.
    """
    rng = np.random.default_rng(0)
    pts = samples.points
    if len(pts) > max_points:
        pts = pts[rng.choice(len(pts), max_points, replace=False)]
    centre = pts.mean(axis=0)
    reach = bounds.max_shift_m
    shifts = np.arange(-reach, reach + 1e-9, step_m)
    sx, sy = np.meshgrid(shifts, shifts)
    grid = np.column_stack([sx.ravel(), sy.ravel()])
    best = (-1.0, IDENTITY)
    for yaw_deg in np.arange(-bounds.max_yaw_deg, bounds.max_yaw_deg + 1e-9, yaw_step_deg):
        yaw = math.radians(yaw_deg)
        rotated = (pts - centre) @ rotation_2d(yaw).T + centre
        # also the shift a yaw about the map origin implies, so the grid is centred on the identity in t
        base = Similarity.about_radians(centre, yaw)
        offset = -np.array([base.dx_m, base.dy_m])
        cand = grid + offset
        depth = field.depth_at(rotated[None, :, :] + cand[:, None, :])
        score = np.minimum(depth, 6.0).mean(axis=1)
        k = int(np.argmax(score))
        if score[k] > best[0]:
            best = (
                float(score[k]),
                Similarity.about_radians(centre, yaw, 1.0, float(cand[k, 0]), float(cand[k, 1])),
            )
    return best[1]


def refine(
    field: CentreField,
    samples: Samples,
    start: Similarity,
    estimate_scale: bool = True,
    iterations: int = 60,
    huber_m: float = 0.5,
) -> Similarity:
    """Gauss-Newton on the point-to-centre offsets with Huber weights, from ``start``."""
    sim = start
    centre = samples.points.mean(axis=0)
    trim = 6.0
    for it in range(iterations):
        q = sim.apply(samples.points)
        n = sim.rotate(samples.normals)
        sec = field.cross_sections(q, n)
        ok = sec.valid & (np.abs(sec.offset_m) < trim)
        if ok.sum() < 20:
            break
        r = sec.offset_m[ok]
        qc = q[ok] - sim.apply(centre[None, :])[0]
        nn = n[ok]
        # offset of the centre along n after an increment (d, dtheta, ds) about the current centroid:
        # r - n . (d + dtheta J qc + ds qc)
        jq = np.column_stack([-qc[:, 1], qc[:, 0]])
        cols = [nn[:, 0], nn[:, 1], np.sum(nn * jq, axis=1)]
        if estimate_scale:
            cols.append(np.sum(nn * qc, axis=1))
        a = np.column_stack(cols)
        w = huber_m / np.maximum(np.abs(r), huber_m)
        sw = np.sqrt(w)
        col_scale = np.maximum(np.abs(a).max(axis=0), 1e-9)
        x, *_ = np.linalg.lstsq((a * sw[:, None]) / col_scale, r * sw, rcond=None)
        x = x / col_scale
        d, dtheta = x[:2], float(x[2])
        ds = float(x[3]) if estimate_scale else 0.0
        c_now = sim.apply(centre[None, :])[0]
        step = Similarity.about_radians(c_now, dtheta, 1.0 + ds, float(d[0]), float(d[1]))
        sim = step.compose(sim)
        trim = max(1.5, min(trim, 4.0 * float(np.median(np.abs(r))) + 1.0))
        if np.hypot(*d) < 1e-5 and abs(dtheta) < 1e-8 and abs(ds) < 1e-8 and it > 2:
            break
    return sim

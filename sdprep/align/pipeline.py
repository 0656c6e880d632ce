"""``sdprep align``: import an OSM extract, place it in a city's map frame, refine, measure, write.

With ``refine`` the city-wide similarity is fitted (:mod:`sdprep.align.register`) and, with
``correction="local"`` (the default), a smooth displacement field on top of it (:mod:`sdprep.align.local`).

Outputs, under the align folder ``OUT``:
- ``OUT/skeleton/<city>.parquet``: the aligned road skeleton (:mod:`sdprep.align.skeleton`), every
  applied correction included;
- ``OUT/alignment/<city>.json``: the alignment record (schema ``schemas/alignment.schema.json``),
  written last, so that its presence means the city is complete.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from numpy.typing import NDArray

from sdprep import __version__
from sdprep.align.config import AlignConfig, Bounds
from sdprep.align.divider import DIVIDER_REACH_M, divider_offsets, divider_stats
from sdprep.align.local import GridField, LocalFit, fit_local, skipped
from sdprep.align.register import (
    IDENTITY,
    Residual,
    Samples,
    coarse_search,
    measure,
    refine,
    residual,
    sample_lines,
)
from sdprep.align.skeleton import write_skeleton
from sdprep.align.surface import CentreField
from sdprep.atomic import sha256_of, write_json_atomic
from sdprep.core.surface import RoadSurface
from sdprep.datasets import get_adapter
from sdprep.errors import AlignmentError
from sdprep.frames.cities import City
from sdprep.frames.projection import CityProjection, projection_for
from sdprep.frames.similarity import Similarity
from sdprep.osm.reader import ImportStats, RoadWays, read_road_ways
from sdprep.records import (
    AlignmentRecord,
    Coverage,
    DividerOffsets,
    ImportCounts,
    LocalCorrection,
    RefineState,
    ResidualStats,
)

MIN_POINTS_ON_MAP = 30


@dataclass
class AlignResult:
    """The record written and where the outputs are."""

    record: AlignmentRecord
    record_path: Path
    skeleton_path: Path
    stats: ImportStats

    def summary_lines(self) -> list[str]:
        """The one-screen summary ``sdprep align`` prints."""
        r = self.record
        ref = r.refinement
        lines = [
            f"city {r.city} ({r.dataset}), method {r.method}, k = {r.projection_k:.5f}",
            f"OSM {Path(r.osm_file).name} (sha256 {r.osm_sha256[:12]}...)",
        ]
        lines += self.stats.summary_lines()
        if r.refine.requested:
            verdict = "accepted" if r.refine.accepted else "REJECTED"
            lines.append(f"refinement {verdict}: {r.refine.reason}")
        lines.append(
            f"refinement dx {ref.dx_m:+.3f} m, dy {ref.dy_m:+.3f} m, yaw {ref.yaw_deg:+.4f} deg, "
            f"scale {ref.scale:.6f}"
        )
        if r.local is not None:
            lines += _local_lines(r.local)
        for res, label in ((r.residual_before_m, "before"), (r.residual_after_m, "after ")):
            lines.append(f"residual {label}: {_fmt_res(res)}")
        if r.coverage is not None:
            c = r.coverage
            lines.append(
                f"OSM road points {c.osm_points}: {c.on_hd_map} on the HD map, {c.outside_hd_map} outside it "
                "(not measured)"
            )
        if r.divider_offset_m is not None:
            lines.append(divider_line(r.divider_offset_m))
        lines += [f"WARNING: {w}" for w in r.warnings]
        lines.append(f"wrote {self.skeleton_path} and {self.record_path}")
        return lines


def divider_line(d: DividerOffsets) -> str:
    """One line: the two-way OSM centrelines' distance to the HD road divider, projected and aligned."""
    return (
        f"two-way OSM centrelines to the HD road divider (within {d.reach_m:g} m): "
        f"as projected {_fmt_res(d.before)}; aligned {_fmt_res(d.after)}"
    )


def _fmt_res(res: ResidualStats) -> str:
    med = "n/a" if res.median is None else f"{res.median:.3f} m"
    p90 = "n/a" if res.p90 is None else f"{res.p90:.3f} m"
    return f"median {med}, p90 {p90}, n {res.n}"


def _fmt_m(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f} m"


def _local_lines(loc: LocalCorrection) -> list[str]:
    """The summary's lines on the local correction."""
    verdict = "applied" if loc.accepted else "NOT applied"
    lines = [f"local correction ({loc.model}) {verdict}: {loc.reason}"]
    if loc.grid.nx == 0:
        return lines
    g = loc.grid
    lines += [
        f"local field: cell {g.cell_m:.0f} m, smoothness {loc.smoothness:g}, {g.nx} x {g.ny} control points; "
        f"shift max {loc.max_shift_m:.2f} m, median {loc.median_shift_m:.2f} m",
        f"local residual median {_fmt_m(loc.residual_before_m.median)} (city-wide) -> "
        f"{_fmt_m(loc.residual_after_m.median)} (local, fitted); held-out "
        f"{_fmt_m(loc.held_out_city_wide_m.median)} -> {_fmt_m(loc.held_out_local_m.median)}",
    ]
    return lines


def lonlat_box(
    projection: CityProjection, box_m: tuple[float, float, float, float]
) -> tuple[float, float, float, float]:
    """WGS84 bbox (lon_min, lat_min, lon_max, lat_max) of a map-frame box (edges sampled)."""
    x0, y0, x1, y1 = box_m
    t = np.linspace(0.0, 1.0, 21)
    edge = np.vstack(
        [
            np.column_stack([x0 + t * (x1 - x0), np.full_like(t, y0)]),
            np.column_stack([x0 + t * (x1 - x0), np.full_like(t, y1)]),
            np.column_stack([np.full_like(t, x0), y0 + t * (y1 - y0)]),
            np.column_stack([np.full_like(t, x1), y0 + t * (y1 - y0)]),
        ]
    )
    lat, lon = projection.map_to_wgs84(edge)
    return float(lon.min()), float(lat.min()), float(lon.max()), float(lat.max())


def to_map_frame(geometry: NDArray[np.object_], projection: CityProjection) -> NDArray[np.object_]:
    """Shapely geometries in lon/lat -> map frame, vectorised."""
    return np.asarray(
        shapely.transform(geometry, lambda ll: projection.wgs84_to_map(ll[:, 1], ll[:, 0])), dtype=object
    )


def _fmt_box(box: tuple[float, float, float, float]) -> str:
    return f"lat {box[1]:.4f}..{box[3]:.4f}, lon {box[0]:.4f}..{box[2]:.4f}"


@dataclass(frozen=True)
class _Placed:
    """OSM road ways of a city in its map frame, and the HD surface they are measured against."""

    city: City
    method: str
    projection: CityProjection
    surface: RoadSurface
    ways: RoadWays
    stats: ImportStats
    geometry: NDArray[np.object_]
    field: CentreField


def _place(cfg: AlignConfig) -> _Placed:
    """Import the OSM ways of the city's box, project them and build the centre field of the overlap."""
    adapter = get_adapter(cfg.dataset)
    city = adapter.city(cfg.city)
    method = adapter.projection_method(cfg.method)
    projection = projection_for(city, cfg.method)
    surface = adapter.road_surface(cfg.dataroot, city.name)
    bbox = lonlat_box(projection, adapter.map_box(city, surface, cfg.margin_m))
    ways, stats = read_road_ways(cfg.osm, bbox)
    if stats.kept == 0:
        covers = (
            "no road ways"
            if stats.roads_lonlat_bbox is None
            else f"road ways in {_fmt_box(stats.roads_lonlat_bbox)}"
        )
        raise AlignmentError(
            f"OSM extract {Path(cfg.osm).name} has {covers} but {city.name} needs {_fmt_box(bbox)}: "
            f"export an extract of that bbox (sdprep osm-bbox --dataset {cfg.dataset} --city {city.name})"
        )
    geometry = to_map_frame(ways.geometry, projection)
    osm_bounds = shapely.total_bounds(geometry)
    sb = surface.bounds
    window = (
        max(sb[0], osm_bounds[0]) - 60.0,
        max(sb[1], osm_bounds[1]) - 60.0,
        min(sb[2], osm_bounds[2]) + 60.0,
        min(sb[3], osm_bounds[3]) + 60.0,
    )
    if window[0] >= window[2] or window[1] >= window[3]:
        raise AlignmentError(
            f"the OSM roads ({_fmt_box(stats.roads_lonlat_bbox or bbox)}) and the HD map of {city.name} "
            f"({surface.source}) do not overlap: check --city and the extract"
        )
    return _Placed(city, method, projection, surface, ways, stats, geometry, CentreField(surface, window))


def align_city(cfg: AlignConfig) -> AlignResult:
    """Run the whole align stage for one city (see the module docstring for the outputs)."""
    placed = _place(cfg)
    city = placed.city
    samples = sample_lines(placed.geometry, cfg.spacing_m)
    before, _, _ = residual(placed.field, samples)
    state = RefineState(cfg.refine, False, "")
    correction = IDENTITY
    if cfg.refine:
        correction, state = _refine(placed.field, samples, before, cfg.bounds)
    local = _local(cfg, placed.field, samples, correction, state) if cfg.refine else None
    grid = None if local is None else local.field
    after, coverage = _measure(placed.field, samples, correction, grid)
    skeleton_rel = Path("skeleton") / f"{city.name}.parquet"
    meta = {
        "city": city.name,
        "dataset": cfg.dataset,
        "frame": f"{cfg.dataset} map frame of {city.name}, metres",
        "method": placed.method,
        "refinement": correction.to_dict(),
        "sdprep_version": __version__,
    }
    geometry = correction.apply_to_geometry(placed.geometry)
    if local is not None:
        meta["local"] = {"model": local.record.model, "accepted": local.record.accepted}
        if grid is not None:
            geometry = grid.apply_to_geometry(geometry, cfg.local.max_segment_m)
    write_skeleton(cfg.out / skeleton_rel, placed.ways, geometry, meta)
    divider = _divider_offsets(cfg, placed, geometry)
    record = AlignmentRecord(
        city=city.name,
        dataset=cfg.dataset,
        method=placed.method,
        origin_lat=city.origin_lat,
        origin_lon=city.origin_lon,
        projection_k=float(placed.projection.scale),
        refinement=correction,
        refine=state,
        residual_before_m=before.stats(),
        residual_after_m=after.stats(),
        osm_file=str(Path(cfg.osm).resolve()),
        osm_sha256=sha256_of(Path(cfg.osm)),
        hd_map=placed.surface.source,
        skeleton=str(skeleton_rel),
        import_counts=_import_counts(placed.stats),
        warnings=tuple(_warnings(cfg, after, coverage, cfg.refine)),
        created=dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        sdprep_version=__version__,
        coverage=coverage,
        local=None if local is None else local.record,
        divider_offset_m=divider,
    )
    record_path = cfg.out / "alignment" / f"{city.name}.json"
    write_json_atomic(record_path, record.to_dict())  # validated by to_dict
    return AlignResult(record, record_path, cfg.out / skeleton_rel, placed.stats)


def _divider_offsets(
    cfg: AlignConfig, placed: _Placed, aligned: NDArray[np.object_]
) -> DividerOffsets | None:
    """Two-way OSM centrelines to the HD road dividers, as projected and aligned (None: no dividers)."""
    dividers = get_adapter(cfg.dataset).road_dividers(cfg.dataroot, placed.city.name)
    if not dividers:
        return None
    oneway = placed.ways.oneway

    def stats(geometry: NDArray[np.object_]) -> ResidualStats:
        return divider_stats(divider_offsets(geometry, oneway, dividers, placed.field, cfg.spacing_m))

    return DividerOffsets(stats(placed.geometry), stats(aligned), DIVIDER_REACH_M)


def _import_counts(stats: ImportStats) -> ImportCounts:
    return ImportCounts(stats.ways_read, stats.kept, dict(stats.dropped), stats.kept_with_missing_nodes)


def _local(
    cfg: AlignConfig, field_: CentreField, samples: Samples, correction: Similarity, state: RefineState
) -> LocalFit | None:
    """The local correction on top of the city-wide one (None: not asked for).

    A city-wide fit rejected for leaving the bounds means OSM and the HD map disagree grossly: no
    field then. One rejected for not improving the residual leaves OSM as projected, which the field
    starts from.
    """
    if cfg.correction != "local":
        return None
    if state.estimate is not None and cfg.bounds.violation(state.estimate) is not None:
        return skipped("the city-wide refinement left the bounds, so no local field is fitted", cfg.local)
    return fit_local(field_, samples, correction, cfg.local)


def _measure(
    field_: CentreField, samples: Samples, correction: Similarity, grid: GridField | None
) -> tuple[Residual, Coverage]:
    """Residual of the OSM points with every applied correction, and how many lie on the HD map."""
    points = correction.apply(samples.points)
    if grid is not None:
        points = grid.apply(points)
    res, sec = measure(field_, points, correction.rotate(samples.normals))
    on = int(sec.reached.sum())
    return res, Coverage(len(points), on, len(points) - on)


def _refine(
    field_: CentreField, samples: Samples, before: Residual, bounds: Bounds
) -> tuple[Similarity, RefineState]:
    start = coarse_search(field_, samples, bounds)
    start_res, _, _ = residual(field_, samples, start)
    if max(before.n, start_res.n) < MIN_POINTS_ON_MAP:
        near = max(before.n, start_res.n)
        raise AlignmentError(
            f"--refine: only {near} OSM road points lie within {bounds.max_shift_m:.0f} m of an HD road "
            f"surface (need {MIN_POINTS_ON_MAP}): the extract and the HD map do not describe the same streets"
        )
    estimate = refine(field_, samples, start)
    est_res, _, _ = residual(field_, samples, estimate)
    violation = bounds.violation(estimate)
    if violation is not None:
        reason = f"fit outside the bounds ({violation}); OSM left as the projection placed it"
        return IDENTITY, RefineState(True, False, reason, estimate)
    if before.n and not est_res.median < before.median:
        reason = (
            f"fit does not improve the residual (median {est_res.median:.3f} m vs "
            f"{before.median:.3f} m); OSM left as the projection placed it"
        )
        return IDENTITY, RefineState(True, False, reason, estimate)
    reason = f"within bounds, median residual {before.median:.3f} m -> {est_res.median:.3f} m"
    return estimate, RefineState(True, True, reason, estimate)


def _warnings(cfg: AlignConfig, after: Residual, coverage: Coverage, refined: bool) -> list[str]:
    out = []
    if after.n and after.median > cfg.warn_residual_m:
        hint = "" if refined else "; try --refine"
        out.append(
            f"residual median {after.median:.2f} m exceeds {cfg.warn_residual_m} m: OSM does not sit on the "
            f"HD roads' centres{hint}"
        )
    # OSM points outside the HD map are expected (real extracts are larger than the map): only the
    # points on it count
    if coverage.on_hd_map and after.n < 0.2 * coverage.on_hd_map:
        out.append(
            f"only {after.n} of the {coverage.on_hd_map} OSM road points on the HD map lie on the HD map's "
            "roads (measurable cross-sections)"
        )
    return out

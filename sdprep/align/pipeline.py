"""``sdprep align``: import an OSM extract, place it in a city's map frame, refine, measure, write.

Outputs, under the align folder ``OUT``:
- ``OUT/skeleton/<city>.parquet``: the aligned road skeleton (:mod:`sdprep.align.skeleton`);
- ``OUT/alignment/<city>.json``: the alignment record (schema ``schemas/alignment.schema.json``),
  written last, so that its presence means the city is complete.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray

from sdprep import __version__
from sdprep.align.register import (
    IDENTITY,
    Bounds,
    Residual,
    coarse_search,
    refine,
    residual,
    sample_lines,
)
from sdprep.align.skeleton import write_skeleton
from sdprep.align.surface import CentreField, RoadSurface, av2_surface, nuscenes_surface
from sdprep.atomic import write_json_atomic
from sdprep.errors import AlignmentError, ConfigError
from sdprep.frames.cities import Av2City, City, NuScenesCity, get_city
from sdprep.frames.projection import METHODS, CityProjection, Method, projection_for
from sdprep.frames.similarity import Similarity
from sdprep.osm.reader import ImportStats, read_road_ways, sha256_of
from sdprep.schema import validate

MIN_POINTS_ON_MAP = 30


@dataclass(frozen=True)
class AlignConfig:
    """One ``sdprep align`` run. ``margin_m``: how far beyond the map OSM ways are kept."""

    dataset: str
    city: str
    dataroot: Path
    osm: Path
    out: Path
    method: Method = "mercator"
    refine: bool = False
    bounds: Bounds = field(default_factory=Bounds)
    margin_m: float = 300.0
    spacing_m: float = 2.0
    warn_residual_m: float = 1.0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f"unknown method {self.method!r}; known: {', '.join(METHODS)}")
        if self.margin_m < 0 or self.spacing_m <= 0:
            raise ConfigError("margin_m must be >= 0 and spacing_m > 0")


@dataclass
class AlignResult:
    """The record written and where the outputs are."""

    record: dict[str, Any]
    record_path: Path
    skeleton_path: Path
    stats: ImportStats

    def summary_lines(self) -> list[str]:
        """The one-screen summary ``sdprep align`` prints."""
        r = self.record
        ref = r["refinement"]
        lines = [
            f"city {r['city']} ({r['dataset']}), method {r['method']}, k = {r['scale']:.5f}",
            f"OSM {Path(r['osm']['file']).name} (sha256 {r['osm']['sha256'][:12]}...)",
        ]
        lines += self.stats.summary_lines()
        state = r["refine"]
        if state["requested"]:
            verdict = "accepted" if state["accepted"] else "REJECTED"
            lines.append(f"refinement {verdict}: {state['reason']}")
        lines.append(
            f"refinement dx {ref['dx_m']:+.3f} m, dy {ref['dy_m']:+.3f} m, yaw {ref['yaw_deg']:+.4f} deg, "
            f"scale {ref['scale']:.6f}"
        )
        for key, label in (("residual_before_m", "before"), ("residual_after_m", "after ")):
            res = r[key]
            med = "n/a" if res["median"] is None else f"{res['median']:.3f} m"
            p90 = "n/a" if res["p90"] is None else f"{res['p90']:.3f} m"
            lines.append(f"residual {label}: median {med}, p90 {p90}, n {res['n']}")
        lines += [f"WARNING: {w}" for w in r["warnings"]]
        lines.append(f"wrote {self.skeleton_path} and {self.record_path}")
        return lines


def region_of(city: City, surface: RoadSurface, margin_m: float) -> tuple[float, float, float, float]:
    """The map-frame box whose OSM ways are kept: the nuScenes canvas (av2: the HD map) plus a margin."""
    if isinstance(city, NuScenesCity):
        x0, y0, x1, y1 = 0.0, 0.0, city.extent_m[0], city.extent_m[1]
    else:
        x0, y0, x1, y1 = surface.bounds
    return x0 - margin_m, y0 - margin_m, x1 + margin_m, y1 + margin_m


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


def _residual_dict(res: Residual) -> dict[str, Any]:
    if res.n == 0 or not math.isfinite(res.median):
        return {"median": None, "p90": None, "n": 0}
    return res.to_dict()


def load_surface(city: City, dataroot: Path) -> RoadSurface:
    """The HD road surface of ``city`` from ``dataroot``, through the dataset's own API."""
    if isinstance(city, NuScenesCity):
        return nuscenes_surface(dataroot, city.name)
    return av2_surface(dataroot, city.name)


def align_city(cfg: AlignConfig) -> AlignResult:
    """Run the whole align stage for one city (see the module docstring for the outputs)."""
    city = get_city(cfg.dataset, cfg.city)
    if isinstance(city, Av2City) and cfg.method != "mercator":
        raise ConfigError("av2 cities use UTM (av2.geometry.utm); --method applies to nuScenes only")
    method = "utm" if isinstance(city, Av2City) else cfg.method
    projection = projection_for(city, cfg.method)
    surface = load_surface(city, cfg.dataroot)
    region = region_of(city, surface, cfg.margin_m)
    bbox = lonlat_box(projection, region)
    ways, stats = read_road_ways(cfg.osm, bbox)
    if stats.kept == 0:
        covers = (
            "no road ways"
            if stats.roads_lonlat_bbox is None
            else f"road ways in {_fmt_box(stats.roads_lonlat_bbox)}"
        )
        raise AlignmentError(
            f"OSM extract {Path(cfg.osm).name} has {covers} but {city.name} needs {_fmt_box(bbox)}: "
            f"export an extract of that bbox (sdprep osm-bbox --dataset {city.dataset} --city {city.name})"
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
    field_ = CentreField(surface, window)
    samples = sample_lines(geometry, cfg.spacing_m)
    before, _, _ = residual(field_, samples)
    state: dict[str, Any] = {"requested": cfg.refine, "accepted": False, "reason": "", "estimate": None}
    correction = IDENTITY
    if cfg.refine:
        correction, state = _refine(field_, samples, before, cfg.bounds)
    after, _, _ = residual(field_, samples, correction)
    warnings = _warnings(cfg, before, after, len(samples.points), cfg.refine)

    skeleton_rel = Path("skeleton") / f"{city.name}.parquet"
    meta = {
        "city": city.name,
        "dataset": city.dataset,
        "frame": f"{city.dataset} map frame of {city.name}, metres",
        "method": method,
        "refinement": correction.to_dict(),
        "sdprep_version": __version__,
    }
    write_skeleton(cfg.out / skeleton_rel, ways, correction.apply_to_geometry(geometry), meta)
    record = {
        "schema_version": 1,
        "sdprep_version": __version__,
        "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "city": city.name,
        "dataset": city.dataset,
        "method": method,
        "origin_lat": city.origin_lat,
        "origin_lon": city.origin_lon,
        "scale": float(projection.scale),
        "refinement": correction.to_dict(),
        "refine": state,
        "residual_before_m": _residual_dict(before),
        "residual_after_m": _residual_dict(after),
        "osm": {"file": str(Path(cfg.osm).resolve()), "sha256": sha256_of(Path(cfg.osm))},
        "hd_map": surface.source,
        "skeleton": str(skeleton_rel),
        "import": {
            "ways_read": stats.ways_read,
            "ways_kept": stats.kept,
            "dropped": dict(stats.dropped),
            "kept_with_missing_nodes": stats.kept_with_missing_nodes,
        },
        "warnings": warnings,
    }
    validate("alignment", record, source="alignment record")
    record_path = cfg.out / "alignment" / f"{city.name}.json"
    write_json_atomic(record_path, record)
    return AlignResult(record, record_path, cfg.out / skeleton_rel, stats)


def _refine(
    field_: CentreField, samples: Any, before: Residual, bounds: Bounds
) -> tuple[Similarity, dict[str, Any]]:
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
    state: dict[str, Any] = {
        "requested": True,
        "accepted": False,
        "reason": "",
        "estimate": estimate.to_dict(),
    }
    violation = bounds.violation(estimate)
    if violation is not None:
        state["reason"] = f"fit outside the bounds ({violation}); OSM left as the projection placed it"
        return IDENTITY, state
    if before.n and not est_res.median < before.median:
        state["reason"] = (
            f"fit does not improve the residual (median {est_res.median:.3f} m vs "
            f"{before.median:.3f} m); OSM left as the projection placed it"
        )
        return IDENTITY, state
    state["accepted"] = True
    state["reason"] = f"within bounds, median residual {before.median:.3f} m -> {est_res.median:.3f} m"
    return estimate, state


def _warnings(cfg: AlignConfig, before: Residual, after: Residual, n_points: int, refined: bool) -> list[str]:
    out = []
    if after.n and after.median > cfg.warn_residual_m:
        hint = "" if refined else "; try --refine"
        out.append(
            f"residual median {after.median:.2f} m exceeds {cfg.warn_residual_m} m: OSM does not sit on the "
            f"HD roads' centres{hint}"
        )
    if n_points and after.n < 0.2 * n_points:
        out.append(f"only {after.n} of {n_points} OSM road points lie on the HD map's roads")
    return out

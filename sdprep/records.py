"""The typed records that pass between stages: the alignment record and the store manifest.

``sdprep align`` writes an :class:`AlignmentRecord` per city (``OUT/alignment/<city>.json``, schema
``schemas/alignment.schema.json``); ``sdprep rasterize`` copies the records of the cities it used into
the :class:`StoreManifest` (the store's root attribute ``sdprep``, schema ``schemas/store.schema.json``),
which every reader of a store gets from :func:`sdprep.store.open_store`. Both are frozen: parse once
with ``from_dict`` (which validates against the schema and names the field, what was expected and what
was found), pass the object around, write with ``to_dict`` (same keys, same order, so the files do
not change by a byte). The file formats are described in docs/contract.md, sections 5 and 6.

The alignment record holds two scales that must not be confused:
- ``projection_k`` (JSON ``scale``): the factor k = 1/cos(lat0) divided out of EPSG:3857 metres by the
  projection method (1.35282 in Boston, 1 for utm), a property of the method and the city;
- ``refinement.scale``: the scale of the similarity that ``--refine`` fitted on top (about 1 +- 1 %),
  a measurement of how OSM and the HD map disagree.

``refinement`` is always that city-wide similarity; the local correction fitted on top of it (a
smooth displacement field, docs/align.md) is :class:`LocalCorrection` under its own key, ``local``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sdprep.frames.similarity import Similarity
from sdprep.frames.tile import TileSpec
from sdprep.schema import validate

JSON = dict[str, Any]


@dataclass(frozen=True)
class ResidualStats:
    """Distance of OSM road-centreline points to the HD road centre: median, p90 (m, None when n = 0), n."""

    median: float | None
    p90: float | None
    n: int

    @classmethod
    def from_dict(cls, doc: JSON) -> ResidualStats:
        """From the record's ``residual_*_m`` object (already validated)."""
        return cls(doc["median"], doc["p90"], int(doc["n"]))

    def to_dict(self) -> JSON:
        """As the record stores it."""
        return {"median": self.median, "p90": self.p90, "n": self.n}


@dataclass(frozen=True)
class RefineState:
    """What ``--refine`` did: asked for, accepted, why, and the fit found (also when rejected)."""

    requested: bool
    accepted: bool
    reason: str
    estimate: Similarity | None = None

    @classmethod
    def from_dict(cls, doc: JSON) -> RefineState:
        """From the record's ``refine`` object (already validated)."""
        est = doc.get("estimate")
        return cls(
            bool(doc["requested"]),
            bool(doc["accepted"]),
            str(doc["reason"]),
            None if est is None else Similarity(**est),
        )

    def to_dict(self) -> JSON:
        """As the record stores it."""
        return {
            "requested": self.requested,
            "accepted": self.accepted,
            "reason": self.reason,
            "estimate": None if self.estimate is None else self.estimate.to_dict(),
        }


@dataclass(frozen=True)
class ImportCounts:
    """What the OSM import kept and dropped (by reason)."""

    ways_read: int
    ways_kept: int
    dropped: dict[str, int]
    kept_with_missing_nodes: int

    def to_dict(self) -> JSON:
        """As the record stores it (``import``)."""
        return {
            "ways_read": self.ways_read,
            "ways_kept": self.ways_kept,
            "dropped": dict(self.dropped),
            "kept_with_missing_nodes": self.kept_with_missing_nodes,
        }


@dataclass(frozen=True)
class Coverage:
    """How many OSM road points lie on the HD map (some HD surface across them) and how many outside it.

    Points outside the HD map (OSM roads the HD map does not cover: service roads, parking aisles,
    beyond its edge) are never measured; real extracts always have some.
    """

    osm_points: int
    on_hd_map: int
    outside_hd_map: int

    @classmethod
    def from_dict(cls, doc: JSON) -> Coverage:
        """From the record's ``coverage`` object (already validated)."""
        return cls(int(doc["osm_points"]), int(doc["on_hd_map"]), int(doc["outside_hd_map"]))

    def to_dict(self) -> JSON:
        """As the record stores it."""
        return {
            "osm_points": self.osm_points,
            "on_hd_map": self.on_hd_map,
            "outside_hd_map": self.outside_hd_map,
        }


@dataclass(frozen=True)
class DividerOffsets:
    """OSM two-way centrelines to the HD road dividers (``sdprep.align.divider``), metres.

    ``before``: as the projection placed OSM (the exact k, no refinement); ``after``: what the
    skeleton holds (every applied correction). ``reach_m``: dividers farther away are not matched.
    """

    before: ResidualStats
    after: ResidualStats
    reach_m: float

    @classmethod
    def from_dict(cls, doc: JSON) -> DividerOffsets:
        """From the record's ``divider_offset_m`` object (already validated)."""
        return cls(
            ResidualStats.from_dict(doc["before"]),
            ResidualStats.from_dict(doc["after"]),
            float(doc["reach_m"]),
        )

    def to_dict(self) -> JSON:
        """As the record stores it."""
        return {"before": self.before.to_dict(), "after": self.after.to_dict(), "reach_m": self.reach_m}


@dataclass(frozen=True)
class LocalGrid:
    """Control points of a bilinear displacement field: point (row r, column c) at (x0 + c cell, y0 + r cell).

    ``dx_m`` / ``dy_m``: ``ny`` rows of ``nx`` displacements (metres, map frame); zero outside the grid.
    """

    x0_m: float
    y0_m: float
    cell_m: float
    nx: int
    ny: int
    dx_m: tuple[tuple[float, ...], ...]
    dy_m: tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class LocalCandidate:
    """One (cell size, smoothness) tried, and its residual on held-out OSM points."""

    cell_m: float
    smoothness: float
    held_out_m: ResidualStats

    def to_dict(self) -> JSON:
        """As the record stores it."""
        return {"cell_m": self.cell_m, "smoothness": self.smoothness, "held_out_m": self.held_out_m.to_dict()}


@dataclass(frozen=True)
class LocalCells:
    """Per grid cell with measured OSM points (cell (row, col) spans control points row..row+1, col..col+1).

    Points, the field's shift at the cell centre (m) and the median residual before / after the field.
    """

    row: tuple[int, ...] = ()
    col: tuple[int, ...] = ()
    n_points: tuple[int, ...] = ()
    shift_m: tuple[float, ...] = ()
    residual_before_m: tuple[float, ...] = ()
    residual_after_m: tuple[float, ...] = ()

    @classmethod
    def from_dict(cls, doc: JSON) -> LocalCells:
        """From the record's ``local.cells`` object (already validated)."""
        return cls(*(tuple(doc[k]) for k in _CELL_KEYS))

    def to_dict(self) -> JSON:
        """As the record stores it (one list per key)."""
        return {k: list(getattr(self, k)) for k in _CELL_KEYS}


_CELL_KEYS = ("row", "col", "n_points", "shift_m", "residual_before_m", "residual_after_m")


@dataclass(frozen=True)
class LocalCorrection:
    """The local correction: a smooth displacement field composed after the city-wide similarity.

    An OSM point p becomes p' = refinement(p), then p'' = p' + d(p') with d the bilinear interpolation of
    ``grid`` (docs/align.md). ``accepted`` False: the field was fitted (``grid`` holds it, for
    inspection) but not applied, for ``reason``. Residuals: ``residual_before_m`` after the similarity,
    ``residual_after_m`` after the field, on every measured point; ``held_out_*`` on OSM points each
    predicted by a fit that did not see them. ``candidates``: the (cell, smoothness) grid searched.
    """

    model: str
    accepted: bool
    reason: str
    grid: LocalGrid
    smoothness: float
    off_map_weight: float
    iterations: int
    huber_m: float
    max_shift_m: float
    median_shift_m: float
    residual_before_m: ResidualStats
    residual_after_m: ResidualStats
    holdout_piece_m: float
    held_out_city_wide_m: ResidualStats
    held_out_local_m: ResidualStats
    candidates: tuple[LocalCandidate, ...]
    cells: LocalCells

    @classmethod
    def from_dict(cls, doc: JSON) -> LocalCorrection:
        """From the record's ``local`` object (already validated)."""
        g, held = doc["grid"], doc["held_out"]
        return cls(
            model=doc["model"],
            accepted=bool(doc["accepted"]),
            reason=doc["reason"],
            grid=LocalGrid(
                g["x0_m"],
                g["y0_m"],
                doc["cell_m"],
                int(g["nx"]),
                int(g["ny"]),
                tuple(tuple(row) for row in g["dx_m"]),
                tuple(tuple(row) for row in g["dy_m"]),
            ),
            smoothness=doc["smoothness"],
            off_map_weight=doc["off_map_weight"],
            iterations=int(doc["iterations"]),
            huber_m=doc["huber_m"],
            max_shift_m=doc["shift_m"]["max"],
            median_shift_m=doc["shift_m"]["median"],
            residual_before_m=ResidualStats.from_dict(doc["residual_before_m"]),
            residual_after_m=ResidualStats.from_dict(doc["residual_after_m"]),
            holdout_piece_m=held["piece_m"],
            held_out_city_wide_m=ResidualStats.from_dict(held["city_wide_m"]),
            held_out_local_m=ResidualStats.from_dict(held["local_m"]),
            candidates=tuple(
                LocalCandidate(c["cell_m"], c["smoothness"], ResidualStats.from_dict(c["held_out_m"]))
                for c in doc["candidates"]
            ),
            cells=LocalCells.from_dict(doc["cells"]),
        )

    def to_dict(self) -> JSON:
        """As the record stores it (``local``)."""
        g = self.grid
        return {
            "model": self.model,
            "accepted": self.accepted,
            "reason": self.reason,
            "cell_m": g.cell_m,
            "smoothness": self.smoothness,
            "off_map_weight": self.off_map_weight,
            "iterations": self.iterations,
            "huber_m": self.huber_m,
            "grid": {
                "x0_m": g.x0_m,
                "y0_m": g.y0_m,
                "nx": g.nx,
                "ny": g.ny,
                "dx_m": [list(row) for row in g.dx_m],
                "dy_m": [list(row) for row in g.dy_m],
            },
            "shift_m": {"max": self.max_shift_m, "median": self.median_shift_m},
            "residual_before_m": self.residual_before_m.to_dict(),
            "residual_after_m": self.residual_after_m.to_dict(),
            "held_out": {
                "piece_m": self.holdout_piece_m,
                "city_wide_m": self.held_out_city_wide_m.to_dict(),
                "local_m": self.held_out_local_m.to_dict(),
            },
            "candidates": [c.to_dict() for c in self.candidates],
            "cells": self.cells.to_dict(),
        }


@dataclass(frozen=True)
class AlignmentRecord:
    """How one city's OSM extract was placed in the map frame and how well it fits (``alignment`` schema).

    ``projection_k`` is the k the projection divided out (JSON ``scale``); ``refinement`` the city-wide
    similarity of ``--refine`` (identity without it), whose own ``scale`` is the fitted one.
    ``skeleton`` is the aligned road skeleton's path relative to the align folder. ``coverage`` (None in
    records written before it existed) counts the OSM points on and outside the HD map; ``local`` is the
    local correction when one was fitted (None: the similarity alone, JSON key absent);
    ``divider_offset_m`` the distance of OSM two-way centrelines to the HD road dividers (None where the
    dataset's HD map has no road dividers, or in older records).
    ``residual_after_m`` is measured with every applied correction (what the skeleton holds).
    """

    city: str
    dataset: str
    method: str
    origin_lat: float
    origin_lon: float
    projection_k: float
    refinement: Similarity
    refine: RefineState
    residual_before_m: ResidualStats
    residual_after_m: ResidualStats
    osm_file: str
    osm_sha256: str
    hd_map: str
    skeleton: str
    import_counts: ImportCounts
    warnings: tuple[str, ...] = ()
    created: str = ""
    sdprep_version: str = ""
    schema_version: int = 1
    coverage: Coverage | None = None
    local: LocalCorrection | None = None
    divider_offset_m: DividerOffsets | None = None

    @property
    def refinement_scale(self) -> float:
        """The fitted scale of the city-wide refinement (not the projection's k)."""
        return self.refinement.scale

    @classmethod
    def from_dict(cls, doc: JSON, source: str = "alignment record") -> AlignmentRecord:
        """Validate ``doc`` against ``alignment.schema.json`` and parse it; errors name ``source``."""
        validate("alignment", doc, source=source)
        imp = doc["import"]
        coverage, local, divider = doc.get("coverage"), doc.get("local"), doc.get("divider_offset_m")
        return cls(
            city=doc["city"],
            dataset=doc["dataset"],
            method=doc["method"],
            origin_lat=doc["origin_lat"],
            origin_lon=doc["origin_lon"],
            projection_k=doc["scale"],
            refinement=Similarity(**doc["refinement"]),
            refine=RefineState.from_dict(doc["refine"]),
            residual_before_m=ResidualStats.from_dict(doc["residual_before_m"]),
            residual_after_m=ResidualStats.from_dict(doc["residual_after_m"]),
            osm_file=doc["osm"]["file"],
            osm_sha256=doc["osm"]["sha256"],
            hd_map=doc["hd_map"],
            skeleton=doc["skeleton"],
            import_counts=ImportCounts(
                imp["ways_read"], imp["ways_kept"], dict(imp["dropped"]), imp["kept_with_missing_nodes"]
            ),
            warnings=tuple(doc["warnings"]),
            created=doc["created"],
            sdprep_version=doc["sdprep_version"],
            schema_version=doc["schema_version"],
            coverage=None if coverage is None else Coverage.from_dict(coverage),
            local=None if local is None else LocalCorrection.from_dict(local),
            divider_offset_m=None if divider is None else DividerOffsets.from_dict(divider),
        )

    def to_dict(self) -> JSON:
        """The JSON document (keys in the order ``sdprep align`` has always written them).

        ``coverage``, ``local`` and ``divider_offset_m`` are written only when present, so older records
        stay byte-identical.
        """
        doc: JSON = {
            "schema_version": self.schema_version,
            "sdprep_version": self.sdprep_version,
            "created": self.created,
            "city": self.city,
            "dataset": self.dataset,
            "method": self.method,
            "origin_lat": self.origin_lat,
            "origin_lon": self.origin_lon,
            "scale": self.projection_k,
            "refinement": self.refinement.to_dict(),
            "refine": self.refine.to_dict(),
            "residual_before_m": self.residual_before_m.to_dict(),
            "residual_after_m": self.residual_after_m.to_dict(),
            "osm": {"file": self.osm_file, "sha256": self.osm_sha256},
            "hd_map": self.hd_map,
            "skeleton": self.skeleton,
            "import": self.import_counts.to_dict(),
            "warnings": list(self.warnings),
        }
        if self.coverage is not None:
            doc["coverage"] = self.coverage.to_dict()
        if self.local is not None:
            doc["local"] = self.local.to_dict()
        if self.divider_offset_m is not None:
            doc["divider_offset_m"] = self.divider_offset_m.to_dict()
        validate("alignment", doc, source=f"alignment record of {self.city}")
        return doc

    def content_key(self) -> JSON:
        """The record without when / by which version it was written: what shapes a store's bytes."""
        return {k: v for k, v in self.to_dict().items() if k not in ("created", "sdprep_version")}


@dataclass(frozen=True)
class SplitFile:
    """A user split file a store was made from, with its sha256."""

    file: str
    sha256: str


@dataclass(frozen=True)
class StoreSources:
    """Where a store was made from (absolute paths; not part of the config hash)."""

    dataroot: str | None
    align_dir: str | None


@dataclass(frozen=True)
class CameraCache:
    """The store's camera cache (``cam_image``, docs/rasterize.md): each camera resized once for the model.

    ``height_px`` x ``width_px``: the model's input size; ``interpolation``: the cv2 resize
    (``INTER_AREA``); ``decode``: ``full`` (the reference) or ``reduced_2`` (libjpeg half-size decode
    first, within the tolerance of docs/model.md).
    """

    height_px: int
    width_px: int
    interpolation: str = "INTER_AREA"
    decode: str = "full"

    @classmethod
    def from_dict(cls, doc: JSON) -> CameraCache:
        """Parse the manifest's ``camera_cache`` object (validated with the manifest)."""
        return cls(doc["height_px"], doc["width_px"], doc["interpolation"], doc["decode"])

    def to_dict(self) -> JSON:
        """The manifest's ``camera_cache`` object."""
        return {
            "height_px": self.height_px,
            "width_px": self.width_px,
            "interpolation": self.interpolation,
            "decode": self.decode,
        }


@dataclass(frozen=True)
class StoreManifest:
    """The root attribute ``sdprep`` of a store (``store`` schema): what every reader of a store needs.

    ``tile`` is the GT tile grid (JSON ``tile_range_m`` + ``resolution_m_per_px``); the SD tiles carry
    ``sd_margin_px`` more pixels on every side (:attr:`sd_tile`). ``alignments``: the record of each
    city whose SD tiles were burnt; ``sd_missing_cities``: cities rasterized without one (empty SD).
    ``camera_cache``: the resized camera images the store holds, None when it holds none (the JSON
    key is then absent, so a store without a cache keeps the manifest it always had).
    """

    dataset: str
    version: str | None
    split: str
    n_samples: int
    tile: TileSpec
    axis_convention: str
    sd_channels: tuple[str, ...]
    gt_channels: tuple[str, ...]
    sd_margin_px: int
    line_widths_m: dict[str, float]
    osm_class_table: dict[str, str]
    alignments: dict[str, AlignmentRecord]
    sd_missing_cities: tuple[str, ...]
    camera_channels: tuple[str, ...]
    shard_size: int
    frame_stride: int
    config_hash: str
    split_file: SplitFile | None = None
    sources: StoreSources | None = None
    created: str = ""
    sdprep_version: str = ""
    schema_version: int = 1
    camera_cache: CameraCache | None = None

    @property
    def sd_tile(self) -> TileSpec:
        """The SD tile grid: the GT grid grown by ``sd_margin_px`` on every side."""
        return self.tile.with_margin(self.sd_margin_px)

    @property
    def cities(self) -> tuple[str, ...]:
        """Every city of the store's samples (with or without an alignment), sorted."""
        return tuple(sorted({*self.alignments, *self.sd_missing_cities}))

    @property
    def dataroot(self) -> str | None:
        """The dataroot the store was made from, when recorded."""
        return None if self.sources is None else self.sources.dataroot

    @property
    def align_dir(self) -> str | None:
        """The align folder the store was made from, when recorded."""
        return None if self.sources is None else self.sources.align_dir

    @classmethod
    def from_dict(cls, doc: JSON, source: str = "store manifest") -> StoreManifest:
        """Validate ``doc`` against ``store.schema.json`` (and each alignment record) and parse it."""
        validate("store", doc, source=source)
        r = doc["tile_range_m"]
        split_file = doc.get("split_file")
        sources = doc.get("sources")
        cache = doc.get("camera_cache")
        return cls(
            dataset=doc["dataset"],
            version=doc["version"],
            split=doc["split"],
            n_samples=doc["n_samples"],
            tile=TileSpec(r["x_min"], r["x_max"], r["y_min"], r["y_max"], doc["resolution_m_per_px"]),
            axis_convention=doc["axis_convention"],
            sd_channels=tuple(doc["sd_channels"]),
            gt_channels=tuple(doc["gt_channels"]),
            sd_margin_px=doc["sd_margin_px"],
            line_widths_m=dict(doc["line_widths_m"]),
            osm_class_table=dict(doc["osm_class_table"]),
            alignments={
                city: AlignmentRecord.from_dict(rec, source=f"{source}, alignment of {city}")
                for city, rec in doc["alignments"].items()
            },
            sd_missing_cities=tuple(doc["sd_missing_cities"]),
            camera_channels=tuple(doc["camera_channels"]),
            shard_size=doc["shard_size"],
            frame_stride=doc["frame_stride"],
            config_hash=doc["config_hash"],
            split_file=None if split_file is None else SplitFile(split_file["file"], split_file["sha256"]),
            sources=None
            if sources is None
            else StoreSources(sources.get("dataroot"), sources.get("align_dir")),
            created=doc["created"],
            sdprep_version=doc["sdprep_version"],
            schema_version=doc["schema_version"],
            camera_cache=None if cache is None else CameraCache.from_dict(cache),
        )

    def to_dict(self) -> JSON:
        """The JSON document (keys in the order ``sdprep rasterize`` has always written them)."""
        t = self.tile
        doc: JSON = {
            "schema_version": self.schema_version,
            "sdprep_version": self.sdprep_version,
            "created": self.created,
            "dataset": self.dataset,
            "version": self.version,
            "split": self.split,
            "split_file": None
            if self.split_file is None
            else {"file": self.split_file.file, "sha256": self.split_file.sha256},
            "n_samples": self.n_samples,
            "tile_range_m": {"x_min": t.x_min_m, "x_max": t.x_max_m, "y_min": t.y_min_m, "y_max": t.y_max_m},
            "resolution_m_per_px": t.res_m_per_px,
            "axis_convention": self.axis_convention,
            "sd_channels": list(self.sd_channels),
            "gt_channels": list(self.gt_channels),
            "sd_margin_px": self.sd_margin_px,
            "line_widths_m": dict(self.line_widths_m),
            "osm_class_table": dict(self.osm_class_table),
            "alignments": {city: rec.to_dict() for city, rec in self.alignments.items()},
            "sd_missing_cities": list(self.sd_missing_cities),
            "camera_channels": list(self.camera_channels),
            "shard_size": self.shard_size,
            "frame_stride": self.frame_stride,
            "config_hash": self.config_hash,
        }
        if self.camera_cache is not None:  # only when set: stores without one keep their exact manifest
            doc["camera_cache"] = self.camera_cache.to_dict()
        if self.sources is not None:
            doc["sources"] = {"dataroot": self.sources.dataroot, "align_dir": self.sources.align_dir}
        validate("store", doc, source="store manifest")
        return doc

    def sd_channel_index(self, name: str) -> int | None:
        """Index of SD channel ``name`` in the ``sd`` array, or None."""
        return self.sd_channels.index(name) if name in self.sd_channels else None

    def gt_channel_index(self, name: str) -> int | None:
        """Index of GT channel ``name`` in the ``gt`` array, or None."""
        return self.gt_channels.index(name) if name in self.gt_channels else None


__all__ = [
    "AlignmentRecord",
    "CameraCache",
    "Coverage",
    "ImportCounts",
    "LocalCandidate",
    "LocalCells",
    "LocalCorrection",
    "LocalGrid",
    "RefineState",
    "ResidualStats",
    "SplitFile",
    "StoreManifest",
    "StoreSources",
]

"""``sdprep export maptrv2``: MapTRv2's info file of a split, with the aligned SD prior beside the GT.

The file is what MapTRv2's converter writes (``{"infos": [...], "metadata": {"version": V}}``;
:mod:`sdprep.datasets.maptr_infos` fills each frame's keys), each info with

- ``annotation``: {divider, ped_crossing, boundary, centerline}, lists of float64 arrays in MapTRv2's
  frame: nuScenes (N, 2) in the LiDAR patch frame (x right, y forward; :func:`sdprep.vectors.maptr_vectors`),
  av2 (N, 3) in the ego frame (x forward, y left; :class:`sdprep.vectors.av2.Av2VectorMap`);
- ``sd_map``: the aligned OSM ways of the frame's city (the align folder's skeleton, every correction
  applied) moved into the same frame and clipped to the SD range (:class:`sdprep.raster.vectors.SdVectorizer`,
  the clip ``rasterize`` stores): ``polylines`` ((N, 2) float64 arrays), ``road_class`` (names),
  ``osm_id``, ``oneway`` (+1 / -1 / 0), ``lanes`` (0 unknown), one entry per piece, plus ``frame``,
  ``range_m`` [x0, y0, x1, y1], ``city`` and the city's alignment residual ``residual_m``
  {median, p90, n} (the record's ``residual_after_m``).

av2 files carry the list under ``samples`` too (the key MapTRv2's av2 dataset reads; one list, not a
copy). The pickle is written by :func:`sdprep.export.safe_pickle.dump` (numpy 1 names, nothing that
runs code) after its structure is checked against ``schemas/maptrv2_infos.schema.json``; with
``write_json`` the same document is written as JSON beside it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from sdprep import __version__
from sdprep.align.io import alignment_path, read_alignments, skeleton_path
from sdprep.align.skeleton import read_skeleton
from sdprep.atomic import write_json_atomic
from sdprep.datasets.av2 import log_city
from sdprep.datasets.maptr_infos import Av2Frames, Frame, NuScenesFrames, av2_static_map
from sdprep.errors import InputFileError
from sdprep.export.config import FRAMES, SD_RANGE_STEP_M, MaptrExportConfig
from sdprep.export.figures import write_figures
from sdprep.export.safe_pickle import dump, safe_load_path
from sdprep.frames.tile import TileSpec
from sdprep.raster.vectors import VECTOR_CLASSES, SdVectorizer, WayTable
from sdprep.records import AlignmentRecord
from sdprep.schema import validate
from sdprep.sdprior import CorruptionSpec, SdPolylines, corrupt_polylines, parse_corruption_spec
from sdprep.vectors import MAPTR_CLASSES, CityVectorMap, lidar2global, maptr_vectors, patch_angle_deg
from sdprep.vectors.av2 import Av2VectorMap

F64 = NDArray[np.float64]
SCHEMA: Final[str] = "maptrv2_infos"


def corruption_spec(cfg: MaptrExportConfig) -> CorruptionSpec | None:
    """The parsed ``cfg.sd_corruption`` (its seed ``cfg.sd_corruption_seed`` where it names none), or None."""
    if cfg.sd_corruption is None:
        return None
    return parse_corruption_spec(cfg.sd_corruption, cfg.sd_corruption_seed)


def sd_tile(cfg: MaptrExportConfig) -> TileSpec:
    """The SD range as a tile (only its extent is used: the clip rectangle)."""
    x0, y0, x1, y1 = cfg.sd_range
    return TileSpec(x0, x1, y0, y1, SD_RANGE_STEP_M)


@dataclass
class ExportSummary:
    """What a run wrote: the files, the frames and instances per class, notes for the log."""

    out: Path
    json_out: Path | None
    n_infos: int
    instances: dict[str, int]
    sd_polylines: int
    notes: list[str] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)


@dataclass
class _City:
    """A city's prepared SD ways and alignment record."""

    record: AlignmentRecord
    vectorizer: SdVectorizer


def _cities(cfg: MaptrExportConfig, names: set[str]) -> dict[str, _City]:
    records, missing = read_alignments(cfg.align_dir, names, allow_missing=True)
    if missing:
        path = alignment_path(cfg.align_dir, missing[0])
        raise InputFileError(
            f"{path} not found: the export's sd_map needs every city's alignment; run "
            f"`sdprep align --dataset {cfg.dataset} --city {missing[0]} ... --out {cfg.align_dir}` first"
        )
    out = {}
    for city, record in records.items():
        w = read_skeleton(skeleton_path(cfg.align_dir, record)).ways
        ways = WayTable.from_skeleton(w.geometry, w.road_class, w.osm_id, w.oneway, w.lanes)
        out[city] = _City(record, SdVectorizer(sd_tile(cfg), ways))
    return out


def sd_map_of(
    city: str, c: _City, frame_pose: tuple[float, float, float], cfg: MaptrExportConfig
) -> dict[str, Any]:
    """The ``sd_map`` of a frame whose annotation frame sits at ``frame_pose`` (x, y, yaw), map frame."""
    shard = c.vectorizer.shard(np.asarray([frame_pose], np.float64))
    v = shard.vertex_offsets
    polylines = [shard.xy_m[v[k] : v[k + 1]].astype(np.float64) for k in range(len(shard.road_class))]
    res = c.record.residual_after_m
    return {
        "frame": "lidar" if cfg.dataset == "nuscenes" else "ego",
        "range_m": [float(x) for x in cfg.sd_range],
        "city": city,
        "polylines": polylines,
        "road_class": [VECTOR_CLASSES[int(k)] for k in shard.road_class],
        "osm_id": [int(x) for x in shard.osm_id],
        "oneway": [int(x) for x in shard.oneway],
        "lanes": [int(x) for x in shard.lanes],
        "residual_m": {"median": res.median, "p90": res.p90, "n": res.n},
    }


def _nuscenes(
    cfg: MaptrExportConfig,
) -> tuple[Iterator[tuple[Frame, dict[str, list[F64]]]], int, str, set[str]]:
    source = NuScenesFrames(
        cfg.dataroot, cfg.version, cfg.split, cfg.split_file, cfg.max_sweeps, cfg.can_bus_root
    )
    maps: dict[str, CityVectorMap] = {}

    def frames() -> Iterator[tuple[Frame, dict[str, list[F64]]]]:
        for frame in source:
            if frame.city not in maps:
                maps[frame.city] = CityVectorMap.from_dataroot(cfg.dataroot, frame.city)
            info = frame.info
            t, q = lidar2global(
                info["lidar2ego_translation"],
                info["lidar2ego_rotation"],
                info["ego2global_translation"],
                info["ego2global_rotation"],
            )
            # sd_map's frame from the very pose the GT's patch is placed by (MapTRv2's arithmetic)
            pose = (float(t[0]), float(t[1]), math.radians(patch_angle_deg(q)))
            yield replace(frame, frame_pose=pose), maptr_vectors(maps[frame.city], t, q, cfg.patch_range)

    cities = {
        source.nusc.get("log", s["log_token"])["location"]
        for s in source.nusc.scene
        if s["token"] in source.scene_tokens
    }
    return frames(), len(source), source.can_bus_note, cities


def _av2(cfg: MaptrExportConfig) -> tuple[Iterator[tuple[Frame, dict[str, list[F64]]]], int, str, set[str]]:
    source = Av2Frames(cfg.dataroot, cfg.split, cfg.frame_stride, cfg.split_file)

    def frames() -> Iterator[tuple[Frame, dict[str, list[F64]]]]:
        for log in source.logs():
            vmap = Av2VectorMap(av2_static_map(source.archive(log)))
            for frame in source.frames(log):
                yield frame, vmap.vectors(frame.frame_R, frame.frame_t, cfg.patch_range)

    return frames(), len(source), source.can_bus_note, {log_city(log) for log in source.logs()}


def export_maptrv2(
    cfg: MaptrExportConfig, progress: Callable[[int, int], None] | None = None
) -> ExportSummary:
    """Write the info file of ``cfg`` (and its JSON / figures when asked).

    ``progress(done, total)`` is called once before the first frame and after each one.
    """
    corruption = _corruption(cfg)
    frames, n_total, can_bus_note, city_names = (_nuscenes if cfg.dataset == "nuscenes" else _av2)(cfg)
    cities = _cities(cfg, city_names)
    if progress is not None:
        progress(0, n_total)
    infos: list[dict[str, Any]] = []
    poses: list[tuple[float, float, float]] = []
    instances = dict.fromkeys(MAPTR_CLASSES, 0)
    n_sd = 0
    for frame, annotation in frames:
        info = frame.info
        if cfg.dataset == "av2":
            info["sample_idx"] = len(infos)
        info["annotation"] = annotation
        sd_map = sd_map_of(frame.city, cities[frame.city], frame.frame_pose, cfg)
        if corruption is not None:
            sd_map = corruption(sd_map, frame)
        info["sd_map"] = sd_map
        for k in instances:
            instances[k] += len(annotation.get(k, []))
        n_sd += len(sd_map["polylines"])
        infos.append(info)
        poses.append(frame.ego_pose)
        if progress is not None:
            progress(len(infos), n_total)
    doc: dict[str, Any] = {"infos": infos, "metadata": _metadata(cfg, can_bus_note, cities, len(infos))}
    if cfg.dataset == "av2":
        doc["samples"] = infos  # the key MapTRv2's av2 dataset reads: the same list
    validate(SCHEMA, _view(doc, arrays_as_lists=False), f"info file {cfg.out}", inline_refs=True)
    dump(doc, cfg.out)
    json_out = None
    if cfg.write_json:
        json_out = cfg.out.with_suffix(".json")
        view = _view({k: v for k, v in doc.items() if k != "samples"}, arrays_as_lists=True)
        validate(SCHEMA, view, f"info file {json_out}", inline_refs=True)
        write_json_atomic(json_out, view)
    notes = [f"can_bus: {can_bus_note}"] if cfg.dataset == "nuscenes" else []
    summary = ExportSummary(cfg.out, json_out, len(infos), instances, n_sd, notes)
    if cfg.figures is not None and infos:
        summary.figures = write_figures(doc, cfg, Path(cfg.figures))
    return summary


def _corruption(cfg: MaptrExportConfig) -> Callable[[dict[str, Any], Frame], dict[str, Any]] | None:
    """The SD corruption of ``cfg`` as a function of (sd_map, frame) -> corrupted sd_map; None without one.

    :func:`sdprep.sdprior.corrupt_polylines` on the frame's polylines, in their frame (its pose in the
    map frame is the one ``warp``'s map-frame field needs), clipped to the SD range; keyed by the
    sample token and city, so that a way deleted or moved is so in every frame that sees it.
    """
    spec = corruption_spec(cfg)
    if spec is None:
        return None
    tile = sd_tile(cfg)

    def apply(sd_map: dict[str, Any], frame: Frame) -> dict[str, Any]:
        clean = SdPolylines.from_lines(
            sd_map["polylines"], sd_map["road_class"], sd_map["osm_id"], sd_map["oneway"], sd_map["lanes"]
        )
        out = corrupt_polylines(
            clean, spec, token=str(frame.info["token"]), city=frame.city, pose=frame.frame_pose, tile=tile
        )
        return {
            **sd_map,
            "polylines": [np.asarray(line, np.float64).copy() for line in out.lines],
            "road_class": out.class_names,
            "osm_id": [int(x) for x in out.osm_id],
            "oneway": [int(x) for x in out.oneway],
            "lanes": [int(x) for x in out.lanes],
        }

    return apply


def _metadata(cfg: MaptrExportConfig, can_bus_note: str, cities: dict[str, _City], n: int) -> dict[str, Any]:
    spec = corruption_spec(cfg)
    meta: dict[str, Any] = {
        "version": cfg.version if cfg.dataset == "nuscenes" else "av2",
        "dataset": cfg.dataset,
        "split": cfg.split,
        "n_infos": n,
        "sdprep_version": __version__,
        "frame": FRAMES[cfg.dataset],
        "pc_range": list(cfg.patch_range),
        "map_classes": list(MAPTR_CLASSES),
        "sd_range_m": list(cfg.sd_range),
        "sd_range_default": cfg.sd_range_m is None,
        "sd_classes": list(VECTOR_CLASSES),
        "sd_corruption": cfg.sd_corruption,
        "sd_corruption_seed": None if spec is None else spec.seed,
        "alignments": {
            city: {
                "method": c.record.method,
                "residual_after_m": c.record.residual_after_m.to_dict(),
                "osm_file": c.record.osm_file,
            }
            for city, c in sorted(cities.items())
        },
    }
    meta["can_bus"] = can_bus_note
    return meta


def _view(value: Any, arrays_as_lists: bool) -> Any:
    """The document as JSON values: arrays as nested lists, or as ``"ndarray <dtype> <shape>"`` strings.

    The strings are what the pickle's structure check validates (schema ``maptrv2_infos``): a few
    milliseconds an info, where nested lists of every vertex would take many times that.
    """
    if isinstance(value, np.ndarray):
        if arrays_as_lists:
            return value.tolist()
        return f"ndarray {value.dtype.str} {tuple(value.shape)}"
    if isinstance(value, dict):
        return {str(k): _view(v, arrays_as_lists) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_view(v, arrays_as_lists) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def read_infos(path: Path) -> dict[str, Any]:
    """An info file ``sdprep export maptrv2`` wrote, read with the safe unpickler and checked (schema)."""
    doc = safe_load_path(Path(path))
    validate(SCHEMA, _view(doc, arrays_as_lists=False), f"info file {path}", inline_refs=True)
    return dict(doc)


__all__ = [
    "SCHEMA",
    "ExportSummary",
    "MaptrExportConfig",
    "corruption_spec",
    "export_maptrv2",
    "read_infos",
    "sd_map_of",
    "sd_tile",
]

"""Builds a small realistic world in the real formats: dataset root + OSM extract + truth file.

One road network is the truth; from it come the HD map (nuScenes map expansion or av2 log map
archives), ego drives with rendered cameras, and an OSM extract (XML and PBF) of the same streets,
placed through the exact inverse of the city's projection with an optional injected misalignment.
``world.json`` (schema ``schemas/world.schema.json``) records what was built; it is written last, so
a folder without it is not a complete world.
"""

from __future__ import annotations

import json
import shutil
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from sdprep import __version__
from sdprep.errors import ConfigError, InputFileError
from sdprep.frames.cities import DEFAULT_CITY, Av2City, NuScenesCity, get_city
from sdprep.frames.projection import projection_for
from sdprep.frames.similarity import Similarity
from sdprep.schema import validate
from sdprep.synthetic.av2_log import write_av2_log
from sdprep.synthetic.cameras import camera_rig
from sdprep.synthetic.deform import Deformation
from sdprep.synthetic.hdmap import av2_map_archive, build_hd_geometry, nuscenes_map_json
from sdprep.synthetic.network import make_city_network
from sdprep.synthetic.nuscenes_db import write_nuscenes
from sdprep.synthetic.osm import densify_draft, draft_osm, write_osm
from sdprep.synthetic.trajectories import plan_drives

WORLD_FILE = "world.json"
OSM_FORMATS = ("osm", "osm.pbf", "osm.gz", "osm.bz2")
# Where the world's south-west corner lies in each city's map frame (inside the nuScenes canvases).
DEFAULT_WORLD_ORIGIN_M: dict[str, tuple[float, float]] = {
    "boston-seaport": (700.0, 600.0),
    "singapore-onenorth": (300.0, 500.0),
    "singapore-hollandvillage": (900.0, 1000.0),
    "singapore-queenstown": (1100.0, 1400.0),
}
AV2_WORLD_ORIGIN_M = (600.0, 1800.0)
# Longest OSM way segment of a deformed world, so that its ways follow the deformation between vertices.
DEFORMED_MAX_SEGMENT_M = 10.0


# The injected error is recorded as the correction that undoes it (docs/contract.md section 5 convention).
Misalignment = Similarity


@dataclass(frozen=True)
class WorldConfig:
    """What world to build. Defaults: a nuScenes v1.0-mini Boston world of 10 scenes x 12 keyframes.

    ``misalignment`` and ``deformation`` (default: none) are what OSM is moved by, each recorded in
    ``world.json`` as the correction that undoes it (``refinement_true``, ``deformation``).
    """

    dataset: Literal["nuscenes", "av2"] = "nuscenes"
    city: str = DEFAULT_CITY
    seed: int = 0
    n_scenes: int = 10
    keyframes_per_scene: int = 12
    version: str = "v1.0-mini"
    misalignment: Misalignment = field(default_factory=Misalignment)
    osm_jitter_m: float = 0.0
    osm_formats: tuple[str, ...] = ("osm", "osm.pbf")
    image_width_px: int = 400
    size_m: float = 900.0
    blocks: tuple[int, int] = (1, 1)
    origin_m: tuple[float, float] | None = None
    deformation: Deformation = field(default_factory=Deformation)

    def __post_init__(self) -> None:
        if self.dataset not in ("nuscenes", "av2"):
            raise ConfigError(f"dataset must be nuscenes or av2, got {self.dataset!r}")
        get_city(self.dataset, self.city)  # raises UnknownCityError with the known names
        if self.n_scenes < 1:
            raise ConfigError(f"a world needs at least 1 scene: n_scenes must be >= 1, got {self.n_scenes}")
        if self.keyframes_per_scene < 2:
            raise ConfigError(
                f"a scene needs at least 2 keyframes: keyframes_per_scene must be >= 2, "
                f"got {self.keyframes_per_scene}"
            )
        if not self.osm_formats:
            raise ConfigError(f"osm_formats must name at least one of {OSM_FORMATS}, got none")
        bad = [f for f in self.osm_formats if f not in OSM_FORMATS]
        if bad:
            raise ConfigError(
                f"osm_formats must be among {OSM_FORMATS}, got unknown {bad} in {self.osm_formats}"
            )
        if self.osm_jitter_m < 0:
            raise ConfigError(f"osm_jitter_m must be >= 0, got {self.osm_jitter_m!r}")
        if not 64 <= self.image_width_px <= 1600:
            raise ConfigError(f"image_width_px must be in [64, 1600], got {self.image_width_px!r}")
        if min(self.blocks) < 1:
            raise ConfigError(f"blocks must be >= (1, 1), got {self.blocks}")


@dataclass(frozen=True)
class World:
    """A built world: its folder and its truth record (the parsed ``world.json``)."""

    root: Path
    truth: dict[str, Any]

    @property
    def dataroot(self) -> Path:
        """The dataset root (nuScenes dataroot or av2 sensor root)."""
        return self.root / str(self.truth["dataroot"])

    @property
    def osm_paths(self) -> list[Path]:
        """The OSM extract in every format written."""
        return [self.root / p for p in self.truth["osm_files"]]

    @property
    def city(self) -> str:
        """Canonical city name."""
        return str(self.truth["city"])

    @classmethod
    def load(cls, root: Path) -> World:
        """Open a world folder written by :func:`build_world`, validating ``world.json``."""
        path = Path(root) / WORLD_FILE
        if not path.is_file():
            raise InputFileError(f"{path} not found: {root} is not a complete sdprep world (build it again)")
        truth = json.loads(path.read_text())
        validate("world", truth, source=str(path))
        return cls(Path(root), truth)


def build_world(cfg: WorldConfig, out: Path, overwrite: bool = False, progress: bool = False) -> World:
    """Write the world of ``cfg`` into ``out`` (created; must be empty unless ``overwrite``)."""
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise InputFileError(f"{out} is not empty: choose another folder or pass overwrite")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(cfg.seed)
    city = get_city(cfg.dataset, cfg.city)
    origin = cfg.origin_m or (
        DEFAULT_WORLD_ORIGIN_M[city.name] if isinstance(city, NuScenesCity) else AV2_WORLD_ORIGIN_M
    )
    network = make_city_network(origin, rng, cfg.blocks, cfg.size_m)
    geom = build_hd_geometry(network)

    version: str | None
    if isinstance(city, NuScenesCity):
        drives = plan_drives(geom.lane_paths, cfg.n_scenes, cfg.keyframes_per_scene, rng)
        map_json = nuscenes_map_json(geom, city.extent_m, rng)
        written = write_nuscenes(
            out / "nuscenes",
            cfg.version,
            city.name,
            map_json,
            geom,
            drives,
            camera_rig(cfg.image_width_px),
            rng,
            progress=progress,
        )
        dataroot, version, scenes, n_samples = (
            "nuscenes",
            cfg.version,
            list(written.scene_names),
            written.n_samples,
        )
    else:
        dataroot, version, scenes, n_samples = _write_av2(cfg, city, geom, out / "av2", rng)

    draft = draft_osm(network, rng, cfg.osm_jitter_m)
    projection = projection_for(city, "mercator")
    deformation = None
    if cfg.deformation.enabled:
        # truth = D(p') + p' with p' = misalignment(osm): OSM = misalignment^-1(D^-1(truth))
        deformation = cfg.deformation.realise(network.hd_extent, cfg.seed)
        densify_draft(draft, DEFORMED_MAX_SEGMENT_M)
        ids = list(draft.nodes)
        moved = deformation.inverse_apply(np.stack([draft.nodes[i] for i in ids]))
        draft.nodes.update(zip(ids, moved, strict=True))
    for nid, xy in draft.nodes.items():
        draft.nodes[nid] = cfg.misalignment.inverse_apply(xy[None, :])[0]
    osm_dir = out / "osm"
    osm_dir.mkdir(exist_ok=True)
    osm_files = [osm_dir / f"{city.name}.{ext}" for ext in cfg.osm_formats]
    write_osm(draft, projection.map_to_wgs84, osm_files)

    road_tags = {r.highway for r in network.osm_roads()}
    ignored = Counter(_way_kind(tags) for _, _, tags in draft.ways if tags.get("highway") not in road_tags)
    truth: dict[str, Any] = {
        "schema_version": 1,
        "sdprep_version": __version__,
        "dataset": cfg.dataset,
        "city": city.name,
        "version": version,
        "seed": cfg.seed,
        "projection": {
            "method": "mercator" if isinstance(city, NuScenesCity) else "utm",
            "scale": float(projection.scale),
        },
        "refinement_true": asdict(cfg.misalignment),
        "osm_jitter_m": cfg.osm_jitter_m,
        "hd_extent_m": list(network.hd_extent),
        "dataroot": dataroot,
        "osm_files": [str(p.relative_to(out)) for p in osm_files],
        "roads": [
            {
                "name": r.name,
                "highway": r.highway,
                "lanes": r.lanes,
                "oneway": r.oneway,
                "in_hd_map": r.in_hd_map,
                "in_osm": r.in_osm,
                "length_m": float(r.line.length),
            }
            for r in network.roads
        ],
        "osm_counts": {
            "nodes": len(draft.nodes),
            "ways": len(draft.ways),
            "road_ways": sum(1 for _, _, t in draft.ways if t.get("highway") in road_tags),
            "ignored_ways": dict(sorted(ignored.items())),
        },
        "scenes": scenes,
        "n_samples": n_samples,
    }
    if deformation is not None:
        truth["deformation"] = deformation.to_dict()
    validate("world", truth, source=WORLD_FILE)
    tmp = out / (WORLD_FILE + ".tmp")
    tmp.write_text(json.dumps(truth, indent=2))
    tmp.replace(out / WORLD_FILE)
    return World(out, truth)


def _way_kind(tags: dict[str, str]) -> str:
    for key in ("highway", "railway", "building", "leisure"):
        if key in tags:
            return f"{key}={tags[key]}"
    return "other"


def _write_av2(
    cfg: WorldConfig, city: Av2City | NuScenesCity, geom: Any, root: Path, rng: np.random.Generator
) -> tuple[str, str | None, list[str], int]:
    # av2 sensor logs are 10 Hz; keyframes_per_scene counts frames at 2 Hz, so 5x as many poses.
    drives = plan_drives(
        geom.lane_paths, cfg.n_scenes, cfg.keyframes_per_scene * 5 - 4, rng, keyframe_dt_s=0.1
    )
    archive = av2_map_archive(geom, rng)
    n_train = max(1, round(0.8 * len(drives))) if len(drives) > 1 else 1
    logs, n_frames = [], 0
    for k, drive in enumerate(drives):
        split = "train" if k < n_train else "val"
        log_dir = write_av2_log(root, split, city.name, drive, archive, rng)
        logs.append(log_dir.name)
        n_frames += len(drive.poses)
    return "av2", None, logs, n_frames

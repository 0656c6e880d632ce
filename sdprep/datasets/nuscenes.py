"""nuScenes through the real devkit: keyframes of a split, and the HD map (road surface, GT layers).

The adapter (:class:`NuScenesAdapter`, registered as ``nuscenes``) is the only place sdprep reads a
nuScenes dataroot: the tables (``<dataroot>/<version>/``) and the map expansion
(``<dataroot>/maps/expansion/<map>.json``).
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, NamedTuple

import numpy as np
import shapely
from numpy.typing import NDArray

from sdprep.core.layers import CityLayers, Layer, valid_polygons
from sdprep.core.samples import CameraCalib, KeyframeTable, Sample
from sdprep.core.surface import RoadSurface, polygon_parts
from sdprep.datasets.split_files import is_split_file, read_split_file
from sdprep.errors import ConfigError, InputFileError
from sdprep.frames.cities import City, NuScenesCity, nuscenes_city
from sdprep.frames.poses import Se3, yaw_from_quaternion
from sdprep.frames.projection import METHODS

# The paper's four GT classes, in the order of the store's gt array (docs/contract.md section 4).
GT_CHANNELS: Final[tuple[str, ...]] = ("lane", "road_segment", "lane_divider", "road_divider")
# The GT channels that make up the drivable surface.
ROAD_CHANNELS: Final[tuple[str, ...]] = ("road_segment", "lane")

CAMERA_CHANNELS = (
    "CAM_FRONT_LEFT",
    "CAM_FRONT",
    "CAM_FRONT_RIGHT",
    "CAM_BACK_LEFT",
    "CAM_BACK",
    "CAM_BACK_RIGHT",
)
# Which splits belong to which table version. The devkit's mini_train holds scenes that its full
# val split also holds (scene-0553, scene-0796): mixing versions and splits would leak val into train.
SPLITS_OF_VERSION = {
    "v1.0-mini": ("mini_train", "mini_val"),
    "v1.0-trainval": ("train", "val", "train_detect", "train_track"),
    "v1.0-test": ("test",),
}


def split_scenes(version: str, split: str, split_file: Path | None = None) -> list[str]:
    """Scene names of ``split`` (the devkit's ``create_splits_scenes``) or of a user split file.

    A split file is one ``sdprep split`` wrote (schema ``split.schema.json``: scenes, or sample
    tokens whose scenes are then returned), JSON ``{"<split>": ["scene-0001", ...]}`` or a text file
    with one name a line.
    """
    if split_file is not None:
        path = Path(split_file)
        if not path.is_file():
            raise InputFileError(f"split file {path} not found")

        if is_split_file(path):
            doc = read_split_file(path, dataset="nuscenes")
            if doc.unit == "sample":
                raise ConfigError(
                    f"split file {path} lists sample tokens, not scenes: load its samples with "
                    "load_samples (sdprep rasterize does)"
                )
            return list(doc.members(split))
        text = path.read_text()
        try:
            doc = json.loads(text)
        except json.JSONDecodeError:
            return [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
        if not isinstance(doc, dict) or split not in doc:
            keys = sorted(doc) if isinstance(doc, dict) else "none"
            raise InputFileError(f"split file {path} has no split {split!r} (keys: {keys})")
        return [str(s) for s in doc[split]]
    if version not in SPLITS_OF_VERSION:
        raise ConfigError(f"unknown nuScenes version {version!r}; known: {', '.join(SPLITS_OF_VERSION)}")
    if split not in SPLITS_OF_VERSION[version]:
        raise ConfigError(
            f"split {split!r} does not belong to {version} (use {', '.join(SPLITS_OF_VERSION[version])}); "
            "the devkit's mini_train shares scenes with val, so splits are never mixed across versions"
        )
    from nuscenes.utils.splits import create_splits_scenes

    return list(create_splits_scenes(verbose=False)[split])


def split_sample_tokens(split: str, split_file: Path | None) -> set[str] | None:
    """The sample tokens of ``split`` when ``split_file`` is a split file of samples, else None."""
    if split_file is None:
        return None

    if not is_split_file(Path(split_file)):
        return None
    doc = read_split_file(Path(split_file), dataset="nuscenes")
    return set(doc.members(split)) if doc.unit == "sample" else None


class NuScenesSamples:
    """Keyframes of the split's scenes in ``dataroot``: the LIDAR_TOP ego pose, six cameras each.

    A :class:`sdprep.core.samples.SampleSource`: the keyframe tables are read once, here
    (:func:`read_keyframes`: the devkit's ``NuScenes`` holds every table row as a dict, 2.6 M
    sample_data and 2.6 M ego_pose rows in v1.0-trainval, several GB, while the keyframe rows are
    about 7 per sample), and each iteration makes the samples one at a time, scene by scene (by
    name). The samples are those of :func:`load_samples_devkit` (tests/synthetic/test_scale.py
    compares them).
    """

    def __init__(self, dataroot: Path, version: str, split: str, split_file: Path | None = None) -> None:
        table_root = _table_root(dataroot, version)
        # a split file by sample tokens: every scene, and only its samples
        self.tokens = split_sample_tokens(split, split_file)
        names = None if self.tokens is not None else set(split_scenes(version, split, split_file))
        self.tables = read_keyframes(table_root, ("LIDAR_TOP", *CAMERA_CHANNELS))
        self.scenes = [
            s
            for s in sorted(self.tables.scenes, key=lambda s: s["name"])
            if names is None or s["name"] in names
        ]
        if self.tokens is not None:
            self.scenes = [s for s in self.scenes if self._scene_tokens(s) & self.tokens]
        if not self.scenes:
            raise InputFileError(
                f"no scene of split {split!r} is in {table_root} ({len(self.tables.scenes)} scenes there)"
            )
        # K and sensor-to-ego per calibrated_sensor row, built once and shared by its samples (read-only)
        self._calib: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}

    def __iter__(self) -> Iterator[Sample]:
        """The samples, scene by scene, each scene's from its first sample on."""
        tables = self.tables
        for scene in self.scenes:
            city = tables.log_location[scene["log_token"]]
            token = scene["first_sample_token"]
            while token:
                sample = tables.sample[token]
                if self.tokens is not None and token not in self.tokens:
                    token = sample[1]
                    continue
                data = tables.keyframes.get(token, {})
                pose = tables.ego_pose[data["LIDAR_TOP"].ego_pose_token]
                yaw = float(yaw_from_quaternion(np.asarray(pose[1])))
                cams = tuple(
                    self._camera(channel, data[channel]) for channel in CAMERA_CHANNELS if channel in data
                )
                yield Sample(token, city, int(sample[0]), (float(pose[0][0]), float(pose[0][1]), yaw), cams)
                token = sample[1]

    def _scene_tokens(self, scene: dict[str, Any]) -> set[str]:
        out, token = set(), scene["first_sample_token"]
        while token:
            out.add(token)
            token = self.tables.sample[token][1]
        return out

    def _camera(self, channel: str, sd: KeyframeRow) -> CameraCalib:
        if sd.calibrated_sensor_token not in self._calib:
            rotation, translation, intrinsic = self.tables.calibrated_sensor[sd.calibrated_sensor_token]
            k = np.asarray(intrinsic, dtype=np.float64)
            ext = Se3.from_quaternion(rotation, translation).matrix()
            k.flags.writeable = ext.flags.writeable = False
            self._calib[sd.calibrated_sensor_token] = (k, ext)
        return CameraCalib(channel, sd.filename, *self._calib[sd.calibrated_sensor_token])


def load_samples(dataroot: Path, version: str, split: str, split_file: Path | None = None) -> list[Sample]:
    """The samples of :class:`NuScenesSamples` as a list."""
    return list(NuScenesSamples(dataroot, version, split, split_file))


def keyframe_table(dataroot: Path, version: str) -> KeyframeTable:
    """Every keyframe of the version's tables (LIDAR_TOP ego pose), its scene, map and official split.

    Keyframes come from :func:`read_keyframes` (the reader :func:`load_samples` uses, held equal to
    the devkit's ``NuScenes``); the official split of each scene from the devkit's
    ``create_splits_scenes``, among the splits of ``version`` (``train`` / ``val`` of
    v1.0-trainval, ``mini_train`` / ``mini_val`` of v1.0-mini).
    """
    from nuscenes.utils.splits import create_splits_scenes

    table_root = _table_root(dataroot, version)
    if version not in SPLITS_OF_VERSION:
        raise ConfigError(f"unknown nuScenes version {version!r}; known: {', '.join(SPLITS_OF_VERSION)}")
    tables = read_keyframes(table_root, ("LIDAR_TOP",))
    devkit = create_splits_scenes(verbose=False)
    official: dict[str, str] = {}
    for split in SPLITS_OF_VERSION[version]:
        if split in ("train_detect", "train_track"):  # subsets of train
            continue
        for name in devkit[split]:
            official.setdefault(name, split)
    tokens, units, cities, xy = [], [], [], []
    for scene in sorted(tables.scenes, key=lambda s: s["name"]):
        city = tables.log_location[scene["log_token"]]
        token = scene["first_sample_token"]
        while token:
            lidar = tables.keyframes.get(token, {}).get("LIDAR_TOP")
            if lidar is not None:
                t = tables.ego_pose[lidar.ego_pose_token][0]
                tokens.append(token)
                units.append(scene["name"])
                cities.append(city)
                xy.append((float(t[0]), float(t[1])))
            token = tables.sample[token][1]
    if not tokens:
        raise InputFileError(f"{table_root} holds no keyframe with a LIDAR_TOP pose")
    names = {s["name"] for s in tables.scenes}
    return KeyframeTable(
        tuple(tokens),
        tuple(units),
        tuple(cities),
        np.asarray(xy, np.float64).reshape(-1, 2),
        {u: official.get(u, "") for u in sorted(names)},
        "scene",
    )


def _table_root(dataroot: Path, version: str) -> Path:
    table_root = Path(dataroot) / version
    if not (table_root / "sample.json").is_file():
        raise InputFileError(
            f"{table_root} has no nuScenes tables (sample.json ...): check --dataroot and --version"
        )
    return table_root


def load_samples_devkit(
    dataroot: Path, version: str, split: str, split_file: Path | None = None
) -> list[Sample]:
    """:func:`load_samples` through the devkit's ``NuScenes`` (every table in memory): the reference."""
    table_root = _table_root(dataroot, version)
    from nuscenes.nuscenes import NuScenes

    names = set(split_scenes(version, split, split_file))
    nusc = NuScenes(version=version, dataroot=str(dataroot), verbose=False)
    out: list[Sample] = []
    for scene in sorted(nusc.scene, key=lambda s: s["name"]):
        if scene["name"] not in names:
            continue
        city = nusc.get("log", scene["log_token"])["location"]
        token = scene["first_sample_token"]
        while token:
            sample = nusc.get("sample", token)
            out.append(_sample(nusc, sample, city))
            token = sample["next"]
    if not out:
        raise InputFileError(
            f"no scene of split {split!r} is in {table_root} ({len(nusc.scene)} scenes there)"
        )
    return out


def _sample(nusc: Any, sample: dict[str, Any], city: str) -> Sample:
    lidar = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
    pose = nusc.get("ego_pose", lidar["ego_pose_token"])
    yaw = float(yaw_from_quaternion(np.asarray(pose["rotation"])))
    cams = []
    for channel in CAMERA_CHANNELS:
        if channel not in sample["data"]:
            continue
        sd = nusc.get("sample_data", sample["data"][channel])
        cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        ext = Se3.from_quaternion(cs["rotation"], cs["translation"]).matrix()
        cams.append(
            CameraCalib(channel, sd["filename"], np.asarray(cs["camera_intrinsic"], dtype=np.float64), ext)
        )
    return Sample(
        sample["token"],
        city,
        int(sample["timestamp"]),
        (float(pose["translation"][0]), float(pose["translation"][1]), yaw),
        tuple(cams),
    )


# Characters of a table file read at a time by iter_table_rows.
_CHUNK_CHARS: Final[int] = 1 << 24
_SEPARATORS = re.compile(r"[\s,]*")
_NOT_KEY_FRAME = re.compile(r'"is_key_frame"\s*:\s*false')
_TOKEN = re.compile(r'"token"\s*:\s*"([^"]*)"')


def iter_table_rows(path: Path, keep: Callable[[str], bool] | None = None) -> Iterator[dict[str, Any]]:
    """The rows of a nuScenes table file (a JSON array of objects), one at a time.

    ``keep`` sees each row's JSON text and decides whether it is decoded at all: a table of
    millions of rows streams through in one pass without its rows ever being held together.

    Kept rather than msgspec or ijson (``python bench/bench_libraries.py --parts tables`` on the
    full-size v1.0-trainval tables, 2.6 M ``sample_data`` rows, 1.26 GB; bench/RESULTS.md): this
    reader 15.9 s and 273 MB; msgspec 15.2 s but 2,668 MB (it decodes only whole documents, so it
    holds the file as bytes plus a Struct per row); this splitter with msgspec decoding the kept
    rows 13.7 s and 317 MB (+16 % memory); ijson 25.9 s and 166 MB (it decodes every row, where this
    skips the sweeps undecoded). None is within 10 % on both time and memory.
    """
    decoder = json.JSONDecoder()
    with open(path, encoding="utf-8") as fh:
        buf, pos = fh.read(_CHUNK_CHARS), 0
        start = buf.find("[")
        if start < 0:
            raise InputFileError(f"{path} is not a nuScenes table (a JSON array of rows)")
        pos = start + 1
        while True:
            pos = _SEPARATORS.match(buf, pos).end()  # type: ignore[union-attr]
            end = buf.find("}", pos)
            if pos < len(buf) and buf[pos] == "]":
                return
            if end < 0:  # the row runs on into the next chunk
                more = fh.read(_CHUNK_CHARS)
                if not more:
                    raise InputFileError(f"{path} ends inside a row: the table file is truncated")
                buf, pos = buf[pos:] + more, 0
                continue
            if buf[pos] != "{":
                raise InputFileError(f"{path}: expected a row object at character {pos} of a chunk")
            text = buf[pos : end + 1]
            # The first "}" closes the row unless the row nests an object or that "}" sits in a string
            # (an odd count of quotes before it; escapes make counting unsafe): then decode in full.
            if "{" in text[1:] or text.count('"') % 2 or "\\" in text:
                try:
                    row, stop = decoder.raw_decode(buf, pos)
                except json.JSONDecodeError:
                    more = fh.read(_CHUNK_CHARS)
                    if not more:
                        raise InputFileError(f"{path} is not valid JSON near a row") from None
                    buf, pos = buf[pos:] + more, 0
                    continue
                text, pos = buf[pos:stop], stop
                if keep is None or keep(text):
                    yield row
                continue
            pos = end + 1
            if keep is None or keep(text):
                yield json.loads(text)


class KeyframeRow(NamedTuple):
    """What a sample needs of one keyframe sample_data row."""

    filename: str
    ego_pose_token: str
    calibrated_sensor_token: str


@dataclass(frozen=True)
class KeyframeTables:
    """The parts of a table set that samples are made of (see :func:`read_keyframes`)."""

    scenes: list[dict[str, Any]]
    log_location: dict[str, str]
    #: sample token -> (timestamp_us, next sample token)
    sample: dict[str, tuple[int, str]]
    #: sample token -> channel -> its keyframe sample_data row (the devkit's ``sample["data"]``)
    keyframes: dict[str, dict[str, KeyframeRow]]
    #: ego_pose token -> (translation, rotation quaternion w, x, y, z); LIDAR_TOP keyframes only
    ego_pose: dict[str, tuple[list[float], list[float]]]
    #: calibrated_sensor token -> (rotation, translation, camera_intrinsic)
    calibrated_sensor: dict[str, tuple[list[float], list[float], list[list[float]]]]


def read_keyframes(table_root: Path, channels: tuple[str, ...]) -> KeyframeTables:
    """Scenes, logs, samples, the keyframe sample_data rows of ``channels`` and their poses.

    As the devkit builds ``sample["data"]``: each keyframe row of a sample is filed under its
    sensor's channel, a later row of the same channel replacing an earlier one. sample_data and
    ego_pose are streamed (:func:`iter_table_rows`): sweeps are skipped undecoded and only the
    LIDAR_TOP keyframes' poses are kept.
    """

    def table(name: str) -> list[dict[str, Any]]:
        return list(iter_table_rows(table_root / f"{name}.json"))

    channel_of_sensor = {r["token"]: r["channel"] for r in table("sensor")}
    calib: dict[str, tuple[list[float], list[float], list[list[float]]]] = {}
    channel_of_calib: dict[str, str] = {}
    for r in table("calibrated_sensor"):
        calib[r["token"]] = (r["rotation"], r["translation"], r["camera_intrinsic"])
        channel_of_calib[r["token"]] = channel_of_sensor[r["sensor_token"]]
    wanted = set(channels)
    keyframes: dict[str, dict[str, KeyframeRow]] = {}
    lidar_poses: set[str] = set()
    for r in iter_table_rows(table_root / "sample_data.json", lambda t: _NOT_KEY_FRAME.search(t) is None):
        channel = channel_of_calib[r["calibrated_sensor_token"]]
        if not r["is_key_frame"] or channel not in wanted:
            continue
        keyframes.setdefault(r["sample_token"], {})[channel] = KeyframeRow(
            r["filename"], r["ego_pose_token"], r["calibrated_sensor_token"]
        )
    for data in keyframes.values():
        if "LIDAR_TOP" in data:
            lidar_poses.add(data["LIDAR_TOP"].ego_pose_token)

    def is_lidar_pose(text: str) -> bool:
        m = _TOKEN.search(text)
        return m is not None and m.group(1) in lidar_poses

    poses = {
        r["token"]: (r["translation"], r["rotation"])
        for r in iter_table_rows(table_root / "ego_pose.json", is_lidar_pose)
    }
    return KeyframeTables(
        scenes=table("scene"),
        log_location={r["token"]: r["location"] for r in table("log")},
        sample={r["token"]: (int(r["timestamp"]), r["next"]) for r in table("sample")},
        keyframes=keyframes,
        ego_pose=poses,
        calibrated_sensor={k: v for k, v in calib.items() if channel_of_calib[k] in wanted},
    )


def _expansion(dataroot: Path, map_name: str) -> Any:
    """The devkit's ``NuScenesMap`` of ``map_name``; one error line when the file is missing or bad."""
    path = Path(dataroot) / "maps" / "expansion" / f"{map_name}.json"
    if not path.is_file():
        raise InputFileError(
            f"{path} not found: the dataroot needs the nuScenes map expansion (v1.3) in maps/expansion/"
        )
    from nuscenes.map_expansion.map_api import NuScenesMap

    try:
        return NuScenesMap(dataroot=str(dataroot), map_name=map_name)
    except Exception as exc:  # the devkit raises bare Exception / KeyError on malformed files
        raise InputFileError(f"{path} could not be read by the nuScenes devkit: {exc}") from exc


def road_surface(dataroot: Path, map_name: str) -> RoadSurface:
    """road_segment and lane polygons of ``<dataroot>/maps/expansion/<map_name>.json`` (devkit)."""
    nmap = _expansion(dataroot, map_name)
    path = Path(dataroot) / "maps" / "expansion" / f"{map_name}.json"
    polys: list[Any] = []
    junctions: list[Any] = []
    for layer in ("road_segment", "lane"):
        for rec in getattr(nmap, layer):
            poly = shapely.make_valid(nmap.extract_polygon(rec["polygon_token"]))
            polys.extend(polygon_parts(poly))
            if layer == "road_segment" and rec.get("is_intersection"):
                junctions.extend(polygon_parts(poly))
    if not polys:
        raise InputFileError(f"{path} has no road_segment or lane polygons")
    return RoadSurface(tuple(polys), tuple(junctions), str(path))


def gt_layers(dataroot: Path, map_name: str, divider_width_m: float) -> CityLayers:
    """lane, road_segment (polygons), lane_divider, road_divider (lines) of a nuScenes map (devkit)."""
    nmap = _expansion(dataroot, map_name)
    out = CityLayers([])
    for name in ("lane", "road_segment"):
        geoms: list[shapely.Geometry] = []
        for rec in getattr(nmap, name):
            polys, repaired = valid_polygons(nmap.extract_polygon(rec["polygon_token"]))
            out.repaired_polygons += repaired
            geoms.extend(polys)
        out.layers.append(Layer.from_geometries(name, "polygon", geoms))
    for name in ("lane_divider", "road_divider"):
        lines = [nmap.extract_line(rec["line_token"]) for rec in getattr(nmap, name)]
        out.dropped_empty += sum(1 for ln in lines if ln.is_empty)
        out.layers.append(
            Layer.from_geometries(name, "line", [ln for ln in lines if not ln.is_empty], divider_width_m)
        )
    return out


class NuScenesAdapter:
    """nuScenes (devkit tables + map expansion v1.3): the ``nuscenes`` dataset adapter."""

    name = "nuscenes"
    gt_channels = GT_CHANNELS
    road_channels = ROAD_CHANNELS
    fixed_canvas = True

    def city(self, name: str) -> City:
        """The nuScenes map called ``name``."""
        return nuscenes_city(name)

    def projection_method(self, method: str) -> str:
        """Every method of :data:`sdprep.frames.projection.METHODS` applies to nuScenes maps."""
        if method not in METHODS:
            raise ConfigError(f"unknown method {method!r}; known: {', '.join(METHODS)}")
        return method

    def record_version(self, version: str | None) -> str | None:
        """The table version, as given."""
        return version

    def load_samples(
        self, dataroot: Path, split: str, version: str | None, split_file: Path | None, frame_stride: int
    ) -> list[Sample]:
        """Keyframes of the split (``frame_stride`` does not apply: keyframes are 2 Hz already)."""
        return list(self.sample_source(dataroot, split, version, split_file, frame_stride))

    def sample_source(
        self, dataroot: Path, split: str, version: str | None, split_file: Path | None, frame_stride: int
    ) -> NuScenesSamples:
        """:meth:`load_samples` as a source that makes them as it is iterated (tables read once)."""
        return NuScenesSamples(dataroot, version or "v1.0-mini", split, split_file)

    def keyframe_table(self, dataroot: Path, version: str | None, frame_stride: int) -> KeyframeTable:
        """Every keyframe of the version's tables (``frame_stride`` does not apply: keyframes are 2 Hz)."""
        return keyframe_table(dataroot, version or "v1.0-mini")

    def road_surface(self, dataroot: Path, city: str) -> RoadSurface:
        """road_segment and lane polygons of the map."""
        return road_surface(dataroot, city)

    def road_dividers(self, dataroot: Path, city: str) -> tuple[shapely.LineString, ...]:
        """The map expansion's road_divider lines (devkit)."""
        nmap = _expansion(dataroot, city)
        lines = (nmap.extract_line(rec["line_token"]) for rec in nmap.road_divider)
        return tuple(ln for ln in lines if not ln.is_empty)

    def gt_layers(self, dataroot: Path, city: str, line_width_m: float) -> CityLayers:
        """The four GT layers of the map."""
        return gt_layers(dataroot, city, line_width_m)

    def map_box(
        self, city: City, surface: RoadSurface | None, margin_m: float
    ) -> tuple[float, float, float, float]:
        """The map's canvas (the devkit's fixed extent) grown by ``margin_m``."""
        if not isinstance(city, NuScenesCity):
            raise ConfigError(f"{city.name} is not a nuScenes map")
        return (-margin_m, -margin_m, city.extent_m[0] + margin_m, city.extent_m[1] + margin_m)


@dataclass(frozen=True)
class LaneCentreline:
    """A lane or lane_connector record as MapTRv2's centreline GT reads it (map frame, metres).

    ``line`` is the record's ``arcline_path_3`` discretised by the devkit (``discretize_lanes``) and
    rounded to the millimetre, as MapTRv2's converter rounds it; ``incoming`` / ``outgoing`` are the
    map's ``connectivity`` lists (empty where the map has no entry for the token).
    """

    token: str
    polygon: shapely.Polygon
    line: shapely.LineString
    incoming: tuple[str, ...]
    outgoing: tuple[str, ...]


@dataclass(frozen=True)
class VectorMapRecords:
    """The HD-map records MapTRv2's vector GT is made of, as shapely geometry in record order.

    As MapTRv2's ``VectorizedLocalMap`` takes them from the devkit: divider lines with at least one
    node; ped_crossing, road_segment and lane polygons that are valid (it skips invalid ones
    silently; :attr:`invalid_polygons` counts those of these three layers); centrelines of the
    lane_connector records, then of the lane records, whose polygon is valid. A record without a
    polygon token, or whose arcline path discretises to fewer than two points, has no centreline
    (MapTRv2 raises on the latter: :attr:`dropped_centrelines` counts them).
    """

    map_name: str
    road_divider: tuple[shapely.LineString, ...]
    lane_divider: tuple[shapely.LineString, ...]
    ped_crossing: tuple[shapely.Polygon, ...]
    road_segment: tuple[shapely.Polygon, ...]
    lane: tuple[shapely.Polygon, ...]
    centrelines: tuple[LaneCentreline, ...]
    invalid_polygons: int = 0
    dropped_centrelines: int = 0


#: MapTRv2's centreline discretisation step (``discretize_lanes(..., 0.5)`` in its converter).
CENTRELINE_STEP_M: Final[float] = 0.5


def vector_map_records(dataroot: Path, map_name: str, step_m: float = CENTRELINE_STEP_M) -> VectorMapRecords:
    """:func:`vector_map_records_of` for ``<dataroot>/maps/expansion/<map_name>.json`` (devkit)."""
    return vector_map_records_of(_expansion(dataroot, map_name), map_name, step_m)


def vector_map_records_of(nmap: Any, map_name: str, step_m: float = CENTRELINE_STEP_M) -> VectorMapRecords:
    """The vector-GT records of a devkit ``NuScenesMap`` (already loaded), read once per map."""
    invalid = 0

    def lines(layer: str) -> tuple[shapely.LineString, ...]:
        out = (nmap.extract_line(rec["line_token"]) for rec in getattr(nmap, layer))
        return tuple(ln for ln in out if not ln.is_empty)

    def polygons(layer: str) -> tuple[shapely.Polygon, ...]:
        nonlocal invalid
        out = []
        for rec in getattr(nmap, layer):
            poly = nmap.extract_polygon(rec["polygon_token"])
            if poly.is_valid:
                out.append(poly)
            else:
                invalid += 1
        return tuple(out)

    centrelines: list[LaneCentreline] = []
    dropped = 0
    for layer in ("lane_connector", "lane"):  # MapTRv2's centerline_classes, in its order
        for rec in getattr(nmap, layer):
            if rec.get("polygon_token") is None:
                continue
            poly = nmap.extract_polygon(rec["polygon_token"])
            if not poly.is_valid:  # counted by polygons("lane") for lanes
                continue
            poses = nmap.discretize_lanes([rec["token"]], step_m)[rec["token"]]
            if len(poses) < 2:
                dropped += 1
                continue
            xy = np.asarray(poses, dtype=np.float64)[:, :2].round(3)
            links = nmap.connectivity.get(rec["token"], {})
            centrelines.append(
                LaneCentreline(
                    rec["token"],
                    poly,
                    shapely.LineString(xy),
                    tuple(links.get("incoming", [])),
                    tuple(links.get("outgoing", [])),
                )
            )
    return VectorMapRecords(
        map_name,
        road_divider=lines("road_divider"),
        lane_divider=lines("lane_divider"),
        ped_crossing=polygons("ped_crossing"),
        road_segment=polygons("road_segment"),
        lane=polygons("lane"),
        centrelines=tuple(centrelines),
        invalid_polygons=invalid,
        dropped_centrelines=dropped,
    )

"""Generated worlds load through the real devkit, av2 API and pyosmium, and hold the truth."""

from __future__ import annotations

import json

import cv2
import numpy as np
import osmium
import pytest
import shapely
from pyproj import Proj, Transformer

from sdprep.errors import ConfigError, InputFileError, SchemaError, UnknownCityError
from sdprep.frames import nuscenes_city, projection_for
from sdprep.synthetic import Misalignment, World, WorldConfig, build_world
from sdprep.synthetic.hdmap import build_hd_geometry
from sdprep.synthetic.network import make_network
from sdprep.synthetic.world import DEFAULT_WORLD_ORIGIN_M

CAMERAS = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_FRONT_LEFT")


def test_devkit_loads_the_13_tables_and_keyframes(boston_world: World):
    from nuscenes.nuscenes import NuScenes
    from nuscenes.utils.splits import create_splits_scenes

    nusc = NuScenes(version="v1.0-mini", dataroot=str(boston_world.dataroot), verbose=False)
    assert len(nusc.scene) == 4 and len(nusc.sample) == 24
    assert nusc.get("log", nusc.scene[0]["log_token"])["location"] == "boston-seaport"
    splits = create_splits_scenes(verbose=False)
    names = {s["name"] for s in nusc.scene}
    assert names <= set(splits["mini_train"]) | set(splits["mini_val"])
    assert names & set(splits["mini_val"])
    sample = nusc.sample[5]
    assert set(sample["data"]) == {"LIDAR_TOP", *CAMERAS}
    for channel in CAMERAS:
        sd = nusc.get("sample_data", sample["data"][channel])
        cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        k = np.array(cs["camera_intrinsic"])
        assert k.shape == (3, 3) and k[0, 0] > 0 and abs(k[0, 2] - sd["width"] / 2) < 1
        img = cv2.imread(nusc.get_sample_data_path(sd["token"]))
        assert img.shape == (sd["height"], sd["width"], 3)
    from nuscenes.utils.data_classes import LidarPointCloud

    pc = LidarPointCloud.from_file(nusc.get_sample_data_path(sample["data"]["LIDAR_TOP"]))
    assert pc.points.shape[0] == 4 and pc.points.shape[1] > 1000
    # ego poses are the truth's drives: the LIDAR_TOP pose lies on a lane of the HD map
    pose = nusc.get("ego_pose", nusc.get("sample_data", sample["data"]["LIDAR_TOP"])["ego_pose_token"])
    from nuscenes.map_expansion.map_api import NuScenesMap

    nmap = NuScenesMap(dataroot=str(boston_world.dataroot), map_name="boston-seaport")
    x, y = pose["translation"][:2]
    assert nmap.layers_on_point(x, y)["road_segment"] != ""


def test_devkit_map_api_reads_the_expansion(boston_world: World):
    from nuscenes.map_expansion.map_api import NuScenesMap

    nmap = NuScenesMap(dataroot=str(boston_world.dataroot), map_name="boston-seaport")
    for layer in ("lane", "road_segment", "lane_divider", "road_divider", "drivable_area"):
        assert len(getattr(nmap, layer)) > 0, layer
    assert any(r["is_intersection"] for r in nmap.road_segment)
    x0, y0, x1, y1 = boston_world.truth["hd_extent_m"]
    centre = ((x0 + x1) / 2, (y0 + y1) / 2)
    mask = nmap.get_map_mask(
        (*centre, y1 - y0, x1 - x0), 0.0, ["road_segment", "lane"], canvas_size=(200, 250)
    )
    assert mask.shape == (2, 200, 250) and 0.05 < mask[0].mean() < 0.6
    polys = [nmap.extract_polygon(r["polygon_token"]) for r in nmap.lane]
    assert all(p.is_valid for p in polys)


def test_cameras_show_the_road_ahead(boston_world: World):
    """The front camera's lower centre is road (dark grey); its sky is bright and bluish."""
    from nuscenes.nuscenes import NuScenes

    nusc = NuScenes(version="v1.0-mini", dataroot=str(boston_world.dataroot), verbose=False)
    sd = nusc.get("sample_data", nusc.sample[0]["data"]["CAM_FRONT"])
    img = cv2.imread(nusc.get_sample_data_path(sd["token"])).astype(float)
    h, w = img.shape[:2]
    road = img[int(0.9 * h) :, int(0.45 * w) : int(0.55 * w)].mean(axis=(0, 1))
    sky = img[: int(0.2 * h)].mean(axis=(0, 1))
    assert road.max() < 110 and abs(road[0] - road[2]) < 25  # grey asphalt
    assert sky.mean() > 170 and sky[0] > sky[2]  # BGR: blue above red


def test_av2_api_reads_the_logs(av2_world: World):
    from av2.map.map_api import ArgoverseStaticMap
    from av2.utils.io import read_city_SE3_ego

    logs = sorted(p for p in av2_world.dataroot.glob("*/*") if p.is_dir())
    assert len(logs) == 3 and {p.parent.name for p in logs} == {"train", "val"}
    for log_dir in logs:
        archive = next((log_dir / "map").glob("log_map_archive_*.json"))
        assert archive.name.split("____")[1].startswith("PIT_city_")
        static_map = ArgoverseStaticMap.from_json(archive)
        assert len(static_map.vector_lane_segments) > 20 and len(static_map.vector_drivable_areas) > 5
        poses = read_city_SE3_ego(log_dir)
        assert len(poses) == 16
        ts, pose = next(iter(poses.items()))
        xy = pose.translation[:2]
        areas = [shapely.Polygon(a.xyz[:, :2]) for a in static_map.vector_drivable_areas.values()]
        assert any(a.buffer(0.5).contains(shapely.Point(xy)) for a in areas)


def _osm_counts(path):
    counts = {"nodes": 0, "ways": 0}
    for obj in osmium.FileProcessor(str(path)):
        if obj.is_node():
            counts["nodes"] += 1
        elif obj.is_way():
            counts["ways"] += 1
    return counts


def test_pyosmium_reads_every_format_with_the_recorded_counts(boston_world: World):
    truth = boston_world.truth["osm_counts"]
    assert len(boston_world.osm_paths) == 4
    for path in boston_world.osm_paths:
        assert _osm_counts(path) == {"nodes": truth["nodes"], "ways": truth["ways"]}, path.name
    tags = [
        dict(w.tags)
        for w in osmium.FileProcessor(str(boston_world.osm_paths[1])).with_filter(
            osmium.filter.EntityFilter(osmium.osm.WAY)
        )
    ]
    highways = {t.get("highway") for t in tags}
    assert {"primary", "secondary", "tertiary", "residential", "service"} <= highways
    assert {
        "footway",
        "cycleway",
        "steps",
        "path",
        "construction",
        "proposed",
        "track",
        "pedestrian",
    } <= highways
    assert any(t.get("oneway") == "yes" for t in tags) and any(t.get("building") == "yes" for t in tags)
    assert any(t.get("railway") == "rail" for t in tags)


def _osm_road_points(path):
    """(N, 2) lon/lat of the nodes of road ways, read with pyosmium (node locations on ways)."""
    fp = osmium.FileProcessor(str(path)).with_locations()
    pts = []
    for obj in fp:
        if obj.is_way() and obj.tags.get("highway") in {"primary", "secondary", "tertiary", "residential"}:
            pts.extend((n.lon, n.lat) for n in obj.nodes)
    return np.array(pts)


@pytest.mark.parametrize("fixture", ["boston_world", "onenorth_world"])
def test_osm_nodes_land_on_the_road_centres_once_the_recorded_correction_is_applied(fixture, request):
    """Independent placement check: pyproj EPSG:3857 / k, then the truth's correction -> HD road centres."""
    world: World = request.getfixturevalue(fixture)
    city = nuscenes_city(world.city)
    lonlat = _osm_road_points(world.osm_paths[0])
    to3857 = Transformer.from_crs("EPSG:4326", "EPSG:3857", always_xy=True)
    ox, oy = to3857.transform(city.origin_lon, city.origin_lat)
    px, py = to3857.transform(lonlat[:, 0], lonlat[:, 1])
    k = Proj("EPSG:3857").get_factors(city.origin_lon, city.origin_lat).meridional_scale
    p = np.column_stack([px - ox, py - oy]) / k
    corr = world.truth["refinement_true"]
    yaw = np.radians(corr["yaw_deg"])
    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    p_true = corr["scale"] * p @ rot.T + [corr["dx_m"], corr["dy_m"]]
    rng = np.random.default_rng(world.truth["seed"])
    network = make_network(DEFAULT_WORLD_ORIGIN_M[city.name], rng, 900.0)
    centrelines = shapely.union_all([r.line for r in network.osm_roads()])
    d_true = shapely.distance(centrelines, shapely.points(p_true))
    d_raw = shapely.distance(centrelines, shapely.points(p))
    assert np.median(d_true) < 0.05 and np.max(d_true) < 0.1  # OSM's 1e-7 deg storage is ~1 cm
    if corr["dx_m"] or corr["dy_m"]:
        assert np.median(d_raw) > 1.0  # along-road shifts do not count, so less than |t|


def test_world_is_reproducible_and_schema_checked(tmp_path):
    cfg = WorldConfig(
        city="queenstown",
        seed=11,
        n_scenes=2,
        keyframes_per_scene=2,
        image_width_px=64,
        misalignment=Misalignment(1.0, 2.0, -0.2, 1.001),
    )
    a = build_world(cfg, tmp_path / "a")
    b = build_world(cfg, tmp_path / "b")
    assert (a.root / "osm/singapore-queenstown.osm").read_bytes() == (
        b.root / "osm/singapore-queenstown.osm"
    ).read_bytes()
    exp = "nuscenes/maps/expansion/singapore-queenstown.json"
    assert (a.root / exp).read_bytes() == (b.root / exp).read_bytes()
    assert World.load(a.root).truth == a.truth
    truth = json.loads((a.root / "world.json").read_text())
    truth["refinement_true"]["scale"] = -1
    (a.root / "world.json").write_text(json.dumps(truth))
    with pytest.raises(SchemaError, match="refinement_true"):
        World.load(a.root)
    with pytest.raises(InputFileError, match="not empty"):
        build_world(cfg, b.root)
    # over an earlier world (as sdprep demo rebuilds its own): the same files again
    (b.root / "stale.txt").write_text("from before")
    again = build_world(cfg, b.root, overwrite=True)
    assert not (b.root / "stale.txt").exists()
    assert (again.root / exp).read_bytes() == (a.root / exp).read_bytes()
    with pytest.raises(InputFileError, match="not a complete sdprep world"):
        World.load(tmp_path)


def test_bad_world_configs_are_refused():
    with pytest.raises(UnknownCityError):
        WorldConfig(city="atlantis")
    with pytest.raises(ConfigError):
        WorldConfig(osm_formats=("shp",))
    with pytest.raises(ConfigError):
        Misalignment(scale=0.0)


def test_hd_map_has_the_features_the_pipeline_must_handle():
    rng = np.random.default_rng(0)
    net = make_network((700.0, 600.0), rng)
    geom = build_hd_geometry(net)
    assert sum(1 for _, j in geom.road_segments if j) >= 6  # junctions
    assert len(geom.lane_dividers) > 10 and len(geom.road_dividers) > 10
    assert any(not r.in_hd_map for r in net.roads) and any(not r.in_osm for r in net.roads)
    assert any(r.oneway for r in net.roads)
    # dividers that curve: a straight patch edge can cut them more than once (the devkit's TypeError)
    curvy = [
        d
        for d in geom.lane_dividers + geom.road_dividers
        if d.length > 50 and shapely.LineString([d.coords[0], d.coords[-1]]).length < 0.999 * d.length
    ]
    assert curvy


def test_paper_and_mercator_projections_differ_by_the_expected_amount():
    """Sanity for the later align stage: 1.35 vs 1.35282 is 0.21 %, 4.2 m at 2 km from the origin.

    The point and both expected map positions come from pyproj (EPSG:3857 and its scale factor at the
    origin), not from sdprep's projection or k.
    """
    city = nuscenes_city("boston")
    lat0, lon0 = 42.336849169438615, -71.05785369873047  # the published boston-seaport map origin
    k = Proj("EPSG:3857").get_factors(lon0, lat0).meridional_scale
    to3857 = Transformer.from_crs("EPSG:4326", "EPSG:3857", always_xy=True)
    x0, y0 = to3857.transform(lon0, lat0)
    lon, lat = to3857.transform(x0 + 2000.0 * k, y0, direction="INVERSE")  # 2 km east in true metres
    x_mercator = projection_for(city, "mercator").wgs84_to_map(np.array([lat]), np.array([lon]))[0, 0]
    x_paper = projection_for(city, "paper").wgs84_to_map(np.array([lat]), np.array([lon]))[0, 0]
    assert x_mercator == pytest.approx(2000.0, abs=1e-6)
    assert x_paper == pytest.approx(2000.0 * k / 1.35, abs=1e-6)
    assert 4.0 < x_paper - x_mercator < 4.4

"""verify's camera sheet of a real nuScenes keyframe on its real map (docs/verify.md), and the camera fits.

A keyframe folder (six real 1600 x 900 JPEGs, ``calibration.json`` with its real calibrated_sensor
and ego_pose records: ../shared/data/nuscenes-cameras-on-map/<token>/ or nuscenes-cameras/<token>/)
is added as a one-sample scene to a copy of ../shared/data/nuscenes-real-subset (real HD-map
excerpts and the real OSM of boston-seaport and singapore-onenorth), which the real nuScenes
devkit then loads; ``sdprep align --refine --correction similarity`` aligns the OSM, ``sdprep
rasterize`` stores the keyframe (camera cache on), and ``sdprep verify`` checks and draws it.

The keyframe's map is found in the subset from its ``nuscenes_real_subset_sample_token`` or its
``scene_name`` (its scene's log), else given (``--city``). Where the ego stands on the excerpts'
drivable area (the keyframes of nuscenes-cameras-on-map), the store's GT holds the real lanes,
lane dividers and road dividers around it. Where it does not (the keyframe of nuscenes-cameras,
~500 m from the excerpts of singapore-onenorth), the map's semantic prior stands in for the road:
``maps/<token>.png``, the real drivable area of the whole map at 0.1 m a pixel (the raster the
devkit's ``MapMask`` reads); its drivable area within :data:`PRIOR_RADIUS_M` of the keyframe is
traced into polygons (``cv2.findContours``, holes kept) and written into the copy's map expansion
as ``road_segment`` records (the subset has none), its orientation checked first against the
excerpts' own drivable area (:func:`prior_agreement`).

    python docs/figures/make_real_camera_figure.py --out /tmp/realcam
    # docs/figures/verify_cameras_real.png (the on-map keyframe's sheet) and
    # docs/figures/camera_fit_real.png (its CAM_FRONT and CAM_BACK under --camera-fit squash and lss)
"""

from __future__ import annotations

import argparse
import gzip
import hashlib
import json
import shutil
from pathlib import Path
from typing import Any, NamedTuple

import cv2
import numpy as np
import shapely
from shapely.geometry import Point, Polygon

SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "data"
SUBSET = SHARED / "nuscenes-real-subset"
#: The keyframe of docs/verify.md's figure: scene-0103 of boston-seaport, inside the HD excerpts.
ON_MAP_KEYFRAME = SHARED / "nuscenes-cameras-on-map" / "3950bd41f74548429c0f7700ff3d8269"
#: The trainval keyframe off the excerpts and its map (PROVENANCE.md: log n015-2018-07-18, Singapore
#: one-north; its calibration names no scene of the subset).
OFF_MAP_KEYFRAME = SHARED / "nuscenes-cameras" / "e93e98b63d3b40209056d129dc53ceee"
OFF_MAP_CITY = "singapore-onenorth"
#: The semantic prior's resolution (metres a pixel), as the devkit's MapMask reads it.
PRIOR_RES_M = 0.1
#: Drivable area traced from the prior within this distance of the keyframe (covers the 400 x 96 m
#: tile turned any way: its half diagonal is 206 m).
PRIOR_RADIUS_M = 260.0


def _table(root: Path, name: str) -> list[dict]:
    return json.loads((root / "v1.0-mini" / f"{name}.json").read_text())


def _write(root: Path, name: str, rows: list[dict]) -> None:
    (root / "v1.0-mini" / f"{name}.json").write_text(json.dumps(rows))


def _prior(root: Path, city: str) -> np.ndarray:
    """The semantic prior of ``city`` (rows: y from the top of the canvas down, columns: x), bool."""
    tables = {n: _table(root, n) for n in ("log", "map")}
    logs = {lg["token"] for lg in tables["log"] if lg["location"] == city}
    png = (
        root
        / "maps"
        / next(m["filename"] for m in tables["map"] if logs & set(m["log_tokens"])).split("/")[-1]
    )
    img = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise SystemExit(f"{png}: cannot read the semantic prior")
    return np.asarray(img > 127)


def _to_rows_cols(prior: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Map-frame (x, y) (N, 2) -> (col, row) of the prior, as MapMask: col = x / res, row = H - y / res."""
    return np.stack([xy[:, 0] / PRIOR_RES_M, prior.shape[0] - xy[:, 1] / PRIOR_RES_M], axis=1)


def prior_agreement(prior: np.ndarray, expansion: dict) -> tuple[float, float]:
    """Fraction of the excerpts' drivable area the prior marks drivable: as read, and flipped in y.

    The first near 1 and the second far below it confirm the orientation of :func:`_to_rows_cols`.
    """
    nodes = {n["token"]: (n["x"], n["y"]) for n in expansion["node"]}
    polys = {p["token"]: p for p in expansion["polygon"]}
    mask = np.zeros(prior.shape, np.uint8)
    for area in expansion["drivable_area"]:
        for tok in area["polygon_tokens"]:
            rings = [polys[tok]["exterior_node_tokens"], *(h["node_tokens"] for h in polys[tok]["holes"])]
            for k, ring in enumerate(rings):
                px = np.round(_to_rows_cols(prior, np.array([nodes[t] for t in ring])) - 0.5)
                cv2.fillPoly(mask, [px.astype(np.int32)], 0 if k else 1)
    inside = mask.astype(bool)
    return float(prior[inside].mean()), float(prior[::-1][inside].mean())


def prior_road_segments(prior: np.ndarray, centre_xy: tuple[float, float]) -> list[Polygon]:
    """The prior's drivable area within PRIOR_RADIUS_M of ``centre_xy`` as map-frame polygons."""
    h = prior.shape[0]
    c0, r0 = (int(v) for v in _to_rows_cols(prior, np.array([centre_xy]))[0])
    n = int(PRIOR_RADIUS_M / PRIOR_RES_M)
    cs, rs = max(c0 - n, 0), max(r0 - n, 0)
    crop = np.ascontiguousarray(prior[rs : r0 + n, cs : c0 + n], dtype=np.uint8)
    contours, hierarchy = cv2.findContours(crop, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if hierarchy is None:
        return []

    def ring(k: int) -> np.ndarray:
        # pixel centres (col, row) of the crop -> map frame x, y
        pts = contours[k][:, 0, :].astype(np.float64)
        return np.stack([(pts[:, 0] + cs + 0.5) * PRIOR_RES_M, (h - (pts[:, 1] + rs) - 0.5) * PRIOR_RES_M], 1)

    out = []
    for k, (_, _, child, parent) in enumerate(hierarchy[0]):
        if parent != -1 or len(contours[k]) < 3:
            continue
        holes = []
        while child != -1:
            if len(contours[child]) >= 3:
                holes.append(ring(child))
            child = hierarchy[0][child][0]
        # half a pixel out: the contour runs through the edge pixels' centres
        poly = shapely.make_valid(Polygon(ring(k), holes)).buffer(PRIOR_RES_M / 2).simplify(PRIOR_RES_M)
        for part in getattr(poly, "geoms", [poly]):
            if isinstance(part, Polygon) and part.area >= 4.0:
                out.append(part)
    return out


def add_road_segments(expansion: dict, polygons: list[Polygon]) -> int:
    """``polygons`` as road_segment records (with their polygon and node records); how many."""

    def nodes(coords: Any, tag: str) -> list[str]:
        toks = []
        for j, (x, y) in enumerate(list(coords)[:-1]):
            expansion["node"].append({"token": f"{tag}-{j}", "x": float(x), "y": float(y)})
            toks.append(f"{tag}-{j}")
        return toks

    for i, poly in enumerate(polygons):
        holes = [{"node_tokens": nodes(r.coords, f"prior-{i}-h{k}")} for k, r in enumerate(poly.interiors)]
        expansion["polygon"].append(
            {
                "token": f"prior-{i}",
                "exterior_node_tokens": nodes(poly.exterior.coords, f"prior-{i}-e"),
                "holes": holes,
            }
        )
        expansion["road_segment"].append(
            {
                "token": f"prior-road-{i}",
                "polygon_token": f"prior-{i}",
                "is_intersection": False,
                "drivable_area_token": "",
            }
        )
    return len(polygons)


def keyframe_map(tables: dict[str, list[dict]], calib: dict) -> tuple[str, str] | None:
    """(map name, log token) of the keyframe's scene in the subset, or None when it names none there.

    By ``nuscenes_real_subset_sample_token`` (the same keyframe in the subset), else ``scene_name``.
    """
    scene_token = None
    sample = calib.get("nuscenes_real_subset_sample_token")
    if sample:
        scene_token = next((s["scene_token"] for s in tables["sample"] if s["token"] == sample), None)
    if scene_token is None and calib.get("scene_name"):
        name = calib["scene_name"]
        scene_token = next((s["token"] for s in tables["scene"] if s["name"] == name), None)
    if scene_token is None:
        return None
    log_token = next(s["log_token"] for s in tables["scene"] if s["token"] == scene_token)
    return next(lg["location"] for lg in tables["log"] if lg["token"] == log_token), log_token


def on_excerpts(expansion: dict, xy: tuple[float, float]) -> bool:
    """Whether ``xy`` (map frame) lies on the drivable area of the map expansion's excerpts."""
    nodes = {n["token"]: (n["x"], n["y"]) for n in expansion["node"]}
    polys = {p["token"]: p for p in expansion["polygon"]}
    here = Point(xy)
    for area in expansion["drivable_area"]:
        for tok in area["polygon_tokens"]:
            ring = [nodes[t] for t in polys[tok]["exterior_node_tokens"]]
            holes = [[nodes[t] for t in h["node_tokens"]] for h in polys[tok]["holes"]]
            if len(ring) >= 3 and shapely.make_valid(Polygon(ring, holes)).covers(here):
                return True
    return False


def _append(rows: list[dict], row: dict) -> None:
    """``row`` added to a table, replacing a row of the same token (the keyframe's records win)."""
    rows[:] = [r for r in rows if r["token"] != row["token"]]
    rows.append(row)


class Dataroot(NamedTuple):
    """A dataroot of :func:`build_dataroot`: its folder, the keyframe's scene and map."""

    root: Path
    scene: str
    city: str


class Prepared(NamedTuple):
    """A dataroot of :func:`build_dataroot` with its alignment and the split file of the keyframe."""

    dataroot: Dataroot
    align: Path
    split: Path


def build_dataroot(out: Path, keyframe: Path = ON_MAP_KEYFRAME, city: str | None = None) -> Dataroot:
    """A copy of the real subset with ``keyframe``'s one-sample scene added, under ``out``.

    ``city``: the keyframe's map where the subset does not know its scene (:func:`keyframe_map`).
    """
    calib = json.loads((keyframe / "calibration.json").read_text())
    token = calib["sample_token"]
    root = out / "dataroot"
    if root.exists():
        shutil.rmtree(root)
    shutil.copytree(SUBSET / "v1.0-mini", root / "v1.0-mini")
    (root / "maps" / "expansion").mkdir(parents=True)
    for png in (SUBSET / "maps").glob("*.png"):
        shutil.copy(png, root / "maps" / png.name)
    for gz in (SUBSET / "maps" / "expansion").glob("*.json.gz"):
        (root / "maps" / "expansion" / gz.name[: -len(".gz")]).write_bytes(gzip.decompress(gz.read_bytes()))
    tables = {
        n: _table(root, n)
        for n in ("log", "map", "scene", "sample", "sample_data", "calibrated_sensor", "ego_pose", "sensor")
    }
    if any(s["token"] == token for s in tables["sample"]):
        raise SystemExit(f"{keyframe}: sample {token} is in the subset already; give another keyframe")
    found = keyframe_map(tables, calib)
    if found is None and city is None:
        raise SystemExit(f"{keyframe}: its scene is not in {SUBSET}: give its map (--city)")
    if found is not None and city is not None and found[0] != city:
        raise SystemExit(f"{keyframe}: its scene lies in {found[0]}, not {city}")
    if found is not None:
        city, log_token = found
    else:
        assert city is not None
        log_token = "realcam-log-" + token[:8]
        tables["log"].append(
            {
                "token": log_token,
                "logfile": "realcam-" + token,
                "vehicle": "",
                "date_captured": "",
                "location": city,
            }
        )
        logs = {lg["token"] for lg in tables["log"] if lg["location"] == city}
        next(m for m in tables["map"] if logs & set(m["log_tokens"]))["log_tokens"].append(log_token)
    scene = f"{calib.get('scene_name', 'scene')}-keyframe-{token[:8]}"
    scene_token = hashlib.md5(f"realcam {token}".encode()).hexdigest()
    sensor_of = {s["channel"]: s["token"] for s in tables["sensor"]}
    tables["scene"].append(
        {
            "token": scene_token,
            "log_token": log_token,
            "nbr_samples": 1,
            "first_sample_token": token,
            "last_sample_token": token,
            "name": scene,
            "description": f"the real keyframe of {keyframe}",
        }
    )
    tables["sample"].append(
        {"token": token, "timestamp": calib["timestamp"], "scene_token": scene_token, "prev": "", "next": ""}
    )
    records = {"LIDAR_TOP": calib["lidar_top"], **calib["cameras"]}
    for channel, rec in records.items():
        cs = dict(rec["calibrated_sensor"], sensor_token=sensor_of[channel])
        _append(tables["calibrated_sensor"], cs)
        _append(tables["ego_pose"], rec["ego_pose"])
        is_cam = channel != "LIDAR_TOP"
        filename = f"samples/{channel}/{rec['filename']}" if is_cam else f"samples/LIDAR_TOP/{token}.pcd.bin"
        _append(
            tables["sample_data"],
            {
                "token": f"{token}-{channel}",
                "sample_token": token,
                "ego_pose_token": rec["ego_pose"]["token"],
                "calibrated_sensor_token": cs["token"],
                "timestamp": rec.get("timestamp", calib["timestamp"]),
                "fileformat": "jpg" if is_cam else "pcd",
                "is_key_frame": True,
                "height": rec.get("height", 0),
                "width": rec.get("width", 0),
                "filename": filename,
                "prev": "",
                "next": "",
            },
        )
        if is_cam:
            dst = root / filename
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(keyframe / rec["filename"], dst)
    for name, rows in tables.items():
        _write(root, name, rows)
    exp_path = root / "maps" / "expansion" / f"{city}.json"
    expansion = json.loads(exp_path.read_text())
    ego = calib["lidar_top"]["ego_pose"]["translation"]
    if on_excerpts(expansion, (ego[0], ego[1])):
        print(f"{keyframe.name}: on the {city} excerpts' drivable area: their lanes and dividers are the GT")
        return Dataroot(root, scene, city)
    # off the excerpts: the real drivable area around the keyframe, from the map's semantic prior
    prior = _prior(root, city)
    right, flipped = prior_agreement(prior, expansion)
    print(
        f"semantic prior vs the excerpts' drivable area: {right:.1%} drivable as read, {flipped:.1%} flipped"
    )
    if right < 0.9 or flipped > right - 0.2:
        raise SystemExit(
            "the semantic prior does not match the excerpts' drivable area: its frame is not MapMask's"
        )
    n = add_road_segments(expansion, prior_road_segments(prior, (ego[0], ego[1])))
    exp_path.write_text(json.dumps(expansion))
    print(f"{n} road_segment polygons traced from the prior within {PRIOR_RADIUS_M:.0f} m of the keyframe")
    return Dataroot(root, scene, city)


def prepare(
    out: Path, refine: bool = True, keyframe: Path = ON_MAP_KEYFRAME, city: str | None = None
) -> Prepared:
    """:func:`build_dataroot` under ``out``, the OSM of its map aligned, the keyframe's split file.

    ``refine``: align with ``--refine --correction similarity`` (the figures); False aligns as
    projected (the tests, which check the cameras and the GT, not the SD road).
    """
    from sdprep.align.pipeline import AlignConfig, align_city

    out.mkdir(parents=True, exist_ok=True)
    data = build_dataroot(out, keyframe, city)
    align = out / "align"
    align_city(
        AlignConfig(
            dataset="nuscenes",
            city=data.city,
            dataroot=data.root,
            osm=SUBSET / f"{data.city}.osm.gz",
            out=align,
            refine=refine,
            correction="similarity",
            margin_m=1500.0,
        )
    )
    split = out / "split.txt"
    split.write_text(data.scene + "\n")
    return Prepared(data, align, split)


def keyframe_store(prepared: Prepared, out: Path, camera_fit: str = "squash") -> Path:
    """The keyframe's store ``out/real-<camera_fit>.zarr`` (camera cache on, ``--camera-fit camera_fit``)."""
    from sdprep.raster.job import RasterConfig, rasterize

    store = out / f"real-{camera_fit}.zarr"
    if store.exists():
        shutil.rmtree(store)
    rasterize(
        RasterConfig(
            dataset="nuscenes",
            dataroot=prepared.dataroot.root,
            align_dir=prepared.align,
            store=store,
            split_file=prepared.split,
            camera_cache=True,
            camera_fit=camera_fit,
        )
    )
    return store


def build_store(
    out: Path,
    refine: bool = True,
    keyframe: Path = ON_MAP_KEYFRAME,
    city: str | None = None,
    camera_fit: str = "squash",
) -> Path:
    """``keyframe``'s store under ``out``: :func:`prepare` then :func:`keyframe_store`."""
    return keyframe_store(prepare(out, refine, keyframe, city), out, camera_fit)


def fit_figure(squash: Path, lss: Path, path: Path) -> Path:
    """``path``: CAM_FRONT and CAM_BACK of the keyframe as the model gets them under each camera fit.

    ``squash`` and ``lss``: the keyframe's stores of the two fits. Each panel is the Dataset's
    352 x 128 input at its own proportions (drawn with verify's overlay: the GT on the ground through
    the Dataset's intrinsics), so the squashed image looks squeezed and LSS's crop does not.
    """
    import matplotlib.pyplot as plt

    from sdprep.bev.dataset import IMAGE_MEAN, IMAGE_STD, StoreDataset
    from sdprep.verify.camera import draw_camera, overlay_layers

    stores = {"squash": squash, "lss": lss}
    fig, axes = plt.subplots(2, 2, figsize=(14, 6.2))
    for r, (fit, store) in enumerate(stores.items()):
        ds = StoreDataset(store, cameras=True)
        item = ds[0]
        rgb = np.clip(
            np.rint((item["images"].numpy().transpose(0, 2, 3, 1) * IMAGE_STD + IMAGE_MEAN) * 255), 0, 255
        ).astype(np.uint8)
        sd = item["sd"].numpy()
        layers = overlay_layers(item["gt"].numpy(), sd.any(axis=0) > 0, ds.manifest.gt_channels)
        for c, channel in enumerate(("CAM_FRONT", "CAM_BACK")):
            k = ds.manifest.camera_channels.index(channel)
            intr, ext = item["intrinsics"][k].numpy(), item["sensor_to_ego"][k].numpy()
            ax = axes[r][c]
            ax.imshow(draw_camera(rgb[k], intr, ext, layers, ds.manifest))
            ax.axis("off")
            ax.set_title(
                f"{channel}, --camera-fit {fit}: fx {intr[0, 0]:.1f}, fy {intr[1, 1]:.1f}, "
                f"cx {intr[0, 2]:.1f}, cy {intr[1, 2]:.1f} px",
                fontsize=9,
            )
    fig.suptitle(
        "the model's 352 x 128 input of the real keyframe (GT drawn through the Dataset's intrinsics): "
        "squash (x 0.22, y 0.142) vs LSS's fit (x 0.22, y 0.22 to 352 x 198, rows 48-176 kept)",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main(out: Path, keyframe: Path, city: str | None) -> None:
    from sdprep.verify.run import verify_store

    prepared = prepare(out, True, keyframe, city)
    stores = {fit: keyframe_store(prepared, out, fit) for fit in ("squash", "lss")}
    report = verify_store(stores["squash"], out / "verify", samples=1, metric_samples=1)
    for check in report.checks:
        print(check.line())
    sheets = [p for p in report.figures if p.parent.name == "cameras"]
    here = Path(__file__).parent
    shutil.copy(sheets[0], here / "verify_cameras_real.png")
    print(f"wrote {here / 'verify_cameras_real.png'}")
    lss = verify_store(stores["lss"], out / "verify-lss", samples=1, metric_samples=1, draw=False)
    for check in lss.checks:
        if check.name.startswith("camera"):
            print("lss:", check.line())
    print(f"wrote {fit_figure(stores['squash'], stores['lss'], here / 'camera_fit_real.png')}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="a work folder")
    parser.add_argument(
        "--keyframe", type=Path, default=ON_MAP_KEYFRAME, help="a keyframe folder (calibration.json, JPEGs)"
    )
    parser.add_argument("--city", default=None, help="its map, where the subset does not know its scene")
    args = parser.parse_args()
    main(args.out, args.keyframe, args.city)

"""verify's camera sheet of the real nuScenes keyframe of ../shared/data/nuscenes-cameras (docs/verify.md).

The keyframe (six real 1600 x 900 JPEGs, its real calibrated_sensor and ego_pose records) is added
as a one-sample scene to a copy of ../shared/data/nuscenes-real-subset (real singapore-onenorth HD-map
excerpts and the real OSM of the whole map), which the real nuScenes devkit then loads; ``sdprep
align --refine --correction similarity`` aligns the OSM, ``sdprep rasterize`` stores the keyframe
(camera cache on), and ``sdprep verify`` checks and draws it.

The HD-map excerpts do not reach this keyframe (~500 m from the nearest record), but the map's
semantic prior does: ``maps/<token>.png``, the real drivable area of the whole map at 0.1 m a pixel
(the raster the devkit's ``MapMask`` reads). Its drivable area within :data:`PRIOR_RADIUS_M` of the
keyframe is traced into polygons (``cv2.findContours``, holes kept) and written into the copy's map
expansion as ``road_segment`` records (the subset has none), so the keyframe's GT tiles hold the real
road surface. The prior's orientation is checked first against the excerpts' own drivable area
(:func:`prior_agreement`). The sheet then shows the real road surface outlined at ground level and
the aligned OSM road centres in all six images: intrinsics, extrinsics, ego pose and the map frame
agree. Lanes and dividers are not in the prior.

    python docs/figures/make_real_camera_figure.py --out /tmp/realcam  # docs/figures/verify_cameras_real.png
"""

from __future__ import annotations

import argparse
import gzip
import json
import shutil
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import shapely
from shapely.geometry import Polygon

SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "data"
CITY = "singapore-onenorth"
SCENE = "scene-realcam"
#: The semantic prior's resolution (metres a pixel), as the devkit's MapMask reads it.
PRIOR_RES_M = 0.1
#: Drivable area traced from the prior within this distance of the keyframe (covers the 400 x 96 m
#: tile turned any way: its half diagonal is 206 m).
PRIOR_RADIUS_M = 260.0


def _table(root: Path, name: str) -> list[dict]:
    return json.loads((root / "v1.0-mini" / f"{name}.json").read_text())


def _write(root: Path, name: str, rows: list[dict]) -> None:
    (root / "v1.0-mini" / f"{name}.json").write_text(json.dumps(rows))


def _prior(root: Path) -> np.ndarray:
    """The semantic prior of CITY (rows: y from the top of the canvas down, columns: x), bool."""
    tables = {n: _table(root, n) for n in ("log", "map")}
    logs = {lg["token"] for lg in tables["log"] if lg["location"] == CITY}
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


def build_dataroot(out: Path) -> Path:
    """A copy of the real subset with the keyframe's scene added; returns the dataroot."""
    subset, cams = (
        SHARED / "nuscenes-real-subset",
        next((SHARED / "nuscenes-cameras").glob("*/calibration.json")),
    )
    root = out / "dataroot"
    if root.exists():
        shutil.rmtree(root)
    shutil.copytree(subset / "v1.0-mini", root / "v1.0-mini")
    (root / "maps" / "expansion").mkdir(parents=True)
    for png in (subset / "maps").glob("*.png"):
        shutil.copy(png, root / "maps" / png.name)
    for gz in (subset / "maps" / "expansion").glob("*.json.gz"):
        (root / "maps" / "expansion" / gz.name[: -len(".gz")]).write_bytes(gzip.decompress(gz.read_bytes()))
    calib = json.loads(cams.read_text())
    token = calib["sample_token"]
    tables = {
        n: _table(root, n)
        for n in ("log", "map", "scene", "sample", "sample_data", "calibrated_sensor", "ego_pose", "sensor")
    }
    sensor_of = {s["channel"]: s["token"] for s in tables["sensor"]}
    log = {
        "token": "realcam-log",
        "logfile": "n015-2018-07-18-11-07-57+0800",
        "vehicle": "n015",
        "date_captured": "2018-07-18",
        "location": CITY,
    }
    tables["log"].append(log)
    map_row = next(
        m
        for m in tables["map"]
        if any(lg["location"] == CITY and lg["token"] in m["log_tokens"] for lg in tables["log"])
    )
    map_row["log_tokens"].append(log["token"])
    tables["scene"].append(
        {
            "token": calib["scene_token"],
            "log_token": log["token"],
            "nbr_samples": 1,
            "first_sample_token": token,
            "last_sample_token": token,
            "name": SCENE,
            "description": "the real keyframe of nuscenes-cameras",
        }
    )
    tables["sample"].append(
        {
            "token": token,
            "timestamp": calib["timestamp"],
            "scene_token": calib["scene_token"],
            "prev": "",
            "next": "",
        }
    )
    records = {"LIDAR_TOP": calib["lidar_top"], **calib["cameras"]}
    for channel, rec in records.items():
        cs = dict(rec["calibrated_sensor"], sensor_token=sensor_of[channel])
        tables["calibrated_sensor"].append(cs)
        tables["ego_pose"].append(rec["ego_pose"])
        is_cam = channel != "LIDAR_TOP"
        filename = f"samples/{channel}/{rec['filename']}" if is_cam else f"samples/LIDAR_TOP/{token}.pcd.bin"
        tables["sample_data"].append(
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
            }
        )
        if is_cam:
            dst = root / filename
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(cams.parent / rec["filename"], dst)
    for name, rows in tables.items():
        _write(root, name, rows)
    # the real drivable area around the keyframe, from the map's semantic prior
    prior = _prior(root)
    exp_path = root / "maps" / "expansion" / f"{CITY}.json"
    expansion = json.loads(exp_path.read_text())
    right, flipped = prior_agreement(prior, expansion)
    print(
        f"semantic prior vs the excerpts' drivable area: {right:.1%} drivable as read, {flipped:.1%} flipped"
    )
    if right < 0.9 or flipped > right - 0.2:
        raise SystemExit(
            "the semantic prior does not match the excerpts' drivable area: its frame is not MapMask's"
        )
    ego = calib["cameras"]["CAM_FRONT"]["ego_pose"]["translation"]
    n = add_road_segments(expansion, prior_road_segments(prior, (ego[0], ego[1])))
    exp_path.write_text(json.dumps(expansion))
    print(f"{n} road_segment polygons traced from the prior within {PRIOR_RADIUS_M:.0f} m of the keyframe")
    return root


def build_store(out: Path, refine: bool = True) -> Path:
    """The keyframe's store under ``out`` (camera cache on), from :func:`build_dataroot` and align.

    ``refine``: align with ``--refine --correction similarity`` (the figure); False aligns as
    projected (the test, which checks the cameras and the GT, not the SD road).
    """
    from sdprep.align.pipeline import AlignConfig, align_city
    from sdprep.raster.job import RasterConfig, rasterize

    out.mkdir(parents=True, exist_ok=True)
    root = build_dataroot(out)
    osm = SHARED / "nuscenes-real-subset" / f"{CITY}.osm.gz"
    align = out / "align"
    align_city(
        AlignConfig(
            dataset="nuscenes",
            city=CITY,
            dataroot=root,
            osm=osm,
            out=align,
            refine=refine,
            correction="similarity",
            margin_m=1500.0,
        )
    )
    split = out / "split.txt"
    split.write_text(SCENE + "\n")
    store = out / "real.zarr"
    if store.exists():
        shutil.rmtree(store)
    rasterize(
        RasterConfig(
            dataset="nuscenes",
            dataroot=root,
            align_dir=align,
            store=store,
            split_file=split,
            camera_cache=True,
        )
    )
    return store


def main(out: Path) -> None:
    from sdprep.verify.run import verify_store

    store = build_store(out)
    report = verify_store(store, out / "verify", samples=1, metric_samples=1)
    for check in report.checks:
        print(check.line())
    sheets = [p for p in report.figures if p.parent.name == "cameras"]
    target = Path(__file__).parent / "verify_cameras_real.png"
    shutil.copy(sheets[0], target)
    print(f"wrote {target}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="a work folder")
    main(parser.parse_args().out)

"""verify's camera sheet of the real nuScenes keyframe of ../shared/data/nuscenes-cameras (docs/verify.md).

The keyframe (six real 1600 x 900 JPEGs, its real calibrated_sensor and ego_pose records) is added
as a one-sample scene to a copy of ../shared/data/nuscenes-real-subset (real singapore-onenorth HD-map
excerpts and the real OSM of the whole map), which the real nuScenes devkit then loads; ``sdprep
align --refine --correction similarity`` aligns the OSM, ``sdprep rasterize`` stores the keyframe
(camera cache on), and ``sdprep verify`` checks and draws it. The HD-map excerpts do not reach this
keyframe (~500 m from the nearest record), so its GT tiles are empty and only the SD road (OSM) is
drawn: that the aligned OSM road centres lie on the roads of all six images shows intrinsics,
extrinsics, ego pose and the map frame agree.

    python docs/figures/make_real_camera_figure.py --out /tmp/realcam  # docs/figures/verify_cameras_real.png
"""

from __future__ import annotations

import argparse
import gzip
import json
import shutil
from pathlib import Path

SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "data"
CITY = "singapore-onenorth"
SCENE = "scene-realcam"


def _table(root: Path, name: str) -> list[dict]:
    return json.loads((root / "v1.0-mini" / f"{name}.json").read_text())


def _write(root: Path, name: str, rows: list[dict]) -> None:
    (root / "v1.0-mini" / f"{name}.json").write_text(json.dumps(rows))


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
    return root


def main(out: Path) -> None:
    from sdprep.align.pipeline import AlignConfig, align_city
    from sdprep.raster.job import RasterConfig, rasterize
    from sdprep.verify.run import verify_store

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
            refine=True,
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

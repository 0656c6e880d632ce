"""The shift check's calibration on the real data of ../shared/data (docs/verify.md, "Calibration").

Aligns the real OSM of both nuScenes HD-map excerpts (nuscenes-real-subset) and the real av2 SD
roads of the av2 logs with ``--refine``, rasterizes the aligned stores and the same skeletons moved
4 m north, east and north-east, plus the false alarm's structure (only one carriageway of each
one-way pair kept: ``--one-direction``), verifies each and prints one markdown table row per store
and city: the road-centre and divider shifts (map frame, m) and the one the check reads. Takes a
few minutes on 2 cores; ``--work`` keeps what it built (a second run reuses it).

    python bench/bench_verify_shift.py --work /tmp/shift_calibration
"""

from __future__ import annotations

import argparse
import shutil
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import shapely
from numpy.typing import NDArray

from sdprep.align import read_skeleton
from sdprep.align.skeleton import write_skeleton
from sdprep.osm.reader import RoadWays
from sdprep.verify.run import verify_store

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the real dataroots the tests build
import real_roots  # type: ignore[import-not-found]  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
NUSCENES_MAPS, AV2_CITIES = real_roots.NUSCENES_MAPS, real_roots.AV2_CITIES
MOVES = {"north": (0.0, 4.0), "east": (4.0, 0.0), "north-east": (2.828, 2.828)}


def nuscenes_root(work: Path) -> Path:
    """A dataroot of the real nuScenes excerpts with the real OSM of both maps aligned (``align``)."""
    root = work / "nuscenes"
    if not (root / "align").is_dir():
        real_roots.nuscenes_root(SHARED, root)
    return root


def av2_root(work: Path) -> Path:
    """A dataroot of links to the real av2 logs with the real av2 SD roads aligned (``align``)."""
    root = work / "av2"
    if not (root / "align").is_dir():
        real_roots.av2_root(SHARED, root)
    return root


Edit = Callable[[RoadWays], tuple[RoadWays, NDArray[np.object_]]]


def rewrite_skeletons(align_dir: Path, out: Path, edit: Edit) -> Path:
    """A copy of ``align_dir`` whose skeletons are ``edit(ways) -> (ways, geometry)``."""
    if out.is_dir():
        return out
    shutil.copytree(align_dir, out)
    for path in sorted((out / "skeleton").glob("*.parquet")):
        skel = read_skeleton(path)
        ways, geometry = edit(skel.ways)
        write_skeleton(path, ways, geometry, skel.meta)
    return out


def moved(dx_m: float, dy_m: float) -> Edit:
    """The edit that moves every way by (dx_m, dy_m) in the map frame."""

    def edit(ways: RoadWays) -> tuple[RoadWays, NDArray[np.object_]]:
        geometry = shapely.transform(ways.geometry, lambda xy: xy + np.array([dx_m, dy_m]))
        return ways, np.asarray(geometry, dtype=object)

    return edit


def westward_one_way(ways: RoadWays) -> tuple[RoadWays, NDArray[np.object_]]:
    """Two-way ways and the one-way ways travelling west (heading 90-270 deg): one carriageway each."""
    keep = []
    for line, oneway in zip(ways.geometry, ways.oneway, strict=True):
        xy = shapely.get_coordinates(line)
        d = (xy[-1] - xy[0]) * (1 if oneway > 0 else -1)
        keep.append(oneway == 0 or 90.0 <= float(np.degrees(np.arctan2(d[1], d[0])) % 360.0) < 270.0)
    pick = np.flatnonzero(keep)
    sub = ways.take(pick)
    return sub, sub.geometry


def store(dataset: str, root: Path, align_dir: Path, path: Path) -> Path:
    """The store of ``align_dir`` (rasterized unless it exists)."""
    if path.exists():
        return path
    build = real_roots.nuscenes_store if dataset == "nuscenes" else real_roots.av2_store
    return Path(build(root, path, align_dir))


def xy(v: list[float] | None) -> str:
    """A map-frame translation as printed."""
    return "-" if v is None else f"{v[0]:+.2f}, {v[1]:+.2f}"


def main() -> None:
    """Build, verify and print the table."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", type=Path, required=True, help="folder for dataroots, align folders, stores")
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    print("| store | city | road centres (dx, dy) | road dividers (dx, dy) | decides | check | passed |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for dataset, root in (("nuscenes", nuscenes_root(args.work)), ("av2", av2_root(args.work))):
        runs = {"aligned": root / "align"}
        for name, (dx, dy) in MOVES.items():
            out = root / f"align_{name}"
            runs[f"moved 4 m {name}"] = rewrite_skeletons(root / "align", out, moved(dx, dy))
        if dataset == "nuscenes":
            west = rewrite_skeletons(root / "align", root / "align_west", westward_one_way)
            runs["one carriageway of each one-way pair"] = west
            west_north = rewrite_skeletons(west, root / "align_west_north", moved(0.0, 4.0))
            runs["the same, moved 4 m north"] = west_north
        for label, align_dir in runs.items():
            path = store(dataset, root, align_dir, root / (align_dir.name + ".zarr"))
            report = verify_store(path, root / "verify" / align_dir.name, draw=False)
            for city, doc in report.document["cities"].items():
                shift = doc["shift"]
                check = next(c for c in report.checks if c.name.startswith(f"{city}: consistent shift"))
                print(
                    f"| {label} | {city} | {xy(doc['all']['sd_shift_xy_m'])} | "
                    f"{xy(doc['all'].get('divider_shift_xy_m'))} | {shift['decided_by']} | "
                    f"{check.value} | {'yes' if check.passed else 'no'} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()

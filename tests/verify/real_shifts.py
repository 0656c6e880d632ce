"""What the real-data verify tests share: the 4 m shifts, the verify call, shifted / thinned align folders."""

from __future__ import annotations

import json
import shutil

import numpy as np
import shapely
from click.testing import CliRunner
from sdprep_cli.main import cli

from sdprep.align import read_skeleton
from sdprep.align.skeleton import write_skeleton

# 4 m north, east and north-east: the estimate must read it within 25 %.
SHIFTS = [(0.0, 4.0), (4.0, 0.0), (2.828, 2.828)]
SHIFT_IDS = ["north", "east", "north-east"]


def _along_across(xy, dx_m, dy_m):
    tx, ty = xy
    return -(tx * dx_m + ty * dy_m) / 4.0, abs(tx * dy_m - ty * dx_m) / 4.0


def assert_shift_measured(doc, cities, dx_m, dy_m):
    """Each city's shift estimates point back by the 4 m, within 25 %, and little across it.

    The shift the check reads (``shift``), the road-centre estimate and, where measured, the divider one.
    """
    for city in cities:
        report = doc["cities"][city]
        estimates = {"check": report["shift"]["shift_xy_m"], "road centres": report["all"]["sd_shift_xy_m"]}
        if report["all"].get("divider_shift_xy_m") is not None:
            estimates["road dividers"] = report["all"]["divider_shift_xy_m"]
        for name, xy in estimates.items():
            along, across = _along_across(xy, dx_m, dy_m)
            assert 3.0 <= along <= 5.0, (city, name, xy)
            assert across < 1.0, (city, name, xy)


def verify(store, out):
    result = CliRunner().invoke(cli, ["verify", "--store", str(store), "--out", str(out), "--no-figures"])
    return result, json.loads((out / "verify.json").read_text())


def shifted(align_dir, out, dx_m, dy_m):
    """A copy of the align folder whose skeletons are moved by (dx_m, dy_m) after alignment."""
    shutil.copytree(align_dir, out)
    for path in sorted((out / "skeleton").glob("*.parquet")):
        skel = read_skeleton(path)
        moved = shapely.transform(skel.ways.geometry, lambda xy: xy + np.array([dx_m, dy_m]))
        write_skeleton(path, skel.ways, np.asarray(moved, dtype=object), skel.meta)
    return out


def heading_deg(line, oneway):
    """The direction of travel of a one-way way, start to end, degrees from east (counter-clockwise)."""
    xy = shapely.get_coordinates(line)
    d = (xy[-1] - xy[0]) * (1 if oneway > 0 else -1)
    return float(np.degrees(np.arctan2(d[1], d[0])) % 360.0)


def one_direction_of_one_way(align_dir, out, lo_deg, hi_deg):
    """A copy of the align folder whose skeletons keep of the one-way ways only those travelling
    ``lo_deg`` to ``hi_deg`` (two-way ways all kept): one carriageway of each dual carriageway.

    The ways kept are where they were aligned; only the opposite carriageways are gone.
    """
    shutil.copytree(align_dir, out)
    for path in sorted((out / "skeleton").glob("*.parquet")):
        skel = read_skeleton(path)
        w = skel.ways
        keep = np.array(
            [
                ow == 0 or lo_deg <= heading_deg(g, ow) < hi_deg
                for g, ow in zip(w.geometry, w.oneway, strict=True)
            ]
        )
        pick = np.flatnonzero(keep)
        ways = w.take(pick)
        write_skeleton(path, ways, ways.geometry, skel.meta)
    return out

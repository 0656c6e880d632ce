"""What the real-data verify tests share: the 4 m shifts, the verify call, a shifted align folder."""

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


def assert_shift_measured(doc, cities, dx_m, dy_m):
    """Each city's shift estimate points back by the 4 m, within 25 %, and little across it."""
    for city in cities:
        tx, ty = doc["cities"][city]["all"]["sd_shift_xy_m"]
        along = -(tx * dx_m + ty * dy_m) / 4.0
        across = abs(tx * dy_m - ty * dx_m) / 4.0
        assert 3.0 <= along <= 5.0, (city, tx, ty)
        assert across < 1.0, (city, tx, ty)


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

"""sdprep split: leakage of a pair, geographically disjoint pairs, split files (ours and Lilja et al.'s)."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial import cKDTree

from sdprep.core.samples import KeyframeTable
from sdprep.datasets import get_adapter
from sdprep.datasets.split_files import read_lilja, read_split_file
from sdprep.errors import InputFileError, SchemaError
from sdprep.splits.config import SplitConfig
from sdprep.splits.leakage import disjoint_split, leakage
from sdprep.splits.run import run_split


def nearest_val_to_train_m(
    dataset: str, root: Path, split_file: Path, version: str | None, stride: int
) -> dict:
    """Per city, the smallest distance of a val keyframe to a train keyframe, from the samples the
    adapter loads for rasterize --split-file (the tables, not the split code)."""
    adapter = get_adapter(dataset)
    train = adapter.load_samples(root, "train", version, split_file, stride)
    val = adapter.load_samples(root, "val", version, split_file, stride)
    out = {}
    for city in {s.city for s in val}:
        tr = np.array([s.pose[:2] for s in train if s.city == city])
        va = np.array([s.pose[:2] for s in val if s.city == city])
        out[city] = float(cKDTree(tr).query(va)[0].min()) if len(tr) else float("inf")
    return out


def test_nuscenes_real_subset_disjoint_pair_and_official_leakage(shared_data, tmp_path):
    from sdprep_cli.main import cli

    root = shared_data / "nuscenes-real-subset"
    out = tmp_path / "geo.json"
    res = CliRunner().invoke(
        cli, ["split", "--dataroot", str(root), "--out", str(out), "--min-distance", "50"]
    )
    assert res.exit_code == 0, res.output
    assert "leakage of the official mini_train / mini_val" in res.output and "boston-seaport" in res.output
    doc = read_split_file(out, dataset="nuscenes")
    assert doc.unit == "scene" and doc.splits["val"]
    gaps = nearest_val_to_train_m("nuscenes", root, out, "v1.0-mini", 1)
    assert gaps and min(gaps.values()) > 50.0
    # whole scenes: every scene is in exactly one of train, val, dropped
    members = doc.splits["train"] + doc.splits["val"] + doc.dropped
    assert len(members) == len(set(members)) == 5


def test_av2_logs_disjoint_pair(shared_data, tmp_path):
    root = shared_data / "av2"
    out = tmp_path / "geo_av2.json"
    run_split(SplitConfig(dataset="av2", dataroot=root, out=out, min_distance_m=50.0, val_share=0.3))
    doc = read_split_file(out, dataset="av2")
    assert doc.unit == "log" and doc.splits["val"]
    gaps = nearest_val_to_train_m("av2", root, out, None, 5)
    assert gaps and min(gaps.values()) > 50.0


def _table(rng: np.random.Generator) -> KeyframeTable:
    """Scenes driven along a few shared streets of two cities (so that most val sits on train)."""
    tokens, units, cities, xy = [], [], [], []
    for c, city in enumerate(("a", "b")):
        for u in range(12):
            street = rng.integers(0, 4)
            start = rng.uniform(0, 200)
            along = start + np.arange(20) * 5.0
            pts = np.stack([along, np.full(20, 400.0 * street)], axis=1) + rng.normal(0, 1.0, (20, 2))
            for k, p in enumerate(pts):
                tokens.append(f"{city}{u}_{k}")
                units.append(f"{city}-scene-{u}")
                cities.append(city)
                xy.append(p + 10_000 * c)
    names = sorted(set(units))
    official = {n: ("val" if n.endswith(("-0", "-1", "-2")) else "train") for n in names}
    return KeyframeTable(tuple(tokens), tuple(units), tuple(cities), np.array(xy), official, "scene")


def test_disjoint_split_keeps_units_whole_far_apart_and_seeded():
    table = _table(np.random.default_rng(0))
    split = disjoint_split(table, min_distance_m=30.0, val_share=0.25, seed=4)
    units = np.asarray(table.unit)
    is_val, is_train = np.isin(units, split.val), np.isin(units, split.train)
    assert is_val.any() and is_train.any()
    d = cKDTree(table.xy_m[is_train]).query(table.xy_m[is_val])[0]
    assert d.min() > 30.0
    assert not set(split.val) & set(split.train) and not set(split.dropped) & (
        set(split.val) | set(split.train)
    )
    assert sorted(split.val + split.train + split.dropped) == sorted(set(table.unit))
    again = disjoint_split(table, min_distance_m=30.0, val_share=0.25, seed=4)
    assert (again.train, again.val) == (split.train, split.val)
    # the leakage report of the written pair is zero within the distance; the official pair leaks
    _, total = leakage(table, set(split.train), set(split.val), (5.0, 30.0))
    assert total == {5.0: 0.0, 30.0: 0.0}
    official = {s: [u for u, v in table.official.items() if v == s] for s in ("train", "val")}
    _, leak = leakage(table, set(official["train"]), set(official["val"]), (5.0, 30.0))
    assert leak[30.0] > 0.3


def test_lilja_pickle_and_txt_are_read_and_code_is_refused(tmp_path):
    tokens = [f"{i:032x}" for i in range(6)]
    pkl = tmp_path / "nusc_samples_geo.pkl"
    pkl.write_bytes(
        pickle.dumps({t: ("val" if i < 2 else "train") for i, t in enumerate(tokens)}, protocol=4)
    )
    splits, unit = read_lilja([pkl])
    assert unit == "sample" and splits == {"train": sorted(tokens[2:]), "val": sorted(tokens[:2])}
    txt = tmp_path / "val.txt"
    txt.write_text("scene-0001\nscene-0002\n")
    assert read_lilja([txt]) == ({"val": ["scene-0001", "scene-0002"]}, "scene")
    marker = tmp_path / "ran"

    class Evil:
        def __reduce__(self):
            import os

            return (os.system, (f"touch {marker}",))

    bad = tmp_path / "evil.pkl"
    bad.write_bytes(pickle.dumps({"x": Evil()}))
    with pytest.raises(InputFileError, match="refused unread"):
        read_lilja([bad])
    assert not marker.exists()


def test_split_file_errors_are_one_line(boston_world, tmp_path):
    """A bad split file given to a valid dataroot: one line naming the file and what is wrong, exit 2."""
    from sdprep_cli.main import cli

    bad = tmp_path / "s.json"
    bad.write_text(json.dumps({"sdprep_split": 1, "dataset": "nuscenes"}))
    with pytest.raises(SchemaError, match="split.schema.json"):
        read_split_file(bad)
    res = CliRunner().invoke(cli, ["split", "--dataroot", str(boston_world.dataroot), "--pair", str(bad)])
    lines = res.output.strip().splitlines()
    assert res.exit_code == 2 and len(lines) == 1, res.output
    assert lines[0].startswith("sdprep: error: ") and str(bad) in lines[0] and "split.schema.json" in lines[0]


def test_pair_reports_the_leakage_of_a_split_file(boston_world, tmp_path):
    """--pair FILE: the leakage of that file's train / val beside the official pair's (none: disjoint)."""
    from sdprep_cli.main import cli

    root, geo = str(boston_world.dataroot), tmp_path / "geo.json"
    res = CliRunner().invoke(cli, ["split", "--dataroot", root, "--out", str(geo), "--min-distance", "50"])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(cli, ["split", "--dataroot", root, "--pair", str(geo)])
    assert res.exit_code == 0, res.output
    assert "leakage of the official mini_train / mini_val" in res.output
    table = res.output.split(f"leakage of {geo} train / val")[1]
    doc = read_split_file(geo, dataset="nuscenes")
    units = {u: s for s in ("train", "val") for u in doc.splits[s]}
    n_val = sum(1 for s in get_adapter("nuscenes").load_samples(Path(root), "val", "v1.0-mini", geo, 1))
    all_row = next(ln for ln in table.splitlines() if ln.startswith("all"))
    assert all_row.split()[2] == str(n_val) and set(units.values()) == {"train", "val"}
    assert all_row.split()[3:6] == ["0.0%", "0.0%", "0.0%"]  # no val keyframe within 50 m of a train one

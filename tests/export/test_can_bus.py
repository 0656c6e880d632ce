"""``can_bus`` from a CAN bus expansion, read as MapTRv2's ``_get_can_bus_info`` reads it.

The converter takes pos and orientation of the last pose message at or before the sample, then the
other fields (accel, rotation_rate, vel, in the file's key order) of the message its loop stopped
on, the first one after the sample, and two zeros. The messages here are built so that the two
differ, which gives the expected 18 numbers by construction.
"""

from __future__ import annotations

import json

import numpy as np

from sdprep.export.config import MaptrExportConfig
from sdprep.export.maptrv2 import export_maptrv2, read_infos


def _message(utime: int, base: float) -> dict:
    return {
        "accel": [base + 1, base + 2, base + 3],
        "orientation": [base + 4, base + 5, base + 6, base + 7],
        "pos": [base + 8, base + 9, base + 10],
        "rotation_rate": [base + 11, base + 12, base + 13],
        "utime": utime,
        "vel": [base + 14, base + 15, base + 16],
    }


def test_can_bus_follows_maptrv2s_reading(boston_world, boston_align, tmp_path):
    tables = boston_world.dataroot / "v1.0-mini"
    scenes = {s["token"]: s["name"] for s in json.loads((tables / "scene.json").read_text())}
    samples = json.loads((tables / "sample.json").read_text())
    (tmp_path / "can_bus").mkdir()
    by_scene: dict[str, list[dict]] = {}
    for s in samples:  # one message 1 us before each sample, one 1 us after, distinct values
        k = len(by_scene.setdefault(s["scene_token"], []))
        by_scene[s["scene_token"]] += [
            _message(s["timestamp"] - 1, 100.0 * k),
            _message(s["timestamp"] + 1, 100.0 * k + 50),
        ]
    for token, messages in by_scene.items():
        messages.sort(key=lambda m: m["utime"])
        (tmp_path / "can_bus" / f"{scenes[token]}_pose.json").write_text(json.dumps(messages))
    out = tmp_path / "infos.pkl"
    export_maptrv2(
        MaptrExportConfig(
            dataset="nuscenes",
            dataroot=boston_world.dataroot,
            align_dir=boston_align,
            out=out,
            split="mini_val",
            can_bus_root=tmp_path,
        )
    )
    doc = read_infos(out)
    assert doc["metadata"]["can_bus"].startswith("from the nuScenes CAN bus expansion")
    ts = {s["token"]: s["timestamp"] for s in samples}
    for info in doc["infos"]:
        messages = by_scene[info["scene_token"]]
        before = next(m for m in reversed(messages) if m["utime"] <= ts[info["token"]])
        after = next(m for m in messages if m["utime"] > ts[info["token"]])
        want = [
            *before["pos"],
            *before["orientation"],
            *after["accel"],
            *after["rotation_rate"],
            *after["vel"],
            0,
            0,
        ]
        np.testing.assert_array_equal(info["can_bus"], want)

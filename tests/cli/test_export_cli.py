"""``sdprep export maptrv2`` end to end through click's CliRunner: outputs, exit codes, one-line errors."""

from __future__ import annotations

import pytest
from click.testing import CliRunner
from sdprep_cli.main import cli

from sdprep.export.maptrv2 import read_infos


def _run(args):
    return CliRunner().invoke(cli, args)


def test_export_writes_the_info_file_and_its_json(boston_world, boston_align, tmp_path):
    out = tmp_path / "data" / "nuscenes_map_infos_temporal_val.pkl"
    args = ["export", "maptrv2", "--dataroot", str(boston_world.dataroot), "--split", "mini_val"]
    result = _run(
        [*args, "--align", str(boston_align), "--out", str(out), "--json", "--figures", str(tmp_path / "f")]
    )
    assert result.exit_code == 0, result.output
    doc = read_infos(out)
    n = len(doc["infos"])
    assert n > 0 and f"wrote {out}: {n} infos (nuscenes mini_val)" in result.output
    assert "GT instances: divider" in result.output and "can_bus: zeros" in result.output
    assert out.with_suffix(".json").is_file() and f"JSON: {out.with_suffix('.json')}" in result.output
    assert len(list((tmp_path / "f").glob("*.png"))) == min(4, n)
    assert not list(out.parent.glob(".*tmp*"))  # written atomically: no temporary left


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--version", "v1.0-trainval"], "has no nuScenes tables"),
        (["--split", "val"], "does not belong to v1.0-mini"),
        (["--sd-corruption", "offset=2"], "has no level"),
        (["--sd-corruption", "shift:1"], "unknown corruption"),
        (["--pc-range", "15", "-30", "-2", "-15", "30", "2"], "--pc-range"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(boston_world, boston_align, tmp_path, extra, message):
    out = tmp_path / "x.pkl"
    args = ["export", "maptrv2", "--dataroot", str(boston_world.dataroot), "--align", str(boston_align)]
    result = _run([*args, "--out", str(out), "--split", "mini_val", *extra])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sdprep: error: ") and message in lines[0], lines
    assert not out.exists()


def test_an_align_folder_without_the_city_names_the_file_and_the_fix(boston_world, tmp_path):
    empty = tmp_path / "align"
    empty.mkdir()
    args = ["export", "maptrv2", "--dataroot", str(boston_world.dataroot), "--align", str(empty)]
    result = _run([*args, "--out", str(tmp_path / "x.pkl"), "--split", "mini_val"])
    assert result.exit_code == 2
    assert f"{empty}/alignment/boston-seaport.json not found" in result.output
    assert "sdprep align --dataset nuscenes --city boston-seaport" in result.output


def test_help_teaches():
    top = _run(["--help"])
    assert "export" in top.output
    group = _run(["export", "--help"])
    assert group.exit_code == 0 and "maptrv2" in group.output and "Example:" in group.output
    sub = _run(["export", "maptrv2", "--help"])
    assert sub.exit_code == 0 and "Example:" in sub.output
    for option in ("--pc-range", "--sd-range", "--sd-corruption", "--json", "--figures", "--can-bus"):
        assert option in sub.output

"""Every command through click's CliRunner: outputs and exit codes."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner
from sdprep_cli.main import cli

from sdprep import __version__


@pytest.fixture()
def runner() -> CliRunner:
    return CliRunner()


def test_help_lists_every_command(runner):
    result = runner.invoke(cli, ["--help"])
    assert result.exit_code == 0
    for name in ("align", "rasterize", "verify", "train", "evaluate", "demo", "osm-bbox"):
        assert f"  {name}" in result.output


@pytest.mark.parametrize(
    "command", [[], ["align"], ["osm-bbox"], ["rasterize"], ["verify"], ["train"], ["demo"]]
)
def test_help_keeps_its_example_blocks_unwrapped(runner, command):
    result = runner.invoke(cli, [*command, "--help"])
    assert result.exit_code == 0
    assert "\\b" not in result.output  # a raw docstring shows click's no-rewrap marker as text
    if command in (["align"], ["rasterize"], ["train"]):
        example = result.output.split("Example")[1].splitlines()[1]
        assert example.strip().startswith(f"sdprep {command[0]} --") and example.rstrip().endswith("\\")


def test_version(runner):
    result = runner.invoke(cli, ["--version"])
    assert result.exit_code == 0 and __version__ in result.output


def test_demo_builds_a_world_and_says_where_it_is(runner, tmp_path):
    out = tmp_path / "demo"
    result = runner.invoke(
        cli, ["demo", "--out", str(out), "--scenes", "2", "--city", "onenorth", "--train-minutes", "0.1"]
    )
    assert result.exit_code == 0, result.output
    truth = json.loads((out / "world" / "world.json").read_text())
    assert truth["city"] == "singapore-onenorth" and truth["n_samples"] == 24
    assert truth["refinement_true"] == {"dx_m": 4.0, "dy_m": -3.0, "yaw_deg": 0.3, "scale": 1.0}
    assert str(out / "world" / "nuscenes") in result.output
    assert (out / "world" / "nuscenes" / "v1.0-mini" / "sample.json").is_file()
    assert (out / "world" / "osm" / "singapore-onenorth.osm.pbf").is_file()
    assert (out / "mini_train.zarr" / "zarr.json").is_file() and (out / "verify" / "verify.json").is_file()
    again = runner.invoke(
        cli, ["demo", "--out", str(out), "--scenes", "2", "--city", "onenorth", "--train-minutes", "0.1"]
    )
    assert again.exit_code == 0, again.output


def test_demo_bad_input_is_one_line_exit_2(runner, tmp_path):
    result = runner.invoke(cli, ["demo", "--out", str(tmp_path / "x"), "--city", "atlantis"])
    assert result.exit_code == 2
    assert result.output.strip().startswith(
        "sdprep: error: unknown nuScenes city 'atlantis'; known: boston-seaport"
    )
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "thesis.tex").write_text("precious")
    result = runner.invoke(cli, ["demo", "--out", str(tmp_path / "busy")])
    assert result.exit_code == 2 and "not an sdprep demo" in result.output
    assert (tmp_path / "busy" / "thesis.tex").read_text() == "precious"


def test_console_script_is_installed():
    from importlib.metadata import entry_points

    (ep,) = [e for e in entry_points(group="console_scripts") if e.name == "sdprep"]
    assert ep.value == "sdprep_cli.main:cli"

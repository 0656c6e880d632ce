"""Every command through click's CliRunner: outputs and exit codes."""

from __future__ import annotations

import json

import click
import pytest
from click.testing import CliRunner
from sdprep_cli.main import cli

from sdprep import __version__
from sdprep.records import AlignmentRecord
from sdprep.synthetic.demo import DemoConfig

pytestmark = pytest.mark.slow  # run first (tests/conftest.py)


@pytest.fixture()
def runner() -> CliRunner:
    return CliRunner()


# contract.md section 5
COMMANDS = ("align", "rasterize", "verify", "split", "train", "evaluate", "export", "demo", "osm-bbox")


def test_help_lists_every_command(runner):
    result = runner.invoke(cli, ["--help"])
    assert result.exit_code == 0
    assert sorted(cli.list_commands(click.Context(cli))) == sorted(COMMANDS)
    for name in COMMANDS:
        assert f"  {name}" in result.output


@pytest.mark.parametrize("command", [[]] + [[name] for name in COMMANDS])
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


def _after(text, marker):
    assert marker in text, text
    return text.split(marker, 1)[1]


def test_demo_builds_a_world_prints_each_stage_and_reruns(runner, tmp_path):
    # one demo run (a minute of CPU) checked for its files and for its printout
    out = tmp_path / "demo"
    args = ["demo", "--out", str(out), "--scenes", "2", "--city", "onenorth", "--offset", "5", "2"]
    args += ["--train-minutes", "0.05"]
    result = runner.invoke(cli, args)
    assert result.exit_code == 0, result.output
    truth = json.loads((out / "world" / "world.json").read_text())
    assert truth["city"] == "singapore-onenorth" and truth["n_samples"] == 24
    assert truth["refinement_true"] == {"dx_m": 5.0, "dy_m": 2.0, "yaw_deg": 0.3, "scale": 1.0}
    assert str(out / "world" / "nuscenes") in result.output
    assert (out / "world" / "nuscenes" / "v1.0-mini" / "sample.json").is_file()
    assert (out / "world" / "osm" / "singapore-onenorth.osm.pbf").is_file()
    assert (out / "mini_train.zarr" / "zarr.json").is_file() and (out / "verify" / "verify.json").is_file()
    assert f"verify page         {out / 'verify' / 'index.html'}" in result.output
    assert (out / "verify" / "index.html").is_file()
    assert (out / "train" / "checkpoint.pt").is_file() and (out / "train" / "evaluate.json").is_file()
    record_path = out / "align" / "alignment" / "singapore-onenorth.json"
    record = AlignmentRecord.from_dict(json.loads(record_path.read_text()), source=str(record_path))
    # the stages in order, the alignment printed between align and rasterize
    text = _after(result.output, "[1/5] building a synthetic singapore-onenorth world (2 scenes)")
    text = _after(text, "[2/5] sdprep align --refine")
    text = _after(text, "refinement accepted")
    found = record.refinement
    text = _after(
        text, f"found    dx {found.dx_m:+.3f} m, dy {found.dy_m:+.3f} m, yaw {found.yaw_deg:+.4f} deg"
    )
    text = _after(text, "injected dx +5.000 m, dy +2.000 m, yaw +0.3000 deg; recovered to ")
    dx_err, rest = text.split(" / ", 1)
    dy_err, yaw_err = rest.split(" m, ", 1)
    assert float(dx_err) < 0.1 and float(dy_err) < 0.1 and float(yaw_err.split()[0]) < 0.01
    before = record.residual_before_m
    text = _after(
        text, f"residual before: median {before.median:.3f} m, p90 {before.p90:.3f} m, n {before.n}"
    )
    text = _after(text, f"residual after : median {record.residual_after_m.median:.3f} m")
    text = _after(text, "[3/5] sdprep rasterize: SD tiles + GT masks of mini_train and mini_val")
    text = _after(text, f"mini_train: 12 samples in {out / 'mini_train.zarr'}; ")
    text = _after(text, f"mini_val: 12 samples in {out / 'mini_val.zarr'}; ")
    text = _after(text, "[4/5] sdprep verify on the mini_train store")
    text = _after(text, "checks passed")
    text = _after(text, "[5/5] sdprep train --model concat --width 16 (about 0.05 min of CPU)")
    text = _after(text, "road_segment")
    text = _after(text, "Written:")
    text = _after(text, f"alignment record    {record_path}")
    assert f"store mini_val      {out / 'mini_val.zarr'}" in text
    # an earlier demo's folder may be run into again (each stage overwrites its own outputs) ...
    DemoConfig(out=out).check_out()
    # ... a folder of other files is refused before anything is written into it
    other = tmp_path / "papers"
    other.mkdir()
    (other / "draft.tex").write_text("%")
    refused = runner.invoke(cli, ["demo", "--out", str(other), "--scenes", "2"])
    assert refused.exit_code == 2
    assert "holds files that are not an sdprep demo" in refused.output
    assert sorted(p.name for p in other.iterdir()) == ["draft.tex"]


def test_demo_help_shows_its_defaults(help_defaults):
    # a 10-scene v1.0-mini world of seed 0, OSM misaligned by 4 / -3 m and 0.3 deg, 1 min of training
    assert help_defaults("demo") == {
        "--out": "sdprep-demo",
        "--city": "boston-seaport",
        "--seed": "0",
        "--scenes": "10; 2<=x<=10",
        "--offset": "4.0, -3.0",
        "--rotation": "0.3",
        "--train-minutes": "1.0",
    }


def test_demo_bad_input_is_one_line_exit_2(runner, tmp_path):
    result = runner.invoke(cli, ["demo", "--out", str(tmp_path / "x"), "--city", "atlantis"])
    assert result.exit_code == 2
    assert result.output.strip().startswith(
        "sdprep: error: unknown nuScenes city 'atlantis'; known: boston-seaport"
    )
    result = runner.invoke(cli, ["demo", "--out", str(tmp_path / "y"), "--train-minutes", "0"])
    assert result.exit_code == 2 and not (tmp_path / "y").exists()
    assert result.output.strip() == "sdprep: error: train_minutes (--train-minutes) must be > 0, got 0.0"
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "thesis.tex").write_text("precious")
    result = runner.invoke(cli, ["demo", "--out", str(tmp_path / "busy")])
    lines = result.output.strip().splitlines()
    assert result.exit_code == 2 and len(lines) == 1, result.output
    assert lines[0].startswith(f"sdprep: error: {tmp_path / 'busy'} holds files that are not an sdprep demo")
    assert (tmp_path / "busy" / "thesis.tex").read_text() == "precious"


def test_console_script_is_installed():
    from importlib.metadata import entry_points

    (ep,) = [e for e in entry_points(group="console_scripts") if e.name == "sdprep"]
    assert ep.value == "sdprep_cli.main:cli"

"""docs/real-data.md: its command blocks run as written on a generated world; its boxes are osm-bbox's."""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from sdprep_cli.main import cli

from sdprep.verify import Thresholds
from sdprep.verify.advice import markdown_table

pytestmark = pytest.mark.slow  # run first (tests/conftest.py)
PAGE = Path(__file__).resolve().parents[2] / "docs" / "real-data.md"
MARKER = "*Runs on the demo world.*"


def demo_blocks(text: str) -> list[list[str]]:
    """The command lines of each ```bash block that follows the marker."""
    blocks = []
    for part in text.split(MARKER)[1:]:
        body = part.split("```bash\n", 1)[1].split("```", 1)[0]
        blocks.append([ln for ln in body.splitlines() if ln.strip() and not ln.startswith("#")])
    return blocks


def test_the_page_marks_its_commands():
    blocks = demo_blocks(PAGE.read_text())
    commands = [ln.split()[0] + " " + ln.split()[1] for block in blocks for ln in block]
    for step in ("sdprep osm-bbox", "osmium extract", "sdprep align", "sdprep rasterize", "sdprep verify"):
        assert step in commands
    assert any("--correction similarity" in ln for block in blocks for ln in block)


@pytest.mark.parametrize(
    "city", ["boston-seaport", "singapore-onenorth", "singapore-hollandvillage", "singapore-queenstown"]
)
def test_the_boxes_on_the_page_are_what_osm_bbox_prints(city):
    out = CliRunner().invoke(cli, ["osm-bbox", "--city", city]).output
    box = re.search(r"osmium extract -b (\S+) ", out)
    assert box is not None
    row = next(ln for ln in PAGE.read_text().splitlines() if ln.startswith(f"| nuScenes | {city} |"))
    assert f"`{box.group(1)}`" in row


def test_the_page_runs_as_written_on_a_generated_world(boston_world, tmp_path):
    pbf = next(p for p in boston_world.osm_paths if p.name.endswith(".osm.pbf"))
    (tmp_path / "massachusetts-latest.osm.pbf").symlink_to(pbf)
    env = {
        **os.environ,
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
        "NUSCENES": str(boston_world.dataroot),
        "VERSION": "v1.0-mini",
        "TRAIN_SPLIT": "mini_train",
        "VAL_SPLIT": "mini_val",
    }
    skipped = []
    for line in (ln for block in demo_blocks(PAGE.read_text()) for ln in block):
        argv = shlex.split(line)
        if argv[0] == "osmium" and shutil.which("osmium") is None:
            # osmium-tool is a system package the CI does not have: the line is skipped, and the
            # generated extract, already cut to the map, stands in for its output (-o FILE)
            skipped.append(line)
            shutil.copy(pbf, tmp_path / argv[argv.index("-o") + 1])
            continue
        done = subprocess.run(["bash", "-c", line], cwd=tmp_path, env=env, capture_output=True, text=True)
        assert done.returncode == 0, f"{line}\n{done.stdout}\n{done.stderr}"
    assert (tmp_path / "verify-train" / "verify.json").is_file()
    assert (tmp_path / "align-similarity" / "alignment" / "boston-seaport.json").is_file()
    assert len(skipped) <= 1


def test_the_failure_table_is_the_advice_the_verify_page_prints():
    """Section 5's table is sdprep.verify.advice.ADVICE with the default bounds, row for row."""
    text = PAGE.read_text()
    section = text.split("## 5. When verify fails", 1)[1].split("\n## ", 1)[0]
    table = "\n".join(ln for ln in section.splitlines() if ln.startswith("|"))
    assert table == markdown_table(Thresholds())

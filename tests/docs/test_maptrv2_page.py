"""docs/maptrv2.md: in the index and the README, its figure present, its Python blocks run as written."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from sdprep.export.config import MaptrExportConfig
from sdprep.export.maptrv2 import export_maptrv2

DOCS = Path(__file__).resolve().parents[2] / "docs"
PAGE = DOCS / "maptrv2.md"


def test_the_page_is_in_the_docs_index_and_the_readme():
    assert "(maptrv2.md)" in (DOCS / "index.md").read_text()
    assert "(docs/maptrv2.md)" in (DOCS.parent / "README.md").read_text()
    text = PAGE.read_text()
    for figure in re.findall(r"\]\((figures/[^)]+\.png)\)", text):
        assert (DOCS / figure).is_file(), figure
    assert "figures/maptrv2_export.png" in text


def test_the_python_blocks_run_on_an_export(boston_world, boston_align, tmp_path, monkeypatch):
    """The page's reading and SD-prior blocks, run in order against a file exported from the demo world."""
    root = tmp_path / "data" / "nuscenes"
    root.mkdir(parents=True)
    export_maptrv2(
        MaptrExportConfig(
            dataset="nuscenes",
            dataroot=boston_world.dataroot,
            align_dir=boston_align,
            out=root / "nuscenes_map_infos_temporal_val.pkl",
            split="mini_val",
        )
    )
    monkeypatch.chdir(tmp_path)
    blocks = re.findall(r"```python\n(.*?)```", PAGE.read_text(), re.S)
    runnable = [b for b in blocks if "import" in b and "data = dict(" not in b]
    assert len(runnable) == 2
    scope: dict = {}
    for block in runnable:
        exec(compile(block, str(PAGE), "exec"), scope)  # noqa: S102 - the page's own code
    assert scope["v"].points.shape == (64, 20, 2) and scope["raster"].shape == (1, 200, 100)
    assert scope["per_class"].shape[0] == len(scope["v"].classes)


@pytest.mark.parametrize(
    "option", ["--pc-range", "--sd-range", "--sd-corruption", "--json", "--can-bus", "--figures"]
)
def test_the_options_the_page_names_exist(option):
    from click.testing import CliRunner
    from sdprep_cli.main import cli

    assert option in PAGE.read_text()
    assert option in CliRunner().invoke(cli, ["export", "maptrv2", "--help"]).output

"""The CLI is thin and starts quickly: held by the modules it loads, not by a timing.

``sdprep --help`` imports click and none of the library's array, image, storage or torch stacks; each
command's module is imported only when that command runs (or shows its own ``--help``), and building
a command's help loads no more than :data:`HELP_MAY_LOAD` names for it (nothing heavy for a command
not listed, such as a new one). The defaults the commands show are the library's.
"""

from __future__ import annotations

import inspect
import json
import subprocess
import sys

import pytest
from sdprep_cli.main import COMMANDS

#: Third-party modules that cost a noticeable share of a second to import (docs/index.md).
HEAVY = (
    "numpy",
    "shapely",
    "scipy",
    "cv2",
    "pyproj",
    "pyarrow",
    "zarr",
    "numcodecs",
    "osmium",
    "jsonschema",
    "matplotlib",
    "pandas",
    "dask",
    "torch",
    "tqdm",
)
#: What building a command's --help may load: its options' choices and defaults come from the
#: library's configuration modules, some of which sit beside numpy (the tile grid, the projections,
#: the alignment record); the demo's options are the synthetic world generator's.
HELP_MAY_LOAD: dict[str, frozenset[str]] = {
    "osm-bbox": frozenset({"numpy"}),
    "align": frozenset({"numpy"}),
    "rasterize": frozenset({"numpy"}),
    "verify": frozenset({"numpy", "shapely"}),
    "evaluate": frozenset({"numpy"}),
    "demo": frozenset({"numpy", "shapely", "cv2", "pyarrow", "osmium", "tqdm"}),
}


def _loaded_after(code: str) -> dict[str, list[str]]:
    """Run ``code`` in a fresh interpreter; the heavy modules and the CLI's modules it left loaded."""
    probe = (
        f"{code}\nimport json, sys\n"
        f"print(json.dumps({{'heavy': sorted(m for m in {HEAVY!r} if m in sys.modules), "
        "'cli': sorted(m for m in sys.modules if m.startswith('sdprep_cli.'))}))"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    result: dict[str, list[str]] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def test_import_and_help_of_the_group_load_nothing_heavy_and_no_command():
    loaded = _loaded_after(
        "from sdprep_cli.main import cli\ntry:\n    cli(['--help'])\nexcept SystemExit:\n    pass"
    )
    assert loaded["heavy"] == []
    assert loaded["cli"] == ["sdprep_cli.main", "sdprep_cli.options"]  # no command module


@pytest.mark.parametrize("name", list(COMMANDS))
def test_each_command_loads_and_builds_its_help_light(name):
    """Every registered command imports, is the command of its name, and builds its --help loading
    only the heavy modules allowed for it (none for a command not in HELP_MAY_LOAD)."""
    module = COMMANDS[name][0].partition(":")[0]
    loaded = _loaded_after(
        "import click\nfrom sdprep_cli.main import load_command\n"
        f"command = load_command({name!r})\n"
        f"text = command.get_help(click.Context(command, info_name={name!r}))\n"
        "assert 'Usage:' in text and '--help' in text"
    )
    assert module in loaded["cli"]
    assert set(loaded["heavy"]) <= HELP_MAY_LOAD.get(name, frozenset()), loaded["heavy"]
    assert "torch" not in loaded["heavy"]


def test_the_group_lists_the_table_in_its_order():
    from click.testing import CliRunner
    from sdprep_cli.main import cli

    out = CliRunner().invoke(cli, ["--help"]).output
    listed = [ln.split()[0] for ln in out.split("Commands:")[1].splitlines() if ln.strip()]
    assert listed == list(COMMANDS)
    assert all(text in out for _, text in COMMANDS.values())


def test_verify_shows_the_librarys_sample_counts():
    from sdprep_cli.verify import verify as command

    from sdprep.verify.run import verify_store

    params = {p.name: p.default for p in command.params}
    defaults = inspect.signature(verify_store).parameters
    assert params["samples"] == defaults["samples"].default
    assert params["metric_samples"] == defaults["metric_samples"].default


def test_dataset_and_city_defaults_are_the_librarys():
    from sdprep_cli.align import align as command

    from sdprep.datasets.names import DATASET_NAMES, DEFAULT_DATASET
    from sdprep.frames.cities import DEFAULT_CITY
    from sdprep.synthetic.world import WorldConfig

    params = {p.name: p.default for p in command.params}
    assert params["dataset"] == DEFAULT_DATASET == DATASET_NAMES[0]
    assert params["city"] == DEFAULT_CITY == WorldConfig().city

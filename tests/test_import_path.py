"""The library's import path holds nothing of the test-world generator (``sdprep.synthetic``)."""

import json
import subprocess
import sys

import pytest

# sdprep.pipeline and every stage a user imports; none may pull in the generator.
LIBRARY_MODULES = (
    "sdprep.pipeline",
    "sdprep.frames",
    "sdprep.osm",
    "sdprep.datasets",
    "sdprep.datasets.nuscenes",
    "sdprep.datasets.av2",
    "sdprep.align",
    "sdprep.raster",
    "sdprep.store",
    "sdprep.verify",
    "sdprep.bev.dataset",
    "sdprep.bev.train",
    "sdprep.vectors",
)

_PROBE = """
import importlib, json, sys
importlib.import_module(sys.argv[1])
gen = "sdprep.synthetic"
print(json.dumps(sorted(m for m in sys.modules if m == gen or m.startswith(gen + "."))))
"""


@pytest.mark.parametrize("module", LIBRARY_MODULES)
def test_library_module_imports_no_generator(module):
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, module], capture_output=True, text=True, check=True
    ).stdout
    assert json.loads(out) == [], f"import {module} loaded the generator"


def test_probe_sees_the_generator_when_it_is_imported():
    """The probe itself can fail: importing the prepare helpers does load the generator."""
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, "sdprep.synthetic.prepare"], capture_output=True, text=True, check=True
    ).stdout
    assert "sdprep.synthetic.world" in json.loads(out)

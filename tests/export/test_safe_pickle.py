"""The info file is a pickle that runs no code: it loads with an unpickler resolving only builtins and numpy.

Acceptance: the exported file loads with a ``pickle.Unpickler`` subclass of this test's own whose
``find_class`` allows only numpy's array globals (either numpy's module paths); mmcv-free code reads
``annotation`` and ``sd_map`` from it; a pickle naming any other global is refused by sdprep's reader.
"""

from __future__ import annotations

import io
import os
import pickle
import subprocess
import sys

import numpy as np
import pytest

from sdprep.errors import InputFileError
from sdprep.export.config import MaptrExportConfig
from sdprep.export.maptrv2 import export_maptrv2, read_infos
from sdprep.export.safe_pickle import SafeUnpickler, UnsafePickleError, dumps, safe_load, safe_load_path

# what a pickle of dicts, lists, strings, numbers and numpy arrays may name (numpy 1 and numpy 2 paths)
ALLOWED = {
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
}


class NumpyOnly(pickle.Unpickler):
    """This test's own strict unpickler: numpy's array globals, nothing else; records what it resolved."""

    def __init__(self, fh):
        super().__init__(fh)
        self.seen: set[tuple[str, str]] = set()

    def find_class(self, module: str, name: str):
        if (module, name) not in ALLOWED:
            raise pickle.UnpicklingError(f"refused {module}.{name}")
        self.seen.add((module, name))
        return super().find_class(module, name)


@pytest.fixture(scope="module")
def info_file(boston_world, boston_align, tmp_path_factory):
    out = tmp_path_factory.mktemp("pickle") / "infos.pkl"
    export_maptrv2(
        MaptrExportConfig(
            dataset="nuscenes",
            dataroot=boston_world.dataroot,
            align_dir=boston_align,
            out=out,
            split="mini_val",
        )
    )
    return out


def test_the_info_file_loads_with_a_numpy_only_unpickler_and_plain_code_reads_it(info_file):
    data = info_file.read_bytes()
    reader = NumpyOnly(io.BytesIO(data))
    doc = reader.load()
    # numpy 1's module path (MapTR's environments), which numpy 2 loads too
    assert reader.seen == {
        ("numpy", "ndarray"),
        ("numpy", "dtype"),
        ("numpy.core.multiarray", "_reconstruct"),
    }
    assert set(doc) == {"infos", "metadata"} and doc["infos"]
    # mmcv-free code: plain dict / list / numpy access
    n_dividers = n_sd = 0
    for info in doc["infos"]:
        for name in ("divider", "ped_crossing", "boundary", "centerline"):
            for inst in info["annotation"][name]:
                assert isinstance(inst, np.ndarray) and inst.ndim == 2 and inst.shape[1] == 2
        n_dividers += len(info["annotation"]["divider"])
        sd = info["sd_map"]
        assert (
            len(sd["polylines"])
            == len(sd["road_class"])
            == len(sd["osm_id"])
            == len(sd["oneway"])
            == len(sd["lanes"])
        )
        assert all(isinstance(c, str) for c in sd["road_class"]) and all(
            isinstance(i, int) for i in sd["osm_id"]
        )
        n_sd += len(sd["polylines"])
    assert n_dividers > 0 and n_sd > 0
    # and what MapTR's loader does (mmcv.load -> pickle.load) gives the same
    plain = pickle.loads(data)
    assert [i["token"] for i in plain["infos"]] == [i["token"] for i in doc["infos"]]


def test_sdprep_reads_it_back_with_its_safe_reader(info_file):
    doc = read_infos(info_file)
    assert doc["metadata"]["dataset"] == "nuscenes" and len(doc["infos"]) > 0


class _RunsCode:
    def __reduce__(self):
        return (os.system, ("echo pwned",))


@pytest.mark.parametrize(
    "payload",
    [
        _RunsCode(),
        {"infos": [eval], "metadata": {}},  # builtins.eval: a builtin, but not an inert one
        {"infos": [np.load], "metadata": {}},  # numpy, but not an array global
    ],
    ids=["os.system", "builtins.eval", "numpy.load"],
)
def test_a_pickle_with_another_global_is_refused(payload, tmp_path):
    data = pickle.dumps(payload, protocol=4)
    with pytest.raises(UnsafePickleError, match="which the safe reader does not load"):
        safe_load(io.BytesIO(data))
    path = tmp_path / "evil.pkl"
    path.write_bytes(data)
    with pytest.raises(InputFileError, match=str(path)):
        read_infos(path)


def test_the_portable_writer_round_trips_every_array_kind():
    doc = {
        "f8": np.arange(6.0).reshape(3, 2),
        "f4": np.ones((2, 2), np.float32),
        "i8": np.arange(3),
        "s": np.array(["a"]),
    }
    back = SafeUnpickler(io.BytesIO(dumps(doc))).load()
    for k, v in doc.items():
        np.testing.assert_array_equal(back[k], v)
        assert back[k].dtype == v.dtype


def test_a_missing_or_truncated_file_is_one_clear_error(info_file, tmp_path):
    with pytest.raises(InputFileError, match="not found"):
        safe_load_path(tmp_path / "none.pkl")
    cut = tmp_path / "cut.pkl"
    cut.write_bytes(info_file.read_bytes()[:1000])
    with pytest.raises(InputFileError, match="not a readable info pickle"):
        safe_load_path(cut)


def test_loading_runs_nothing_in_a_fresh_interpreter(info_file):
    """A fresh Python loads the file with the strict unpickler, importing nothing of sdprep."""
    code = (
        "import pickle, sys\n"
        "class U(pickle.Unpickler):\n"
        "    def find_class(self, m, n):\n"
        "        ok = {('numpy', 'ndarray'), ('numpy', 'dtype'), ('numpy.core.multiarray', '_reconstruct')}\n"
        "        assert (m, n) in ok, (m, n)\n"
        "        return super().find_class(m, n)\n"
        f"d = U(open({str(info_file)!r}, 'rb')).load()\n"
        "assert not any(k.startswith('sdprep') for k in sys.modules)\n"
        "print(len(d['infos']))\n"
    )
    out = subprocess.run(
        [sys.executable, "-W", "ignore", "-c", code], capture_output=True, text=True, check=True
    )
    assert int(out.stdout) > 0

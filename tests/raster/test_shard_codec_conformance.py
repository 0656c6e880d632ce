"""The direct shard codec runs only on a zarr it was checked against, and says so loudly otherwise.

sdprep.store.shard_codec lays out zarr's shards itself and calls zarr.core internals; its
ZARR_SUPPORTED range and pyproject's zarr bound must be the same range, and the installed zarr must
lie in it. A new zarr (outside the range) fails here, with what to do, before any store is written:
rerun the shard tests (test_shard_write.py, test_shard_read.py: byte for byte against zarr's own
shards) on it and widen both ranges together.
"""

from __future__ import annotations

import re
from pathlib import Path

import zarr
from packaging.specifiers import SpecifierSet
from packaging.version import Version

from sdprep.store.shard_codec import ZARR_SUPPORTED

PYPROJECT = Path(__file__).resolve().parents[2] / "pyproject.toml"


def test_pyproject_bounds_zarr_to_the_range_the_codec_supports():
    # the dependency line '"zarr...",' of [project] dependencies (tomllib is not in Python 3.10)
    (zarr_dep,) = re.findall(r'^\s*"(zarr[<>=!~][^"]*)",', PYPROJECT.read_text(), re.MULTILINE)
    assert SpecifierSet(zarr_dep.removeprefix("zarr")) == SpecifierSet(",".join(ZARR_SUPPORTED)), (
        f"pyproject has {zarr_dep!r} but sdprep.store.shard_codec.ZARR_SUPPORTED is {ZARR_SUPPORTED}"
    )
    assert list(SpecifierSet(zarr_dep.removeprefix("zarr")).filter(["3.1.0", "99.0"])) == ["3.1.0"]  # bounded


def test_installed_zarr_is_one_the_codec_knows():
    supported = SpecifierSet(",".join(ZARR_SUPPORTED))
    assert Version(zarr.__version__) in supported, (
        f"zarr {zarr.__version__} is outside {supported}, the versions sdprep.store.shard_codec was "
        "checked against: its direct shard layout and zarr.core calls may no longer match. Run "
        "tests/raster/test_shard_write.py and test_shard_read.py on it, then widen ZARR_SUPPORTED and "
        "pyproject's zarr bound together (or install zarr from that range)."
    )


def test_the_zarr_internals_the_codec_calls_exist():
    from zarr.codecs.sharding import ShardingCodecIndexLocation
    from zarr.core.buffer import default_buffer_prototype
    from zarr.core.sync import sync

    assert callable(sync) and callable(default_buffer_prototype)
    assert ShardingCodecIndexLocation.end.value == "end"

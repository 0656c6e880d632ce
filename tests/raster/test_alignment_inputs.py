"""The align folder as rasterize reads it (sdprep.align.io): good records, and broken ones refused
with one line naming the file and the fix."""

from __future__ import annotations

import json
import shutil

import pytest

from sdprep.align.io import alignment_path, read_alignment, read_alignments, skeleton_path
from sdprep.errors import InputFileError, SchemaError
from sdprep.records import AlignmentRecord


@pytest.fixture()
def align_copy(boston_align, tmp_path):
    out = tmp_path / "align"
    shutil.copytree(boston_align, out)
    return out


def test_records_are_typed_and_the_skeleton_is_where_the_record_says(boston_align):
    records, missing = read_alignments(boston_align, ["boston-seaport", "boston-seaport"])
    assert missing == [] and list(records) == ["boston-seaport"]
    rec = records["boston-seaport"]
    assert isinstance(rec, AlignmentRecord) and rec.city == "boston-seaport"
    # the file as sdprep align wrote it, field by field
    doc = json.loads(alignment_path(boston_align, "boston-seaport").read_text())
    assert rec.to_dict() == doc
    assert skeleton_path(boston_align, rec) == boston_align / "skeleton" / "boston-seaport.parquet"
    assert skeleton_path(boston_align, rec).is_file()


def test_missing_records_are_listed_only_when_allowed(boston_align, tmp_path):
    records, missing = read_alignments(boston_align, ["singapore-onenorth", "boston-seaport"], True)
    assert list(records) == ["boston-seaport"] and missing == ["singapore-onenorth"]
    with pytest.raises(
        InputFileError, match="alignment/singapore-onenorth.json not found: run `sdprep align"
    ):
        read_alignments(boston_align, ["singapore-onenorth"])
    with pytest.raises(InputFileError, match="no --align folder given.*pass --align DIR"):
        read_alignments(None, ["boston-seaport"])
    assert read_alignments(None, ["boston-seaport"], True) == ({}, ["boston-seaport"])


def test_a_record_that_is_not_json_names_the_file(align_copy):
    path = alignment_path(align_copy, "boston-seaport")
    path.write_text('{"city": "boston-seaport", ')
    with pytest.raises(InputFileError) as err:
        read_alignment(path)
    assert str(path) in str(err.value) and "run `sdprep align` again" in str(err.value)


def test_a_record_breaking_the_schema_names_the_field(align_copy):
    path = alignment_path(align_copy, "boston-seaport")
    doc = json.loads(path.read_text())
    del doc["skeleton"]
    path.write_text(json.dumps(doc))
    with pytest.raises(SchemaError, match="skeleton"):
        read_alignments(align_copy, ["boston-seaport"])


def test_a_missing_skeleton_is_refused_before_rendering(align_copy):
    (align_copy / "skeleton" / "boston-seaport.parquet").unlink()
    with pytest.raises(
        InputFileError, match=r"boston-seaport.parquet \(the road skeleton of boston-seaport\)"
    ):
        read_alignments(align_copy, ["boston-seaport"])

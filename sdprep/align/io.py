"""Reading what ``sdprep align --out DIR`` wrote: the alignment records and the skeletons they name.

Layout of an align folder (docs/contract.md section 5): ``DIR/alignment/<city>.json`` (schema
``schemas/alignment.schema.json``) and the aligned road skeleton at the record's ``skeleton`` path,
relative to ``DIR``. Readers get :class:`sdprep.records.AlignmentRecord` objects, validated.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

from sdprep.errors import InputFileError
from sdprep.records import AlignmentRecord


def alignment_path(align_dir: Path, city: str) -> Path:
    """Where ``sdprep align --out align_dir`` writes the record of ``city``."""
    return Path(align_dir) / "alignment" / f"{city}.json"


def read_alignment(path: Path) -> AlignmentRecord:
    """The alignment record at ``path``, validated (errors name the file and the field)."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputFileError(
            f"alignment record {path} could not be read ({exc}): run `sdprep align` again"
        ) from exc
    return AlignmentRecord.from_dict(doc, source=str(path))


def skeleton_path(align_dir: Path | None, record: AlignmentRecord) -> Path:
    """The road skeleton ``record`` names (its path is relative to the align folder)."""
    return Path(align_dir or ".") / record.skeleton


def check_skeleton(align_dir: Path | None, record: AlignmentRecord) -> Path:
    """The skeleton's path; InputFileError when the file is not there."""
    path = skeleton_path(align_dir, record)
    if not path.is_file():
        raise InputFileError(
            f"{path} (the road skeleton of {record.city}) is missing: run `sdprep align` again"
        )
    return path


def read_alignments(
    align_dir: Path | None, cities: Iterable[str], allow_missing: bool = False
) -> tuple[dict[str, AlignmentRecord], list[str]]:
    """The record of every city (sorted by city), each with its skeleton present; and the cities without one.

    A city without a record is an error unless ``allow_missing`` (its SD tiles are then empty, and the
    store manifest lists it under ``sd_missing_cities``). ``align_dir`` None: no city has a record.
    """
    records: dict[str, AlignmentRecord] = {}
    missing: list[str] = []
    for city in sorted(set(cities)):
        path = alignment_path(Path(align_dir or "."), city)
        if align_dir is None or not path.is_file():
            if allow_missing:
                missing.append(city)
                continue
            raise InputFileError(_missing_record_message(align_dir, path, city))
        record = read_alignment(path)
        check_skeleton(align_dir, record)
        records[city] = record
    return records, missing


def _missing_record_message(align_dir: Path | None, path: Path, city: str) -> str:
    fallback = "(or pass --allow-missing-sd to write empty SD tiles for that city)"
    if align_dir is None:
        return (
            f"no --align folder given, so no alignment for {city}: run `sdprep align --city {city} ... "
            f"--out DIR` and pass --align DIR {fallback}"
        )
    return f"{path} not found: run `sdprep align --city {city} ... --out {align_dir}` first {fallback}"


__all__ = ["alignment_path", "check_skeleton", "read_alignment", "read_alignments", "skeleton_path"]

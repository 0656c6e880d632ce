"""Split files: the JSON ``sdprep split`` writes (schema ``split.schema.json``), and Lilja et al.'s files.

An ``sdprep split`` file maps split names to units (nuScenes scene names, av2 log ids, or nuScenes
sample tokens) and records how the pair was made and its leakage (docs/splits.md).

The published geographical splits of Lilja et al. ("Localization Is All You Evaluate", CVPR 2024;
repository LiljaAdam/geographical-splits) come as:

- a pickle of one dict: nuScenes sample token -> ``"train"`` / ``"val"`` / ``"test"``
  (``geo_splits/nuscenes/samples/nusc_samples_geo.pkl``; their geographic regions cut scenes, so the
  unit is the sample), or av2 log id -> split (``geo_splits/argo_geo.pkl``);
- text files with one entry a line, named after the split: sample tokens
  (``.../samples/nusc_samples_geo_txts/<split>.txt``) or scene names
  (``.../scenes/nusc_scenes_geo_txts/<split>.txt``).

The pickle is read with an unpickler that resolves no global at all: a dict of strings needs none,
and a file that asks for one (code) is refused before anything in it runs.
"""

from __future__ import annotations

import datetime as dt
import json
import pickle
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from sdprep import __version__
from sdprep.atomic import write_json_atomic
from sdprep.errors import InputFileError
from sdprep.schema import validate

#: The key that marks a JSON file as one ``sdprep split`` wrote.
MARKER: Final[str] = "sdprep_split"
_TOKEN = re.compile(r"^[0-9a-f]{32}$")
_SCENE = re.compile(r"^scene-\d{4}$")


@dataclass(frozen=True)
class SplitDoc:
    """A split file's content: units per split, what they are, and how the pair was made."""

    dataset: str
    version: str | None
    unit: str  # scene, log or sample
    splits: dict[str, list[str]]
    method: dict[str, Any]
    dropped: list[str] = field(default_factory=list)
    leakage: dict[str, Any] = field(default_factory=dict)

    def members(self, split: str) -> list[str]:
        """The units of ``split``; an error naming the splits the file has when it has not."""
        if split not in self.splits:
            raise InputFileError(
                f"split file has no split {split!r} (it has: {', '.join(sorted(self.splits))})"
            )
        return list(self.splits[split])

    def to_dict(self) -> dict[str, Any]:
        """The JSON document (validated)."""
        doc = {
            MARKER: 1,
            "sdprep_version": __version__,
            "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
            "dataset": self.dataset,
            "version": self.version,
            "unit": self.unit,
            "splits": {k: list(v) for k, v in self.splits.items()},
            "dropped": list(self.dropped),
            "method": dict(self.method),
            "leakage": dict(self.leakage),
        }
        validate("split", doc, source="split file")
        return doc


def write_split_file(path: Path, doc: SplitDoc) -> None:
    """Write ``doc`` to ``path`` atomically."""
    write_json_atomic(Path(path), doc.to_dict())


def is_split_file(path: Path) -> bool:
    """Whether ``path`` is a JSON object carrying the ``sdprep_split`` key."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return False
    return isinstance(doc, dict) and MARKER in doc


def read_split_file(path: Path, dataset: str | None = None) -> SplitDoc:
    """An ``sdprep split`` file, validated; ``dataset``: the dataset it must be for."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"split file {path} not found")
    try:
        doc = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputFileError(
            f"split file {path} is not JSON ({exc}): write it again with `sdprep split`"
        ) from None
    validate("split", doc, source=f"split file {path}")
    if dataset is not None and doc["dataset"] != dataset:
        raise InputFileError(
            f"split file {path} is for {doc['dataset']}, not {dataset}: pass the right --dataset"
        )
    return SplitDoc(
        doc["dataset"],
        doc["version"],
        doc["unit"],
        {k: list(v) for k, v in doc["splits"].items()},
        dict(doc["method"]),
        list(doc.get("dropped", [])),
        dict(doc.get("leakage", {})),
    )


class _NoGlobals(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        raise pickle.UnpicklingError(f"refused: the file asks for {module}.{name}")


def read_lilja(paths: list[Path]) -> tuple[dict[str, list[str]], str]:
    """Lilja et al.'s split (a ``.pkl``, or ``<split>.txt`` files): (split -> entries, unit).

    The unit is ``sample`` (32-hex nuScenes sample tokens), ``scene`` (``scene-NNNN``) or ``log``
    (anything else: av2 log ids).
    """
    splits: dict[str, list[str]] = {}
    for path in paths:
        path = Path(path)
        if not path.is_file():
            raise InputFileError(f"geographical-splits file {path} not found")
        if path.suffix == ".pkl":
            try:
                with path.open("rb") as fh:
                    obj = _NoGlobals(fh).load()
            except (pickle.UnpicklingError, EOFError, ValueError) as exc:
                raise InputFileError(
                    f"{path} is not a plain dict of strings as Lilja et al. publish ({exc}): refused unread"
                ) from None
            if not isinstance(obj, dict) or not all(isinstance(k, str) for k in obj):
                raise InputFileError(f"{path} does not hold a dict of token / log id -> split")
            for key, split in obj.items():
                name = (
                    next(iter(split)) if isinstance(split, (set, frozenset, list, tuple)) and split else split
                )
                splits.setdefault(str(name), []).append(key)
        elif path.suffix == ".txt":
            lines = [ln.strip() for ln in path.read_text().splitlines() if ln.strip()]
            splits.setdefault(path.stem, []).extend(lines)
        else:
            raise InputFileError(f"{path}: expected Lilja et al.'s .pkl or <split>.txt files")
    entries = [e for v in splits.values() for e in v]
    if not entries:
        raise InputFileError(f"{', '.join(map(str, paths))} list no sample, scene or log")
    if all(_TOKEN.match(e) for e in entries):
        unit = "sample"
    elif all(_SCENE.match(e) for e in entries):
        unit = "scene"
    else:
        unit = "log"
    return {k: sorted(v) for k, v in sorted(splits.items())}, unit


__all__ = ["MARKER", "SplitDoc", "is_split_file", "read_lilja", "read_split_file", "write_split_file"]

"""Dataset adapters: they own the datasets' files and HD maps (samples, road surface, GT layers).

``get_adapter("nuscenes")`` / ``get_adapter("av2")`` return an object of the :class:`DatasetAdapter`
protocol (:mod:`sdprep.datasets.base`); the stages talk to datasets only through it. The names are
loaded on first use, so reading :data:`DATASET_NAMES` (:mod:`sdprep.datasets.names`) loads no adapter
and no numpy.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from sdprep.datasets.names import ADAPTERS, DATASET_NAMES

if TYPE_CHECKING:
    from sdprep.core.samples import CameraCalib, Sample
    from sdprep.datasets.base import DatasetAdapter, get_adapter

_EXPORTS = {
    "CameraCalib": "sdprep.core.samples",
    "Sample": "sdprep.core.samples",
    "DatasetAdapter": "sdprep.datasets.base",
    "get_adapter": "sdprep.datasets.base",
}


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'sdprep.datasets' has no attribute {name!r}")


__all__ = ["ADAPTERS", "DATASET_NAMES", "CameraCalib", "DatasetAdapter", "Sample", "get_adapter"]

"""Dataset adapters: they own the datasets' files and HD maps (samples, road surface, GT layers).

``get_adapter("nuscenes")`` / ``get_adapter("av2")`` return an object of the :class:`DatasetAdapter`
protocol (:mod:`sdprep.datasets.base`); the stages talk to datasets only through it. The names are
loaded on first use, so reading :data:`DATASET_NAMES` (:mod:`sdprep.datasets.names`) loads no adapter
and no numpy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sdprep import lazy_exports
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

__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = ["ADAPTERS", "DATASET_NAMES", "CameraCalib", "DatasetAdapter", "Sample", "get_adapter"]

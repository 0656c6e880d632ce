"""Dataset adapters: they own the datasets' files and HD maps (samples, road surface, GT layers).

``get_adapter("nuscenes")`` / ``get_adapter("av2")`` return an object of the :class:`DatasetAdapter`
protocol (:mod:`sdprep.datasets.base`); the stages talk to datasets only through it.
"""

from sdprep.core.samples import CameraCalib, Sample
from sdprep.datasets.base import ADAPTERS, DATASET_NAMES, DatasetAdapter, get_adapter

__all__ = ["ADAPTERS", "DATASET_NAMES", "CameraCalib", "DatasetAdapter", "Sample", "get_adapter"]

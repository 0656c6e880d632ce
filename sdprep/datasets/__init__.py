"""Dataset adapters: samples (pose, city, cameras) and HD-map layers from nuScenes and Argoverse 2."""

from sdprep.datasets.samples import CameraCalib, Sample

__all__ = ["CameraCalib", "Sample"]

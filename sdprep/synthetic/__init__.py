"""Generators of small, realistic worlds in the real formats (used by the tests and ``sdprep demo``).

A world is one road network rendered as a nuScenes dataroot (13 tables, keyframes with LIDAR_TOP and
six cameras, map expansion v1.3) or Argoverse 2 logs (poses, calibration, log map archive), plus an
OSM extract (XML / PBF) of the same streets with a recorded, optionally injected misalignment and
smooth non-linear deformation.
"""

from sdprep.synthetic.deform import Deformation, DeformationField
from sdprep.synthetic.world import Misalignment, World, WorldConfig, build_world

__all__ = ["Deformation", "DeformationField", "Misalignment", "World", "WorldConfig", "build_world"]

"""Generators of small, realistic worlds in the real formats (used by the tests and ``sdprep demo``).

A world is one road network rendered as a nuScenes dataroot (13 tables, keyframes with LIDAR_TOP and
six cameras, map expansion v1.3) or Argoverse 2 logs (poses, calibration, log map archive), plus an
OSM extract (XML / PBF) of the same streets with a recorded, optionally injected misalignment and
smooth non-linear deformation.

The names are loaded on first use (PEP 562), so importing one module of the package (its light
configuration, say) does not load the others' dependencies.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sdprep import lazy_exports

if TYPE_CHECKING:
    from sdprep.synthetic.deform import Deformation, DeformationField
    from sdprep.synthetic.world import Misalignment, World, WorldConfig, build_world

_EXPORTS = {
    "Deformation": "sdprep.synthetic.deform",
    "DeformationField": "sdprep.synthetic.deform",
    "Misalignment": "sdprep.synthetic.world",
    "World": "sdprep.synthetic.world",
    "WorldConfig": "sdprep.synthetic.world",
    "build_world": "sdprep.synthetic.world",
}

__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = ["Deformation", "DeformationField", "Misalignment", "World", "WorldConfig", "build_world"]

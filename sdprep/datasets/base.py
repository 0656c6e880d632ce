"""The dataset adapter: everything sdprep asks of a driving dataset, behind one small protocol.

An adapter owns its dataset's files and HD map. The stages ask it for
- the samples of a split (poses, cities, cameras) -> ``rasterize``;
- the road surface of a city (the HD polygons that ``align`` measures OSM against);
- the GT layers of a city and their channel names (what ``rasterize`` burns into ``gt``), and which
  of those channels are road surface (what ``verify`` checks SD roads against);
- the map-frame box that OSM ways are kept in.

Adapters are looked up by name (:func:`get_adapter`); nothing outside :mod:`sdprep.datasets` branches
on the dataset's name or reads a dataset's files. A new dataset is one module with one class
registered in :data:`sdprep.datasets.names.ADAPTERS` (modules imported on first use: each pulls in
its dataset's API).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from sdprep.core.layers import CityLayers
from sdprep.core.samples import KeyframeTable, Sample, SampleSource
from sdprep.core.surface import RoadSurface
from sdprep.datasets.names import ADAPTERS, DATASET_NAMES
from sdprep.errors import ConfigError
from sdprep.frames.cities import City

if TYPE_CHECKING:
    from shapely import LineString


class DatasetAdapter(Protocol):
    """What the stages need of a dataset (see the module docstring)."""

    name: str
    #: GT channel names in the order of the store's ``gt`` array (docs/contract.md section 4).
    gt_channels: tuple[str, ...]
    #: The GT channels that together are the drivable road surface.
    road_channels: tuple[str, ...]
    #: Whether a city's map box is fixed (nuScenes canvases) or comes from its HD map (av2).
    fixed_canvas: bool

    def city(self, name: str) -> City:
        """The city (map) called ``name`` (name or alias)."""
        ...

    def projection_method(self, method: str) -> str:
        """The method recorded for ``align --method method`` (ConfigError where it does not apply)."""
        ...

    def record_version(self, version: str | None) -> str | None:
        """The table version a store records (None where the dataset has no versions)."""
        ...

    def load_samples(
        self, dataroot: Path, split: str, version: str | None, split_file: Path | None, frame_stride: int
    ) -> list[Sample]:
        """The samples of ``split`` under ``dataroot`` in a fixed order."""
        ...

    def sample_source(
        self, dataroot: Path, split: str, version: str | None, split_file: Path | None, frame_stride: int
    ) -> SampleSource:
        """:meth:`load_samples` without holding them: each iteration makes them one at a time."""
        ...

    def keyframe_table(self, dataroot: Path, version: str | None, frame_stride: int) -> KeyframeTable:
        """Every keyframe of the dataroot with its split unit (scene / log), city and official split."""
        ...

    def road_surface(self, dataroot: Path, city: str) -> RoadSurface:
        """The HD road-surface (and junction) polygons of ``city``, map frame."""
        ...

    def road_dividers(self, dataroot: Path, city: str) -> tuple[LineString, ...]:
        """The HD map's road dividers (lines between the two directions of a road), map frame; () if none."""
        ...

    def gt_layers(self, dataroot: Path, city: str, line_width_m: float) -> CityLayers:
        """The GT layers of ``city`` in ``gt_channels`` order; lines drawn ``line_width_m`` wide."""
        ...

    def map_box(
        self, city: City, surface: RoadSurface | None, margin_m: float
    ) -> tuple[float, float, float, float]:
        """The map-frame box (x0, y0, x1, y1) of ``city`` grown by ``margin_m``: where OSM ways are kept."""
        ...


_INSTANCES: dict[str, DatasetAdapter] = {}


def get_adapter(name: str) -> DatasetAdapter:
    """The adapter of dataset ``name`` (``nuscenes``, ``av2``)."""
    if name not in ADAPTERS:
        raise ConfigError(f"unknown dataset {name!r}; known: {', '.join(DATASET_NAMES)}")
    if name not in _INSTANCES:
        module, _, cls = ADAPTERS[name].partition(":")
        _INSTANCES[name] = getattr(importlib.import_module(module), cls)()
    return _INSTANCES[name]

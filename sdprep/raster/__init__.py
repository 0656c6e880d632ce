"""The rasterize stage: map layers, pure tile rendering, the driver, its executors and workers.

``from sdprep.raster import RasterConfig, RasterSummary, rasterize`` is the stage's API. The names are
loaded on first use, so a worker that imports :mod:`sdprep.raster.worker` (or a test that imports
:mod:`sdprep.raster.tiles`) does not pull in the driver's imports (the align stage, the datasets).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sdprep import lazy_exports

if TYPE_CHECKING:
    from sdprep.raster.config import RasterConfig
    from sdprep.raster.job import RasterSummary, rasterize

_EXPORTS = {
    "RasterConfig": "sdprep.raster.config",
    "RasterSummary": "sdprep.raster.job",
    "rasterize": "sdprep.raster.job",
}

__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = ["RasterConfig", "RasterSummary", "rasterize"]

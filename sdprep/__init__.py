"""sdprep: OpenStreetMap SD-map priors for BEV segmentation (BLOS-BEV) on nuScenes and Argoverse 2.

Pipeline: import OSM -> align to the dataset's map frame -> rasterize ego-centred tiles and GT masks
-> zarr store -> verify -> torch Dataset -> BLOS-BEV train / evaluate. The package imports nothing
heavy at the top: import the stage you need (``sdprep.frames``, ``sdprep.synthetic`` ...).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__: str = version("sdprep")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]

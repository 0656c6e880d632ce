"""sdprep: OpenStreetMap SD-map priors for BEV segmentation (BLOS-BEV) on nuScenes and Argoverse 2.

Pipeline: import OSM -> align to the dataset's map frame -> rasterize ego-centred tiles and GT masks
-> zarr store -> verify -> torch Dataset -> BLOS-BEV train / evaluate. The package imports nothing
heavy at the top: import the stage you need (``sdprep.frames``, ``sdprep.synthetic`` ...).
"""

import importlib
from collections.abc import Callable, Mapping
from importlib.metadata import PackageNotFoundError, version
from typing import Any

try:
    __version__: str = version("sdprep")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"


def lazy_exports(package: str, exports: Mapping[str, str]) -> Callable[[str], Any]:
    """The module ``__getattr__`` (PEP 562) of a package face that re-exports names lazily.

    ``exports``: name -> the module that holds it, imported when the name is first asked for, so that
    importing one light module of the package (a stage's configuration) does not load the rest.
    """

    def __getattr__(name: str) -> Any:
        if name in exports:
            return getattr(importlib.import_module(exports[name]), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__


__all__ = ["__version__", "lazy_exports"]

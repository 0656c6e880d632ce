"""The dataset registry's names: which adapters exist, importable without any of them.

A plain table (no numpy, no adapter imported), so that choices such as the CLI's ``--dataset`` and
:class:`sdprep.raster.config.RasterConfig`'s check read the one list without loading a dataset's API;
:func:`sdprep.datasets.base.get_adapter` imports an adapter's module on first use.
"""

from __future__ import annotations

from typing import Final

#: name -> "module:class" of its adapter (a new dataset is one row and one module).
ADAPTERS: Final[dict[str, str]] = {
    "nuscenes": "sdprep.datasets.nuscenes:NuScenesAdapter",
    "av2": "sdprep.datasets.av2:Av2Adapter",
}
#: The known dataset names, in the registry's order.
DATASET_NAMES: Final[tuple[str, ...]] = tuple(ADAPTERS)
#: The dataset a command reads unless told otherwise (``--dataset``).
DEFAULT_DATASET: Final = DATASET_NAMES[0]

__all__ = ["ADAPTERS", "DATASET_NAMES", "DEFAULT_DATASET"]

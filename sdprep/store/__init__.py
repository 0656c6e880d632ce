"""The zarr v3 store (docs/contract.md section 6): opening, layout, shard writes, done flags, the writer lock.

The manifest a run writes is built by the stage that writes it (:mod:`sdprep.raster.manifest`).
"""

from sdprep.store.zarr_store import OpenedStore, create_store, open_store, read_done

__all__ = ["OpenedStore", "create_store", "open_store", "read_done"]

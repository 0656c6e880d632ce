"""The zarr v3 store (docs/contract.md section 6): manifest, layout, shard writes and done flags."""

from sdprep.store.manifest import build_manifest, config_hash
from sdprep.store.zarr_store import OpenedStore, create_store, open_store, read_done

__all__ = ["OpenedStore", "build_manifest", "config_hash", "create_store", "open_store", "read_done"]

"""The zarr v3 store (SPEC section 6): manifest, layout, shard writes and done flags."""

from sdprep.store.zarr_store import create_store, open_store, read_done, tile_spec

__all__ = ["create_store", "open_store", "read_done", "tile_spec"]

"""Give the memory a finished phase freed back to the operating system.

Reading a city's HD map through the dataset's API parses its JSON into millions of small Python
objects; the layers keep a small part of them (shapely geometry, numpy arrays). Freed, the rest stays
in the process as heap that the next city's parse does not reuse in full, so the driver's peak RSS
grew with how the cities' parses happened to interleave: 497 to 605 MB for the same four full-size
maps (docs/scale.md). :func:`release_freed_memory` after each city collects the parse's reference
cycles and asks glibc to return the freed heap (``malloc_trim``), which holds the peak at 408-410 MB
for every run of those maps.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
from functools import cache
from typing import Any


@cache
def _libc() -> Any:
    """glibc, or None where the C library has no ``malloc_trim`` (macOS, musl)."""
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        libc = ctypes.CDLL(name)
    except OSError:
        return None
    return libc if hasattr(libc, "malloc_trim") else None


def release_freed_memory() -> bool:
    """Collect garbage and return freed heap to the OS; True where ``malloc_trim`` could be asked."""
    gc.collect()
    libc = _libc()
    if libc is None:
        return False
    libc.malloc_trim(0)
    return True

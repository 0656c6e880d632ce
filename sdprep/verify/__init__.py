"""Store integrity, alignment / coverage metrics and overlay PNGs (``sdprep verify``).

:mod:`sdprep.verify.checks` (thresholds, checks; light, the CLI reads its defaults) is imported here;
:func:`verify_store` and :class:`VerifyReport` load the store and image stack on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from sdprep.verify.checks import Check, Thresholds

if TYPE_CHECKING:
    from sdprep.verify.run import VerifyReport, verify_store

__all__ = ["Check", "Thresholds", "VerifyReport", "verify_store"]


def __getattr__(name: str) -> Any:
    if name in ("VerifyReport", "verify_store"):
        # deferred: the package face stays light (the CLI reads the thresholds); the run loads the store
        # (zarr) and the figures (matplotlib) on first use
        from sdprep.verify import run

        return getattr(run, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

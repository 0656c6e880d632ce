"""Store integrity, alignment / coverage metrics and overlay PNGs (``sdprep verify``).

:mod:`sdprep.verify.checks` (thresholds, checks; light, the CLI reads its defaults) is imported here;
:func:`verify_store` and :class:`VerifyReport` load the store and image stack on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sdprep import lazy_exports
from sdprep.verify.checks import Check, Thresholds

if TYPE_CHECKING:
    from sdprep.verify.run import VerifyReport, verify_store

__all__ = ["Check", "Thresholds", "VerifyReport", "verify_store"]


# the run loads the store (zarr) and the figures (matplotlib) on first use; the thresholds are light
__getattr__ = lazy_exports(
    __name__, {"VerifyReport": "sdprep.verify.run", "verify_store": "sdprep.verify.run"}
)

"""Store integrity, alignment / coverage metrics and overlay PNGs (``sdprep verify``)."""

from sdprep.verify.run import Check, Thresholds, VerifyReport, verify_store

__all__ = ["Check", "Thresholds", "VerifyReport", "verify_store"]

"""The error classes of sdprep.

Every error a user can cause by bad input is an :class:`SdprepError`; each also subclasses the builtin
that fits (as rasterio's ``CRSError(ValueError)``), so callers may catch either. The CLI turns an
``SdprepError`` into one line on stderr and exit status 2.
"""


class SdprepError(Exception):
    """Base of all errors caused by input or environment; the message names the input and the fix."""


class UnknownCityError(SdprepError, KeyError):
    """A city name or alias that no registry knows."""

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0]) if self.args else ""


class InputFileError(SdprepError, ValueError):
    """A missing, unreadable or malformed input file."""


class ConfigError(SdprepError, ValueError):
    """An invalid option or configuration value."""


class SchemaError(SdprepError, ValueError):
    """A file sdprep reads or writes does not match its JSON Schema."""


class MissingDependencyError(SdprepError, ImportError):
    """An optional dependency (an extra) is needed for this operation and not installed."""


class NotBuiltError(SdprepError, NotImplementedError):
    """A command of the documented pipeline that this version does not implement yet."""


class AlignmentError(SdprepError, ValueError):
    """OSM and the HD map cannot be aligned as asked (no overlap, no HD roads near OSM roads ...)."""


class StoreAccessError(SdprepError, OSError):
    """A store could not be reached, read or written (endpoint down, bucket missing, access denied)."""

"""Validation of the files sdprep writes and reads against the JSON Schemas in ``schemas/``."""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from typing import Any

from sdprep.errors import SchemaError


@cache
def load_schema(name: str) -> dict[str, Any]:
    """The schema ``schemas/<name>.schema.json`` as a dict."""
    text = resources.files("sdprep.schemas").joinpath(f"{name}.schema.json").read_text()
    schema: dict[str, Any] = json.loads(text)
    return schema


def _short(value: Any, limit: int = 80) -> str:
    text = json.dumps(value, default=str) if not isinstance(value, str) else repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def validate(name: str, document: Any, source: str = "document") -> None:
    """Raise :class:`SchemaError` when ``document`` breaks schema ``name``.

    The message names the first bad field, what the schema expects there and what was found, e.g.
    ``manifest of s.zarr does not match store.schema.json at tile_range_m/x_min: expected type
    'number', found "a" ('a' is not of type 'number')``.
    """
    import jsonschema

    validator = jsonschema.Draft202012Validator(load_schema(name))
    errors = sorted(validator.iter_errors(document), key=lambda e: list(e.absolute_path))
    if errors:
        err = errors[0]
        where = "/".join(str(p) for p in err.absolute_path) or "(root)"
        expected = f"{err.validator} {_short(err.validator_value)}"
        raise SchemaError(
            f"{source} does not match {name}.schema.json at {where}: expected {expected}, "
            f"found {_short(err.instance)} ({err.message})"
        )

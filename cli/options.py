"""Shared click options and the one place that turns sdprep errors into one line and exit status 2."""

from __future__ import annotations

import dataclasses
import functools
import logging
from collections.abc import Callable
from typing import Any, Final, TypeVar

import click

from sdprep.bev.config import SD_NOISE_MAX_SHIFT_M, SD_NOISE_MAX_YAW_DEG
from sdprep.datasets.names import DATASET_NAMES, DEFAULT_DATASET
from sdprep.errors import SdprepError
from sdprep.frames.cities import DEFAULT_CITY
from sdprep.sdprior.spec import help_text as corruption_help

F = TypeVar("F", bound=Callable[..., Any])
#: The SD noise's bounds as train's and evaluate's --noise help states them.
NOISE_BOUNDS: Final = f"shift <= {SD_NOISE_MAX_SHIFT_M:g} m, yaw <= {SD_NOISE_MAX_YAW_DEG:g} deg"


def sd_corruption_option(text: str) -> Callable[[F], F]:
    """``--sd-corruption SPEC``: the suite's members and levels in its help (sdprep.sdprior.spec)."""
    return click.option("--sd-corruption", metavar="SPEC", default=None, help=f"{text} {corruption_help()}")


def default_of(config: type[Any], name: str) -> Any:
    """The default of field ``name`` of the config dataclass ``config``, for an option's ``default=``.

    The library's config is the one place a default lives; the CLI reads it from there. A default made
    by a ``default_factory`` is built once here; a field without a default is an error.
    """
    for f in dataclasses.fields(config):
        if f.name != name:
            continue
        if f.default is not dataclasses.MISSING:
            return f.default
        if f.default_factory is not dataclasses.MISSING:
            return f.default_factory()
        raise TypeError(f"{config.__name__}.{name} has no default")
    raise TypeError(f"{config.__name__} has no field {name!r}")


def config_option(*decls: str, config: type[Any], field: str, **kwargs: Any) -> Callable[[F], F]:
    """A click option defaulting to ``config``'s ``field`` default (:func:`default_of`), shown in --help."""
    return click.option(*decls, default=default_of(config, field), show_default=True, **kwargs)


def fail(message: str) -> None:
    """Print ``sdprep: error: <message>`` on stderr and exit with status 2 (bad input)."""
    click.echo(f"sdprep: error: {message}", err=True)
    raise SystemExit(2)


def handle_errors(fn: F) -> F:
    """Run a command body; an :class:`SdprepError` becomes one clear line and exit 2, no traceback."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except SdprepError as exc:
            fail(str(exc))
        except KeyboardInterrupt:
            click.echo("sdprep: interrupted", err=True)
            raise SystemExit(130) from None

    return wrapper  # type: ignore[return-value]


def configure_logging(verbose: int, quiet: int) -> None:
    """Set up logging once, from the root group's -v / -q counts."""
    level = logging.WARNING - 10 * verbose + 10 * quiet
    logging.basicConfig(
        level=max(logging.DEBUG, min(logging.CRITICAL, level)), format="%(levelname)s %(name)s: %(message)s"
    )


def city_option(fn: F) -> F:
    """``--city``: a city name or alias (boston, onenorth, PIT ...)."""
    return click.option(
        "--city",
        default=DEFAULT_CITY,
        show_default=True,
        help="City: nuScenes map name or alias (boston, onenorth, hollandvillage, queenstown) "
        "or an av2 city code (ATX, DTW, MIA, PAO, PIT, WDC).",
    )(fn)


def dataset_option(fn: F) -> F:
    """``--dataset``: nuscenes or av2."""
    return click.option(
        "--dataset",
        type=click.Choice(DATASET_NAMES),
        default=DEFAULT_DATASET,
        show_default=True,
        help="Dataset whose map frame and HD map to use.",
    )(fn)

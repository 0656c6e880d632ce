"""Shared click options and the one place that turns sdprep errors into one line and exit status 2."""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from typing import Any, TypeVar

import click

from sdprep.errors import SdprepError

F = TypeVar("F", bound=Callable[..., Any])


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
        default="boston-seaport",
        show_default=True,
        help="City: nuScenes map name or alias (boston, onenorth, hollandvillage, queenstown) "
        "or an av2 city code (ATX, DTW, MIA, PAO, PIT, WDC).",
    )(fn)


def dataset_option(fn: F) -> F:
    """``--dataset``: nuscenes or av2."""
    return click.option(
        "--dataset",
        type=click.Choice(["nuscenes", "av2"]),
        default="nuscenes",
        show_default=True,
        help="Dataset whose map frame and HD map to use.",
    )(fn)

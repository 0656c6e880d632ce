"""Commands of the documented pipeline that this version does not implement yet.

Each one exists so that ``sdprep --help`` shows the whole pipeline; running it says in one line
which issue brings it and exits with status 2.
"""

from __future__ import annotations

import click
from sdprep_cli.options import fail

_PLANNED = {
    "train": ("Train a BLOS-BEV model from a store (SPEC 7).", 6),
    "evaluate": ("IoU per class and distance band of a checkpoint, as the paper's tables (SPEC 7).", 6),
}


def _make(name: str, summary: str, issue: int) -> click.Command:
    @click.command(
        name=name,
        help=f"{summary}\n\nNot built yet in this version (planned in issue #{issue}).",
        context_settings={"ignore_unknown_options": True, "allow_extra_args": True},
        add_help_option=True,
    )
    @click.pass_context
    def command(ctx: click.Context) -> None:
        fail(f"`sdprep {name}` is not built yet in this version (planned in issue #{issue})")

    return command


COMMANDS = [_make(name, summary, issue) for name, (summary, issue) in _PLANNED.items()]

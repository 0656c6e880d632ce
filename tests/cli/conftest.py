"""Helpers of the CLI tests: a command's options as its ``--help`` shows them."""

from __future__ import annotations

import re

import pytest
from click.testing import CliRunner
from sdprep_cli.main import cli


def _options_help(command: str) -> dict[str, str]:
    """``sdprep COMMAND --help``: option (its first name) -> its help, the wrapped lines joined."""
    result = CliRunner().invoke(cli, [command, "--help"])
    assert result.exit_code == 0, result.output
    entries = re.split(r"\n  (?=-)", result.output.split("Options:", 1)[1])
    joined = (" ".join(e.split()) for e in entries if e.strip())
    return {re.match(r"(-\w, )?(--[\w-]+)", e).group(2): e for e in joined}


@pytest.fixture()
def options_help():
    """``options_help("align")["--method"]``: that option's help, one line."""
    return _options_help


@pytest.fixture()
def help_defaults():
    """``help_defaults("demo")``: option -> the ``[default: ...]`` its help shows (options with one)."""

    def defaults(command: str) -> dict[str, str]:
        shown = {k: re.search(r"\[default: ([^\]]*)\]", v) for k, v in _options_help(command).items()}
        return {k: m.group(1) for k, m in shown.items() if m}

    return defaults

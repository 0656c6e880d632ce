"""``train --help`` and ``evaluate --help`` list every corruption with its levels."""

from __future__ import annotations

import re

import pytest
from click.testing import CliRunner
from sdprep_cli.main import cli

from sdprep.sdprior.spec import CORRUPTIONS


@pytest.mark.parametrize("command", ["train", "evaluate"])
def test_help_lists_the_corruptions_and_their_levels(command):
    run = CliRunner().invoke(cli, [command, "--help"], terminal_width=10_000)
    assert run.exit_code == 0
    text = re.sub(r"\s+", " ", run.output)
    assert "--sd-corruption SPEC" in text and "NAME:LEVEL" in text
    for m in CORRUPTIONS:
        levels = "/".join(f"{v:g}" for v in m.severities)
        assert f"{m.name}: " in text and f"{levels}{m.unit}" in text, m.name
    if command == "evaluate":
        assert "--robustness" in text

"""``python -m sdprep_cli``: the ``sdprep`` command, for launchers that start a module (``torchrun -m``)."""

from sdprep_cli.main import cli

if __name__ == "__main__":
    cli(prog_name="sdprep")

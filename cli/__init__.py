"""The ``sdprep`` command line (installed as the ``sdprep_cli`` package; entry point ``sdprep``)."""

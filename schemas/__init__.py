"""JSON Schemas of every file sdprep writes (installed as the ``sdprep.schemas`` package data)."""

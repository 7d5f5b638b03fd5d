"""``python -m gcs.cli ...``: the ``gcs`` command (tests and tools start it this way)."""

from . import app

app()

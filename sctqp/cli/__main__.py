"""``python -m sctqp.cli``."""

from sctqp.cli import app

app()

"""``python -m soarbench.cli``: the ``soarbench`` command."""

from soarbench.cli import app

app()

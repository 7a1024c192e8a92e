"""``python -m soarbench``: the command line (``soarbench``) run by this interpreter."""

from soarbench.cli import app

app()

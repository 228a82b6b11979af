"""``python -m thickwall`` runs the command line."""

from .cli import run

run()

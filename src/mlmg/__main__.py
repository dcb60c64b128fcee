"""`python -m mlmg` runs the command line."""

from mlmg.apps.cli import app

app(prog_name="mlmg")

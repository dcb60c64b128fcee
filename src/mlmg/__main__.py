"""`python -m mlmg` runs the command line."""

from mlmg.cli import app

app(prog_name="mlmg")

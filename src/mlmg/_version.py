"""The package version, in one place (read by the .mlmg writer and the CLI)."""

__version__ = "0.1.0"

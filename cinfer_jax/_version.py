"""The package version, in one place (the root package and the program cache's key read it)."""

__version__ = "0.1.0"

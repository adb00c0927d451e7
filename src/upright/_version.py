"""The package version (its own module, so that any part of upright can read it)."""

__version__ = "0.1.0"

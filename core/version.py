"""The version of PSE Variation (imports nothing, so that anything may read it)."""

__version__ = "0.1.0"

"""gpom's version (written into model files, tile stores and run summaries)."""

__version__ = "0.1.0"

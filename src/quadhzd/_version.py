"""The package's version, in a module of its own below every layer: the files quadhzd writes
record it (``io/``, ``opt/``), and importing the top-level package from there would be an import
upward (the top-level package is the front door, above the public API)."""

__version__ = "0.1.0"

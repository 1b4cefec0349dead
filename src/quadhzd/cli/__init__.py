"""The command line: ``quadhzd`` (:func:`main`); it parses arguments and calls the public API."""

from .app import main

__all__ = ["main"]

"""Pictures of gaits: plots (:mod:`.plots`), a GIF (:mod:`.animate`), library figures
(:mod:`.library`) and the 3-D viewer (:mod:`.viewer`: :func:`show` in a notebook,
:func:`page` for an HTML page)."""

from .viewer import page, show, write_page

__all__ = ["page", "show", "write_page"]

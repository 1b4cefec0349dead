"""Progress of the public functions, as :class:`Progress` events passed to callbacks.

A callback is any callable of one :class:`Progress`; every function of :mod:`quadhzd.api`
takes ``callbacks=`` (one callable, a sequence of them, or None: silent, the default).  A call
sends a ``"start"`` event (fraction 0), its lines (``"message"``; the optimizer's iterates as
``"iteration"``; ``"warning"``), and a ``"done"`` event (fraction 1) when it returns.  Two
callbacks are built in:

* :class:`TextProgress` prints the lines (what the command line prints);
* :class:`ProgressBar` draws a bar: tqdm's when tqdm is installed, an ipywidgets bar in a
  notebook that has ipywidgets, else one line of text rewritten in place on stderr.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import IO, Any

from ..errors import OptionsError

KINDS = ("start", "message", "iteration", "warning", "done")


@dataclass(frozen=True)
class Progress:
    """One step of a call: ``stage`` names the function (``"optimize"``, ``"stabilize"``, ...),
    ``message`` is one line of text, ``fraction`` the part of the call done (0 to 1) where it
    is known (else None), ``kind`` one of :data:`KINDS`, and ``event`` the underlying event
    where there is one (the optimizer's :class:`~quadhzd.opt.callbacks.Note`,
    :class:`~quadhzd.opt.callbacks.Iteration` or :class:`~quadhzd.opt.callbacks.StageDone`)."""

    stage: str
    message: str
    fraction: float | None = None
    kind: str = "message"
    event: object = None


class TextProgress:
    """Prints every line with ``printer`` (default :func:`print`): messages, warnings and every
    ``every``-th optimizer iterate; the start and done lines too with ``edges``.  ``warn``, if
    given, prints the warnings instead (their bare text: a program puts its own prefix and
    stream on them, as the command line does with ``quadhzd: warning:`` on stderr)."""

    def __init__(self, printer: Callable[[str], Any] = print, every: int = 1, edges: bool = False,
                 warn: Callable[[str], Any] | None = None) -> None:
        if not callable(printer):
            raise TypeError(f"TextProgress: printer must be callable, got {printer!r}")
        if warn is not None and not callable(warn):
            raise TypeError(f"TextProgress: warn must be callable or None, got {warn!r}")
        self.printer, self.every, self.edges = printer, max(1, int(every)), bool(edges)
        self.warn = warn

    def __call__(self, p: Progress) -> None:
        if p.kind in ("start", "done") and not self.edges:
            return
        if p.kind == "iteration" and getattr(p.event, "iteration", 0) % self.every:
            return
        if p.kind == "warning":
            if self.warn is not None:
                self.warn(p.message)
            else:
                self.printer(f"warning: {p.message}")
            return
        self.printer(p.message)


class ProgressBar:
    """A progress bar of a call (or of several, one after the other): ``backend`` "auto" (tqdm
    if installed, else ipywidgets in a notebook that has it, else "text"), "tqdm", "widgets"
    or "text" (one line on ``stream``, default stderr, rewritten in place).  Where the
    fraction is not known the bar shows the latest line and counts the steps."""

    def __init__(self, backend: str = "auto", stream: IO[str] | None = None, width: int = 30) -> None:
        if backend not in ("auto", "tqdm", "widgets", "text"):
            raise ValueError(f"ProgressBar: backend must be auto, tqdm, widgets or text, got {backend!r}")
        self.backend, self.stream, self.width = backend, stream, int(width)
        self._bar: Any = None  # the open bar: a tqdm bar, (widget, label), or the stage's name (text)
        self._kind: str | None = None
        self.steps, self.last = 0, ""

    # which bar: chosen when a call starts, so that a missing package only falls back
    def _open(self, stage: str) -> None:
        kinds = [self.backend] if self.backend != "auto" else ["tqdm", "widgets", "text"]
        for kind in kinds:
            try:
                self._bar = getattr(self, f"_open_{kind}")(stage)
            except ImportError:
                if self.backend != "auto":
                    raise
                continue
            self._kind = kind
            return

    def _open_tqdm(self, stage: str) -> Any:
        from tqdm.auto import tqdm  # optional: only where it is installed

        return tqdm(total=1000, desc=stage, leave=True, file=self.stream)

    def _open_widgets(self, stage: str) -> tuple[Any, Any]:
        if "ipykernel" not in sys.modules:  # a widget draws nothing outside a notebook kernel
            raise ImportError("not in a notebook")
        import ipywidgets  # optional: only where it is installed
        from IPython.display import display

        bar = ipywidgets.FloatProgress(value=0.0, min=0.0, max=1.0, description=stage)
        label = ipywidgets.Label()
        display(ipywidgets.HBox([bar, label]))
        return bar, label

    def _open_text(self, stage: str) -> str:
        return stage

    def __call__(self, p: Progress) -> None:
        if p.kind == "start" or self._bar is None:
            self.close()
            self.steps, self.last = 0, ""
            self._open(p.stage)
        self.steps += 1
        if p.message:
            self.last = p.message
        getattr(self, f"_update_{self._kind}")(p)
        if p.kind == "done":
            self.close()

    def _update_tqdm(self, p: Progress) -> None:
        if p.fraction is not None:
            self._bar.n = int(round(1000 * p.fraction))
        self._bar.set_postfix_str(self.last[:60], refresh=False)
        self._bar.refresh()

    def _update_widgets(self, p: Progress) -> None:
        bar, label = self._bar
        if p.fraction is not None:
            bar.value = float(p.fraction)
        label.value = self.last[:80]

    def _update_text(self, p: Progress) -> None:
        stream = self.stream or sys.stderr
        frac = p.fraction
        if frac is None:
            bar = f"[{'.' * self.width}] step {self.steps}"
        else:
            full = int(round(self.width * frac))
            bar = f"[{'#' * full}{'.' * (self.width - full)}] {100 * frac:3.0f} %"
        line = f"{p.stage} {bar} {self.last}"[:100]
        stream.write("\r" + line.ljust(100))
        if p.kind == "done":
            stream.write("\n")
        stream.flush()

    def close(self) -> None:
        """End the current bar (called by the done event; call it after an interrupted call)."""
        if self._bar is not None and self._kind == "tqdm":
            self._bar.close()
        self._bar = None


class Emitter:
    """The callbacks of one call: ``emit(message, fraction, kind, event)`` sends a
    :class:`Progress` of ``stage`` to each; ``log`` is a one-argument function (the ``log=`` of
    the lower layers) that sends its lines as messages; ``active``: there is a callback."""

    def __init__(self, stage: str,
                 callbacks: Callable[[Progress], Any] | Iterable[Callable[[Progress], Any]] | None) -> None:
        given: Any = callbacks
        if given is None:
            given = ()
        elif callable(given):
            given = (given,)
        try:
            cbs = tuple(given)
        except TypeError:
            cbs = (given,)
        for cb in cbs:
            if not callable(cb):
                raise OptionsError("callbacks", f"callbacks: expected callables of one Progress, got "
                                                f"{type(cb).__name__}")
        self.stage, self.callbacks, self.active = stage, cbs, bool(cbs)
        self.t0 = time.perf_counter()

    def __call__(self, message: object, fraction: float | None = None, kind: str = "message",
                 event: object = None) -> None:
        if self.callbacks:
            p = Progress(self.stage, str(message), fraction, kind, event)
            for cb in self.callbacks:
                cb(p)

    def start(self, message: str) -> None:
        self.t0 = time.perf_counter()
        self(message, 0.0, "start")

    def done(self, message: str) -> None:
        self(f"{message} ({time.perf_counter() - self.t0:.1f} s)", 1.0, "done")

    @property
    def log(self) -> Callable[[str], None] | None:
        """A ``log=`` function for the lower layers (None when there is no callback: they then
        skip formatting their lines)."""
        return (lambda line: self(line)) if self.active else None


__all__ = ["KINDS", "Progress", "ProgressBar", "TextProgress"]

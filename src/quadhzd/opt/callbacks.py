"""What a gait optimization reports while it runs, as events passed to callbacks.

:func:`quadhzd.opt.optimize` calls every callback of its ``callbacks`` argument with each event:

* :class:`Note` — a line of text: a stage starts (its size), derivatives are compiled, ...
* :class:`Iteration` — one Ipopt iterate: objective, constraint violation, elapsed time;
* :class:`StageDone` — a stage finished, with its :class:`quadhzd.opt.stats.SolveStats`.

A callback is any callable of one argument.  Two are built in: :class:`Verbose` prints (the
CLI's progress lines) and :class:`History` records::

    hist = History()
    result = optimize(robot, "trot", callbacks=[Verbose(), hist])
    hist.objective("closed-loop")  # the objective per iteration of that stage
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .stats import SolveStats


@dataclass(frozen=True)
class Note:
    stage: str
    text: str


@dataclass(frozen=True)
class Iteration:
    stage: str
    iteration: int
    objective: float
    violation: float  # largest constraint violation (unscaled bounds)
    elapsed: float  # s since the stage started (building the solver included)


@dataclass(frozen=True)
class StageDone:
    stage: str
    stats: SolveStats


class Verbose:
    """Prints notes and (every ``every``-th) iteration with ``printer`` (default ``print``)."""

    def __init__(self, printer=print, every=1):
        if not callable(printer):
            raise TypeError(f"Verbose: printer must be callable, got {printer!r}")
        self.printer, self.every = printer, max(1, int(every))

    def __call__(self, event):
        if isinstance(event, Note):
            self.printer(event.text)
        elif isinstance(event, Iteration) and event.iteration % self.every == 0:
            self.printer(f"  {event.stage:<11} iter {event.iteration:4d}  objective "
                         f"{event.objective:11.5e}  violation {event.violation:9.2e}  "
                         f"{event.elapsed:7.1f} s")


@dataclass
class History:
    """Records every event: ``iterations`` (:class:`Iteration`), ``notes``, ``stages``."""

    iterations: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    stages: list = field(default_factory=list)

    def __call__(self, event):
        {Iteration: self.iterations, Note: self.notes, StageDone: self.stages}[type(event)].append(event)

    def objective(self, stage=None):
        """The objective per iteration (of one stage, or of all in order)."""
        return [e.objective for e in self.iterations if stage is None or e.stage == stage]

    def violation(self, stage=None):
        return [e.violation for e in self.iterations if stage is None or e.stage == stage]


def emitter(callbacks):
    """One function that passes an event to every callback (None or () for none); an emitter
    passes through unchanged."""
    if getattr(callbacks, "is_emitter", False):
        return callbacks
    if callbacks is None:
        callbacks = ()
    elif callable(callbacks):
        callbacks = (callbacks,)
    callbacks = tuple(callbacks)
    for cb in callbacks:
        if not callable(cb):
            raise TypeError(f"callbacks: expected callables of one event, got {cb!r}")

    def emit(event):
        for cb in callbacks:
            cb(event)

    emit.active, emit.is_emitter = bool(callbacks), True
    return emit

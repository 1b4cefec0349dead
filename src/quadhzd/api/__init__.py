"""The public API of quadhzd, what ``import quadhzd`` offers: one convention for every step,
``f(gait, robot=None, *, options=..., callbacks=...)`` (see :mod:`.functions`)::

    import quadhzd as q

    design = q.optimize("walk", options={"nodes": 4})       # robot: the Vision 60
    stable = q.stabilize(design, options=q.StabilizeOptions(region=False))
    run = q.simulate(stable, options=q.SimulateOptions(steps=10, perturb=0.01))
    run.plot()                                               # a matplotlib Figure

Options are frozen, validated dataclasses (:mod:`.options`; :func:`optimize` takes
:class:`~quadhzd.opt.ProblemOptions` and :class:`~quadhzd.opt.SolverOptions`), results frozen
dataclasses with a one-screen ``repr`` and ``plot()`` (:mod:`.results`), progress goes to
callbacks (:mod:`.progress`).  Nothing is printed or written unless asked.
"""

from ..errors import OptionsError, QuadhzdError
from ..io.gaitfile import Gait
from .functions import analyze, optimize, playback, plot, robustness, simulate, stabilize
from .options import (
    AnalyzeOptions,
    PlaybackOptions,
    PlotOptions,
    RobustnessOptions,
    SimulateOptions,
    StabilizeOptions,
)
from .progress import Progress, ProgressBar, TextProgress
from .results import (
    AnalyzeResult,
    OptimizeResult,
    PlaybackResult,
    PlotResult,
    RobustnessResult,
    SimulateResult,
    StabilizeResult,
)

__all__ = [
    "optimize", "analyze", "stabilize", "simulate", "playback", "robustness", "plot", "Gait",
    "AnalyzeOptions", "StabilizeOptions", "SimulateOptions", "PlaybackOptions",
    "RobustnessOptions", "PlotOptions",
    "OptimizeResult", "AnalyzeResult", "StabilizeResult", "SimulateResult", "PlaybackResult",
    "RobustnessResult", "PlotResult",
    "Progress", "ProgressBar", "TextProgress", "QuadhzdError", "OptionsError",
]

"""quadhzd: hybrid zero dynamics (HZD) planning and control for quadruped robots.

The public API (:mod:`quadhzd.api`), one convention for every step,
``f(gait, robot=None, *, options=..., callbacks=...)``::

    import quadhzd as q

    design = q.optimize("walk", options={"nodes": 4})  # a preset, or a GaitCycle
    stable = q.stabilize(design)                        # the gait (its robot) of a result
    q.simulate(stable).plot()

Layers (imports go one way only)::

    robot  ->  hybrid  ->  opt  ->  stability  ->  api  ->  cli
    (Pinocchio + CasADi)   (domains, maps)  (collocation NLP)  (Poincare, BMI)

Every name is loaded on first use: ``import quadhzd`` stays cheap.  ``quadhzd.playback`` is the
MuJoCo package (:mod:`quadhzd.playback`) and, called, the public function
:func:`quadhzd.api.playback` (one name cannot be both a package and a function otherwise).
"""

import types

from ._version import __version__
from .errors import QuadhzdError

# name -> the module that defines it (loaded on first access)
_LAZY = {
    "load_robot": "quadhzd.model.robot",
    "optimize_stable": "quadhzd.stability.design",
    "Gait": "quadhzd.io.gaitfile",
    "GaitCycle": "quadhzd.hybrid",
    "ProblemOptions": "quadhzd.opt.options",
    "SolverOptions": "quadhzd.opt.options",
    "OptionsError": "quadhzd.errors",
    **{name: "quadhzd.api" for name in (
        "optimize", "analyze", "stabilize", "simulate", "robustness", "plot",
        "AnalyzeOptions", "StabilizeOptions", "SimulateOptions", "PlaybackOptions",
        "RobustnessOptions", "PlotOptions",
        "OptimizeResult", "AnalyzeResult", "StabilizeResult", "SimulateResult",
        "PlaybackResult", "RobustnessResult", "PlotResult",
        "Progress", "ProgressBar", "TextProgress")},
}

__all__ = ["__version__", "QuadhzdError", "playback", *_LAZY]


class _PlaybackPackage(types.ModuleType):
    """The class of the :mod:`quadhzd.playback` package (set by the package itself): a module
    that, called, is :func:`quadhzd.api.playback`."""

    def __call__(self, gait, robot=None, *, options=None, callbacks=None):
        from .api import playback  # the public API imports quadhzd.playback: a cycle

        return playback(gait, robot, options=options, callbacks=callbacks)


def __getattr__(name):  # lazy: `import quadhzd` stays cheap
    import importlib

    if name == "playback":  # the package, callable (_PlaybackPackage)
        return importlib.import_module("quadhzd.playback")
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'quadhzd' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # once loaded, a plain attribute
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))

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

from __future__ import annotations

import types
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from ._version import __version__
from .errors import QuadhzdError

if TYPE_CHECKING:  # what a type checker sees of the lazy names below (import quadhzd stays cheap)
    from .api import (
        AnalyzeOptions,
        AnalyzeResult,
        OptimizeResult,
        PlaybackOptions,
        PlaybackResult,
        PlotOptions,
        PlotResult,
        Progress,
        ProgressBar,
        RobustnessOptions,
        RobustnessResult,
        SimulateOptions,
        SimulateResult,
        StabilizeOptions,
        StabilizeResult,
        TextProgress,
        analyze,
        optimize,
        plot,
        robustness,
        simulate,
        stabilize,
    )
    from .api.functions import Callbacks, GaitLike, RobotLike
    from .errors import OptionsError
    from .hybrid import GaitCycle
    from .io.gaitfile import Gait
    from .io.parts import Layout, Provenance, RecordedOrbit, SolveInfo, StabilizedController
    from .model.robot import load_robot
    from .opt.options import ProblemOptions, SolverOptions
    from .stability.design import optimize_stable

# name -> the module that defines it (loaded on first access)
_LAZY = {
    "load_robot": "quadhzd.model.robot",
    "optimize_stable": "quadhzd.stability.design",
    "Gait": "quadhzd.io.gaitfile",
    # the typed parts of a Gait (gait.solve, gait.controller, ...)
    **{name: "quadhzd.io.parts" for name in ("Layout", "SolveInfo", "StabilizedController", "RecordedOrbit",
                                             "Provenance")},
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

__all__ = [  # the names above, spelled out for type checkers and linters (tests/test_types.py)
    "__version__", "QuadhzdError", "playback", "load_robot", "optimize_stable", "Gait", "GaitCycle",
    "Layout", "SolveInfo", "StabilizedController", "RecordedOrbit", "Provenance",
    "ProblemOptions", "SolverOptions", "OptionsError", "optimize", "analyze", "stabilize",
    "simulate", "robustness", "plot", "AnalyzeOptions", "StabilizeOptions", "SimulateOptions",
    "PlaybackOptions", "RobustnessOptions", "PlotOptions", "OptimizeResult", "AnalyzeResult",
    "StabilizeResult", "SimulateResult", "PlaybackResult", "RobustnessResult", "PlotResult",
    "Progress", "ProgressBar", "TextProgress",
]


class _PlaybackPackage(types.ModuleType):
    """The class of the :mod:`quadhzd.playback` package (set by the package itself): a module
    that, called, is :func:`quadhzd.api.playback`."""

    def __call__(self, gait: GaitLike, robot: RobotLike = None, *,
                 options: PlaybackOptions | Mapping | None = None, callbacks: Callbacks = None) -> PlaybackResult:
        from .api import playback  # the public API imports quadhzd.playback: a cycle

        return playback(gait, robot, options=options, callbacks=callbacks)


def __getattr__(name: str) -> Any:  # lazy: `import quadhzd` stays cheap
    import importlib

    if name == "playback":  # the package, callable (_PlaybackPackage)
        return importlib.import_module("quadhzd.playback")
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'quadhzd' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # once loaded, a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

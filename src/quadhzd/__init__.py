"""quadhzd: hybrid zero dynamics (HZD) planning and control for quadruped robots.

Layers (imports go one way only)::

    robot  ->  hybrid  ->  opt  ->  stability  ->  cli
    (Pinocchio + CasADi)   (domains, maps)  (collocation NLP)  (Poincare, BMI)
"""

__version__ = "0.1.0"

from .errors import QuadhzdError  # noqa: E402

__all__ = ["__version__", "QuadhzdError", "load_robot", "optimize_stable"]


def __getattr__(name):  # lazy: `import quadhzd` stays cheap
    if name == "load_robot":
        from .model.robot import load_robot

        return load_robot
    if name == "optimize_stable":
        from .stability.design import optimize_stable

        return optimize_stable
    raise AttributeError(name)

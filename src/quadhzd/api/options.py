"""The options of the public functions (:mod:`quadhzd.api`): frozen dataclasses validated on
construction, as :class:`quadhzd.opt.ProblemOptions` is (which, with
:class:`quadhzd.opt.SolverOptions`, is what :func:`quadhzd.optimize` takes).

A bad value raises :class:`~quadhzd.errors.OptionsError` (a :class:`~quadhzd.errors.QuadhzdError`)
whose one-line message names the class and the field, e.g. ``StabilizeOptions.target: expected
a number in (0, 1], got 2``; ``OptionsError.field`` is the field's name.  Change one with
:func:`dataclasses.replace`, which validates again.  Every function also takes a plain mapping
of fields (``options={"target": 0.8}``), checked the same way (:func:`coerce`).
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, ClassVar, Protocol, TypeVar

from ..errors import OptionsError
from ..io.numbers import shown

LAWS = ("io", "vc", "vc+ff", "pd")  # every law analyze, simulate and playback run
CERTIFIABLE = ("io", "vc", "vc+ff")  # the laws stabilize certifies
PLOT_KINDS = ("all", "phase", "joints", "torques", "contact_forces", "footfall", "body")
MAX_GAIN = 1e6  # PD and IO gains (the CLI's bound)
MAX_SECONDS = 3600.0  # a playback or robustness run [s]
MAX_STEPS = 10000  # half cycles of a run, BMI iterations, directions, workers


def _fail(owner, name, expected, got):
    raise OptionsError(name, f"{type(owner).__name__}.{name}: expected {expected}, got {shown(got)}")


def _interval(low, high, low_open, high_open):
    return (f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}")


def _number(owner, name, low, high, *, low_open=True, high_open=False, none=False):
    """The field ``name`` of ``owner`` as a float in the interval (None only with ``none``)."""
    value = getattr(owner, name)
    if value is None and none:
        return None
    what = f"a number in {_interval(low, high, low_open, high_open)}" + (" or None" if none else "")
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        _fail(owner, name, what, value)
    v = float(value)
    if not (math.isfinite(v) and (v > low if low_open else v >= low)
            and (v < high if high_open else v <= high)):
        _fail(owner, name, what, value)
    return v


def _integer(owner, name, low, high, *, none=False):
    value = getattr(owner, name)
    if value is None and none:
        return None
    what = f"an integer in [{low}, {high}]" + (" or None" if none else "")
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not low <= value <= high:
        _fail(owner, name, what, value)
    return int(value)


def _choice(owner, name, choices, *, none=False):
    value = getattr(owner, name)
    if value is None and none:
        return None
    if not isinstance(value, str) or value not in choices:
        _fail(owner, name, "one of " + ", ".join(repr(c) for c in choices)
              + (" or None" if none else ""), value)
    return value


def _flag(owner, name):
    value = getattr(owner, name)
    if not isinstance(value, bool):
        _fail(owner, name, "True or False", value)
    return value


def _path(owner, name):
    value = getattr(owner, name)
    if value is None:
        return None
    if not isinstance(value, (str, os.PathLike)) or not str(os.fspath(value)).strip():
        _fail(owner, name, "a path (str or os.PathLike) or None", value)
    return Path(value)


def _names(owner, name, choices=None, *, none=True):
    """A tuple of names (a single name is a tuple of one), each of ``choices`` if given."""
    value = getattr(owner, name)
    if value is None and none:
        return None
    items = (value,) if isinstance(value, str) else value
    try:
        items = tuple(items)
    except TypeError:
        _fail(owner, name, "a name or a sequence of names", value)
    if not items or not all(isinstance(v, str) and v for v in items):
        _fail(owner, name, "a non-empty sequence of names", value)
    if choices is not None:
        bad = [v for v in items if v not in choices]
        if bad:
            _fail(owner, name, "names of " + ", ".join(repr(c) for c in choices), bad[0])
    return items


def _numbers(owner, name, low, high, *, empty=False):
    value = getattr(owner, name)
    what = (f"a {'' if empty else 'non-empty '}sequence of numbers in "
            f"{_interval(low, high, True, False)}")
    try:
        items = tuple(value)
    except TypeError:
        _fail(owner, name, what, value)
    ok = (empty or items) and all(not isinstance(v, bool) and isinstance(v, numbers.Real)
                                  and math.isfinite(v) and low < v <= high for v in items)
    if not ok:
        _fail(owner, name, what, value)
    return tuple(float(v) for v in items)


def _put(owner, name, value):
    object.__setattr__(owner, name, value)  # frozen: the validated, normalized value


class _Options:
    """What every option class shares: :meth:`as_dict`."""

    __dataclass_fields__: ClassVar[dict[str, Any]]  # every option class is a dataclass

    def as_dict(self) -> dict:
        """Every field as plain data (paths as text, tuples as lists)."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = str(v) if isinstance(v, Path) else list(v) if isinstance(v, tuple) else v
        return out


@dataclass(frozen=True)
class AnalyzeOptions(_Options):
    """:func:`quadhzd.analyze`: which closed loop, and how its fixed point is found."""

    law: str | None = None  # io, vc, vc+ff, pd; None: the law the gait is certified for, else io
    epsilon: float | None = None  # io law: the output gain (None: the gait's)
    liftoff: str | None = None  # io law: "force" (the hybrid model's guard, default) or "time"
    nominal: bool = False  # the Bezier outputs even when the gait stores stabilized ones
    fd: bool = False  # also the Jacobian by central finite differences (slower)
    tol: float = 1e-10  # |P(x) - x| that ends Newton's method
    max_newton: int = 20  # Newton iterations
    measure: str | None = None  # "mujoco": also the contraction per half cycle measured in MuJoCo
    measure_push: float = 2.0  # the shove of the measurement [N s]

    def __post_init__(self):
        _put(self, "law", _choice(self, "law", LAWS, none=True))
        _put(self, "epsilon", _number(self, "epsilon", 0.0, MAX_GAIN, none=True))
        _put(self, "liftoff", _choice(self, "liftoff", ("force", "time"), none=True))
        _flag(self, "nominal")
        _flag(self, "fd")
        _put(self, "tol", _number(self, "tol", 0.0, 1e-2))
        _put(self, "max_newton", _integer(self, "max_newton", 1, 1000))
        _put(self, "measure", _choice(self, "measure", ("mujoco",), none=True))
        _put(self, "measure_push", _number(self, "measure_push", 0.0, 100.0))
        if self.law not in (None, "io"):
            for name in ("epsilon", "liftoff"):
                if getattr(self, name) is not None:
                    raise OptionsError(name, f"AnalyzeOptions.{name}: an option of the io law; the "
                                             f"{self.law} law has the PD gains of playback and "
                                             "switches as in MuJoCo")
        if self.measure is not None and (self.epsilon is not None or self.nominal):
            raise OptionsError("measure", "AnalyzeOptions.measure: measures the gait's own "
                                          "controller as playback runs it; not with epsilon or "
                                          "nominal")


@dataclass(frozen=True)
class StabilizeOptions(_Options):
    """:func:`quadhzd.stabilize`: the target, the search (io law: gain scan and BMI), the checks
    in the nonlinear closed loop, and what is written (nothing unless ``output`` is given)."""

    target: float = 0.9  # spectral radius to reach
    max_iter: int = 20  # BMI iterations (0: the gain scan only)
    law: str = "io"  # the law certified: io (gain scan, BMI), vc or vc+ff (playback's PD laws)
    epsilon: float | None = None  # io: the output gain (None: the scan over ``epsilons``)
    epsilons: tuple = (10.0, 20.0, 40.0, 70.0, 100.0)  # io: the gains scanned, with the gait's own
    liftoff: str = "force"  # io: the lift-off guard ("force" or "time")
    structure: str = "body+leg"  # io: the H0(xi) structure ("body+leg" or "body")
    check_steps: int = 20  # half cycles of each check run
    check_pushes: tuple = (0.001, 0.01)  # the pushes of the check runs (relative sizes)
    region: bool = True  # estimate the region of attraction after the checks pass
    region_directions: int = 3  # push directions of the region estimate
    workers: int | None = None  # processes of the check runs (None: one per core, 1: none)
    record: bool = False  # keep the check runs' trajectories (for convergence pictures)
    plot_dir: str | os.PathLike | None = None  # an existing folder: the check runs' pictures
    validate: str = "none"  # MuJoCo check of the result against its input: none, quick, margins
    validate_seconds: float | None = None  # length of each validation run (None: its default)
    allow_worse: bool = False  # keep a result that measures less robust in MuJoCo
    output: str | os.PathLike | None = None  # write the stabilized gait here (None: nothing)
    save_failed: str | os.PathLike | None = None  # write a result that failed its checks here
    robust: tuple = ()  # vc+ff: lower the l2 gain from these disturbances ("push", "ground")
    robust_iter: int = 3  # iterations of the robust descent

    def __post_init__(self):
        _put(self, "target", _number(self, "target", 0.0, 1.0))
        _put(self, "max_iter", _integer(self, "max_iter", 0, 1000))
        _put(self, "law", _choice(self, "law", CERTIFIABLE))
        _put(self, "epsilon", _number(self, "epsilon", 0.0, MAX_GAIN, none=True))
        _put(self, "epsilons", _numbers(self, "epsilons", 0.0, MAX_GAIN, empty=True))
        _put(self, "liftoff", _choice(self, "liftoff", ("force", "time")))
        _put(self, "structure", _choice(self, "structure", ("body+leg", "body")))
        _put(self, "check_steps", _integer(self, "check_steps", 1, MAX_STEPS))
        _put(self, "check_pushes", _numbers(self, "check_pushes", 0.0, 10.0))
        _flag(self, "region")
        _put(self, "region_directions", _integer(self, "region_directions", 1, MAX_STEPS))
        _put(self, "workers", _integer(self, "workers", 1, MAX_STEPS, none=True))
        _flag(self, "record")
        _put(self, "plot_dir", _path(self, "plot_dir"))
        _put(self, "validate", _choice(self, "validate", ("none", "quick", "margins")))
        _put(self, "validate_seconds", _number(self, "validate_seconds", 0.0, MAX_SECONDS,
                                               none=True))
        _flag(self, "allow_worse")
        _put(self, "output", _path(self, "output"))
        _put(self, "save_failed", _path(self, "save_failed"))
        robust = () if self.robust in ((), None) else _names(self, "robust", ("push", "ground"))
        _put(self, "robust", robust)
        _put(self, "robust_iter", _integer(self, "robust_iter", 1, 1000))
        if robust and self.law != "vc+ff":
            raise OptionsError("robust", f"StabilizeOptions.robust: the robust BMI is built for "
                                         f"law 'vc+ff', not {self.law!r}")
        if self.law != "io":  # the io law's search, which the PD laws do not run
            given = [n for n, v in (("epsilon", self.epsilon is not None),
                                    ("liftoff", self.liftoff != "force"),
                                    ("structure", self.structure != "body+leg")) if v]
            if given:
                raise OptionsError(given[0], f"StabilizeOptions.{given[0]}: belongs to the io law's "
                                             f"gain scan and BMI, which law {self.law!r} does not run")
        if self.output is not None and self.save_failed is not None and \
                os.path.abspath(self.output) == os.path.abspath(self.save_failed):
            raise OptionsError("save_failed", "StabilizeOptions.save_failed: the same file as "
                                              "output; choose another path")


@dataclass(frozen=True)
class SimulateOptions(_Options):
    """:func:`quadhzd.simulate`: a run of the gait's controller in the hybrid simulator from its
    fixed point, pushed."""

    steps: int = 50  # half cycles
    perturb: float = 0.0  # the push: relative size of a shove of the base (e.g. 0.01)
    controller: str | None = None  # io, vc, vc+ff, pd; None: the gait's certified law, else io
    nominal: bool = False  # the Bezier outputs even when the gait stores stabilized ones
    switching: str = "state"  # "state" (the guards) or "time" (the designed durations)
    seed: int = 0  # of the push direction
    epsilon: float | None = None  # io: the output gain (None: the gait's)

    def __post_init__(self):
        _put(self, "steps", _integer(self, "steps", 1, MAX_STEPS))
        _put(self, "perturb", _number(self, "perturb", 0.0, 10.0, low_open=False))
        _put(self, "controller", _choice(self, "controller", LAWS, none=True))
        _flag(self, "nominal")
        _put(self, "switching", _choice(self, "switching", ("state", "time")))
        _put(self, "seed", _integer(self, "seed", 0, 2**32 - 1))
        _put(self, "epsilon", _number(self, "epsilon", 0.0, MAX_GAIN, none=True))
        if self.nominal and self.controller == "pd":
            raise OptionsError("nominal", "SimulateOptions.nominal: only with controller io, vc or "
                                          "vc+ff (the pd law has no stabilized form)")


@dataclass(frozen=True)
class PlaybackOptions(_Options):
    """:func:`quadhzd.playback`: the gait's controller in MuJoCo (the ``mujoco`` extra)."""

    seconds: float = 20.0
    controller: str | None = None  # pd, vc, vc+ff, io; None: the gait's certified law, else pd
    switching: str | None = None  # "time" or "contact"; None: time for pd, contact otherwise
    kp: float | None = None  # joint stiffness [N m/rad] (None: the one gain rule)
    kd: float | None = None  # joint damping [N m s/rad]
    feedforward: bool = False  # pd: add the designed torques
    rate: float = 1000.0  # control rate [Hz] of vc, vc+ff and io
    io_model: str = "qp"  # io: "qp", "rigid" or "engine"
    mu: float | None = None  # ground friction (None: the gait's design value)
    engine: str = "mujoco"  # the physics engine (MuJoCo is the one there is)
    csv: str | os.PathLike | None = None  # write the log (t, q, dq, u) here
    png: str | os.PathLike | None = None  # write the run's picture here

    def __post_init__(self):
        _put(self, "seconds", _number(self, "seconds", 0.0, MAX_SECONDS))
        _put(self, "controller", _choice(self, "controller", LAWS, none=True))
        _put(self, "switching", _choice(self, "switching", ("time", "contact"), none=True))
        _put(self, "kp", _number(self, "kp", 0.0, MAX_GAIN, low_open=False, none=True))
        _put(self, "kd", _number(self, "kd", 0.0, MAX_GAIN, low_open=False, none=True))
        _flag(self, "feedforward")
        _put(self, "rate", _number(self, "rate", 0.0, 1e5))
        _put(self, "io_model", _choice(self, "io_model", ("qp", "rigid", "engine")))
        _put(self, "mu", _number(self, "mu", 0.0, 10.0, none=True))
        _put(self, "engine", _choice(self, "engine", ("mujoco",)))
        _put(self, "csv", _path(self, "csv"))
        _put(self, "png", _path(self, "png"))
        if self.controller == "pd" and self.switching == "contact":
            raise OptionsError("switching", "PlaybackOptions.switching: the pd law (eq. 9) is "
                                            "time-based; contact switching needs vc, vc+ff or io")


@dataclass(frozen=True)
class RobustnessOptions(_Options):
    """:func:`quadhzd.robustness`: the fixed suite of disturbances in MuJoCo, or (``margins``)
    the largest disturbance of each family survived."""

    margins: bool = False  # bisect each family instead of running the fixed suite
    controllers: tuple | None = None  # of pd, vc, vc+ff, io; None: the gait's law, else pd, vc, io
    scenarios: tuple | None = None  # suite names or FAMILY=MAGNITUDE; margins: family names
    seconds: float = 20.0  # length of every run
    workers: int = 1  # runs side by side (processes)
    output: str | os.PathLike | None = None  # folder for the CSV and the picture (None: nothing)

    def __post_init__(self):
        _flag(self, "margins")
        _put(self, "controllers", _names(self, "controllers", LAWS))
        _put(self, "scenarios", _names(self, "scenarios"))
        _put(self, "seconds", _number(self, "seconds", 0.0, MAX_SECONDS))
        _put(self, "workers", _integer(self, "workers", 1, 256))
        _put(self, "output", _path(self, "output"))


@dataclass(frozen=True)
class PlotOptions(_Options):
    """:func:`quadhzd.plot`: which figures of a gait, and where to save them (None: nowhere)."""

    kind: str = "all"  # all, phase (one per actuated joint), joints, torques, contact_forces, ...
    n_half: int = 2  # half cycles drawn (2: the full cycle, the mirror half included)
    output: str | os.PathLike | None = None  # folder to save the figures in
    format: str = "png"  # png or pdf
    dpi: int = 150

    def __post_init__(self):
        _put(self, "kind", _choice(self, "kind", PLOT_KINDS))
        _put(self, "n_half", _integer(self, "n_half", 1, 20))
        _put(self, "output", _path(self, "output"))
        _put(self, "format", _choice(self, "format", ("png", "pdf")))
        _put(self, "dpi", _integer(self, "dpi", 10, 1200))


class _Dataclass(Protocol):
    __dataclass_fields__: ClassVar[dict[str, Any]]


OptionsT = TypeVar("OptionsT", bound=_Dataclass)  # an option class: this module's, ProblemOptions, ...


def coerce(kind: type[OptionsT], value: OptionsT | Mapping[str, Any] | None, where: str) -> OptionsT:
    """``value`` as an instance of the option class ``kind``: the instance itself, a mapping of
    its fields, or None (the defaults); else an :class:`OptionsError` naming ``where``."""
    if value is None:
        return kind()
    if isinstance(value, kind):
        return value
    if isinstance(value, Mapping):
        known = {f.name for f in fields(kind)}
        bad = [k for k in value if k not in known]
        if bad:
            raise OptionsError(str(bad[0])[:40], f"{kind.__name__}: unknown field "
                                                 f"{str(bad[0])[:40]!r} (fields: {', '.join(sorted(known))})")
        return kind(**value)
    raise OptionsError(where, f"{where}: expected a {kind.__name__} or a mapping of its fields, "
                              f"got {type(value).__name__}")


__all__ = ["AnalyzeOptions", "StabilizeOptions", "SimulateOptions", "PlaybackOptions",
           "RobustnessOptions", "PlotOptions", "coerce"]

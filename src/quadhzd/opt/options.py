"""The two option sets of a gait optimization: what the NLP *is* (:class:`ProblemOptions`:
the physics, limits, outputs and transcription) and how it is *solved* (:class:`SolverOptions`:
the initial guess, the strategy, the solver (Ipopt, or FATROP on the stage-wise NLP),
derivatives, compilation, threads).

Both are frozen and validated on construction: a bad value raises :class:`OptionsError` naming
the field (``OptionsError.field``), so a program can map it to its own flag (the CLI does).
Change one with :func:`dataclasses.replace`, which validates again::

    from dataclasses import replace
    fine = replace(ProblemOptions(), nodes=12, mu=0.5)

:meth:`ProblemOptions.as_dict` / :meth:`SolverOptions.as_dict` are plain JSON data; the gait file
stores the first, and :meth:`ProblemOptions.digest` is a stable hash of it (the same problem
gives the same digest on every machine and run).
"""

from __future__ import annotations

import hashlib
import json
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Any

from ..errors import OptionsError
from .transcription import TRANSCRIPTIONS, Transcription

SEEDS = ("sketch", "stand")
OUTPUT_FORMS = ("exact", "dynamics")
DERIVATIVES = ("structured", "automatic")
COMPILE = ("background", "auto", "never")
SOLVERS = ("ipopt", "fatrop")


def _fail(name, expected, got):
    raise OptionsError(name, f"{name}: expected {expected}, got {got!r}")


# Upper bounds: far above anything meaningful for a legged robot, low enough that a typo
# (1e300, 1000000) is refused at once instead of overflowing or building an NLP that never
# finishes (the NLP grows linearly in the nodes: 8 per domain is the default, 100 is 12 times
# the trot's 4 x 8 intervals).  MAX[field] is the bound of each bounded field.
MAX = {"speed": 10.0, "durations": 10.0, "duration_range": 10.0, "nodes": 100, "mu": 10.0,
       "clearance": 1.0, "torque_limit": 1e4, "epsilon": 1e4, "degree": 20, "height_range": 3.0,
       "joint_margin": math.pi, "posture_range": 2 * math.pi, "max_tilt": math.pi / 2,
       "strike_speed": 10.0, "liftoff_rate": 1e3, "min_normal_force": 10.0,
       "touchdown_speed": 100.0, "velocity_weight": 1e6,
       "threads": 1024, "max_iter": 1_000_000, "tol": 1.0, "max_time": 86400.0}


def _range(low, strict, high, none):
    parts = [] if low is None else [f"{'>' if strict else '>='} {low:g}"]
    if high is not None:
        parts.append(f"<= {high:g}" if isinstance(high, float) else f"<= {high}")
    return (" " + " and ".join(parts) if parts else "") + (" or None" if none else "")


def _number(name, value, low=None, strict=True, none=False):
    """A finite real number (> low, or >= low when not ``strict``; <= MAX[name]); None only if
    ``none``."""
    if value is None and none:
        return None
    high = MAX.get(name)
    bound = _range(low, strict, high, none)
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        _fail(name, f"a finite number{bound}", value)
    if low is not None and (value <= low if strict else value < low) or high is not None and value > high:
        _fail(name, f"a number{bound}", value)
    return float(value)


def _integer(name, value, low, none=False):
    if value is None and none:
        return None
    bound = _range(low, False, MAX.get(name), none)
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        _fail(name, f"an integer{bound}", value)
    if int(value) < low or name in MAX and int(value) > MAX[name]:
        _fail(name, f"an integer{bound}", value)
    return int(value)


def _choice(name, value, choices):
    if value not in choices:
        _fail(name, "one of " + ", ".join(repr(c) for c in choices), value)
    return value


def _pair(name, value, low=0.0, none=False):
    """(a, b) with low < a <= b <= MAX[name]."""
    if value is None and none:
        return None
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        _fail(name, f"two numbers (low, high){' or None' if none else ''}", value)
    if not (math.isfinite(a) and math.isfinite(b) and low < a <= b <= MAX[name]):
        _fail(name, f"two finite numbers {low:g} < low <= high <= {MAX[name]:g}", value)
    return (a, b)


@dataclass(frozen=True)
class ProblemOptions:
    """What the gait NLP is (paper eq. 7).  Every field has a default that works for the
    built-in gaits; ``None`` for ``speed`` and ``durations`` takes the gait preset's
    (:func:`quadhzd.hybrid.gait_defaults`)."""

    speed: float | None = None  # target mean forward speed [m/s]
    durations: tuple | None = None  # nominal duration per domain [s]
    duration_range: tuple | None = (0.7, 1.4)  # bounds as factors of the nominal; None: fixed
    nodes: int | tuple = 8  # collocation intervals per domain (one count, or one per domain)
    transcription: str = "hermite_simpson"
    mu: float = 0.6  # friction coefficient (inner pyramid mu/sqrt(2))
    clearance: float = 0.05  # swing-foot apex height [m]
    torque_limit: float | None = None  # |u| bound [N m]; None: the robot's effort limit
    epsilon: float = 10.0  # output dynamics ydd = -2 eps yd - eps^2 y
    degree: int = 5  # Bezier degree
    closed_loop: bool = True  # include the output dynamics (the HZD problem)
    output_form: str = "exact"  # "exact": actuated joints = Bezier; "dynamics": ydd = -2 eps yd - eps^2 y
    height_range: tuple = (0.85, 1.1)  # body height bounds as factors of the standing height
    joint_margin: float = 0.1  # keep the joints this far [rad] inside their URDF limits
    posture_range: float | None = 1.0  # and within this distance [rad] of the standing pose
    max_tilt: float = 0.35  # |roll|, |pitch|, |yaw| bounds [rad]
    # transversality of the guards (quadhzd.hybrid.Guard): measured on the Vision 60 optima,
    # touchdown speeds are 0.41-0.5 m/s and lift-off force rates 12-28 kN/s (47-108 m g / s),
    # so these bounds guarantee a transversal crossing without moving the optimum
    strike_speed: float = 0.1  # the striking foot moves down at least this fast [m/s]
    liftoff_rate: float = 2.0  # the lifting foot's normal force falls at least this fast [m g / s]
    min_normal_force: float = 0.02  # stance normal force >= this fraction of the weight
    touchdown_speed: float = 0.5  # |foot velocity| components just before a strike [m/s]
    velocity_weight: float = 0.05  # cost weight of the joint velocities [N^2 m^2 s^2 / rad^2]

    def __post_init__(self):
        put = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 (frozen)
        put("speed", _number("speed", self.speed, 0.0, strict=False, none=True))
        if self.durations is not None:
            try:
                durations = tuple(float(d) for d in self.durations)
            except (TypeError, ValueError):
                _fail("durations", "a sequence of durations [s]", self.durations)
            if not durations or not all(math.isfinite(d) and 0 < d <= MAX["durations"] for d in durations):
                _fail("durations", f"durations > 0 and <= {MAX['durations']:g} s, one per domain",
                      self.durations)
            put("durations", durations)
        put("duration_range", _pair("duration_range", self.duration_range, none=True))
        if isinstance(self.nodes, (list, tuple)):
            if not self.nodes:
                _fail("nodes", f"2 to {MAX['nodes']} intervals per domain", self.nodes)
            put("nodes", tuple(_integer("nodes", n, 2) for n in self.nodes))
        else:
            put("nodes", _integer("nodes", self.nodes, 2))
        if not isinstance(self.transcription, Transcription):  # a name, or the object itself
            _choice("transcription", self.transcription, tuple(TRANSCRIPTIONS))
        put("mu", _number("mu", self.mu, 0.0))
        put("clearance", _number("clearance", self.clearance, 0.0))
        put("torque_limit", _number("torque_limit", self.torque_limit, 0.0, none=True))
        put("epsilon", _number("epsilon", self.epsilon, 0.0))
        put("degree", _integer("degree", self.degree, 3))
        if not isinstance(self.closed_loop, bool):
            _fail("closed_loop", "True or False", self.closed_loop)
        _choice("output_form", self.output_form, OUTPUT_FORMS)
        put("height_range", _pair("height_range", self.height_range))
        put("joint_margin", _number("joint_margin", self.joint_margin, 0.0, strict=False))
        put("posture_range", _number("posture_range", self.posture_range, 0.0, none=True))
        put("max_tilt", _number("max_tilt", self.max_tilt, 0.0))
        for name in ("strike_speed", "liftoff_rate", "min_normal_force", "velocity_weight"):
            put(name, _number(name, getattr(self, name), 0.0, strict=False))
        put("touchdown_speed", _number("touchdown_speed", self.touchdown_speed, 0.0))

    def as_dict(self) -> dict:
        """Every field as plain JSON data (tuples as lists, a transcription by its name)."""
        out = {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
               for f in fields(self)}
        if isinstance(self.transcription, Transcription):
            out["transcription"] = self.transcription.name
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ProblemOptions:
        """The options a gait records (``Gait.solve.options``, :meth:`as_dict`).  Files written
        before ``seed`` moved to :class:`SolverOptions` carry it there: a field of
        SolverOptions is left out; any other unknown key is an :class:`OptionsError`."""
        if not isinstance(data, Mapping):
            _fail("options", "an object of ProblemOptions fields", data)
        known = {f.name for f in fields(cls)}
        solver = {f.name for f in fields(SolverOptions)}
        for key in data:
            if key not in known and key not in solver:
                raise OptionsError(str(key)[:40], f"options: unknown ProblemOptions field {str(key)[:40]!r}")
        return cls(**{k: v for k, v in data.items() if k in known})

    def digest(self) -> str:
        """SHA-256 (hex, 16 characters) of :meth:`as_dict`: equal options, equal digest."""
        text = json.dumps(self.as_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class SolverOptions:
    """How the gait NLP is solved; none of it changes what an optimum is."""

    seed: str = "sketch"  # initial guess: "sketch" (the cycle's contact sequence) or "stand"
    open_loop_first: bool = False  # the paper's heuristic: an open-loop solve warm starts it
    derivatives: str = "structured"  # "structured": assembled per point; "automatic": CasADi's, whole NLP
    # "background": point derivatives in compiled C where a compiler is present, the libraries
    # a solve lacks compiled by a background process for the next solves; "auto": compile
    # first and wait; "never": CasADi's virtual machine
    compile: str = "background"
    threads: int | None = 1  # OpenMP threads in Ipopt's linear algebra; None: the runtime's default
    max_iter: int = 1500
    tol: float = 1e-6
    ipopt: Mapping = field(default_factory=dict)  # extra Ipopt options (read-only once built)
    # "ipopt": Ipopt with MUMPS on the NLP as built; "fatrop": FATROP's Riccati recursion on the
    # same NLP ordered by stages (quadhzd.opt.stagewise; measured slower, docs/results.md)
    solver: str = "ipopt"
    fatrop: Mapping = field(default_factory=dict)  # extra FATROP options (read-only once built)
    # wall-clock limit of one solve [s]; None: Ipopt none, FATROP FATROP_TIME_LIMIT (its solve runs
    # in a child process that is ended at the limit: it can loop inside one iteration)
    max_time: float | None = None

    def __post_init__(self):
        put = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 (frozen)
        _choice("seed", self.seed, SEEDS)
        if not isinstance(self.open_loop_first, bool):
            _fail("open_loop_first", "True or False", self.open_loop_first)
        _choice("derivatives", self.derivatives, DERIVATIVES)
        _choice("compile", self.compile, COMPILE)
        put("threads", _integer("threads", self.threads, 1, none=True))
        put("max_iter", _integer("max_iter", self.max_iter, 0))
        put("tol", _number("tol", self.tol, 0.0))
        if not isinstance(self.ipopt, Mapping) or not all(isinstance(k, str) for k in self.ipopt):
            _fail("ipopt", "a mapping of Ipopt option names to values", self.ipopt)
        put("ipopt", MappingProxyType(dict(self.ipopt)))
        _choice("solver", self.solver, SOLVERS)
        if not isinstance(self.fatrop, Mapping) or not all(isinstance(k, str) for k in self.fatrop):
            _fail("fatrop", "a mapping of FATROP option names to values", self.fatrop)
        put("fatrop", MappingProxyType(dict(self.fatrop)))
        put("max_time", _number("max_time", self.max_time, 0.0, none=True))

    def as_dict(self) -> dict:
        return {f.name: (dict(v) if isinstance(v := getattr(self, f.name), Mapping) else v)
                for f in fields(self)}

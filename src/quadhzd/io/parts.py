"""The typed parts of a gait (:class:`quadhzd.io.gaitfile.Gait`): frozen, validated on
construction, each with a one-line :class:`~quadhzd.errors.GaitFileError` naming its field.

* :class:`Layout` -- the robot's coordinates as the gait names them (the columns of ``q`` and
  ``u``, the feet, the joint groups, the foot frames): the sizes ``nq``, ``nu`` and the number
  of feet come from here, i.e. from the robot the gait was designed on.
* :class:`SolveInfo` -- the problem solved (target speed, friction, torque limit,
  transcription, options) and how the solve went (status, iterations, times, cost).
* :class:`RecordedOrbit` and :class:`StabilizedController` -- the feedback law a stabilizer
  wrote into the gait (its output matrix ``H0`` on a recorded orbit, gains, fixed points, the
  law it certifies and the certificate's record).
* :class:`Provenance` -- when and by what the gait was made (versions, a library's build, an
  interpolation's sources).

The cycle (:class:`quadhzd.hybrid.GaitCycle`) and the mirror (:class:`quadhzd.model.mirror.Mirror`)
are the hybrid layer's and the model's own types.  What the parts hold that is free-form (the
options of a solve, a certificate's record) is plain JSON data, copied on construction.

The parts know nothing of files: :mod:`quadhzd.io.stored` reads and writes them.
"""

from __future__ import annotations

import dataclasses
import datetime
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._version import __version__
from .checks import checked_array, fail, json_object, plain_json
from .numbers import NumberError, parse_number

MAX_SPEED = 100.0  # m/s, |speed| and |mean_speed| (the shipped gaits: 0.2-0.4 m/s)
MAX_MU = 10.0  # friction coefficient (the shipped gaits: 0.6)
MAX_EFFORT = 1e6  # N m
LAWS = ("io", "vc", "vc+ff", "pd")  # the feedback laws a controller may be certified for
SOLVER_TIMES = ("t_setup", "t_function", "t_ipopt")  # the solver record's time split [s]


def same(a: object, b: object) -> bool:
    """Equality of gait data: arrays by dtype, shape and values; parts, mappings and sequences
    entry by entry; anything else by ``==``."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype
                and a.shape == b.shape and bool(np.array_equal(a, b)))
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        return type(a) is type(b) and all(same(getattr(a, f.name), getattr(b, f.name))
                                          for f in dataclasses.fields(a) if f.compare)
    if isinstance(a, Mapping):
        return isinstance(b, Mapping) and set(a) == set(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return a == b
    return type(a) is type(b) and bool(a == b)


def refreeze(state: dict[str, Any]) -> None:
    """Make the arrays of an unpickled part's ``state`` (its ``__dict__``) read-only again (pickle
    does not keep the flag)."""
    for value in state.values():
        for arr in (value.values() if isinstance(value, dict) else (value,)):
            if isinstance(arr, np.ndarray):
                arr.flags.writeable = False


class _Part:
    """Equality by :func:`same` (the dataclasses hold arrays); not hashable; read-only arrays,
    unpickled too."""

    def __eq__(self, other: object) -> bool:
        return same(self, other)

    __hash__ = None  # type: ignore[assignment]

    def __setstate__(self, state: dict[str, Any]) -> None:
        refreeze(state)
        self.__dict__.update(state)

    def _set(self, name: str, value: object) -> None:
        object.__setattr__(self, name, value)


def _names(where: str, name: str, value: object, min_len: int = 1) -> tuple[str, ...]:
    if isinstance(value, str) or not isinstance(value, Sequence) or len(value) < min_len or not all(
            isinstance(s, str) and s for s in value):
        fail(where, f"field '{name}' must be a list of at least {min_len} non-empty strings, got {value!r:.60}")
    return tuple(value)


def _optional_json(where: str, name: str, value: object) -> dict[str, Any] | None:
    return None if value is None else json_object(where, name, value)


def _number(where: str, name: str, value: object, low: float | None = None, high: float | None = None,
            above: bool = False, what: str | None = None) -> float:
    try:
        return float(parse_number(value, low, high, above=above))
    except NumberError as exc:
        fail(where, f"field '{name}' must be {what or exc.expected}, got {exc.got}")


def _optional_number(where: str, name: str, value: object, low: float | None = None) -> float | None:
    return None if value is None else _number(where, name, value, low)


def effort_limit_value(where: str, name: str, value: object) -> float | tuple[float, ...] | None:
    """A torque limit: None, a number > 0 (every motor) or one number > 0 per motor."""
    if value is None:
        return None
    if isinstance(value, (list, tuple)):
        return tuple(_number(where, f"{name}[{j}]", x, 0.0, MAX_EFFORT, above=True) for j, x in enumerate(value))
    return _number(where, name, value, 0.0, MAX_EFFORT, above=True)


# ------------------------------------------------------------------------------- layout
@dataclasses.dataclass(frozen=True, eq=False)
class Layout(_Part):
    """The robot's coordinates as the gait names them.

    ``q_names`` names the ``nq`` columns of ``q`` (six floating-base coordinates, then the
    joints), ``actuated`` the ``nu`` motors (the columns of ``u``, the rows of ``alpha[v]``);
    actuated joint ``j`` is the column of ``q`` named ``actuated[j]`` (column ``6 + j`` if the
    names do not match).  ``feet`` names the feet (the blocks of three columns of ``lam``).
    ``joint_groups`` lists actuated indices by kind of joint (entry ``i`` of each list is the
    joint of foot ``feet[i]``, unless ``joint_feet`` names the foot of each motor).
    ``foot_frames`` maps each foot to its frame of the robot model (None: unknown).
    """

    q_names: tuple[str, ...]
    actuated: tuple[str, ...]
    feet: tuple[str, ...]
    joint_groups: Mapping[str, tuple[int, ...]]
    joint_feet: tuple[str, ...] | None = None
    foot_frames: Mapping[str, str] | None = None

    def __post_init__(self) -> None:
        w = "Layout"
        self._set("q_names", _names(w, "q_names", self.q_names, 7))
        self._set("actuated", _names(w, "actuated", self.actuated))
        if self.nu > self.nq - 6:
            fail(w, f"field 'actuated' names {self.nu} motors; the {self.nq} coordinates of q have "
                    f"{self.nq - 6} joints after the six of the floating base")
        self._set("feet", _names(w, "feet", self.feet))
        if len(set(self.feet)) != len(self.feet):
            fail(w, f"field 'feet' names a foot twice: {list(self.feet)}")
        if not isinstance(self.joint_groups, Mapping):
            fail(w, "field 'joint_groups' must map group names to lists of actuated indices")
        groups: dict[str, tuple[int, ...]] = {}
        for g, idx in self.joint_groups.items():
            if not isinstance(g, str) or isinstance(idx, str) or not isinstance(idx, Sequence) or not all(
                    isinstance(i, (int, np.integer)) and not isinstance(i, bool) and 0 <= i < self.nu for i in idx):
                fail(w, f"field 'joint_groups.{g}' must list actuated indices 0..{self.nu - 1}")
            groups[g] = tuple(int(i) for i in idx)
        self._set("joint_groups", groups)
        if self.joint_feet is not None:
            jf = _names(w, "joint_feet", self.joint_feet)
            if len(jf) != self.nu or not all(f in self.feet for f in jf):
                fail(w, f"field 'joint_feet' must list {self.nu} names from 'feet'")
            self._set("joint_feet", jf)
        if self.foot_frames is not None:
            ff = self.foot_frames
            if not isinstance(ff, Mapping) or sorted(ff) != sorted(self.feet) or not all(
                    isinstance(v, str) and v for v in ff.values()):
                fail(w, f"field 'foot_frames' must map each of 'feet' {list(self.feet)} to a frame name")
            self._set("foot_frames", {f: str(ff[f]) for f in self.feet})

    @property
    def nq(self) -> int:
        return len(self.q_names)

    @property
    def nu(self) -> int:
        return len(self.actuated)

    @property
    def n_feet(self) -> int:
        return len(self.feet)

    def actuated_q_columns(self) -> list[int]:
        """Column of ``q`` holding each actuated joint (by name, else ``6 + j``)."""
        if all(a in self.q_names for a in self.actuated):
            return [self.q_names.index(a) for a in self.actuated]
        return list(range(6, 6 + self.nu))

    @classmethod
    def of_robot(cls, robot: Any) -> Layout:
        """The layout of a :class:`quadhzd.model.robot.Robot` (its sizes and names)."""
        return cls(tuple(robot.q_names), tuple(robot.actuated_names), tuple(robot.legs),
                   {g: tuple(idx) for g, idx in robot.joint_groups.items()},
                   foot_frames=dict(robot.foot_frame_names))


# -------------------------------------------------------------------------------- solve
@dataclasses.dataclass(frozen=True, eq=False)
class SolveInfo(_Part):
    """The problem a gait solves and how the solve went (:func:`quadhzd.opt.optimize`).

    The problem: ``speed`` (the target mean forward speed [m/s]), ``mu`` (the friction
    coefficient), ``transcription``, ``effort_limit`` (the torque limit [N m]: one number, one
    per motor, or None), ``nodes`` (collocation nodes per domain), ``options`` (the
    :class:`~quadhzd.opt.ProblemOptions` as :meth:`~quadhzd.opt.ProblemOptions.as_dict`, their
    ``options_digest``) and ``solver_options`` (:class:`~quadhzd.opt.SolverOptions` and the seed).
    The solve: Ipopt's ``status`` and whether it counts as a ``success``, ``iterations``,
    ``wall_time`` [s], ``cost`` (the integral of ``|u|^2`` [N^2 m^2 s]), ``times`` (its split:
    ``t_setup``, ``t_function``, ``t_ipopt``), ``stages`` (each stage's record), ``record`` (the
    solver's other entries: ``label``, ``n_variables``, ``n_constraints``, ``worst``,
    ``derivatives``, ...) and ``summary`` (``max_abs_u`` per joint group, ``min_normal_force``,
    ``max_friction_ratio``).  None where it was not recorded.
    """

    status: str
    success: bool
    speed: float
    mu: float
    transcription: str
    iterations: int | None = None
    wall_time: float | None = None
    cost: float | None = None
    times: Mapping[str, float] = dataclasses.field(default_factory=dict)
    stages: tuple[Mapping[str, Any], ...] = ()
    record: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    effort_limit: float | tuple[float, ...] | None = None
    nodes: tuple[int, ...] | None = None
    options: Mapping[str, Any] | None = None
    options_digest: str | None = None
    solver_options: Mapping[str, Any] | None = None
    summary: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        w = "SolveInfo"
        if not isinstance(self.status, str):
            fail(w, f"field 'status' must be a string, got {self.status!r:.40}")
        if not isinstance(self.success, (bool, np.bool_)):
            fail(w, f"field 'success' must be true or false, got {self.success!r:.40}")
        self._set("success", bool(self.success))
        self._set("speed", _number(w, "speed", self.speed, -MAX_SPEED, MAX_SPEED))
        self._set("mu", _number(w, "mu", self.mu, 0.0, MAX_MU, above=True,
                                what=f"a friction coefficient > 0 and <= {MAX_MU:g}"))
        if not isinstance(self.transcription, str):
            fail(w, f"field 'transcription' must be a string, got {self.transcription!r:.40}")
        if self.iterations is not None:
            try:
                self._set("iterations", int(parse_number(self.iterations, 0, integer=True)))
            except NumberError as exc:
                fail(w, f"field 'iterations' must be {exc.expected} or null, got {exc.got}")
        self._set("wall_time", _optional_number(w, "wall_time", self.wall_time, 0.0))
        self._set("cost", _optional_number(w, "cost", self.cost))
        if not isinstance(self.times, Mapping):
            fail(w, "field 'times' must map names to seconds")
        self._set("times", {str(k): _number(w, f"times.{k}", v, 0.0) for k, v in self.times.items()})
        if isinstance(self.stages, (str, Mapping)) or not isinstance(self.stages, Sequence):
            fail(w, "field 'stages' must be a list of objects")
        self._set("stages", tuple(json_object(w, f"stages[{i}]", s) for i, s in enumerate(self.stages)))
        record = json_object(w, "record", self.record)
        clash = sorted(set(record) & {"status", "success", "iterations", "wall_time", "cost", "stages",
                                      *SOLVER_TIMES})
        if clash:
            fail(w, f"field 'record' holds '{clash[0]}', which is a field of its own")
        self._set("record", record)
        self._set("effort_limit", effort_limit_value(w, "effort_limit", self.effort_limit))
        if self.nodes is not None:
            if isinstance(self.nodes, str) or not isinstance(self.nodes, Sequence):
                fail(w, "field 'nodes' must be a list of node counts (one per domain)")
            try:
                self._set("nodes", tuple(int(parse_number(n, 1, integer=True)) for n in self.nodes))
            except NumberError as exc:
                fail(w, f"field 'nodes' must list {exc.expected}, got {exc.got}")
        self._set("options", _optional_json(w, "options", self.options))
        if self.options_digest is not None and not isinstance(self.options_digest, str):
            fail(w, f"field 'options_digest' must be a string or null, got {self.options_digest!r:.40}")
        self._set("solver_options", _optional_json(w, "solver_options", self.solver_options))
        self._set("summary", _optional_json(w, "summary", self.summary))

    def effort_limits(self, nu: int, default: float | ArrayLike) -> np.ndarray:
        """(nu,) torque limits [N m]: ``effort_limit`` per motor, else ``default``."""
        lim = self.effort_limit
        return np.broadcast_to(np.asarray(default if lim is None else lim, float), (nu,)).copy()


# --------------------------------------------------------------------------- controller
@dataclasses.dataclass(frozen=True, eq=False)
class RecordedOrbit(_Part):
    """The periodic orbit a stabilized controller was certified on, sampled: global time ``t``
    (N,) from 0, the state ``q``, ``dq`` (N, nq), ``ddq`` (N, nq), the domain index of each
    sample (N,) and, for a law with feed-forward torques, the torque ``u`` (N, nu) along it."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    domain: np.ndarray
    u: np.ndarray | None = None

    def __post_init__(self) -> None:
        w = "RecordedOrbit"
        t = checked_array(w, "orbit_t", self.t, ndim=1)
        self._set("t", t)
        for name in ("q", "dq", "ddq"):
            self._set(name, checked_array(w, f"orbit_{name}", getattr(self, name), ndim=2))
        dom = checked_array(w, "orbit_domain", self.domain, "biu", np.int64, ndim=1)
        self._set("domain", dom)
        if self.u is not None:
            self._set("u", checked_array(w, "orbit_u", self.u, ndim=2))
        nq = self.q.shape[1]
        for name, arr in (("orbit_q", self.q), ("orbit_dq", self.dq), ("orbit_ddq", self.ddq),
                          ("orbit_domain", self.domain), ("orbit_u", self.u)):
            if arr is not None and arr.shape[0] != t.size:
                fail(w, f"field '{name}' has {arr.shape[0]} rows, expected {t.size} (one per orbit_t sample)")
            if name in ("orbit_dq", "orbit_ddq") and arr is not None and arr.shape[1] != nq:
                fail(w, f"field '{name}' has shape {arr.shape}, expected ({t.size}, {nq}) as orbit_q")


ORBIT_ARRAYS = ("orbit_t", "orbit_q", "orbit_dq", "orbit_ddq", "orbit_domain")  # and orbit_u, optional
# the arrays of a controller, by their names in a gait file, and the dtype kinds each takes
CONTROLLER_ARRAYS = {"H0": "biuf", "Gamma": "biuf", "xi": "biuf", "xi_structure": "biu", "x_star": "biuf",
                     "law_xi": "biuf", "law_xi_structure": "biu", "law_x_star": "biuf",
                     "eig_before": "biufc", "eig_after": "biufc"}


@dataclasses.dataclass(frozen=True, eq=False)
class StabilizedController(_Part):
    """The feedback law a stabilizer wrote into a gait, and what it certified.

    ``law`` is the feedback law certified (``"io"``, ``"vc"``, ``"vc+ff"``, ``"pd"``; None: a
    file that predates the field, whose ``H0`` is the IO law's).  The IO law runs the outputs
    ``y = H0_v (q - q*(s))`` on the recorded ``orbit`` (``H0`` (V, nu, nq) and the orbit come
    together) at the gait's ``epsilon``, with the optional state feedback ``Gamma``
    (V, nu, 2 nq); ``xi`` are the stabilizer's parameters of ``H0`` (``xi_structure`` (p, 3):
    domain, actuated joint, q column of each) and ``x_star`` (2 nq) its fixed point.  The
    ``law_*`` arrays are those of a PD law (``vc+ff``'s parameters, the fixed point of a file
    certified for a PD law).  ``eig_before``/``eig_after`` are the eigenvalues of the return map
    before and after, ``bmi_log_json`` the stabilizer's iteration log (a JSON text).

    ``certificate`` is the stabilizer's record (status, ``stable``, spectral radii, the check
    runs, the region estimate, the physics check, ...; plain JSON).  The stabilizer adds to it as
    its checks run by building another controller
    (``dataclasses.replace(controller, certificate={**controller.certificate, ...})``, in a gait
    of its own), never by changing this one's.
    """

    law: str | None = None
    certificate: Mapping[str, Any] | None = None
    H0: np.ndarray | None = None
    orbit: RecordedOrbit | None = None
    Gamma: np.ndarray | None = None
    xi: np.ndarray | None = None
    xi_structure: np.ndarray | None = None
    x_star: np.ndarray | None = None
    law_xi: np.ndarray | None = None
    law_xi_structure: np.ndarray | None = None
    law_x_star: np.ndarray | None = None
    eig_before: np.ndarray | None = None
    eig_after: np.ndarray | None = None
    bmi_log_json: str | None = None

    def __post_init__(self) -> None:
        w = "StabilizedController"
        if self.law is not None and self.law not in LAWS:
            fail(w, f"field 'law' is {self.law!r:.40}, expected one of {', '.join(LAWS)}")
        if self.certificate is not None:
            self._set("certificate", json_object(w, "certificate", self.certificate))
        ndims = {"H0": 3, "Gamma": 3, "xi": 1, "xi_structure": 2, "x_star": 1, "law_xi": 1,
                 "law_xi_structure": 2, "law_x_star": 1, "eig_before": 1, "eig_after": 1}
        for name, kinds in CONTROLLER_ARRAYS.items():
            value = getattr(self, name)
            if value is not None:
                dtype = np.int64 if kinds == "biu" else (complex if np.asarray(value).dtype.kind == "c" else float)
                arr = checked_array(w, name, value, kinds, dtype, ndim=ndims[name])
                if name.endswith("xi_structure") and arr.shape[1] != 3:
                    fail(w, f"field '{name}' has shape {arr.shape}, expected (p, 3): domain, actuated joint, "
                            "q column")
                self._set(name, arr)
        if (self.H0 is None) != (self.orbit is None):
            have, lack = ("H0", "the recorded orbit") if self.orbit is None else ("a recorded orbit", "H0")
            fail(w, f"has {have} but not {lack} ({', '.join(('H0',) + ORBIT_ARRAYS)}): the stabilized "
                    "controller's outputs and its orbit come together")
        if self.orbit is not None and not isinstance(self.orbit, RecordedOrbit):
            fail(w, f"field 'orbit' must be a RecordedOrbit, got {type(self.orbit).__name__}")
        if self.bmi_log_json is not None and not isinstance(self.bmi_log_json, str):
            fail(w, f"field 'bmi_log_json' must be a JSON text, got {type(self.bmi_log_json).__name__}")
        if self.law is None and self.certificate is None and not self.arrays():
            fail(w, "holds nothing (no law, certificate or array); a gait without a controller has "
                    "controller=None")

    def arrays(self) -> dict[str, np.ndarray]:
        """The controller's arrays by their names in a gait file (``H0``, ``orbit_t``, ...)."""
        out = {name: getattr(self, name) for name in CONTROLLER_ARRAYS if getattr(self, name) is not None}
        if self.orbit is not None:
            o = self.orbit
            out.update(orbit_t=o.t, orbit_q=o.q, orbit_dq=o.dq, orbit_ddq=o.ddq, orbit_domain=o.domain)
            if o.u is not None:
                out["orbit_u"] = o.u
        if self.bmi_log_json is not None:
            out["bmi_log_json"] = np.array(self.bmi_log_json)
        return out

    @property
    def stable(self) -> bool | None:
        """The certificate's verdict (``stable``), None when it records none."""
        st = self.certificate
        value = None if st is None else st.get("stable")
        return None if value is None else bool(value)


# ---------------------------------------------------------------------------- provenance
def now() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


@dataclasses.dataclass(frozen=True, eq=False)
class Provenance(_Part):
    """When and by what the gait was made: ``created`` (ISO 8601 UTC), ``quadhzd_version``,
    ``build`` (what produced a solve, to reproduce it: versions, the Ipopt options, the
    derivative route, thread settings), ``library`` (a library build's record: the options
    digest, the warm start) and ``interpolated`` (a blend's sources, speeds and weight)."""

    created: str = dataclasses.field(default_factory=now)
    quadhzd_version: str = __version__
    build: Mapping[str, Any] | None = None
    library: Mapping[str, Any] | None = None
    interpolated: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        w = "Provenance"
        for name in ("created", "quadhzd_version"):
            if not isinstance(getattr(self, name), str):
                fail(w, f"field '{name}' must be a string, got {getattr(self, name)!r:.40}")
        for name in ("build", "library", "interpolated"):
            self._set(name, _optional_json(w, name, getattr(self, name)))


def json_mapping(where: str, name: str, value: object) -> dict[str, Any]:
    """A mapping of plain JSON values (the ``other`` entries of a gait)."""
    out: dict[str, Any] = plain_json(where, name, dict(value) if isinstance(value, Mapping) else value)
    if not isinstance(out, dict):
        fail(where, f"field '{name}' must be a JSON object")
    return out

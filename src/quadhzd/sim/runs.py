"""Closed-loop runs of a designed gait in our hybrid simulator (``quadhzd simulate``).

The controller is the gait file's own (:func:`gait_controller`):

* ``"stabilized"`` — a gait written by ``quadhzd stabilize`` (its
  :class:`~quadhzd.io.parts.StabilizedController`: ``H0`` and the recorded orbit
  ``orbit_t, orbit_q, orbit_dq, orbit_ddq, orbit_domain``): the IO controller with
  outputs ``y = H0_v (q - q*(s))``, ``q*`` the orbit of domain v at local time s, i.e. the
  desired outputs ``H0_v q*(s)``, ``H0_v dq*(s)``, ``H0_v ddq*(s)`` and the file's epsilon.  It
  is rebuilt from the file alone (no re-integration): per domain a cubic Hermite spline of
  ``q*`` with ``dq*``, one of ``dq*`` with ``ddq*`` and a cubic spline of ``ddq*``, extrapolated
  past the last sample (a domain that lasts a little longer off the orbit).  An optional
  ``Gamma`` (V x nu x 2 nq, rows of inactive motors zero) adds the state feedback
  ``Gamma_v (x - x*(s))`` to the output dynamics (zero on the orbit).
* ``"nominal"`` — the IO-linearizing controller with the file's Bezier outputs and epsilon
  (also for a stabilized file with ``nominal=True``).
* ``"pd"`` — the paper's time-based PD law (eq. 9) with the one gain formula of
  :func:`quadhzd.sim.control.default_gains` (never tuned per gait).

A push (:func:`push_state`, the one definition for ``simulate`` and ``stabilize``) is a random
velocity change of relative size ``size`` in the null space of the first domain's stance-foot
Jacobian, so the pushed state still satisfies the contact constraints.

:func:`run_gait` (``quadhzd simulate FILE``, through
:func:`quadhzd.stability.verification.run_gait`) starts from the fixed point of the half-cycle
map (:func:`quadhzd.stability.analysis.find_fixed_point`: the stored ``x_star`` or Newton's
method, the stability layer's, passed in).  ``x_star`` is the section state *just after the relabeling*, normalized to
x = y = yaw = 0; that is a valid physical start of domain 0 (the first half cycle is in
physical labels), so the run starts at ``x_star`` itself (pushed if asked), and
``errors[h] = |N(x_h) - x_star|`` on the 33 reduced coordinates (``N`` the normalization of
:func:`quadhzd.model.section.normalize_state`) at every crossing of the section, the first
entry the initial state.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import GaitFileError, OptionsError, QuadhzdError
from ..model.bezier import bezier, derivative_coefficients
from ..model.contact import ContactModel
from ..model.section import DROPPED, normalize_state
from ..model.section import keep as _keep
from .control import BezierOutputs, IOController, OutputPD, PDController, default_gains
from .simulate import simulate

ORBIT_EXTRAS = ("orbit_t", "orbit_q", "orbit_dq", "orbit_ddq", "orbit_domain")
STABILIZED_EXTRAS = ("H0",) + ORBIT_EXTRAS
# every array of a gait's controller (quadhzd.io.parts.StabilizedController: io or a PD law) by its
# name in the file, what a gait certified for another controller drops: the stability code
# builds gaits from these arrays (io's own list, quadhzd.io.stored.CONTROLLER_EXTRAS, is the same:
# tests/test_gaitfile_typed.py; sim sits below io and does not import it)
CONTROLLER_EXTRAS = STABILIZED_EXTRAS + ("xi", "xi_structure", "x_star", "eig_before",
                                         "eig_after", "bmi_log_json", "orbit_u", "Gamma",
                                         "law_xi", "law_xi_structure", "law_x_star")
# q columns (x, y, yaw) and dq columns (world-frame vx, vy) that a state feedback must not use:
# the closed loop must not depend on where the robot is (x, y) or which way it faces (yaw)
_NOT_INVARIANT = DROPPED


def controller_kind(gait, kind="io", nominal=False):
    """"stabilized", "nominal", "vc", "vc+ff" or "pd": which controller :func:`gait_controller`
    builds."""
    if kind in PD_LAWS:
        return kind
    if kind != "io":
        raise OptionsError("controller", f"controller: expected 'io', {', '.join(repr(k) for k in PD_LAWS)}, "
                                         f"got '{kind}'")
    if nominal:
        return "nominal"
    # a gait's controller holds H0 with its recorded orbit, or neither (checked when it is built)
    c = gait.controller
    return "stabilized" if c is not None and c.H0 is not None else "nominal"


class FeedForward:
    """The feed-forward torques of ``vc+ff`` per domain, ``u_ff(v, s)`` (robot joint order, the
    cycle's own labels): a file stabilized for ``vc+ff`` stores the torques along its recorded
    orbit (extra ``orbit_u`` beside ``orbit_t``, ``orbit_domain``: on that orbit the outputs
    vanish and the torque is this one, so the orbit is the closed loop's whatever its outputs
    and gains); otherwise the designed torques, the gait's rows.  Linear between samples at
    local times ``t - t_v``, held before a domain's first sample.  Past its last sample the last
    interval's line continues up to the domain's duration ``T_v`` and the torque is held after
    it (a late touchdown): a recorded orbit ends where its guard fired, a little before
    ``T_v``, and a closed loop pushed to end a little later must see the same torque's
    continuation, not a kink there (holding it at the last sample made the return map
    non-differentiable at its own fixed point: a lift-off force that falls more slowly from
    then on, so a later lift-off came later still).  The one definition of the feed-forward in
    our model and in MuJoCo."""

    def __init__(self, gait, n_domains):
        orbit = None if gait.controller is None else gait.controller.orbit
        if orbit is not None and orbit.u is not None:
            t, u, dom = orbit.t, orbit.u, orbit.domain
            what = "the recorded orbit"
        else:
            t, u, dom = (np.asarray(a) for a in (gait.t, gait.u, gait.domain))
            what = "the gait"
        t, dom = t.reshape(-1), dom.reshape(-1)
        if u.ndim != 2 or u.shape[0] != t.size or dom.size != t.size:
            raise GaitFileError(f"gait file: {what}'s torques have shape {u.shape}, expected "
                                f"({t.size}, nu) beside its {t.size} times")
        self.s, self.u = [], []
        durations = np.asarray(gait.durations, float).reshape(-1)
        self.hold = []  # local time from which the torque is held
        for v in range(n_domains):
            r = np.flatnonzero(dom == v)
            if r.size < 2:
                raise GaitFileError(f"gait file: domain {v} of {what} has {r.size} samples, "
                                    "the feed-forward needs at least 2")
            self.s.append(np.asarray(t[r], float) - float(t[r[0]]))
            self.u.append(np.asarray(u[r], float))
            T = float(durations[v]) if v < durations.size else -np.inf
            self.hold.append(max(T, float(self.s[-1][-1])))

    def __call__(self, v, s):
        sv, uv = self.s[v], self.u[v]
        s = min(float(s), self.hold[v])
        k = int(np.clip(np.searchsorted(sv, s, side="right") - 1, 0, sv.size - 2))
        h = sv[k + 1] - sv[k]
        w = 0.0 if h <= 0 else max((s - sv[k]) / h, 0.0)
        if k < sv.size - 2:
            w = min(w, 1.0)
        return (1.0 - w) * uv[k] + w * uv[k + 1]


class StoredOrbit:
    """The recorded orbit of a stabilized gait (a :class:`~quadhzd.io.parts.RecordedOrbit`, its
    shapes checked when the gait was built) as splines per domain (see module doc).

    ``state(v, s)`` -> x*(s) (2 nq), ``desired(v, s, H0)`` -> (H0 q*, H0 dq*, H0 ddq*)."""

    def __init__(self, recorded, n_domains):
        from scipy.interpolate import CubicHermiteSpline, CubicSpline, PPoly

        t, q, dq, ddq = recorded.t, recorded.q, recorded.dq, recorded.ddq
        dom = recorded.domain
        nq = q.shape[1]
        self.q, self.dq, self.ddq, self.s_end = [], [], [], []
        for v in range(n_domains):
            sel = np.flatnonzero(dom == v)
            if sel.size < 4:
                raise GaitFileError(f"gait file: the recorded orbit has {sel.size} samples of domain "
                                 f"{v}, need at least 4")
            s = t[sel] - t[sel[0]]
            if np.any(np.diff(s) <= 0):
                raise GaitFileError(f"gait file: orbit_t of domain {v} is not increasing")
            self.q.append(CubicHermiteSpline(s, q[sel], dq[sel], axis=0, extrapolate=True))
            self.dq.append(CubicHermiteSpline(s, dq[sel], ddq[sel], axis=0, extrapolate=True))
            self.ddq.append(CubicSpline(s, ddq[sel], axis=0, extrapolate=True))
            self.s_end.append(float(s[-1]))
        # the three splines share their breakpoints: one piecewise polynomial of (q, dq, ddq)
        # columns evaluates them in one call (the same numbers; the closed loop asks for them at
        # every evaluation of its vector field)
        self._all = [PPoly(np.concatenate([a.c, b.c, c.c], axis=2), a.x, extrapolate=True)
                     for a, b, c in zip(self.q, self.dq, self.ddq)]
        self.nq = nq

    def state(self, v, s):
        return self._all[v](s)[:2 * self.nq]

    def desired(self, v, s, H0):
        n = self.nq
        z = self._all[v](s)
        return H0 @ z[:n], H0 @ z[n:2 * n], H0 @ z[2 * n:]


def _robot_sizes(robot, gait, V):
    """The gait's stabilized controller fits the robot and the cycle it runs on (it fits the
    gait's own: checked when the gait was built)."""
    shape = gait.controller.H0.shape
    if shape != (V, robot.nu, robot.nq):
        raise GaitFileError(f"gait file: the controller's 'H0' has shape {shape}, expected ({V}, {robot.nu}, "
                            f"{robot.nq}) for {V} domains of robot {robot.name}")


def stabilized_controller(robot, gait, cycle, epsilon=None):
    """The stored controller of a stabilized gait (see module doc)."""
    c = gait.controller
    V = len(cycle.domains)
    n = robot.nq
    _robot_sizes(robot, gait, V)
    H0 = np.asarray(c.H0, float)
    masks = [d.motor_mask() for d in cycle.domains]
    H0s = [H0[v][masks[v]] for v in range(V)]
    orbit = StoredOrbit(c.orbit, V)
    gamma = x_star = None
    if c.Gamma is not None:
        G = np.asarray(c.Gamma, float)
        cols = list(_NOT_INVARIANT) + [n, n + 1]
        if np.any(G[:, :, cols]):
            raise ValueError("gait file: extra 'Gamma' feeds back x, y, yaw or the world-frame "
                             "vx, vy (columns 0, 1, 3, nq, nq+1 must be zero: the closed loop must "
                             "not depend on where the robot is or which way it faces)")
        gamma = [G[v][masks[v]] for v in range(V)]
        x_star = orbit.state
    outputs = BezierOutputs(gait.alpha, gait.durations)

    def desired(v, s):
        return orbit.desired(v, s, H0s[v])
    ctl = IOController(robot, cycle, outputs, epsilon or gait.epsilon, H0=H0s, desired=desired,
                       gamma=gamma, x_star=x_star)
    ctl.orbit = orbit
    return ctl


def gait_controller(robot, gait, kind="io", nominal=False, epsilon=None, cycle=None):
    """``(cycle, controller)`` of ``gait``: the stored stabilized controller when the file has
    one (unless ``nominal``), else the Bezier IO controller; ``kind="pd"`` the PD law,
    ``kind="vc"`` the deployed PD on the file's outputs (:func:`law_controller`, ``nominal`` its
    Bezier outputs).  The controller's ``label`` says which ("stabilized", "nominal", "vc",
    "pd")."""
    cycle = cycle or gait.cycle
    label = controller_kind(gait, kind, nominal)
    outputs = BezierOutputs(gait.alpha, gait.durations)
    if label in OUTPUT_LAWS:
        ctl = law_controller(robot, gait, label, cycle, nominal=nominal)
    elif label == "stabilized":
        ctl = stabilized_controller(robot, gait, cycle, epsilon)
    elif label == "nominal":
        ctl = IOController(robot, cycle, outputs, epsilon or gait.epsilon)
    else:
        kp, kd = default_gains(robot)
        ctl = PDController(robot, cycle, outputs, kp, kd)
    ctl.label = label
    return cycle, ctl


PD_LAWS = ("vc", "vc+ff", "pd")
OUTPUT_LAWS = ("vc", "vc+ff")  # the PD laws on the file's outputs, switched on contact


def law_controller(robot, gait, law, cycle=None, kp=None, kd=None, nominal=False):
    """The deployed PD law ``law`` of ``gait`` (:class:`~quadhzd.sim.control.OutputPD`), as
    :mod:`quadhzd.playback` runs it in MuJoCo, in the cycle's coordinates:

    * ``"vc"`` (:class:`quadhzd.playback.laws.VCController` on
      :class:`quadhzd.playback.reference.GaitOutputs`): a stabilized file's ``H0`` with the rows
      of the motors that are off selecting their joints, desired ``H_v q*(s)`` along the
      recorded orbit; a nominal file's joint selection and Bezier desired; past a domain's
      duration the desired continues linearly (``b(T) + db(T) (s - T)``, ``db(T)``: a late
      touchdown under contact switching); the effort limit of the file's metadata.
    * ``"vc+ff"``: ``vc`` plus the designed torques (:class:`FeedForward`) inside the clip:
      on the designed orbit the outputs vanish and the torque is the designed one, so the
      orbit does not move with the gains (up to the collocation's interpolation error).
    * ``"pd"`` (playback's time-based eq. 9): the joint selection and the Bezier desired, the
      robot's effort limit.

    ``kp``, ``kd`` default to :func:`~quadhzd.sim.control.default_gains` (playback's);
    ``nominal`` runs ``vc`` on the nominal outputs of a stabilized file."""
    if law not in PD_LAWS:
        raise OptionsError("law", f"law: expected one of {', '.join(PD_LAWS)}, got {law!r}")
    cycle = cycle or gait.cycle
    V, n = len(cycle.domains), robot.nq
    durations = np.array(gait.durations, float)
    outputs = BezierOutputs(gait.alpha, durations)
    kp0, kd0 = default_gains(robot)
    kp, kd = (kp0 if kp is None else kp), (kd0 if kd is None else kd)
    H = np.tile(np.eye(n)[robot.actuated], (V, 1, 1))
    orbit = None
    vc = law in OUTPUT_LAWS
    if vc and controller_kind(gait, nominal=nominal) == "stabilized":
        _robot_sizes(robot, gait, V)
        H = np.array(gait.controller.H0, float)
        for v, d in enumerate(cycle.domains):  # a motor that is off: vc holds its joint
            off = ~d.motor_mask()
            H[v][off] = np.eye(n)[robot.actuated[off]]
        orbit = StoredOrbit(gait.controller.orbit, V)

    dalpha = [derivative_coefficients(a) for a in outputs.alpha]  # once: called per evaluation

    def within(v, s):  # the desired inside the domain's duration
        if orbit is not None:
            b, bd, _ = orbit.desired(v, s, H[v])
            return b, bd
        tau = s / durations[v]
        return bezier(outputs.alpha[v], tau), bezier(dalpha[v], tau) / durations[v]

    def desired(v, s):
        tv = durations[v]
        if s > tv:
            b, bd = within(v, tv)
            return b + bd * (s - tv), bd
        return within(v, s)

    lim = gait.solve.effort_limits(robot.nu, robot.effort_limit) if vc else robot.effort_limit
    u_ff = FeedForward(gait, V) if law == "vc+ff" else None
    return OutputPD(robot, cycle, outputs, H, desired, kp, kd, lim, label=law, u_ff=u_ff)


def push_state(robot, cycle, x, size, seed=0):
    """``x`` pushed: an impulse on the floating base in a random (seeded) direction of its six
    coordinates, resolved through the plastic-contact dynamics of the first domain's stance
    feet, ``[[D, -J^T], [J, 0]] [d dq; Lambda] = [iota; 0]`` (the stance feet stay put, the
    legs and the body share the velocity change as they would under a shove), and scaled so
    that ``|d dq| = size * max(|dq|, 1)``.

    (A random joint-velocity change of the same size is not a push a robot meets: it is an
    instantaneous output-velocity error, which the IO controller answers with accelerations of
    order ``2 eps |d dq|`` that unload stance feet at once.)
    """
    x = np.array(x, dtype=float)
    if not np.isfinite(size) or size < 0:
        raise OptionsError("perturb", f"perturb: must be a number >= 0, got {size}")
    if size == 0:
        return x
    n = robot.nq
    legs = list(cycle.domains[0].stance)
    rng = np.random.default_rng(seed)
    iota = np.zeros(n)
    iota[:6] = rng.normal(0.0, 1.0, 6)
    model = ContactModel(robot, legs)  # the impulse form with dq- = 0 (no stance: D dv = iota)
    dv, _ = model.impulse(model.calc(model.create_data(), x[:n]), np.zeros(n), iota)
    scale = size * max(np.linalg.norm(x[n:]), 1.0)
    x[n:] += scale * dv / max(np.linalg.norm(dv), 1e-12)
    return x


def perturbed_start(robot, gait, perturb=0.0, seed=0, cycle=None):
    """The gait's first state pushed by ``perturb`` (:func:`push_state`)."""
    cycle = cycle or gait.cycle
    return push_state(robot, cycle, np.concatenate([gait.q[0], gait.dq[0]]), perturb, seed)


def section_errors(tr, x_star, steps):
    """Reduced distance to ``x_star`` at each section crossing of a run of ``steps`` half
    cycles (first entry the initial state; as many entries as crossings reached)."""
    keep = _keep(len(x_star) // 2)
    errs = []
    for h in range(steps + 1):
        idx = np.flatnonzero(tr.half_cycle == h)
        xh = tr.x[idx[0]] if idx.size else (tr.x_final if h == steps and tr.ok else None)
        if xh is None:
            break
        errs.append(float(np.linalg.norm((normalize_state(xh) - x_star)[keep])))
    return np.array(errs)


@dataclass
class GaitRun:
    """A run of :func:`run_gait` (``as_dict`` is what
    ``quadhzd simulate --json`` prints)."""

    trajectory: object
    controller: str
    epsilon: float | None
    perturb: float
    seed: int
    steps: int
    start: str  # "fixed_point" or "first_state"
    x_star: np.ndarray
    errors: np.ndarray
    notes: list = field(default_factory=list)

    @property
    def ok(self):
        return self.trajectory.ok

    @property
    def half_cycles(self):
        tr = self.trajectory
        return int(tr.half_cycle[-1]) + (1 if tr.ok else 0) if len(tr.t) else 0

    def as_dict(self):
        tr = self.trajectory
        return {"controller": self.controller, "status": tr.status, "reason": tr.reason,
                "half_cycles": self.half_cycles, "steps": self.steps,
                "errors": [float(e) for e in self.errors], "epsilon": self.epsilon,
                "perturb": self.perturb, "seed": self.seed, "start": self.start,
                "duration": float(tr.t[-1] - tr.t[0]) if len(tr.t) else 0.0}


def check_run(steps, perturb, epsilon=None):
    """The arguments of a closed-loop run: ``steps`` >= 1 half cycles, a push ``perturb`` >= 0,
    an IO gain ``epsilon`` > 0 (or None: the gait's); :class:`OptionsError` naming the one that
    is not."""
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise OptionsError("steps", f"steps: must be an integer >= 1, got {steps!r}")
    if not (np.isfinite(perturb) and perturb >= 0):
        raise OptionsError("perturb", f"perturb: must be a number >= 0, got {perturb}")
    if epsilon is not None and not (np.isfinite(epsilon) and epsilon > 0):
        raise OptionsError("epsilon", f"epsilon: must be a number > 0, got {epsilon}")


def run_gait(robot, gait, steps=50, perturb=0.0, controller="io", seed=0, switching="state",
             epsilon=None, nominal=False, x_star=None, fixed_point=None):
    """``steps`` half cycles of ``gait``'s controller (:func:`gait_controller`) from its fixed
    point ``x_star`` pushed by ``perturb`` (:func:`push_state`); returns a :class:`GaitRun`
    with the errors at the section crossings (:func:`section_errors`); ``quadhzd simulate FILE``.

    Without ``x_star``: a PD law on the outputs (``vc``, ``vc+ff``) starts from the fixed point
    the file stores for it (``law_x_star``, when the file is certified for that law), the other
    controllers from the stabilized file's ``x_star``, else ``fixed_point(gait, robot=robot)``
    (the stability layer's Newton search,
    :func:`quadhzd.stability.analysis.find_fixed_point`, which
    :func:`quadhzd.stability.verification.run_gait` passes).  Where there is none (no stored
    one, no ``fixed_point``, or it raises a :class:`~quadhzd.errors.QuadhzdError`), the run
    starts from the gait's first state (``start="first_state"``, noted) and the errors are
    distances to that state."""
    check_run(steps, perturb, epsilon)
    cycle, ctl = gait_controller(robot, gait, controller, nominal, epsilon)
    notes, start = [], "fixed_point"

    def first_state(why):
        nonlocal start
        start = "first_state"
        notes.append(why)
        return normalize_state(np.concatenate([gait.q[0], gait.dq[0]]))

    if controller in OUTPUT_LAWS:
        if switching == "state":  # the deployed rule of the vc laws
            switching = "contact"
        if x_star is None and gait.law == controller and gait.controller.law_x_star is not None:
            x_star = gait.controller.law_x_star
        elif x_star is None:
            x_star = first_state(f"the file stores no fixed point of the {controller} law (quadhzd "
                                 f"stabilize --law {controller} finds and stores it); starting from the "
                                 "gait's first state")
    if x_star is None:
        c = gait.controller
        if c is not None and c.x_star is not None:  # a stabilized file's (what fixed_point returns)
            x_star = c.x_star
        elif fixed_point is None:
            x_star = first_state("no fixed point (none given); starting from the gait's first state")
        else:
            try:
                x_star = fixed_point(gait, robot=robot)
            except QuadhzdError as exc:
                x_star = first_state(f"no fixed point ({exc}); starting from the gait's first state")
    x_star = np.asarray(x_star, float)
    x0 = push_state(robot, cycle, x_star, perturb, seed)
    tr = simulate(robot, cycle, ctl, x0, steps=steps, switching=switching)
    eps = getattr(ctl, "epsilon", None)
    return GaitRun(tr, ctl.label, eps, float(perturb), int(seed), int(steps), start, x_star,
                   section_errors(tr, x_star, steps), notes)


def simulate_gait(robot, gait, steps=50, perturb=0.0, controller="io", seed=0, switching="state",
                  epsilon=None, nominal=False):
    """Run ``steps`` half cycles from the gait's (pushed) first state; returns the sim
    Trajectory (:func:`run_gait`, ``quadhzd simulate FILE``, starts from the fixed point and
    measures the errors)."""
    check_run(steps, perturb, epsilon)
    cycle, ctl = gait_controller(robot, gait, controller, nominal, epsilon)
    x0 = perturbed_start(robot, gait, perturb, seed, cycle)
    return simulate(robot, cycle, ctl, x0, steps=steps, switching=switching)

"""Closed-loop simulation of the hybrid model: integrate each domain, detect events, apply maps.

``simulate(robot, cycle, controller, x0, steps=...)`` runs ``steps`` half cycles (each ends at
the relabeling edge; for a cycle without relabeling, whole cycles).  Each domain is integrated
by :func:`integrate` (scipy's DOP853 by default, stepped here so that an event inside a step is
not missed) from local time s = 0 (the controllers' phase restarts at every domain start, as
in FROST's time-based outputs):

* ``switching="state"`` — the domain ends at its edge's guard, :func:`quadhzd.hybrid.edge_guard`
  (the one guard definition shared with the NLP and the Poincare map): the striking foot's
  height reaching 0 moving down (impact; also for an edge that strikes and lifts at once), or,
  for a pure lift-off, the lifting foot's normal force reaching 0 moving down.  Neither is
  searched before ``min_time_frac`` of the designed duration, *unless* the foot has really left
  the level first (an early contact change of the foot the cycle expects): a striking foot that
  has been more than ``HEIGHT_ARM`` (1 mm) above the ground and comes down through 0 strikes at
  once, and so does a lifting foot whose force has been above ``FORCE_ARM`` (1 % of the weight)
  and comes down through 0.  A foot that has just lifted (height 0) or just struck (force about
  0) therefore does not fire a guard spuriously.
* ``switching="time"`` — every domain lasts its nominal duration (the paper's experiment).
* ``switching="contact"`` — the rule of the output-feedback laws in MuJoCo (the constants of
  :mod:`quadhzd.sim.control`, the rule of :class:`quadhzd.stability.poincare.LawPoincare`): a
  strike at the striking foot's height reaching 0, a pure lift-off at the lifting foot's
  normal force falling to ``LIFT_FORCE_FRAC`` of the weight, neither searched before
  ``CONTACT_MIN_FRAC`` of the designed duration (a guard already crossed then fires at once),
  and on time at the latest (``CONTACT_MAX_FRAC`` of the duration for a strike, the duration
  for a lift-off).

**Unplanned contacts** stop the run with ``status="contact_sequence_broken"`` and a reason
naming the foot, the domain and the time, e.g. ``"contact sequence broken: swing foot RL
touched down in D2 at t = 1.2345 s"``:

* a swing foot other than the striking one touches down (height reaching 0 moving down);
* a stance foot unloads (normal force reaching ``-force_tol``), including the lifting foot of an
  edge that strikes and lifts at once (walk, amble) before the strike happens.

Every one of these monitors has the same hysteresis as the early guards: a foot counts as off
the ground once it has been above ``HEIGHT_ARM``, and as loaded once its force has been above
``FORCE_ARM``; before that (a foot that has just lifted or just struck) it only counts when it
goes through the ground by more than ``HEIGHT_ARM``, or pulls on it by more than ``FORCE_ARM``
(then an expected foot fires its guard, any other breaks the sequence).  With
``switching="time"`` the designed lifting foot may pull on the ground by up to 2 % of the weight
and the designed striking foot go 2 mm through it before the time-triggered switch.

The run also stops on a fall (``"fall"``: body height below ``fall_height``), a failed
integration (``"integration_failed"``) or a guard that does not fire within ``max_time_factor``
times the nominal duration (``"guard_never_fired"``).

States are stored in the cycle's (relabeled) coordinates, and feet in the reasons are named in
those labels (with the physical foot added on mirrored half cycles); ``Trajectory.physical()``
undoes the relabeling of every other half cycle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.integrate import DOP853, RK23, RK45
from scipy.optimize import brentq

from ..hybrid import apply_edge, edge_guard, mirror_feet
from ..model.robot import FOOT_ROWS, LEGS
from .control import CONTACT_MAX_FRAC, CONTACT_MIN_FRAC, LIFT_FORCE_FRAC

if TYPE_CHECKING:  # the name of a hint only
    from ..model.mirror import Mirror

HEIGHT_ARM = 1e-3  # [m] a foot is off the ground once it has been this high
FORCE_ARM = 1e-2  # [fraction of the weight] a foot is loaded once its normal force exceeded this
# a step is also searched for events inside (see integrate) when a force is within this fraction
# of the weight, or a height within this many metres, of its level at either end of the step
EVENT_FORCE_MARGIN = 0.1
EVENT_HEIGHT_MARGIN = 0.01


@dataclass
class Trajectory:
    t: np.ndarray
    x: np.ndarray  # (K, 2 nq) in the cycle's labels
    u: np.ndarray  # (K, nu)
    lam: np.ndarray  # (K, 3 x 4 feet) stance forces, foot-major, zeros for swing feet
    domain: np.ndarray  # (K,) index into cycle.domains
    half_cycle: np.ndarray  # (K,) number of relabelings before this sample
    events: list = field(default_factory=list)
    status: str = "completed"
    reason: str = ""
    mirror: Mirror | None = None
    x_final: np.ndarray | None = None  # state after the last reset map (None if the run stopped)

    @property
    def ok(self):
        return self.status == "completed"

    def physical(self) -> Trajectory:
        """The same run in physical labels (odd half cycles mirrored back)."""
        if self.mirror is None:
            return self
        x, u, lam = self.x.copy(), self.u.copy(), self.lam.copy()
        odd = self.half_cycle % 2 == 1
        x[odd], u[odd], lam[odd] = self.mirror.x(x[odd]), self.mirror.u(u[odd]), self.mirror.forces(lam[odd])
        return Trajectory(self.t, x, u, lam, self.domain, self.half_cycle, self.events, self.status,
                          self.reason, None, None)


@dataclass
class _Monitor:
    """One foot's contact quantity g(s, x) (height of a swing foot, normal force of a stance
    foot) with hysteresis: armed once ``g > arm`` (or from ``arm_time`` on), it counts when
    ``g`` comes down through ``-floor``; unarmed when it comes down through ``-slack``."""

    leg: str
    kind: str  # "height" or "force"
    role: str  # "guard" (ends the domain) or "broken" (stops the run)
    value: object
    arm: float
    slack: float
    floor: float = 0.0
    arm_time: float = np.inf
    armed: bool = False
    margin: float = np.inf  # a step is also checked inside when g is this close to its level

    def crossing(self):
        off = self.floor if self.armed else self.slack

        def g(s, x):
            return self.value(s, x) + off
        g.terminal, g.direction, g.margin = True, -1, self.margin
        return g

    def arming(self):
        def g(s, x):
            return self.value(s, x) - self.arm
        g.terminal, g.direction, g.margin = True, 1, self.margin
        return g


METHODS = {"RK45": RK45, "DOP853": DOP853, "RK23": RK23}
SAMPLE_DT = 1e-3  # [s] the longest interval between two stored samples of a trajectory (1 kHz)
EVENT_SAMPLES = 3  # interior points at which a step near an event's level is checked too
EPS = np.finfo(float).eps


def integrate(rhs, t0, x0, t_end, events, method="DOP853", rtol=1e-8, atol=1e-9, max_step=np.inf,
              sample_dt=None):
    """Integrate ``x' = rhs(t, x)`` from ``(t0, x0)`` to ``t_end`` or the first of the terminal
    ``events`` (functions ``g(t, x)`` with a ``direction``, as :func:`scipy.integrate.solve_ivp`'s),
    with one of scipy's explicit Runge-Kutta solvers (``method``: RK45, DOP853, RK23).

    Returns ``(t, X, failed, fired)``: the step points after ``t0`` (the last one the event's
    root, if one fired; with ``sample_dt``, points of the dense output in between, so that no
    two are farther apart than ``sample_dt``), the message of a failed step (else None) and
    ``(t_event, index)`` (else None).

    Every event is terminal (the integration stops at the first root).

    Unlike ``solve_ivp``, which looks for a sign change of each event function between step
    ends only, the functions are also evaluated at ``EVENT_SAMPLES`` interior points of a step
    (on the solver's dense output) whenever one of them is, at an end of the step, within its
    ``margin`` (an attribute of the function; none: always) of its level or closer to it than
    its change across the step: a contact force
    that dips below zero and comes back within one step (seen on a pushed trot: a lifting
    foot's force down to -2.7 N and back within 1 ms of a 3.3 ms step) fires its event instead
    of being stepped over.  A dip narrower than the spacing of those points (a quarter of the
    step) can still be missed.  The root is found by Brent's method on the dense output, in the
    sub-interval of the first sign change."""
    if method not in METHODS:
        raise ValueError(f"method: expected one of {', '.join(METHODS)}, got '{method}'")
    solver = METHODS[method](rhs, t0, np.asarray(x0, float), t_end, rtol=rtol, atol=atol,
                             max_step=max_step)
    direction = np.array([getattr(g, "direction", 0) for g in events], float)
    margin = np.array([getattr(g, "margin", np.inf) for g in events], float)
    g_old = np.array([g(t0, solver.y) for g in events])
    ts, xs = [], []
    fracs = np.arange(1, EVENT_SAMPLES + 1) / (EVENT_SAMPLES + 1)
    while solver.status == "running":
        message = solver.step()
        if solver.status == "failed":
            return np.array(ts), np.array(xs).reshape(-1, len(x0)), message, None
        t_a, t_b = solver.t_old, solver.t
        sol = None
        g_new = np.array([g(t_b, solver.y) for g in events])
        # the values along the step: start, interior samples (dense output), end
        grid, values = [t_a], [g_old]
        # near its level at an end of the step, or changing by more than that distance across
        # the step (a force from 28 N to 817 N within 7 ms of a diverging trot dipped to -3 N)
        # (a guard not armed yet is +inf at both ends: inf - inf is NaN, which compares False)
        with np.errstate(invalid="ignore"):
            near = np.any(np.minimum(np.abs(g_old), np.abs(g_new))
                          < np.maximum(margin, np.abs(g_new - g_old)))
        if near:
            sol = solver.dense_output()
            for tm in t_a + fracs * (t_b - t_a):
                xm = sol(tm)
                grid.append(tm), values.append(np.array([g(tm, xm) for g in events]))
        grid.append(t_b), values.append(g_new)
        first = None
        for j in range(len(grid) - 1):
            ga, gb = values[j], values[j + 1]
            up, down = (ga <= 0) & (gb >= 0), (ga >= 0) & (gb <= 0)
            hit = np.flatnonzero((up & (direction > 0)) | (down & (direction < 0))
                                 | ((up | down) & (direction == 0)))
            if hit.size:
                sol = solver.dense_output() if sol is None else sol
                roots = []
                for k in hit:
                    g = events[k]
                    roots.append((brentq(lambda t, g=g, sol=sol: g(t, sol(t)), grid[j], grid[j + 1],
                                         xtol=4 * EPS, rtol=4 * EPS), int(k)))
                first = min(roots)
                break
        t_stop = t_b if first is None else first[0]
        if sample_dt is not None and t_stop - t_a > sample_dt:
            sol = solver.dense_output() if sol is None else sol
            m = int(np.ceil((t_stop - t_a) / sample_dt))
            for tm in t_a + (t_stop - t_a) * np.arange(1, m) / m:
                ts.append(tm), xs.append(sol(tm))
        if first is not None:
            ts.append(first[0]), xs.append(sol(first[0]))
            return np.array(ts), np.array(xs), None, first
        ts.append(t_b), xs.append(solver.y.copy())
        g_old = g_new
    return np.array(ts), np.array(xs).reshape(-1, len(x0)), None, None


CACHE_LIMIT = 20_000  # closed-loop evaluations kept per domain (a few thousand per half cycle)


def _eval_key(s, x):
    """Key of one closed-loop evaluation at (s, x) in a domain's evaluation cache."""
    return float(s), np.asarray(x, float).tobytes()


def _domain_run(robot, controller, cycle, v, x0, t_start, duration, switching, max_time, rtol, atol,
                fall_height, force_tol, method, max_step, mirrored=False, evaluations=None,
                sample_dt=None):
    """Integrate domain ``v`` from ``x0``; returns (s, X, stop) with ``stop`` None when the
    domain ended at its guard (or its duration), else a dict with status, reason, foot."""
    n = robot.nq
    domain = cycle.domains[v]
    edge = cycle.edge_from(domain.name)
    cache = {} if evaluations is None else evaluations

    def evaluate(s, x):
        # kept for the whole domain (bounded): the points the solver returns are stage points
        # (every Runge-Kutta step evaluates the field at its new point), so the quantities of the
        # trajectory are read back from here instead of being computed again
        key = _eval_key(s, x)
        if key not in cache:
            if len(cache) > CACHE_LIMIT:
                cache.clear()
            cache[key] = controller.closed_loop(v, s, x[:n], x[n:])
        return cache[key]

    def rhs(s, x):
        qdd, _, _ = evaluate(s, x)
        return np.concatenate([x[n:], qdd])

    def height(leg):
        i = LEGS.index(leg)
        return lambda s, x: robot.foot_positions(x[:n])[i, 2]

    def force(i):
        return lambda s, x: evaluate(s, x)[1][3 * i + 2]

    weight = robot.mass * 9.81
    f_arm = FORCE_ARM * weight
    guard = edge_guard(edge) if (edge.strike or edge.lift) else None
    min_time = guard.min_time_frac * duration if guard is not None else 0.0
    contact = switching == "contact" and guard is not None
    state = switching == "state" or contact
    if contact:  # armed by time only, at its level from then on; on time at the latest
        min_time = CONTACT_MIN_FRAC * duration
        max_time = (CONTACT_MAX_FRAC if guard.kind == "strike" else 1.0) * duration
        level = LIFT_FORCE_FRAC * weight
    def force_above(i, level):
        f = force(i)
        return lambda s, x: f(s, x) - level

    monitors = []
    for i, leg in enumerate(domain.stance):
        if contact and guard.kind == "liftoff" and leg == guard.foot:
            monitors.append(_Monitor(leg, "force", "guard", force_above(i, level), np.inf, np.inf,
                                     0.0, min_time))
        elif state and guard is not None and guard.kind == "liftoff" and leg == guard.foot:
            monitors.append(_Monitor(leg, "force", "guard", force(i), f_arm, f_arm, 0.0, min_time))
        else:
            floor = 0.02 * weight if (not state and leg in edge.lift) else force_tol
            monitors.append(_Monitor(leg, "force", "broken", force(i), f_arm, f_arm, floor))
    for leg in domain.swing:
        if contact and guard.kind == "strike" and leg == guard.foot:
            monitors.append(_Monitor(leg, "height", "guard", height(leg), np.inf, np.inf, 0.0,
                                     min_time))
        elif state and guard is not None and guard.kind == "strike" and leg == guard.foot:
            monitors.append(_Monitor(leg, "height", "guard", height(leg), HEIGHT_ARM, HEIGHT_ARM,
                                     0.0, min_time))
        elif not state and leg in edge.strike:
            monitors.append(_Monitor(leg, "height", "broken", height(leg), HEIGHT_ARM, 2e-3, 2e-3))
        else:
            monitors.append(_Monitor(leg, "height", "broken", height(leg), HEIGHT_ARM, HEIGHT_ARM))

    for mon in monitors:
        mon.margin = EVENT_FORCE_MARGIN * weight if mon.kind == "force" else EVENT_HEIGHT_MARGIN

    def fall(s, x):
        return x[2] - fall_height
    fall.terminal, fall.direction, fall.margin = True, -1, EVENT_HEIGHT_MARGIN

    def stop_at(kind, s, reason, leg=None):
        return dict(status=kind, reason=reason, foot=leg, s=float(s))

    where = f"{domain.name} at t = "
    phys = {leg: mirror_feet((leg,))[0] if mirrored else leg for leg in LEGS}

    def broken(mon, s):
        what = ("swing foot {} touched down" if mon.kind == "height" else "stance foot {} unloaded")
        name = mon.leg + (f" (physical {phys[mon.leg]}, mirrored half cycle)" if mirrored else "")
        return stop_at("contact_sequence_broken",
                       s, f"contact sequence broken: {what.format(name)} in {where}{t_start + s:.4f} s",
                       mon.leg)

    t_end = duration if not state else max_time
    s, x = 0.0, np.asarray(x0, float)
    ss, xs = [np.zeros(1)], [x[None, :]]
    for mon in monitors:
        value = mon.value(s, x)
        mon.armed = mon.arm_time <= 0.0 or value > mon.arm
        if value <= -mon.slack:  # already through the ground / pulling on it at the start
            return ss[0], xs[0], (None if mon.role == "guard" else broken(mon, s))
    while True:
        seg_end = min([t_end] + [m.arm_time for m in monitors if not m.armed and m.arm_time > s])
        events, labels = [fall], [("fall", None)]
        for mon in monitors:
            events.append(mon.crossing())
            labels.append(("cross", mon))
            if not mon.armed:
                events.append(mon.arming())
                labels.append(("arm", mon))
        t_pts, x_pts, failed, fired = integrate(rhs, s, x, seg_end, events, method, rtol, atol,
                                                max_step, sample_dt)
        ss.append(t_pts), xs.append(x_pts)
        if len(t_pts):  # (none when the first step failed)
            s, x = float(t_pts[-1]), x_pts[-1]
        if failed is not None:
            return (np.concatenate(ss), np.concatenate(xs),
                    stop_at("integration_failed", s, f"integration failed in {domain.name}: {failed}"))
        if fired is not None:
            te, k = fired
            kind, mon = labels[k]
            out = np.concatenate(ss), np.concatenate(xs)
            if kind == "fall":
                return (*out, stop_at("fall", te, f"fall: body height below {fall_height:.3f} m in "
                                                  f"{where}{t_start + te:.4f} s"))
            if kind == "cross":
                return (*out, None) if mon.role == "guard" else (*out, broken(mon, te))
            mon.armed = True  # an arming event: on to the arming by time below (its time may be now)
        elif s >= t_end:
            out = np.concatenate(ss), np.concatenate(xs)
            if not state or contact:
                return (*out, None)
            return (*out, stop_at("guard_never_fired", s,
                                  f"guard of edge {edge.source}->{edge.target} never fired within "
                                  f"{max_time:.3f} s of {domain.name}"))
        # the guard is searched from min_time on: armed now; already through its level (a foot
        # that never left the ground, or a force that stayed about 0): it fires at once
        for mon in monitors:
            if not mon.armed and mon.arm_time <= s:
                mon.armed = True
                if mon.value(s, x) <= 0.0:
                    return (np.concatenate(ss), np.concatenate(xs), None)


def simulate(robot, cycle, controller, x0, steps=1, start_domain=0, t0=0.0, switching="state",
             durations=None, max_time_factor=3.0, fall_height=None, force_tol=1e-6, rtol=1e-8,
             atol=1e-9, method="DOP853", max_step=np.inf, sample_dt=SAMPLE_DT) -> Trajectory:
    """Simulate the closed-loop hybrid system for ``steps`` half cycles (see module doc).

    ``method``: DOP853 (default), RK45 or RK23 (explicit Runge-Kutta, see :func:`integrate`).
    The trajectory holds the solver's step points and, where a step is longer than
    ``sample_dt`` seconds, points of its dense output in between (for plots, animations and
    comparisons); ``sample_dt=None`` keeps the step points only (fewer evaluations of the
    closed loop, for runs of which only the section crossings are read)."""
    if sample_dt is not None and not sample_dt > 0:
        raise ValueError(f"sample_dt: expected a number of seconds > 0 or None, got {sample_dt}")
    if switching not in ("state", "time", "contact"):
        raise ValueError(f"switching: expected 'state', 'time' or 'contact', got '{switching}'")
    durations = controller.durations if durations is None else np.asarray(durations, float)
    if durations is None:
        raise ValueError("durations: the controller has none; pass durations=[...] (one per domain)")
    if len(durations) != len(cycle.domains):
        raise ValueError(f"durations: expected {len(cycle.domains)} values, got {len(durations)}")
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (robot.nx,):
        raise ValueError(f"x0: expected shape ({robot.nx},), got {x0.shape}")
    fall_height = 0.4 * robot.standing_height if fall_height is None else fall_height
    n = robot.nq
    ts, xs, us, lams, doms, halves, log = [], [], [], [], [], [], []
    t, x, v, half = t0, x0.copy(), start_domain, 0
    status, reason = "completed", ""
    relabels = cycle.relabels
    while half < steps:
        domain = cycle.domains[v]
        seen: dict[tuple[float, bytes], tuple] = {}  # _eval_key -> one closed-loop evaluation
        s_pts, x_pts, stop = _domain_run(robot, controller, cycle, v, x, t, durations[v], switching,
                                         max_time_factor * durations[v], rtol, atol, fall_height,
                                         force_tol, method, max_step, mirrored=relabels and half % 2 == 1,
                                         evaluations=seen, sample_dt=sample_dt)
        stance = list(domain.stance)
        for s, xi in zip(s_pts, x_pts):
            hit = seen.get(_eval_key(s, xi))
            qdd, lam, u = hit if hit is not None else controller.closed_loop(v, s, xi[:n], xi[n:])
            full = np.zeros(FOOT_ROWS)
            for i, leg in enumerate(stance):
                full[3 * LEGS.index(leg): 3 * LEGS.index(leg) + 3] = lam[3 * i: 3 * i + 3]
            ts.append(t + s)
            xs.append(xi)
            us.append(u)
            lams.append(full)
            doms.append(v)
            halves.append(half)
        x_end = x_pts[-1]
        t_end = t + s_pts[-1]
        if stop is not None:
            status, reason = stop["status"], stop["reason"]
            entry = {"t": t_end, "domain": domain.name, "event": status, "reason": reason}
            if stop.get("foot"):
                entry["foot"] = stop["foot"]
            log.append(entry)
            break
        edge = cycle.edge_from(domain.name)
        x, impulse = apply_edge(robot, cycle, edge, x_end)
        log.append({"t": t_end, "domain": domain.name, "event": edge.kind, "edge": f"{edge.source}->{edge.target}",
                    "strike": list(edge.strike), "lift": list(edge.lift), "relabel": edge.relabel,
                    "duration": float(s_pts[-1]), "impulse": impulse.tolist()})
        t = t_end
        v = cycle.index(edge.target)
        if edge.relabel or (not relabels and v == start_domain):
            half += 1
    return Trajectory(np.array(ts), np.array(xs), np.array(us), np.array(lams), np.array(doms),
                      np.array(halves), log, status, reason, robot.mirror,
                      x if status == "completed" else None)

"""Closed-loop simulation of the hybrid model: integrate each domain, detect events, apply maps.

``simulate(robot, cycle, controller, x0, steps=...)`` runs ``steps`` half cycles (each ends at
the relabeling edge; for a cycle without relabeling, whole cycles).  Each domain is integrated
with scipy's ``solve_ivp`` from local time s = 0 (the controllers' phase restarts at every
domain start, as in FROST's time-based outputs):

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

import numpy as np
from scipy.integrate import solve_ivp

from ..hybrid import apply_edge, edge_guard, mirror_feet
from ..model.robot import FOOT_ROWS, LEGS

HEIGHT_ARM = 1e-3  # [m] a foot is off the ground once it has been this high
FORCE_ARM = 1e-2  # [fraction of the weight] a foot is loaded once its normal force exceeded this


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
    mirror: object = None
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

    def crossing(self):
        off = self.floor if self.armed else self.slack

        def g(s, x):
            return self.value(s, x) + off
        g.terminal, g.direction = True, -1
        return g

    def arming(self):
        def g(s, x):
            return self.value(s, x) - self.arm
        g.terminal, g.direction = True, 1
        return g


CACHE_LIMIT = 20_000  # closed-loop evaluations kept per domain (a few thousand per half cycle)


def _eval_key(s, x):
    """Key of one closed-loop evaluation at (s, x) in a domain's evaluation cache."""
    return float(s), np.asarray(x, float).tobytes()


def _domain_run(robot, controller, cycle, v, x0, t_start, duration, switching, max_time, rtol, atol,
                fall_height, force_tol, method, max_step, mirrored=False, evaluations=None):
    """Integrate domain ``v`` from ``x0``; returns (s, X, stop) with ``stop`` None when the
    domain ended at its guard (or its duration), else a dict with status, reason, foot."""
    n = robot.nq
    domain = cycle.domains[v]
    edge = cycle.edge_from(domain.name)
    cache = {} if evaluations is None else evaluations

    def evaluate(s, x):
        # kept for the whole domain (bounded): the points the solver returns are stage points
        # (RK45 evaluates its last stage at the new step), so the closed-loop quantities of the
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
    state = switching == "state"
    monitors = []
    for i, leg in enumerate(domain.stance):
        if state and guard is not None and guard.kind == "liftoff" and leg == guard.foot:
            monitors.append(_Monitor(leg, "force", "guard", force(i), f_arm, f_arm, 0.0, min_time))
        else:
            floor = 0.02 * weight if (not state and leg in edge.lift) else force_tol
            monitors.append(_Monitor(leg, "force", "broken", force(i), f_arm, f_arm, floor))
    for leg in domain.swing:
        if state and guard is not None and guard.kind == "strike" and leg == guard.foot:
            monitors.append(_Monitor(leg, "height", "guard", height(leg), HEIGHT_ARM, HEIGHT_ARM,
                                     0.0, min_time))
        elif not state and leg in edge.strike:
            monitors.append(_Monitor(leg, "height", "broken", height(leg), HEIGHT_ARM, 2e-3, 2e-3))
        else:
            monitors.append(_Monitor(leg, "height", "broken", height(leg), HEIGHT_ARM, HEIGHT_ARM))

    def fall(s, x):
        return x[2] - fall_height
    fall.terminal, fall.direction = True, -1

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
        sol = solve_ivp(rhs, (s, seg_end), x, method=method, events=events, rtol=rtol, atol=atol,
                        max_step=max_step)
        ss.append(sol.t[1:]), xs.append(sol.y.T[1:])
        s, x = float(sol.t[-1]), sol.y[:, -1]
        if sol.status == -1:
            return (np.concatenate(ss), np.concatenate(xs),
                    stop_at("integration_failed", s, f"integration failed in {domain.name}: {sol.message}"))
        fired = [(te[0], k) for k, te in enumerate(sol.t_events) if len(te)]
        if fired:
            te, k = min(fired)
            kind, mon = labels[k]
            if kind == "arm":
                mon.armed = True
                continue
            out = np.concatenate(ss), np.concatenate(xs)
            if kind == "fall":
                return (*out, stop_at("fall", te, f"fall: body height below {fall_height:.3f} m in "
                                                  f"{where}{t_start + te:.4f} s"))
            if mon.role == "guard":
                return (*out, None)
            return (*out, broken(mon, te))
        if s >= t_end:
            out = np.concatenate(ss), np.concatenate(xs)
            if not state:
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
             atol=1e-9, method="RK45", max_step=np.inf) -> Trajectory:
    """Simulate the closed-loop hybrid system for ``steps`` half cycles (see module doc)."""
    if switching not in ("state", "time"):
        raise ValueError(f"switching: expected 'state' or 'time', got '{switching}'")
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
        seen = {}
        s_pts, x_pts, stop = _domain_run(robot, controller, cycle, v, x, t, durations[v], switching,
                                         max_time_factor * durations[v], rtol, atol, fall_height,
                                         force_tol, method, max_step, mirrored=relabels and half % 2 == 1,
                                         evaluations=seen)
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

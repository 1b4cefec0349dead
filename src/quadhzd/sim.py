"""Closed-loop simulation of the hybrid model: integrate each domain, detect events, apply maps.

``simulate(robot, cycle, controller, x0, steps=...)`` runs ``steps`` half cycles (each ends at
the relabeling edge; for a cycle without relabeling, whole cycles).  Each domain is integrated
with scipy's ``solve_ivp`` from local time s = 0 (the controllers' phase restarts at every
domain start, as in FROST's time-based outputs):

* ``switching="state"`` — the domain ends at its edge's guard: the striking foot's height
  reaching 0 moving down (impact), or the lifting foot's normal force reaching 0 (pure lift-off;
  at the latest at the designed duration, when the time-based controller lifts the foot).
* ``switching="time"`` — every domain lasts its nominal duration (the paper's experiment).

The run stops early, with ``status`` and a one-line ``reason``, on a fall (body height below
``fall_height``), a negative normal force on a stance foot that is not lifting, a swing foot
going through the ground, or a guard that does not fire within ``max_time_factor`` times the
nominal duration.

States are stored in the cycle's (relabeled) coordinates; ``Trajectory.physical()`` undoes the
relabeling of every other half cycle.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from .hybrid import apply_edge
from .robot import LEGS


@dataclass
class Trajectory:
    t: np.ndarray
    x: np.ndarray  # (K, 2 nq) in the cycle's labels
    u: np.ndarray  # (K, 12)
    lam: np.ndarray  # (K, 12) stance forces, foot-major, zeros for swing feet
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

    def physical(self) -> "Trajectory":
        """The same run in physical labels (odd half cycles mirrored back)."""
        if self.mirror is None:
            return self
        x, u, lam = self.x.copy(), self.u.copy(), self.lam.copy()
        odd = self.half_cycle % 2 == 1
        x[odd], u[odd], lam[odd] = self.mirror.x(x[odd]), self.mirror.u(u[odd]), self.mirror.forces(lam[odd])
        return Trajectory(self.t, x, u, lam, self.domain, self.half_cycle, self.events, self.status,
                          self.reason, None, None)


class _Stop(Exception):
    pass


def _domain_run(robot, controller, cycle, v, x0, t_start, duration, switching, max_time, rtol, atol,
                fall_height, force_tol, method, max_step, liftoff="first"):
    n = robot.nq
    domain = cycle.domains[v]
    edge = cycle.edge_from(domain.name)
    cache = {}

    def evaluate(s, x):
        key = (s, x.tobytes())
        if key not in cache:
            if len(cache) > 64:
                cache.clear()
            cache[key] = controller.closed_loop(v, s, x[:n], x[n:])
        return cache[key]

    def rhs(s, x):
        qdd, _, _ = evaluate(s, x)
        return np.concatenate([x[n:], qdd])

    stance = list(domain.stance)
    swing = [f for f in LEGS if f not in stance]
    events, labels = [], []

    def foot_z(x, leg):
        return robot.foot_positions(x[:n])[LEGS.index(leg), 2]

    if switching == "state" and edge.strike:
        leg = edge.strike[0]

        def guard(s, x, leg=leg):
            return foot_z(x, leg) if s > 0.05 * duration else 1.0
        guard.terminal, guard.direction = True, -1
        events.append(guard)
        labels.append(("guard", leg))
    elif switching == "state" and edge.lift:
        leg = edge.lift[0]
        i = stance.index(leg)

        def guard(s, x, i=i):
            # "force": the foot leaves when its normal force reaches 0; "first": that, or at the
            # latest when the time-based controller commands it (the designed duration)
            if s <= 0.05 * duration:
                return 1.0
            force = evaluate(s, x)[1][3 * i + 2]
            return force if liftoff == "force" else min(force, duration - s)
        guard.terminal, guard.direction = True, -1
        events.append(guard)
        labels.append(("guard", leg))
    lifting = set(edge.lift)
    weight = robot.mass * 9.81
    for i, leg in enumerate(stance):
        if leg in lifting and switching == "state":
            continue
        # a foot designed to unload at the end of the domain may dip slightly below zero before a
        # time-triggered switch; other stance feet get the strict tolerance
        tol = 0.02 * weight if leg in lifting else force_tol

        def neg_force(s, x, i=i, tol=tol):
            return evaluate(s, x)[1][3 * i + 2] + tol
        neg_force.terminal, neg_force.direction = True, -1
        events.append(neg_force)
        labels.append(("negative_force", leg))
    for leg in swing:
        if switching == "state" and leg in edge.strike:
            continue

        def through(s, x, leg=leg):
            return foot_z(x, leg) + 2e-3
        through.terminal, through.direction = True, -1
        events.append(through)
        labels.append(("through_ground", leg))

    def fall(s, x):
        return x[2] - fall_height
    fall.terminal, fall.direction = True, -1
    events.append(fall)
    labels.append(("fall", None))

    t_end = duration if switching == "time" else max_time
    sol = solve_ivp(rhs, (0.0, t_end), x0, method=method, events=events, rtol=rtol, atol=atol,
                    max_step=max_step)
    if sol.status == -1:
        return sol, ("integration_failed", f"integration failed in {domain.name}: {sol.message}")
    for k, te in enumerate(sol.t_events):
        if len(te):
            kind, leg = labels[k]
            if kind == "guard":
                return sol, None
            s = te[0]
            msg = {
                "negative_force": f"negative normal force on stance foot {leg} in {domain.name} at t = {t_start + s:.4f} s",
                "through_ground": f"swing foot {leg} went through the ground in {domain.name} at t = {t_start + s:.4f} s",
                "fall": f"fall: body height below {fall_height:.3f} m in {domain.name} at t = {t_start + s:.4f} s",
            }[kind]
            return sol, (kind, msg)
    if switching == "time":
        return sol, None
    return sol, ("guard_never_fired",
                 f"guard of edge {edge.source}->{edge.target} never fired within {max_time:.3f} s of {domain.name}")


def simulate(robot, cycle, controller, x0, steps=1, start_domain=0, t0=0.0, switching="state",
             durations=None, max_time_factor=3.0, fall_height=None, force_tol=1e-6, rtol=1e-8,
             atol=1e-9, method="RK45", max_step=np.inf, liftoff="first") -> Trajectory:
    """Simulate the closed-loop hybrid system for ``steps`` half cycles (see module doc)."""
    if switching not in ("state", "time"):
        raise ValueError(f"switching: expected 'state' or 'time', got '{switching}'")
    if liftoff not in ("first", "force"):
        raise ValueError(f"liftoff: expected 'first' or 'force', got '{liftoff}'")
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
        sol, stop = _domain_run(robot, controller, cycle, v, x, t, durations[v], switching,
                                max_time_factor * durations[v], rtol, atol, fall_height, force_tol,
                                method, max_step, liftoff)
        s_pts, x_pts = sol.t, sol.y.T
        stance = list(domain.stance)
        for s, xi in zip(s_pts, x_pts):
            qdd, lam, u = controller.closed_loop(v, s, xi[:n], xi[n:])
            full = np.zeros(12)
            for i, leg in enumerate(stance):
                full[3 * LEGS.index(leg): 3 * LEGS.index(leg) + 3] = lam[3 * i: 3 * i + 3]
            ts.append(t + s)
            xs.append(xi)
            us.append(u)
            lams.append(full)
            doms.append(v)
            halves.append(half)
        x_end = sol.y[:, -1]
        t_end = t + sol.t[-1]
        if stop is not None:
            status, reason = stop
            log.append({"t": t_end, "domain": domain.name, "event": status, "reason": reason})
            break
        edge = cycle.edge_from(domain.name)
        x, impulse = apply_edge(robot, cycle, edge, x_end)
        log.append({"t": t_end, "domain": domain.name, "event": edge.kind, "edge": f"{edge.source}->{edge.target}",
                    "strike": list(edge.strike), "lift": list(edge.lift), "relabel": edge.relabel,
                    "duration": float(sol.t[-1]), "impulse": impulse.tolist()})
        t = t_end
        v = cycle.index(edge.target)
        if edge.relabel or (not relabels and v == start_domain):
            half += 1
    return Trajectory(np.array(ts), np.array(xs), np.array(us), np.array(lams), np.array(doms),
                      np.array(halves), log, status, reason, robot.mirror,
                      x if status == "completed" else None)

"""Built-in initial guesses, so that no gait needs a user-supplied one.

* ``"stand"`` — every point at the nominal standing pose, the body moving forward at the target
  speed, the weight shared by the stance feet, torques by least squares.
* ``"sketch"`` (default) — a kinematic footfall sketch: the body moves at the target speed at the
  nominal height (with flight domains: ballistic in flight, :func:`body_height_offset`); each
  stance foot is planted under its hip at mid-stance; each swing foot
  travels to its next footfall on a smooth arc of the clearance height; joint angles by leg
  inverse kinematics; velocities and accelerations by central differences; contact forces and
  torques by least squares on the dynamics.
"""

from __future__ import annotations

import numpy as np

from ..hybrid import foot_intervals
from ..model.robot import LEGS


def foot_targets(robot, cycle, durations, speed, clearance, t):
    """World positions (4, 3) of the feet at time t of the sketch (and the stance set)."""
    ivs, _ = foot_intervals(cycle, durations, stance=True)
    pos = np.zeros((4, 3))
    offsets = robot.foot_positions(robot.q_nominal) - robot.q_nominal[:3]
    for i, leg in enumerate(LEGS):
        lst = ivs[leg]
        if not lst:
            pos[i] = offsets[i] + [speed * t, 0, robot.q_nominal[2]]
            pos[i, 2] = clearance
            continue
        base = offsets[i] + [0.0, 0.0, robot.q_nominal[2]]

        def planted(iv, base=base):
            mid = 0.5 * (iv[0] + iv[1])
            return base + [speed * mid, 0.0, 0.0]

        inside = [iv for iv in lst if iv[0] - 1e-12 <= t <= iv[1] + 1e-12]
        if inside:
            pos[i] = planted(inside[0])
            pos[i, 2] = 0.0
            continue
        before = max((iv for iv in lst if iv[1] < t), key=lambda iv: iv[1])
        after = min((iv for iv in lst if iv[0] > t), key=lambda iv: iv[0])
        sigma = (t - before[1]) / (after[0] - before[1])
        smooth = sigma - np.sin(2 * np.pi * sigma) / (2 * np.pi)  # zero velocity at both ends
        p0, p1 = planted(before), planted(after)
        pos[i] = p0 + (p1 - p0) * smooth
        pos[i, 2] = 16.0 * clearance * sigma**2 * (1 - sigma) ** 2
    return pos


def body_height_offset(cycle, durations, t, gravity=9.81):
    """Vertical offset [m] of the body from the nominal height at time t of the sketch.

    Ballistic (acceleration -g) in the domains with no stance feet (flight), a constant upward
    acceleration in the others that gives the fall back (the support carries the weight on
    average), periodic over the half cycle with zero mean.  Identically 0 for a cycle without
    flight domains, whose sketch keeps the body at the nominal height.
    """
    durations = np.asarray(durations, float)
    flight = np.array([not d.stance for d in cycle.domains])
    t_flight, period = float(durations[flight].sum()), float(durations.sum())
    if t_flight <= 0.0 or t_flight >= period:
        return 0.0
    acc = np.where(flight, -gravity, gravity * t_flight / (period - t_flight))
    # z(t) = z0 + v0 t + A(t), A the double integral of acc from 0: per domain A_i, A'_i at its start
    starts = np.concatenate([[0.0], np.cumsum(durations)])
    a_pos, a_vel = np.zeros(len(durations) + 1), np.zeros(len(durations) + 1)
    mean = 0.0  # the mean of A over the half cycle (Simpson's rule: exact on each quadratic piece)
    for i, (h, a) in enumerate(zip(durations, acc)):
        mid = a_pos[i] + a_vel[i] * h / 2 + a * h**2 / 8
        a_pos[i + 1] = a_pos[i] + a_vel[i] * h + a * h**2 / 2
        a_vel[i + 1] = a_vel[i] + a * h
        mean += h / 6 * (a_pos[i] + 4 * mid + a_pos[i + 1]) / period
    v0 = -a_pos[-1] / period  # periodic: z(period) = z(0)
    z0 = -(mean + v0 * period / 2)  # zero mean
    tm = float(t) % period
    i = min(int(np.searchsorted(starts, tm, side="right")) - 1, len(durations) - 1)
    s = tm - starts[i]
    return float(z0 + v0 * tm + a_pos[i] + a_vel[i] * s + acc[i] * s**2 / 2)


def sketch_configuration(robot, cycle, durations, speed, clearance, t, q_guess=None):
    q = robot.q_nominal.copy() if q_guess is None else np.array(q_guess, float)
    q[:6] = robot.q_nominal[:6]
    q[0] = speed * t
    q[2] += body_height_offset(cycle, durations, t)
    targets = foot_targets(robot, cycle, durations, speed, clearance, t)
    for i, leg in enumerate(LEGS):
        q = robot.leg_ik(q, leg, targets[i])
    return q


def least_squares_inputs(robot, domain, q, dq, ddq):
    """Torques of the active motors and stance forces that best explain (q, dq, ddq)."""
    legs = list(domain.stance)
    mask = domain.motor_mask()
    tau = robot.functions["inverse_dynamics"](q, dq, ddq)
    tau = np.array(tau, dtype=float).ravel()
    j = robot.foot_jacobians(q, legs)
    bv = robot.B[:, mask]
    a = np.hstack([bv, j.T])
    k = len(legs)
    # weight the forces lightly so the weight is carried by them, not by torques
    sol = np.linalg.lstsq(a, tau, rcond=None)[0]
    u = np.zeros(robot.nu)
    u[mask] = sol[: mask.sum()]
    lam = sol[mask.sum():]
    if k:
        lam = lam.reshape(k, 3)
        lam[:, 2] = np.maximum(lam[:, 2], 1.0)
        lam = lam.ravel()
    return u, lam


def seed_trajectory(robot, cycle, durations, speed, clearance, taus_per_domain, kind="sketch"):
    """Initial guess per domain: dict with arrays q, dq, ddq (P, nq), u (P, 12), lam (P, 3k)."""
    if kind not in ("sketch", "stand"):
        raise ValueError(f"seed: unknown seed '{kind}' (expected 'sketch' or 'stand')")
    durations = np.asarray(durations, float)
    t0s = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
    out = []
    q_prev = robot.q_nominal.copy()
    delta = 1e-3
    for v, domain in enumerate(cycle.domains):
        times = t0s[v] + np.asarray(taus_per_domain[v]) * durations[v]
        qs, dqs, ddqs, us, lams = [], [], [], [], []
        for t in times:
            if kind == "stand":
                q = robot.q_nominal.copy()
                q[0] = speed * t
                dq = np.zeros(robot.nq)
                dq[0] = speed
                ddq = np.zeros(robot.nq)
            else:
                q = sketch_configuration(robot, cycle, durations, speed, clearance, t, q_prev)
                qp = sketch_configuration(robot, cycle, durations, speed, clearance, t + delta, q)
                qm = sketch_configuration(robot, cycle, durations, speed, clearance, t - delta, q)
                dq = (qp - qm) / (2 * delta)
                ddq = (qp - 2 * q + qm) / delta**2
                q_prev = q
            u, lam = least_squares_inputs(robot, domain, q, dq, ddq)
            qs.append(q)
            dqs.append(dq)
            ddqs.append(ddq)
            us.append(u)
            lams.append(lam)
        out.append({"q": np.array(qs), "dq": np.array(dqs), "ddq": np.array(ddqs), "u": np.array(us),
                    "lam": np.array(lams).reshape(len(times), -1), "t": times})
    return out

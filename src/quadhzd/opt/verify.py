"""Independent re-check of a gait with Pinocchio's numeric algorithms (not our CasADi code).

``check_gait`` evaluates, row by row, the constrained dynamics D qdd + H = B_v u + J^T lam and
J qdd + Jdot dq = 0 (``pin.crba``, ``pin.nonLinearEffects``, frame Jacobians and classical
accelerations), the stance-foot heights and velocities, the friction pyramid, the unilateral
condition and the torque bound, the impact map at every strike edge (plastic impact solved
with Pinocchio's matrices), and the periodicity through the relabeling.
"""

from __future__ import annotations

import numpy as np

from ..hybrid import actuation_matrix, edge_guard
from ..model.contact import ContactModel
from ..model.robot import LEGS


def check_gait(robot, gait, cycle=None) -> dict:
    """Max residuals of a :class:`~quadhzd.io.gaitfile.Gait` (N m, N, m, m/s, ...)."""
    cycle = cycle or gait.cycle
    mu = gait.solve.mu / np.sqrt(2.0)
    limit = gait.solve.effort_limits(gait.layout.nu, 50.0)
    res = {"dynamics": 0.0, "contact_acc": 0.0, "stance_height": 0.0, "stance_velocity": 0.0,
           "friction": 0.0, "unilateral": 0.0, "torque": 0.0, "swing_height": 0.0}
    for k in range(len(gait.t)):
        v = int(gait.domain[k])
        domain = cycle.domains[v]
        q, dq, ddq, u = gait.q[k], gait.dq[k], gait.ddq[k], gait.u[k]
        legs = list(domain.stance)
        lam = (np.concatenate([gait.lam[k, 3 * LEGS.index(f):3 * LEGS.index(f) + 3] for f in legs])
               if legs else np.zeros(0))
        d, h = robot.mass_matrix(q), robot.bias(q, dq)
        j = robot.foot_jacobians(q, legs)
        lhs = d @ ddq + h - actuation_matrix(robot, domain) @ u - j.T @ lam
        res["dynamics"] = max(res["dynamics"], np.abs(lhs).max())
        if legs:
            res["contact_acc"] = max(res["contact_acc"], np.abs(j @ ddq + robot.foot_drift(q, dq, legs)).max())
            feet = robot.foot_positions(q)
            z = feet[[LEGS.index(f) for f in legs], 2]
            res["stance_height"] = max(res["stance_height"], np.abs(z).max())
            res["stance_velocity"] = max(res["stance_velocity"], np.abs(j @ dq).max())
            lam3 = lam.reshape(-1, 3)
            fr = np.maximum(np.abs(lam3[:, :2]) - mu * lam3[:, 2:3], 0.0)
            res["friction"] = max(res["friction"], fr.max())
            res["unilateral"] = max(res["unilateral"], max(0.0, -lam3[:, 2].min()))
        swing = [LEGS.index(f) for f in domain.swing]
        if swing:
            res["swing_height"] = max(res["swing_height"], max(0.0, -robot.foot_positions(q)[swing, 2].min()))
        res["torque"] = max(res["torque"], max(0.0, (np.abs(u) - limit).max()))
    # edges: impact map and periodicity
    res["impact"] = 0.0
    for v, domain in enumerate(cycle.domains):
        edge = cycle.edge_from(domain.name)
        rows = np.flatnonzero(gait.domain == v)
        last = rows[-1]
        w = cycle.index(edge.target)
        first = np.flatnonzero(gait.domain == w)[0]
        q, dq = gait.q[last], gait.dq[last]
        if edge.strike:
            dq_plus, _ = robot.impact(q, dq, cycle.physical_target(edge).stance)
        else:
            dq_plus = dq
        x_plus = np.concatenate([q, dq_plus])
        if edge.relabel:
            x_plus = robot.mirror.x(x_plus)
            x_plus[0] -= gait.q[last, 0] - gait.q[0, 0]  # the forward step
        err = np.abs(x_plus - np.concatenate([gait.q[first], gait.dq[first]]))
        key = "periodic" if edge.relabel else "impact"
        res[key] = max(res.get(key, 0.0), err.max())
    return res


def guard_transversality(robot, gait, cycle=None) -> list:
    """How transversally the designed orbit crosses each guard, with Pinocchio's numerics.

    Per edge, the guard of :func:`quadhzd.hybrid.edge_guard`: for a strike, the striking foot's
    vertical velocity at the end of the domain (frame Jacobian times dq, m/s, must be < 0); for
    a lift-off, the lifting foot's normal force there (from the constrained dynamics with the
    stored q, dq, u, not the NLP's force variables) and its time derivative by the one-sided
    three-point difference on the last samples (N/s, must be < 0).  Returns
    ``[{"edge", "kind", "foot", "value", "rate"}]`` (``value``: height or force at the event).
    """
    cycle = cycle or gait.cycle
    out = []
    for v, domain in enumerate(cycle.domains):
        edge = cycle.edge_from(domain.name)
        if not (edge.strike or edge.lift):
            continue
        guard = edge_guard(edge)
        rows = np.flatnonzero(gait.domain == v)
        last = rows[-1]
        entry: dict[str, str | float] = {"edge": f"{edge.source}->{edge.target}", "kind": guard.kind,
                                         "foot": guard.foot}
        if guard.kind == "strike":
            q, dq = gait.q[last], gait.dq[last]
            entry["value"] = float(robot.foot_positions(q)[LEGS.index(guard.foot), 2])
            entry["rate"] = float((robot.foot_jacobians(q, [guard.foot]) @ dq)[2])
        else:
            i = list(domain.stance).index(guard.foot)
            ks = rows[-3:]
            model = ContactModel.of(robot, domain)
            data = model.create_data()
            f = np.array([model.forward(model.calc(data, gait.q[k], gait.dq[k]), gait.u[k])[1][3 * i + 2]
                          for k in ks])
            t0, t1, t2 = gait.t[ks]
            # derivative at t2 of the quadratic through the three samples
            d = (f[0] * (t2 - t1) / ((t0 - t1) * (t0 - t2)) + f[1] * (t2 - t0) / ((t1 - t0) * (t1 - t2))
                 + f[2] * (2 * t2 - t0 - t1) / ((t2 - t0) * (t2 - t1)))
            entry["value"], entry["rate"] = float(f[2]), float(d)
        out.append(entry)
    return out

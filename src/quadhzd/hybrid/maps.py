"""The continuous and discrete maps of a domain and an edge on a robot: constrained dynamics
(eq. 2-3), the plastic impact (eq. 6) and the reset of an edge, through the one contact model
(:mod:`quadhzd.model.contact`).

Constrained dynamics (eq. 2-3): with the stance-foot Jacobian J_v (3 rows per stance foot),
``D qdd + H = B_v u + J_v^T lam`` and ``J_v qdd + Jdot_v dq = 0``; the KKT system gives qdd and
lam, so ``xdot = f_v(x) + g_v(x) u``."""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..model.contact import ContactModel, casadi_forward


def actuation_matrix(robot, domain) -> np.ndarray:
    """B_v (nq x 12): columns of motors that are off are zero."""
    return robot.B * domain.motor_mask()[None, :]


def constrained_dynamics(robot, domain, q, dq, u):
    """Numeric KKT solve (eq. 2): returns (qdd, lam) with lam stacked per stance foot (world).

    One-off form of :meth:`quadhzd.model.contact.ContactModel.forward`; a loop over states of one
    domain keeps a model and its data instead."""
    model = ContactModel.of(robot, domain)
    return model.forward(model.calc(model.create_data(), q, dq), u)


def control_affine(robot, domain, q, dq):
    """(f_v, g_v) with xdot = f_v(x) + g_v(x) u (eq. 3), numerically (one LU for both)."""
    model = ContactModel.of(robot, domain)
    return model.control_affine(model.calc(model.create_data(), q, dq))


def dynamics_function(robot, domain) -> ca.Function:
    """CasADi Function ``f_<domain>(q, dq, u) -> (qdd, lam)`` solving the KKT system (MX);
    :func:`quadhzd.model.contact.casadi_forward`."""
    return casadi_forward(robot, domain)


def impact_map(robot, q, dq_minus, stance_after):
    """Plastic impact onto the feet ``stance_after`` (eq. 6): (dq+, impulse)."""
    return robot.impact(q, dq_minus, list(stance_after))


def apply_edge(robot, cycle, edge, x):
    """The reset map of an edge on x = (q, dq): identity, impact, then relabeling if asked.

    Returns (x+, impulse) with impulse stacked per foot of the physical target domain.
    """
    n = robot.nq
    q, dq = x[:n].copy(), x[n:].copy()
    impulse = np.zeros(0)
    phys = cycle.physical_target(edge)
    if edge.strike:
        dq, impulse = impact_map(robot, q, dq, phys.stance)
    out = np.concatenate([q, dq])
    if edge.relabel:
        out = robot.mirror.x(out)
    return out, impulse

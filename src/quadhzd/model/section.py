"""The Poincare section's symmetry reduction, shared by the simulator's runs and the stability
layer: a gait's state is compared after translating it to x = y = 0 and rotating it about world
z to yaw = 0 (:func:`normalize_state`); the reduced coordinates drop x, y and yaw
(:func:`keep`).  Model layer: imports nothing from quadhzd.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

IX, IY, IZ, IYAW = 0, 1, 2, 3
DROPPED = (IX, IY, IYAW)  # q indices removed by the symmetry reduction


def keep(nq, vertical=False):
    """Indices of the reduced state among the 2 nq state coordinates; ``vertical``: the base
    height dropped as well (a map whose every domain ends by time, where moving the whole robot
    vertically is a symmetry too)."""
    dropped = DROPPED + ((IZ,) if vertical else ())
    return np.array([i for i in range(2 * nq) if i not in dropped])


def _normalizer(nq):
    x = ca.SX.sym("x", 2 * nq)
    y = ca.SX(x)
    psi = x[IYAW]
    c, s = ca.cos(psi), ca.sin(psi)
    y[IX], y[IY], y[IYAW] = 0, 0, 0
    vx, vy = x[nq + IX], x[nq + IY]
    y[nq + IX] = c * vx + s * vy
    y[nq + IY] = -s * vx + c * vy
    return ca.Function("normalize", [x], [y, ca.jacobian(y, x)])


_NORM = {}


def normalize_state(x):
    """``N(x)``: translate to x = y = 0 and rotate about world z to yaw = 0."""
    x = np.asarray(x, float).reshape(-1)
    nq = x.size // 2
    if nq not in _NORM:
        _NORM[nq] = _normalizer(nq)
    return np.asarray(_NORM[nq](x)[0]).reshape(-1)


def normalize_jacobian(x):
    """dN/dx at ``x`` (2 nq x 2 nq)."""
    x = np.asarray(x, float).reshape(-1)
    nq = x.size // 2
    if nq not in _NORM:
        _NORM[nq] = _normalizer(nq)
    return np.asarray(_NORM[nq](x)[1])

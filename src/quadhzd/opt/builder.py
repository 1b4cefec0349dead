"""The NLP builder: decision variables and constraint blocks with names, bounds, initial values
and scales, collected in order (the order is the NLP's: changing it changes the iterates)."""

from __future__ import annotations

import casadi as ca
import numpy as np


def _full(value, rows, cols):
    """``value`` (scalar, per-row vector or matrix) as a column-major vector of rows x cols."""
    value = np.asarray(value, float)
    if value.ndim == 1 and value.size == rows:
        value = value[:, None]
    return np.broadcast_to(value, (rows, cols)).ravel(order="F")


class Builder:
    """Collects variables and constraints with names, bounds, initial values and scales."""

    def __init__(self):
        self.syms, self.x0, self.lbx, self.ubx, self.scale = [], [], [], [], []
        self.xblocks = []  # (name, start, stop)
        self.g, self.lbg, self.ubg, self.gblocks = [], [], [], []
        self.raw = {}  # name -> (raw symbol reshaped, positions in x), both (rows, cols)
        self.points = []  # PointBlock rows of g (their derivatives are assembled per point)
        self.nx = 0
        self.ng = 0

    def var(self, name, shape, lb, ub, init, scale=1.0):
        rows, cols = shape
        n = rows * cols
        sym = ca.MX.sym(name, n)

        def full(value):
            return _full(value, rows, cols)

        sc = full(scale)
        self.syms.append(sym)
        self.x0.append(full(init) / sc)
        self.lbx.append(full(lb) / sc)
        self.ubx.append(full(ub) / sc)
        self.scale.append(sc)
        self.xblocks.append((name, self.nx, self.nx + n))
        self.raw[name] = (ca.reshape(sym, rows, cols),
                          (self.nx + np.arange(n)).reshape((rows, cols), order="F"))
        self.nx += n
        return ca.reshape(sym * ca.DM(sc), rows, cols)

    def index(self, name):
        """Positions in x of the variable ``name`` (column-major, as :meth:`var` stores it)."""
        return self.raw[name][1].ravel(order="F")

    def pack(self, values):
        """A scaled initial point: the builder's, with the variables named in ``values``
        (name -> unscaled value, broadcast as :meth:`var` broadcasts ``init``) replaced."""
        x0 = np.concatenate(self.x0)
        scale = np.concatenate(self.scale)
        for name, value in values.items():
            idx = self.index(name)
            rows, cols = self.raw[name][1].shape
            x0[idx] = _full(value, rows, cols) / scale[idx]
        return x0

    def point_con(self, block, value, lb=0.0, ub=0.0):
        """Rows given by a :class:`PointBlock`; ``value`` is its expression (vec of nr x P)."""
        nr, P = block.fun.size1_out(0), block.n_points
        block.rows = self.ng + np.arange(nr * P).reshape((P, nr)).T
        self.points.append(block)
        self._add(block.name, ca.vec(value), lb, ub)

    def con(self, name, expr, lb=0.0, ub=0.0):
        self._add(name, ca.vec(expr), lb, ub)

    def _add(self, name, expr, lb, ub):
        n = expr.shape[0]
        if n == 0:
            return
        self.g.append(expr)
        self.lbg.append(np.broadcast_to(np.asarray(lb, float), (n,)).copy())
        self.ubg.append(np.broadcast_to(np.asarray(ub, float), (n,)).copy())
        self.gblocks.append((name, self.ng, self.ng + n))
        self.ng += n

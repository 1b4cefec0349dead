"""Rigid-contact dynamics of one domain, with a model/data split (as Crocoddyl's).

In a domain with the stance feet ``c`` (3 rows per foot, world frame) and the actuation
``B_v`` (the robot's ``B`` with the columns of the motors that are off zeroed), every solver of
the package solves one of three linear systems with the same block ``[[D, -J^T], [J, 0]]``:

* forward dynamics (eq. 2)::

      [[D, -J^T], [J, 0]] [qdd; lam] = [B_v u - h; -Jdot dq]

* plastic impact (eq. 6), or an impulse ``iota`` with the stance feet held (a push)::

      [[D, -J^T], [J, 0]] [dq+; Lambda] = [D dq- + iota; 0]

* the input-output linearizing law (:class:`quadhzd.sim.control.IOController`), bordered by the
  output rows ``H qdd = acc`` and the active motor columns ``B_a`` (``u_a`` unknown)::

      [[D, -J^T, -B_a], [J, 0, 0], [H, 0, 0]] [qdd; lam; u_a] = [-h; -Jdot dq; acc]

  (exact; least squares when the matrix is singular, as the controller always did).  Two
  variants for a controller on a real (or simulated) robot: :meth:`ContactModel.io_least_squares`
  (dynamics and contact exact, outputs in the least-squares sense) and
  :meth:`ContactModel.io_qp` (the outputs as a QP under friction cones and torque limits).

:class:`ContactModel` holds what depends on the (robot, domain) only: stance feet, motor mask,
``B_v``, ``B_a`` and the sizes.  :class:`ContactData` (``model.create_data()``) holds what
depends on the state: ``D, h, J, Jdot dq`` and the LU factorizations, computed once per state
and reused by every solve at it (``control_affine`` solves twice with one LU; the Poincare field
solves its Jacobian with the LU of the io solve).  ``model.calc(data, q, dq)`` fills the data
from the robot (Pinocchio); ``model.set(data, D, h, J, drift)`` from outside (another engine's
quantities, e.g. MuJoCo's), so that every controller uses the same solves.

The factorizations are LAPACK ``getrf``/``getrs`` (the ones behind ``scipy.linalg.lu_factor``
and ``lu_solve``; ``data.kkt_lu`` and ``data.io_lu`` are ``(lu, piv)`` pairs that
``scipy.linalg.lu_solve`` accepts).

Symbolic twins (CasADi MX, Pinocchio's CasADi functions of :attr:`quadhzd.model.robot.Robot.functions`):
:func:`casadi_terms`, :func:`casadi_forward` (the Function behind
:func:`quadhzd.hybrid.dynamics_function`), :func:`casadi_impulse` and :func:`casadi_io`
(expressions for :mod:`quadhzd.stability.poincare`).

Import layer: this is a model-layer module, next to :mod:`quadhzd.model.robot`.  It imports only
numpy, scipy, casadi and :mod:`quadhzd.model.robot` (for ``LEGS``); :mod:`quadhzd.hybrid`,
:mod:`quadhzd.sim.control`, :mod:`quadhzd.sim.runs`, :mod:`quadhzd.opt` and :mod:`quadhzd.stability`
import it, never the reverse (``Robot.impact`` reaches it through a local import).  A domain
is used by duck typing (``.stance``, ``.motor_mask()``), so it needs nothing of
:mod:`quadhzd.hybrid`.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from .idents import casadi_name
from .robot import LEGS

__all__ = [
    "ContactData",
    "ContactModel",
    "casadi_forward",
    "casadi_impulse",
    "casadi_io",
    "casadi_terms",
    "stance_rows",
]


@functools.lru_cache(maxsize=1)
def _lapack():
    """LAPACK's (dgetrf, dgetrs), imported on first use: importing scipy.linalg is 0.2-0.3 s,
    which commands that never factor a matrix here (info, export, plots) need not pay."""
    from scipy.linalg import lapack

    return lapack.dgetrf, lapack.dgetrs


IO_QP_REGULARIZATION = 1e-6  # weight of |lam|^2 and |u_a|^2 against |H qdd - acc|^2 (io_qp)


def stance_rows(stance) -> np.ndarray:
    """Row indices of the stance feet in the stacked 12-row foot quantities."""
    return np.array([3 * LEGS.index(f) + k for f in stance for k in range(3)], dtype=int)


def _factor(a):
    """(lu, piv) of ``a`` by LAPACK getrf, or None when ``a`` is exactly singular (a zero pivot,
    the condition under which ``numpy.linalg.solve`` raises)."""
    lu, piv, info = _lapack()[0](a)
    if info < 0:  # pragma: no cover - an argument error, never for a finite square matrix
        raise ValueError(f"getrf: illegal argument {-info}")
    return None if info > 0 else (lu, piv)


def _solve(lu_piv, rhs):
    x, info = _lapack()[1](lu_piv[0], lu_piv[1], rhs)
    if info != 0:  # pragma: no cover
        raise ValueError(f"getrs: illegal argument {-info}")
    return x


class ContactData:
    """The state-dependent part of a :class:`ContactModel` (see module docstring).

    ``q``, ``dq`` (None when filled by :meth:`ContactModel.set`), ``D`` (nq x nq), ``h`` (nq,),
    ``J`` (k x nq), ``drift`` (k,: ``Jdot dq``), ``Bv``, ``Ba`` (the model's), ``kkt_lu`` (LU of
    ``[[D, -J^T], [J, 0]]``, made on the first solve that needs it), ``io_K``/``io_lu`` (the
    bordered matrix of the last :meth:`ContactModel.io` and its LU, None if singular).
    Arrays are replaced, never written in place, so a result handed out stays valid after the
    data is refilled.
    """

    __slots__ = ("model", "q", "dq", "D", "h", "J", "drift", "Bv", "Ba", "kkt_lu", "io_K", "io_lu")

    def __init__(self, model):
        self.model = model
        self.Bv, self.Ba = model.Bv, model.Ba
        self.q = self.dq = self.D = self.h = self.J = self.drift = None
        self.kkt_lu = self.io_K = self.io_lu = None

    def _reset(self):
        self.kkt_lu = self.io_K = self.io_lu = None


class ContactModel:
    """Contact dynamics of one (robot, domain): stance feet, actuation and the solves.

    ``stance``: the feet on the ground, in the order the forces are stacked (3 per foot,
    world frame); ``motors``: 12 booleans in actuated-joint order (None: all motors on).
    ``ContactModel.of(robot, domain)`` takes both from a :class:`quadhzd.hybrid.Domain`.
    """

    def __init__(self, robot, stance, motors=None):
        stance = tuple(stance)
        for leg in stance:
            if leg not in LEGS:
                raise ValueError(f"legs: unknown foot '{leg}' (expected one of {', '.join(LEGS)})")
        self.robot, self.stance = robot, stance
        nu = robot.B.shape[1]
        mask = np.ones(nu, dtype=bool) if motors is None else np.asarray(motors, dtype=bool)
        if mask.shape != (nu,):
            raise ValueError(f"motors: expected {nu} booleans, got shape {mask.shape}")
        self.mask = mask
        self.Bv = robot.B * mask[None, :]
        self.Ba = self.Bv[:, mask]
        self.nq, self.k, self.m, self.nu = robot.nq, 3 * len(stance), int(mask.sum()), nu

    @classmethod
    def of(cls, robot, domain):
        """The model of a :class:`quadhzd.hybrid.Domain` (its stance and motor mask)."""
        return cls(robot, domain.stance, domain.motor_mask())

    def __repr__(self):
        return f"ContactModel(stance={self.stance}, motors on={self.m}/{self.nu})"

    def create_data(self) -> ContactData:
        return ContactData(self)

    # ------------------------------------------------------------------ filling the data
    def calc(self, data, q, dq=None):
        """Fill ``data`` at (q, dq) with the robot's Pinocchio numerics.  Without ``dq`` only
        the kinematic part (D, J) is computed: enough for :meth:`impulse`."""
        rb, legs = self.robot, list(self.stance)
        q = np.asarray(q, float)
        data._reset()
        data.q = q
        data.D = rb.mass_matrix(q)
        data.J = rb.foot_jacobians(q, legs)
        if dq is None:
            data.dq = data.h = data.drift = None
        else:
            dq = np.asarray(dq, float)
            data.dq = dq
            data.h = rb.bias(q, dq)
            data.drift = rb.foot_drift(q, dq, legs)
        return data

    def set(self, data, D, h=None, J=None, drift=None):
        """Fill ``data`` from outside: ``D`` (nq x nq), ``h`` (nq,), ``J`` (k x nq) and
        ``drift = Jdot dq`` (k,), e.g. another engine's quantities at its state.  ``h`` and
        ``drift`` may be omitted for :meth:`impulse`; ``J`` only when there is no stance foot."""
        n, k = self.nq, self.k
        D = np.asarray(D, float)
        J = np.zeros((0, n)) if J is None and k == 0 else np.asarray(J, float)
        if D.shape != (n, n):
            raise ValueError(f"D: expected shape ({n}, {n}), got {D.shape}")
        if J.shape != (k, n):
            raise ValueError(f"J: expected shape ({k}, {n}) for stance {self.stance}, got {J.shape}")
        data._reset()
        data.q = data.dq = None
        data.D, data.J = D, J
        data.h = None if h is None else np.asarray(h, float).reshape(n)
        data.drift = None if drift is None else np.asarray(drift, float).reshape(k)
        return data

    # ------------------------------------------------------------------ solves
    def kkt(self, data) -> np.ndarray:
        """The matrix ``[[D, -J^T], [J, 0]]`` at the data."""
        n, k = self.nq, self.k
        a = np.zeros((n + k, n + k), order="F")
        a[:n, :n], a[:n, n:] = data.D, -data.J.T
        a[n:, :n] = data.J
        return a

    def factor(self, data):
        """The LU of :meth:`kkt` (cached on the data until it is refilled)."""
        if data.kkt_lu is None:
            lu = _factor(self.kkt(data))
            if lu is None:
                raise np.linalg.LinAlgError(f"singular contact KKT matrix (stance {self.stance})")
            data.kkt_lu = lu
        return data.kkt_lu

    def solve(self, data, rhs):
        """``[[D, -J^T], [J, 0]]^-1 rhs`` (rhs of n + k rows, one or more columns)."""
        return _solve(self.factor(data), rhs)

    def forward(self, data, u):
        """Forward dynamics (eq. 2): (qdd, lam), lam stacked per stance foot (world frame)."""
        n = self.nq
        rhs = np.concatenate([self.Bv @ u - data.h, -data.drift])
        sol = self.solve(data, rhs)
        return sol[:n], sol[n:]

    def impulse(self, data, dq_minus, iota=None):
        """Plastic impact (eq. 6) onto the stance feet, plus the generalized impulse ``iota``:
        (dq+, Lambda)."""
        n = self.nq
        top = data.D @ np.asarray(dq_minus, float)
        if iota is not None:
            top = top + iota
        sol = self.solve(data, np.concatenate([top, np.zeros(self.k)]))
        return sol[:n], sol[n:]

    def control_affine(self, data):
        """(f_v, g_v) with xdot = f_v(x) + g_v(x) u (eq. 3); needs data filled with dq."""
        n = self.nq
        qdd0, _ = self.forward(data, np.zeros(self.nu))
        gq = self.solve(data, np.vstack([self.Bv, np.zeros((self.k, self.nu))]))[:n]
        return np.concatenate([data.dq, qdd0]), np.vstack([np.zeros((n, self.nu)), gq])

    def io_matrix(self, data, H) -> np.ndarray:
        """``[[D, -J^T, -B_a], [J, 0, 0], [H, 0, 0]]`` (H: m x nq output rows)."""
        n, k, m = self.nq, self.k, self.m
        N = n + k + m
        a = np.zeros((N, N), order="F")
        a[:n, :n], a[:n, n:n + k], a[:n, n + k:] = data.D, -data.J.T, -self.Ba
        a[n:n + k, :n] = data.J
        a[n + k:, :n] = H
        return a

    def io(self, data, H, acc):
        """The IO law: (qdd, lam, u_a) with ``H qdd = acc`` and the contact dynamics; u_a on the
        active motors (``model.mask``).  Exact (LU); least squares when the bordered matrix is
        singular.  The LU stays in ``data.io_lu`` for :meth:`io_solve` (None if singular)."""
        n, k = self.nq, self.k
        a = self.io_matrix(data, H)
        rhs = np.concatenate([-data.h, -data.drift, acc])
        data.io_K, data.io_lu = a, _factor(a)
        if data.io_lu is None:
            sol = np.linalg.lstsq(a, rhs, rcond=None)[0]
        else:
            sol = _solve(data.io_lu, rhs)
        return sol[:n], sol[n:n + k], sol[n + k:]

    def io_least_squares(self, data, H, acc):
        """(qdd, lam, u_a) of the IO law with the dynamics ``D qdd + h = J^T lam + B_a u_a`` and
        the contact ``J qdd + Jdot dq = 0`` exact, ``H qdd = acc`` in the least-squares sense
        (exact whenever it can be: one solution when the system is square and regular), the
        remaining freedom (e.g. internal forces with four feet down) the least-norm solution.

        Unlike a least-squares solve of the whole bordered system (:meth:`io` when singular), an
        over-determined domain (four feet down: 12 outputs, 6 free accelerations) never trades
        dynamics residuals (N m) against output residuals (rad/s^2)."""
        n, k, m = self.nq, self.k, self.m
        a_eq, b_eq = self._io_equalities(data)
        _, sv, vt = np.linalg.svd(a_eq)
        rank = int(np.sum(sv > sv[0] * 1e-10))
        z_p = np.linalg.lstsq(a_eq, b_eq, rcond=None)[0]
        null = vt[rank:].T
        c = np.zeros((H.shape[0], n + k + m))
        c[:, :n] = H
        w = np.linalg.lstsq(c @ null, acc - c @ z_p, rcond=1e-10)[0]
        z = z_p + null @ w
        return z[:n], z[n:n + k], z[n + k:]

    def io_qp(self, data, H, acc, mu, limit, reg=IO_QP_REGULARIZATION):
        """(qdd, lam, u_a) of the IO law as a QP: ``min |H qdd - acc|^2 + reg (|lam|^2 +
        |u_a|^2)`` subject to the dynamics and the pinned stance feet (as
        :meth:`io_least_squares`), and to what a ground can give and a motor can do: every stance
        force in its Coulomb cone ``|(f_x, f_y)| <= mu f_z`` (so ``f_z >= 0``: no pulling) and
        ``|u_a| <= limit`` (per active motor).

        Where the exact law asks for a force the ground cannot give, this law gives up output
        tracking instead of lifting or sliding a stance foot.  Solved by Clarabel
        (second-order cones), a few hundred microseconds for the 40-odd variables; if Clarabel
        does not solve it, :meth:`io_least_squares`."""
        import clarabel
        import scipy.sparse as sp

        n, k, m = self.nq, self.k, self.m
        nz = n + k + m
        limit = np.broadcast_to(np.asarray(limit, float), (m,))
        p = np.zeros((nz, nz))
        p[:n, :n] = H.T @ H + 1e-9 * np.eye(n)
        p[n:, n:] += reg * np.eye(k + m)
        c = np.zeros(nz)
        c[:n] = -H.T @ acc
        a_eq, b_eq = self._io_equalities(data)
        a_lim = np.zeros((2 * m, nz))
        a_lim[:m, n + k:], a_lim[m:, n + k:] = np.eye(m), -np.eye(m)
        cones = [np.zeros((3, nz)) for _ in range(k // 3)]
        for i, blk in enumerate(cones):  # s = (mu f_z, f_x, f_y) in the second-order cone
            blk[0, n + 3 * i + 2], blk[1, n + 3 * i], blk[2, n + 3 * i + 1] = -mu, -1.0, -1.0
        a = sp.csc_matrix(np.vstack([a_eq, a_lim] + cones))
        b = np.concatenate([b_eq, limit, limit, np.zeros(3 * len(cones))])
        kinds = ([clarabel.ZeroConeT(n + k), clarabel.NonnegativeConeT(2 * m)]
                 + [clarabel.SecondOrderConeT(3)] * len(cones))
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        sol = clarabel.DefaultSolver(sp.csc_matrix(np.triu(p)), c, a, b, kinds, settings).solve()
        if str(sol.status) not in ("Solved", "AlmostSolved"):
            return self.io_least_squares(data, H, acc)
        z = np.asarray(sol.x)
        return z[:n], z[n:n + k], z[n + k:]

    def _io_equalities(self, data):
        """The dynamics and contact rows of the IO law in ``z = (qdd, lam, u_a)``: (A, b)."""
        n, k, m = self.nq, self.k, self.m
        a_eq = np.zeros((n + k, n + k + m))
        a_eq[:n, :n], a_eq[:n, n:n + k], a_eq[:n, n + k:] = data.D, -data.J.T, -self.Ba
        a_eq[n:, :n] = data.J
        return a_eq, np.concatenate([-data.h, -data.drift])

    def io_solve(self, data, rhs):
        """The bordered matrix of the last :meth:`io` at this data, inverted on ``rhs``."""
        if data.io_lu is None:
            raise np.linalg.LinAlgError("io_solve: no regular io factorization at this data "
                                        "(call io first; the matrix may be singular)")
        return _solve(data.io_lu, rhs)


# --------------------------------------------------------------------------- CasADi twins
def casadi_terms(robot, stance, q, dq=None):
    """MX ``(D, h, J, drift)`` of the stance feet at symbolic (q, dq) (h, drift None without
    dq)."""
    F = robot.functions
    rows = stance_rows(stance).tolist()
    D = F["mass_matrix"](q)
    J = F["foot_jacobian"](q)[rows, :]
    if dq is None:
        return D, None, J, None
    return D, F["bias"](q, dq), J, F["foot_drift"](q, dq)[rows]


def casadi_forward(robot, domain) -> ca.Function:
    """CasADi Function ``dynamics_<domain>(q, dq, u) -> (qdd, lam)``: :meth:`ContactModel.forward`
    in MX (``ca.solve`` of the KKT system)."""
    n = robot.nq
    f = robot.functions
    q, dq, u = ca.MX.sym("q", n), ca.MX.sym("dq", n), ca.MX.sym("u", robot.nu)
    rows = stance_rows(domain.stance)
    d = f["mass_matrix"](q)
    h = f["bias"](q, dq)
    k = len(rows)
    bv = ca.DM(ContactModel.of(robot, domain).Bv)
    if k:
        j = f["foot_jacobian"](q)[rows.tolist(), :]
        drift = f["foot_drift"](q, dq)[rows.tolist()]
        kkt = ca.vertcat(ca.horzcat(d, -j.T), ca.horzcat(j, ca.MX.zeros(k, k)))
        sol = ca.solve(kkt, ca.vertcat(ca.mtimes(bv, u) - h, -drift))
        qdd, lam = sol[:n], sol[n:]
    else:
        qdd, lam = ca.solve(d, ca.mtimes(bv, u) - h), ca.MX.zeros(0)
    return ca.Function(casadi_name("dynamics", domain.name), [q, dq, u], [qdd, lam], ["q", "dq", "u"], ["qdd", "lam"])


def casadi_impulse(robot, stance, q, dq_minus):
    """MX (dq+, Lambda): :meth:`ContactModel.impulse` (no iota) at symbolic (q, dq-)."""
    n = robot.nq
    D, _, J, _ = casadi_terms(robot, stance, q)
    k = 3 * len(stance)
    K = ca.vertcat(ca.horzcat(D, -J.T), ca.horzcat(J, ca.MX(k, k)))
    sol = ca.solve(K, ca.vertcat(D @ dq_minus, ca.MX(k, 1)))
    return sol[:n], sol[n:]


def casadi_io(model, q, dq, H, acc):
    """MX (qdd, lam, u_a): :meth:`ContactModel.io` of ``model`` at symbolic (q, dq), output rows
    ``H`` (m x nq) and demanded ``acc`` (``ca.solve``; no least-squares fallback)."""
    n, k, m = model.nq, model.k, model.m
    D, h, J, drift = casadi_terms(model.robot, model.stance, q, dq)
    Ba = ca.DM(model.Ba)
    K = ca.vertcat(ca.horzcat(D, -J.T, -Ba), ca.horzcat(J, ca.MX(k, k + m)),
                   ca.horzcat(H, ca.MX(m, k + m)))
    z = ca.solve(K, ca.vertcat(-h, -drift, acc))
    return z[:n], z[n:n + k], z[n + k:]

"""Poincare map of the closed-loop robot (time-based IO controller) on top of :mod:`.hybrid_flow`.

Closed-loop vector field (:class:`ClosedLoopField`)
---------------------------------------------------
In domain ``v`` the IO-linearizing controller of :class:`quadhzd.sim.control.IOController` solves
the KKT system ``K z = r`` with ``z = (qdd, lam, u_a)``::

    K = [[D, -J^T, -B_a], [J, 0, 0], [H0, 0, 0]],
    r = [-H, -Jdot dq, bdd - 2 eps (H0 dq - bd) - eps^2 (H0 q - b)]

(``b, bd, bdd`` the desired outputs at the phase-local time ``s``).  Write it as a residual
``R(x, z) = 0`` with ``R_dyn = [D qdd + H - J^T lam - B_a u; J qdd + Jdot dq]`` (CasADi
``contact_dynamics`` of the robot) and ``R_out = H0 qdd - bdd + 2 eps (H0 dq - bd) +
eps^2 (H0 q - b)``.  ``K = dR/dz``, so by the implicit function theorem

    dz/dx = -K^-1 G,   G = dR/dx = [d R_dyn/dx (CasADi SX, at the solved z); H0 [eps^2 I, 2 eps I]]

and ``f = (dq, qdd)``, ``df/dx = [[0, I], [dqdd/dx]]``.  One Pinocchio evaluation (D, H, J,
Jdot dq), one LU of ``K`` and one SX evaluation of ``d R_dyn / dx`` per call (about 0.4 ms);
:func:`casadi_field` builds the same field as one CasADi MX Function (``ca.solve`` of the KKT
system, derivatives by AD) for reference and timing.

The PD laws (:class:`TorqueLawField`, :class:`LawPoincare`)
-----------------------------------------------------------
The laws that run in MuJoCo, ``vc`` (PD on the file's outputs) and ``pd`` (eq. 9 on the
joints), are torque laws ``u = clip(-Kp y - Kd dy)`` on every motor
(:class:`quadhzd.sim.control.OutputPD`): ``z = (qdd, lam)`` solves the forward dynamics
``[[D, -J^T], [J, 0]] z = [B u - H; -Jdot dq]`` and, with the same residual ``R_dyn`` minus
``[B u; 0]``, ``dz/dx = -K^-1 (dR_dyn/dx - [B du/dx; 0])`` (``du/dx = -[Kp H, Kd H]`` where the
clip is not active, 0 where it is).  A PD law does not track its outputs exactly: its orbit is
not the designed one, and its fixed point comes from Newton's method on its own return map.
Its phases switch as playback switches them (contact switching for ``vc``, time for ``pd``;
:class:`LawPoincare`).

Controller parameters xi (:class:`XiStructure`)
-----------------------------------------------
Outputs ``y = H0_v(xi) (q - q*(s))`` with ``q*(s)`` the recorded closed-loop orbit of domain ``v``
(:class:`Orbit`) and ``H0_v(xi) = H0_v + sum_j xi_j E_j``.  ``H0_v`` selects the motors active
in ``v``; each ``E_j`` is one entry ``(row r, column c)``: structure ``"body+leg"`` (default) lets
each active joint output mix in the body pitch and roll and the other two joints of its leg
(4 parameters per output), ``"body"`` only pitch and roll.  The orbit solves ``y = 0`` for
every xi, so the fixed point, period and event times do not depend on xi.  On the orbit
(``w = qdd - ddq* + 2 eps (dq - dq*) + eps^2 (q - q*) = 0``) the derivative of ``df/dx`` w.r.t.
``xi_j`` is ``d(dqdd/dx)/dxi_j = -K^-1[:, out_r] (dqdd/dx + [eps^2 I, 2 eps I])[c, :]`` (rank one);
the terms dropped off the orbit are proportional to ``w`` (and are never needed: the
sensitivity is evaluated along the orbit).

Because the orbit does not depend on xi it is integrated once (:meth:`RobotPoincare._orbit_flow`)
and every BMI iteration only integrates the variational equations along it.  The sensitivity of
each domain's transition matrix is the variation-of-constants integral
``Psi_j(tau) = int_0^tau Phi(tau, s) dJ_j(s) Phi(s) ds``; with the rank-one ``dJ_j`` it is computed
by Gauss-Legendre quadrature from one forward integration of ``Phi`` and one backward (adjoint)
integration of ``Phi(tau, s)``, whatever the number of parameters
(:meth:`RobotPoincare._psi_adjoint`, the default; ``eval_xi(method="forward")`` integrates
the ``(1 + p_v) n^2`` variational states instead, for checking).

Phases, guards, section
-----------------------
One :class:`~quadhzd.stability.core.hybrid_flow.Phase` per domain of the half cycle, each with its
own clock ``s`` (the time-based outputs restart at each domain, as in the simulator).

* An edge that strikes a foot ends at the striking foot's height reaching 0 moving down
  (first striking foot, as in :mod:`quadhzd.sim.simulate`), searched after ``min_time = 0.05 T_v``.
* A pure lift-off ends (``liftoff="force"``, default) at the lifting foot's normal force
  reaching 0 moving down (the guard of :class:`quadhzd.hybrid.Guard`, the one the NLP makes
  transversal and :func:`quadhzd.sim.simulate` uses; ``dg/ds`` by central differences in ``s``,
  since the force depends on ``s`` through the desired outputs); or (``"time"``) at the nominal
  domain duration (time-triggered, no event-time correction: the simulator's
  ``switching="time"``).  ``"min"`` is the old corner rule ``min(force, T_v - s)``: only
  piecewise smooth, and on an orbit whose lift-off force vanishes at ``T_v`` it sits exactly on
  the corner, where the map is not differentiable (the linearization then holds on one side
  only); it is kept to show that, and :func:`~quadhzd.stability.analysis.analyze`
  refuses it.
  The force guard's gradient depends on xi even on the orbit, so ``dA/dxi`` includes
  ``d Pi / d xi`` for it (:meth:`RobotPoincare._dPi`); the generic
  :func:`~quadhzd.stability.core.hybrid_flow.sensitivity` assumes a xi-independent ``Pi``.
* Resets are the edge maps: identity (lift-off) or plastic impact onto the physical target
  stance, ``[[D, -J^T], [J, 0]] [dq+; Lambda] = [D dq-; 0]`` (Jacobian by CasADi AD of the MX
  ``solve``); the last edge then relabels left/right.

**Section**: just after the relabeling that ends the half cycle, followed by the
*normalization* ``N`` that removes the planar symmetry group (translation in x, y and rotation
about the vertical): ``N`` translates the base to x = y = 0 and rotates the whole robot about
the world z axis to yaw = 0 (rotating (dx, dy) with it; z, pitch, roll, the joints and all the
other rates are invariant with the Z-Y-X Euler angles).  The dynamics, the ground and every
output (joints, plus pitch and roll with xi) are invariant under that group, so

* without ``N`` the half-cycle map ``P`` has the structural eigenvalues ``+1`` (x translation:
  ``A e_x = e_x``), ``-1`` (y translation, ``y -> -y`` by the relabeling: ``A e_y = -e_y``) and
  ``-1`` (yaw rotation, ``yaw -> -yaw``: ``A v(x*) = -v(P(x*))`` with ``v`` the generator
  ``(-y, x, 0, 1, 0.., -dy, dx, 0..)``); x has no fixed point at all (the robot walks);
* with ``N`` those three directions are mapped to exactly 0 (``P(x) in {x = y = yaw = 0}``) and
  the *reduced* Jacobian on the slice, ``A_red = A[keep, keep]`` with ``keep`` = all 36
  coordinates but x, y, yaw (33), carries every other eigenvalue (``A`` is block triangular).

Reported spectra, and the BMI design, use ``A_red``.  No clock state is needed (phase-local
clocks; the paper's augmented ``x_a = (x, t)`` would add an exact 0).  If the last phase is
state-triggered with ``dg/ds = 0`` (a strike, e.g. the amble) ``A_red`` has one more exact 0
(``Pi f- = 0``); the force lift-off of the trot has ``dg/ds != 0`` and no such zero.
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.linalg as sla
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

from ..hybrid import edge_guard
from ..model.bezier import bezier_time
from ..model.contact import ContactModel, casadi_impulse, casadi_io, stance_rows
from ..model.robot import FOOT_ROWS, LEGS, load_robot
from ..opt import compiled
from ..sim.control import CONTACT_MAX_FRAC, CONTACT_MIN_FRAC, LIFT_FORCE_FRAC, G
from ..sim.runs import law_controller
from .core import hybrid_flow as hf

__all__ = [
    "DROPPED",
    "KEEP",
    "ClosedLoopField",
    "LawPoincare",
    "Orbit",
    "RobotPoincare",
    "TorqueLawField",
    "XiStructure",
    "casadi_field",
    "normalize_state",
]

LIFTOFF_GUARDS = ("force", "time", "min")  # "force": the hybrid model's guard; "min": non-smooth
from ..model.section import (  # noqa: E402,F401  (the section's reduction)
    DROPPED,
    IX,
    IY,
    IYAW,
    IZ,  # noqa: E402
    normalize_state,  # noqa: E402
)
from ..model.section import keep as _keep  # noqa: E402
from ..model.section import normalize_jacobian as _normalize_jac  # noqa: E402

KEEP = _keep(18)  # for nq = 18


# --------------------------------------------------------------------------- vector field
def _cached_evaluator(field_at, size=8):
    """``ev(s, x, jac=True)`` of a domain's field ``field_at(s, x, jac)`` (a dict, with "J" when
    the Jacobian was computed), remembering the last few points: the integrator, the guards and
    the variational equations ask for the same point several times."""
    cache = {}

    def ev(s, x, jac=True):
        key = (float(s), np.asarray(x, float).tobytes())
        hit = cache.get(key)
        if hit is not None and (not jac or "J" in hit):
            return hit
        if len(cache) > size:
            cache.clear()
        out = field_at(s, x, jac)
        cache[key] = out
        return out
    return ev


class _Buffered:
    """A CasADi Function of dense inputs and outputs called through its evaluation buffer
    (``Function.buffer``): no DM conversion on the way in or out, which costs more than the
    evaluation itself for these small matrices.  Returns fresh numpy arrays."""

    def __init__(self, f: ca.Function):
        self.f = f  # the buffer points into this Function: it must stay alive with it
        self._buf, self._trigger = f.buffer()
        self._ins = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self._outs = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        self._shapes = [(f.size2_out(i), f.size1_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(self._ins):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self._outs):
            self._buf.set_res(i, memoryview(a))

    def __call__(self, *args):
        for a, x in zip(self._ins, args):
            a[:] = np.asarray(x, float).reshape(-1, order="F")
        self._trigger()
        # CasADi stores column-major: the transpose of a C-order reshape
        return [o.reshape(shape).T.copy() for o, shape in zip(self._outs, self._shapes)]


def contact_residual_gradient(robot, stance):
    """CasADi Function ``(q, dq, qdd, lam) -> d R_dyn / d(q, dq)`` (dense, (nq + 3 |stance|) x
    2 nq) of the contact residual ``R_dyn = [D qdd + H - J^T lam; J qdd + Jdot dq]``, built once
    per robot and stance.  Its name carries the hash of its content, and it is compiled like the
    NLP's point functions (:mod:`quadhzd.opt.compiled`): the cached library when there is one,
    else CasADi's virtual machine while one is built in the background for the next runs."""
    key = tuple(stance)
    cache = robot.__dict__.setdefault("_contact_residual_gradients", {})
    if key in cache:
        return cache[key]
    n = robot.nq
    q, dq, qdd = (ca.SX.sym(s, n) for s in ("q", "dq", "qdd"))
    rows = stance_rows(stance).tolist()
    lam = ca.SX.sym("lam", len(rows))
    ff = ca.SX.zeros(FOOT_ROWS)
    for i, rr in enumerate(rows):
        ff[rr] = lam[i]
    tau, acc = robot.functions["contact_dynamics"](q, dq, qdd, ff)
    R = ca.vertcat(tau, acc[rows]) if rows else tau
    G = ca.densify(ca.jacobian(R, ca.vertcat(q, dq)))
    digest = hashlib.sha256(ca.Function("dR", [q, dq, qdd, lam], [G]).serialize().encode())
    fun = ca.Function(f"dR_{digest.hexdigest()[:16]}", [q, dq, qdd, lam], [G])
    lib = compiled.load(fun.name(), "background")
    cache[key] = lib or fun
    if lib is None:
        robot.__dict__.setdefault("_contact_residual_gradients_missing", []).append(fun)
    return cache[key]


def compile_contact_gradients(robot):
    """Start one background build (:func:`quadhzd.opt.compiled.compile_in_background`) of the
    :func:`contact_residual_gradient` functions of ``robot`` that have no library yet."""
    missing = robot.__dict__.pop("_contact_residual_gradients_missing", [])
    if missing:
        compiled.compile_in_background(missing, "background")


class ClosedLoopField:
    """Closed-loop field of the IO controller, its Jacobian and its xi-sensitivity (see module
    docstring).  ``eval(v, x, H0, b, bd, bdd, jac)`` -> dict with f, J, qdd, lam, u (+ Kinv_out
    and C for :meth:`dJ_dxi`)."""

    def __init__(self, robot, cycle, epsilon):
        self.robot, self.cycle, self.eps = robot, cycle, float(epsilon)
        self.n = robot.nq
        self.masks, self.Ba, self.legs, self._grad = [], [], [], []
        self.contact = [ContactModel.of(robot, d) for d in cycle.domains]
        self._contact_data = [m.create_data() for m in self.contact]
        for d, model in zip(cycle.domains, self.contact):
            self._grad.append(_Buffered(contact_residual_gradient(robot, d.stance)))
            self.masks.append(model.mask)
            self.Ba.append(model.Ba)
            self.legs.append(list(d.stance))
        compile_contact_gradients(robot)
        self.n_calls = 0

    def default_H0(self, v):
        return np.eye(self.n)[self.robot.actuated[self.masks[v]]]

    def eval(self, v, x, H0, b, bd, bdd, jac=True):
        self.n_calls += 1
        n, eps = self.n, self.eps
        x = np.asarray(x, float).reshape(-1)
        q, dq = x[:n], x[n:]
        model = self.contact[v]
        data = model.calc(self._contact_data[v], q, dq)  # D, H, J, Jdot dq (Pinocchio)
        k, m = model.k, model.m
        qdd, lam, u = model.io(data, H0, bdd - 2 * eps * (H0 @ dq - bd) - eps**2 * (H0 @ q - b))
        out = dict(f=np.concatenate([dq, qdd]), qdd=qdd, lam=lam, u=u, k=k, m=m)
        if jac:
            Gd = self._grad[v](q, dq, qdd, lam)[0]
            Go = H0 @ np.hstack([eps**2 * np.eye(n), 2 * eps * np.eye(n)])
            dz = -model.io_solve(data, np.vstack([Gd, Go]))  # the LU of the io solve, reused
            Jcl = np.zeros((2 * n, 2 * n))
            Jcl[:n, n:] = np.eye(n)
            Jcl[n:] = dz[:n]
            out.update(J=Jcl, dz=dz, lu=data.io_lu)
        return out

    def dJ_factors(self, ev):
        """``(Kinv_out, C)`` of an :meth:`eval` result (``jac=True``) on the orbit: the
        derivative of ``dqdd/dx`` w.r.t. the ``(r, c)`` entry of ``H0`` is the rank-one
        ``-Kinv_out[:, r] C[c, :]`` (``Kinv_out`` n x m, ``C`` n x 2n; module docstring)."""
        n, eps = self.n, self.eps
        k, m = ev["k"], ev["m"]
        E = np.zeros((n + k + m, m))
        E[n + k:] = np.eye(m)
        Kinv_out = sla.lu_solve(ev["lu"], E, check_finite=False)[:n]  # (n, m)
        C = ev["dz"][:n] + np.hstack([eps**2 * np.eye(n), 2 * eps * np.eye(n)])  # (n, 2n)
        return Kinv_out, C

    def dJ_dxi(self, v, ev, rows, cols):
        """``(p, 2n, 2n)`` derivative of ``df/dx`` w.r.t. single-entry parameters ``(rows[j],
        cols[j])`` of ``H0_v``, from an :meth:`eval` result ``ev`` (with ``jac=True``) on the
        orbit."""
        n = self.n
        Kinv_out, C = self.dJ_factors(ev)
        out = np.zeros((len(rows), 2 * n, 2 * n))
        out[:, n:, :] = -Kinv_out[:, rows].T[:, :, None] * C[cols][:, None, :]
        return out


def casadi_field(robot, cycle, v, epsilon):
    """One CasADi MX Function ``(x, H0, b, bd, bdd) -> (f, df/dx, lam)`` of domain ``v``:
    ``ca.solve`` of the KKT system, Jacobian by AD (reference implementation and timing)."""
    n = robot.nq
    d = cycle.domains[v]
    model = ContactModel.of(robot, d)
    m = model.m
    x = ca.MX.sym("x", 2 * n)
    H0 = ca.MX.sym("H0", m, n)
    b, bd, bdd = ca.MX.sym("b", m), ca.MX.sym("bd", m), ca.MX.sym("bdd", m)
    q, dq = x[:n], x[n:]
    eps = float(epsilon)
    qdd, lam, _ = casadi_io(model, q, dq, H0, bdd - 2 * eps * (H0 @ dq - bd) - eps**2 * (H0 @ q - b))
    f = ca.vertcat(dq, qdd)
    return ca.Function(f"closed_loop_{d.name}", [x, H0, b, bd, bdd],
                       [f, ca.jacobian(f, x), lam], ["x", "H0", "b", "bd", "bdd"],
                       ["f", "dfdx", "lam"])


# --------------------------------------------------------------------------- xi structure
@dataclass
class XiStructure:
    """Parameters ``xi_j`` = entry ``(row[j], col[j])`` of ``H0_{domain[j]}(xi)`` (row = index
    among the active outputs of that domain, col = q index)."""

    domain: np.ndarray
    row: np.ndarray
    col: np.ndarray
    joint: np.ndarray  # actuated index (0..11) of the output the entry belongs to
    kind: str

    @property
    def size(self):
        return int(self.domain.size)

    @classmethod
    def build(cls, robot, cycle, kind="body+leg"):
        if kind not in ("body", "body+leg"):
            raise ValueError(f"structure: expected 'body' or 'body+leg', got {kind!r}")
        dom, row, col, jnt = [], [], [], []
        leg_of = {}
        for leg in LEGS:
            for iq in robot.leg_joints[leg]:
                leg_of[int(iq)] = leg
        for v, d in enumerate(cycle.domains):
            act = robot.actuated[d.motor_mask()]
            for r, iq in enumerate(act):
                cols = [4, 5]  # body pitch, roll
                if kind == "body+leg":
                    cols += [int(j) for j in robot.leg_joints[leg_of[int(iq)]] if j != iq]
                for c in cols:
                    dom.append(v), row.append(r), col.append(c), jnt.append(int(iq) - 6)
        return cls(np.array(dom), np.array(row), np.array(col), np.array(jnt), kind)

    def H0(self, field_: ClosedLoopField, xi):
        xi = np.zeros(self.size) if xi is None else np.asarray(xi, float).reshape(-1)
        if xi.size != self.size:
            raise ValueError(f"xi: expected {self.size} values, got {xi.size}")
        out = [field_.default_H0(v) for v in range(len(field_.masks))]
        for j in range(self.size):
            out[self.domain[j]][self.row[j], self.col[j]] += xi[j]
        return out

    def as_array(self):
        """(p, 3) ints: domain, actuated joint index (0..11), q column."""
        return np.stack([self.domain, self.joint, self.col], axis=1).astype(np.int64)


# --------------------------------------------------------------------------- orbit
@dataclass
class Orbit:
    """The closed-loop orbit per phase: ``x*(s)`` (dense, extended past the event by the same
    nominal field) and ``ddq*(s)`` (cubic spline of the field on a fine grid)."""

    s_end: list
    xs: list  # callables s -> x*(s) (2n,)
    ddq: list  # CubicSpline s -> ddq*(s) (n,)
    x0: np.ndarray

    def state(self, k, s):
        return np.asarray(self.xs[k](s), float).reshape(-1)

    def desired(self, k, s, H0):
        n = H0.shape[1]
        x = self.state(k, s)
        return H0 @ x[:n], H0 @ x[n:], H0 @ self.ddq[k](s)

    def sample(self, num=200):
        """(t, q, dq, ddq, phase) rows over the half cycle (global time from 0)."""
        ts, qs, dqs, dds, ks = [], [], [], [], []
        t0 = 0.0
        for k, T in enumerate(self.s_end):
            s = np.linspace(0.0, T, num)
            X = np.array([self.state(k, si) for si in s])
            n = X.shape[1] // 2
            ts.append(t0 + s), qs.append(X[:, :n]), dqs.append(X[:, n:])
            dds.append(self.ddq[k](s)), ks.append(np.full(num, k))
            t0 += T
        return (np.concatenate(ts), np.concatenate(qs), np.concatenate(dqs),
                np.concatenate(dds), np.concatenate(ks))


# --------------------------------------------------------------------------- the edge maps
class _EdgeMaps:
    """The reset maps of the half cycle and the section's reduction, shared by the maps of
    every law (:class:`RobotPoincare`, :class:`LawPoincare`); needs ``robot``, ``cycle``,
    ``n``, ``keep`` and ``_impact_jac``."""

    def _impact_fun(self, legs):
        key = tuple(legs)
        if key not in self._impact_jac:
            n = self.n
            x = ca.MX.sym("x", 2 * n)
            q, dq = x[:n], x[n:]
            dq_plus, _ = casadi_impulse(self.robot, legs, q, dq)
            xp = ca.vertcat(q, dq_plus)
            self._impact_jac[key] = ca.Function("impact", [x], [xp, ca.jacobian(xp, x)])
        return self._impact_jac[key]

    def _reset(self, edge, last):
        rb, n = self.robot, self.n
        phys = self.cycle.physical_target(edge)
        Mir = rb.mirror.matrix(state=True)

        def reset(x):
            x = np.asarray(x, float).reshape(-1)
            if edge.strike:
                dqp, _ = rb.impact(x[:n], x[n:], list(phys.stance))
                x = np.concatenate([x[:n], dqp])
            if edge.relabel:
                x = rb.mirror.x(x)
            return normalize_state(x) if last else x

        def dreset(x):
            x = np.asarray(x, float).reshape(-1)
            Dm = np.eye(2 * n)
            if edge.strike:
                fx, jx = self._impact_fun(list(phys.stance))(x)
                Dm, x = np.asarray(jx), np.asarray(fx).reshape(-1)
            if edge.relabel:
                Dm, x = Mir @ Dm, rb.mirror.x(x)
            if last:
                Dm = _normalize_jac(x) @ Dm
            return Dm
        return reset, dreset

    def reduce(self, A):
        A = np.asarray(A)
        k = self.keep
        return A[..., k[:, None], k[None, :]]


# --------------------------------------------------------------------------- the map
class RobotPoincare(_EdgeMaps):
    """Phases of the robot's half cycle for :mod:`.hybrid_flow` (see module docstring).

    ``alpha`` (V, 12, M+1) and ``durations`` (V,) define the nominal (Bezier) controller;
    after :meth:`set_orbit` the xi-parameterized controller ``y = H0(xi)(q - q*(s))`` is
    available through :meth:`phases` with ``xi`` given.
    """

    def __init__(self, robot, cycle, alpha, durations, epsilon, liftoff="force",
                 structure="body+leg", max_time_factor=3.0,
                 normalize=True):
        if liftoff not in LIFTOFF_GUARDS:
            raise ValueError(f"liftoff: expected one of {', '.join(LIFTOFF_GUARDS)}, got {liftoff!r}")
        self.robot, self.cycle = robot, cycle
        self.alpha, self.durations = np.asarray(alpha, float), np.asarray(durations, float)
        self.eps = float(epsilon)
        self.liftoff = liftoff
        self.normalize = bool(normalize)
        self.field = ClosedLoopField(robot, cycle, epsilon)
        self.xi_structure = XiStructure.build(robot, cycle, structure)
        self.max_time_factor = max_time_factor
        self.n = robot.nq
        self.keep = _keep(self.n)
        self.orbit: Orbit | None = None
        self._impact_jac = {}

    @classmethod
    def from_gait(cls, gait, robot=None, epsilon=None, **kw):
        robot = robot or load_robot(gait.robot)
        eps = gait.epsilon if epsilon is None else float(epsilon)
        return cls(robot, gait.cycle, gait.alpha, np.array(gait.durations, float), eps, **kw)

    # ---------------------------------------------------------------- controllers
    def _bezier_desired(self, v):
        a, T, mask = self.alpha[v], self.durations[v], self.field.masks[v]

        def des(s):
            b, bd, bdd = bezier_time(a, s, T)
            return b[mask], bd[mask], bdd[mask]
        return des

    def _evaluator(self, v, xi):
        """(s, x, jac) -> eval dict, cached on the last few points."""
        fld = self.field
        if xi is None:
            H0 = fld.default_H0(v)
            des = self._bezier_desired(v)
        else:
            if self.orbit is None:
                raise RuntimeError("set_orbit() first: the xi-controller tracks the orbit")
            H0 = self.xi_structure.H0(fld, xi)[v]
            orb = self.orbit
            def des(s):
                return orb.desired(v, s, H0)

        def field_at(s, x, jac):
            b, bd, bdd = des(s)
            return fld.eval(v, x, H0, b, bd, bdd, jac=jac)
        return _cached_evaluator(field_at)

    # ---------------------------------------------------------------- phases
    def phases(self, xi=None, with_dJ=True):
        """Phases of the half cycle: nominal Bezier controller (``xi=None``) or the orbit
        controller with parameters ``xi`` (then ``dJdxi`` w.r.t. all ``xi`` if ``with_dJ``)."""
        cyc, rb, n = self.cycle, self.robot, self.n
        st = self.xi_structure
        out = []
        V = len(cyc.domains)
        for v, d in enumerate(cyc.domains):
            edge = cyc.edge_from(d.name)
            ev = self._evaluator(v, xi)
            reset, dreset = self._reset(edge, last=(v == V - 1 and self.normalize))
            T = float(self.durations[v])
            kw = dict(name=d.name,
                      f=lambda s, x, ev=ev: ev(s, x, jac=False)["f"],
                      dfdx=lambda s, x, ev=ev: ev(s, x)["J"],
                      reset=reset, dreset=dreset)
            guard = edge_guard(edge) if (edge.strike or edge.lift) else None
            tmin = guard.min_time_frac * T if guard else 0.0
            if edge.strike:
                leg = guard.foot
                li = LEGS.index(leg)
                kw.update(guard=lambda s, x, li=li: float(rb.foot_positions(x[:n])[li, 2]),
                          dguard_dx=lambda s, x, leg=leg: np.concatenate(
                              [rb.foot_jacobians(x[:n], [leg])[2], np.zeros(n)]),
                          min_time=tmin, max_time=self.max_time_factor * T)
            elif edge.lift and self.liftoff in ("force", "min"):
                i = list(d.stance).index(guard.foot)
                row = 3 * i + 2
                h = 1e-4 * T

                def g(s, x, ev=ev, row=row):
                    return float(ev(s, x, jac=False)["lam"][row])

                def gs(s, x, g=g, h=h):
                    return (g(s + h, x) - g(s - h, x)) / (2 * h)

                def gx(s, x, ev=ev, row=row):
                    return ev(s, x)["dz"][n + row]
                if self.liftoff == "min":  # min(force, T - s): the old, non-smooth corner rule
                    def time_branch(s, x, g=g, T=T):
                        return T - s < g(s, x)
                    kw.update(guard=lambda s, x, g=g, T=T: min(g(s, x), T - s),
                              dguard_dx=lambda s, x, gx=gx, tb=time_branch: (
                                  np.zeros(2 * n) if tb(s, x) else gx(s, x)),
                              dguard_ds=lambda s, x, gs=gs, tb=time_branch: (
                                  -1.0 if tb(s, x) else gs(s, x)))
                else:
                    kw.update(guard=g, dguard_dx=gx, dguard_ds=gs)
                kw.update(min_time=tmin, max_time=self.max_time_factor * T)
            else:
                kw.update(duration=T)
            if xi is not None and with_dJ:
                sel = np.flatnonzero(st.domain == v)
                rows, cols = st.row[sel], st.col[sel]
                p = st.size

                def dJ(s, x, ev=ev, v=v, sel=sel, rows=rows, cols=cols, p=p):
                    full = np.zeros((p, 2 * n, 2 * n))
                    full[sel] = self.field.dJ_dxi(v, ev(s, x), rows, cols)
                    return full
                kw["dJdxi"] = dJ
            out.append(hf.Phase(**kw))
        return out

    # ---------------------------------------------------------------- orbit
    def set_orbit(self, x_star, rtol=1e-12, atol=1e-12, extend=0.5, grid=400):
        """Record the nominal closed-loop orbit through the fixed point ``x_star``."""
        phases = self.phases(None)
        res = hf.flow(phases, x_star, rtol=rtol, atol=atol)
        xs, dds, s_end = [], [], []
        for _v, (ph, pf) in enumerate(zip(phases, res.phases)):
            T = pf.s_end * (1 + extend)
            sol = solve_ivp(lambda s, x, ph=ph: ph.f(s, x), (0.0, T), pf.x_start,
                            method="DOP853", rtol=rtol, atol=atol, dense_output=True)
            s = np.linspace(0.0, T, grid)
            dd = np.array([ph.f(si, sol.sol(si))[self.n:] for si in s])
            xs.append(sol.sol), dds.append(CubicSpline(s, dd, axis=0)), s_end.append(pf.s_end)
        self.orbit = Orbit(s_end, xs, dds, np.array(x_star, float))
        return self.orbit

    # ---------------------------------------------------------------- reduced quantities
    def eval_xi(self, x_star, xi, sensitivities=True, rtol=1e-10, atol=1e-10, per_domain=True,
                method="adjoint"):
        """``(A_red, dA_red)`` at parameters xi along the fixed orbit (``dA_red`` None if not
        asked).  ``method`` of ``dA``: ``"adjoint"`` (default) by quadrature of the transition
        matrices (:meth:`_psi_adjoint`), ``"forward"`` by integrating each domain's Psi
        for its own parameters (``per_domain``; else all parameters in every domain, by
        :func:`~quadhzd.stability.core.hybrid_flow.linearize`)."""
        if method not in ("adjoint", "forward"):
            raise ValueError(f"method: expected 'adjoint' or 'forward', got {method!r}")
        phases = self.phases(xi, with_dJ=not per_domain and method == "forward")
        orbit = self._orbit_flow(x_star, rtol, atol)
        if not sensitivities:
            lin = hf.linearize(phases, x_star, rtol=rtol, atol=atol, orbit=orbit)
            return self.reduce(lin.A), None
        if method == "forward" and not per_domain:
            lin = hf.linearize(phases, x_star, sensitivities=True, rtol=rtol, atol=atol,
                               orbit=orbit)
            return self.reduce(lin.A), self.reduce(lin.dA)
        lin = hf.linearize(phases, x_star, rtol=rtol, atol=atol, orbit=orbit)
        psi = self._psi_adjoint if method == "adjoint" else self._psi_forward
        dA = self._sensitivity(phases, lin, xi, rtol, atol, psi)
        return self.reduce(lin.A), self.reduce(dA)

    def _orbit_flow(self, x_star, rtol, atol):
        """The flow of the half cycle from ``x_star`` under the orbit controller, integrated once
        and reused for every xi: the outputs ``H0(xi)(q - q*(s))`` vanish on the recorded orbit
        whatever xi, so the states, event times and pre-event states are the same for all of
        them (``tests/test_poincare.py`` checks it) and only the variational equations depend
        on xi."""
        key = (np.asarray(x_star, float).tobytes(), float(rtol), float(atol))
        cached = getattr(self, "_orbit_flow_cache", None)
        if cached is None or cached[0] != key or cached[1] is not self.orbit:
            res = hf.flow(self.phases(np.zeros(self.xi_structure.size), with_dJ=False), x_star,
                          rtol=rtol, atol=atol)
            self._orbit_flow_cache = cached = (key, self.orbit, res)
        return cached[2]

    def _sensitivity(self, phases, lin, xi, rtol, atol, psi):
        """dA/dxi by the product rule with per-domain Psi (see hybrid_flow docstring);
        ``psi(k, ph, pf, ev, rows, cols, rtol, atol)`` -> Psi_k (p_k, 2n, 2n)."""
        n2 = 2 * self.n
        st = self.xi_structure
        Ms = [D @ P @ F for D, P, F in zip(lin.DDelta, lin.Pi, lin.Phi)]
        N = len(Ms)
        right = [np.eye(n2)]
        for M in Ms:
            right.append(M @ right[-1])
        left = [None] * N
        acc = np.eye(n2)
        for k in range(N - 1, -1, -1):
            left[k] = acc
            acc = acc @ Ms[k]
        dA = np.zeros((st.size, n2, n2))
        for k, (ph, pf) in enumerate(zip(phases, lin.orbit.phases)):
            sel = np.flatnonzero(st.domain == k)
            if not sel.size:
                continue
            ev = self._evaluator(k, xi)
            Psi = psi(k, ph, pf, ev, st.row[sel], st.col[sel], rtol, atol)
            dM = np.matmul(lin.DDelta[k] @ lin.Pi[k], Psi)
            if self._xi_guard(k, pf):
                dM = dM + np.matmul(lin.DDelta[k] @ self._dPi(k, ph, pf, xi, sel), lin.Phi[k])
            dA[sel] = np.matmul(np.matmul(left[k], dM), right[k])
        return dA

    def _psi_forward(self, k, ph, pf, ev, rows, cols, rtol, atol, method="DOP853"):
        """Psi_k by the variational equations ``Psi' = J Psi + dJ Phi`` (p_k n^2 states)."""
        from dataclasses import replace

        phk = replace(ph, dJdxi=lambda s, x: self.field.dJ_dxi(k, ev(s, x), rows, cols))
        _, Psi = hf._variational(phk, pf, 2 * self.n, True, len(rows), method, rtol, atol, False)
        return Psi

    def _psi_adjoint(self, k, ph, pf, ev, rows, cols, rtol, atol, method="DOP853", nodes=4):
        """Psi_k by quadrature: ``Psi_j(tau) = int_0^tau Phi(tau, s) dJ_j(s) Phi(s) ds`` (the
        variation of constants), with the transition ``Lam(s) = Phi(tau, s)`` from one backward
        integration of ``Lam' = -Lam J`` (``Lam(tau) = I``; stable: the closed loop's fast
        decaying modes decay backwards too, no inverse of Phi) and ``Phi(s)`` from one forward
        one, both dense.  ``dJ_j = -[0; Kinv_out[:, r_j] C[c_j, :]]`` is rank one
        (:meth:`ClosedLoopField.dJ_factors`), so the integrand is
        ``-(Lam[:, n:] Kinv_out[:, r_j]) (C[c_j, :] Phi)^T``: two small products per node for all
        ``p_k`` parameters.  Gauss-Legendre with ``nodes`` points on every step of either integration
        (their steps follow the variation of ``Phi`` and of ``Lam``).  Two n^2 integrations whatever
        ``p_k``, against one of (1 + p_k) n^2 states for :meth:`_psi_forward`."""
        n = self.n
        n2 = 2 * n

        def J(s):
            return ev(s, pf.dense(s))["J"]

        def fwd(s, z):
            return (J(s) @ z.reshape(n2, n2)).reshape(-1)

        def bwd(s, z):
            return -(z.reshape(n2, n2) @ J(s)).reshape(-1)

        eye = np.eye(n2).reshape(-1)
        phi_pieces, lam_pieces, steps, z = [], [], {}, eye
        for s0, s1 in pf.segments:
            if s1 > s0:
                sol = hf._solve(fwd, s0, s1, z, method, rtol, atol)
                phi_pieces.append((s0, s1, sol.sol))
                steps[(s0, s1)] = [sol.t]
                z = sol.y[:, -1]
        z = eye
        for s0, s1 in reversed(pf.segments):
            if s1 > s0:
                sol = hf._solve(bwd, s1, s0, z, method, rtol, atol)
                lam_pieces.append((s0, s1, sol.sol))
                steps[(s0, s1)].append(sol.t)
                z = sol.y[:, -1]
        x_gl, w_gl = np.polynomial.legendre.leggauss(nodes)
        phi_of = hf._Piecewise(phi_pieces)
        ss, ws = [], []
        for ts in steps.values():  # the panels: every step of either integration
            t = np.unique(np.concatenate(ts))
            a, b = t[:-1], t[1:]
            ss.append(0.5 * (a + b)[:, None] + 0.5 * (b - a)[:, None] * x_gl[None, :])
            ws.append(0.5 * (b - a)[:, None] * w_gl[None, :])
        ss, ws = np.concatenate(ss, axis=None), np.concatenate(ws, axis=None)
        lam_of = hf._Piecewise(lam_pieces[::-1])
        U = np.empty((ss.size, n2, len(rows)))
        W = np.empty((ss.size, len(rows), n2))
        for i, s in enumerate(ss):
            Kinv_out, C = self.field.dJ_factors(ev(s, pf.dense(s)))
            U[i] = lam_of(s).reshape(n2, n2)[:, n:] @ Kinv_out[:, rows]
            W[i] = C[cols] @ phi_of(s).reshape(n2, n2)
        return -np.einsum("i,iaj,ijb->jab", ws, U, W, optimize=True)

    def _xi_guard(self, k, pf=None):
        d = self.cycle.domains[k]
        if self.cycle.edge_from(d.name).strike or self.liftoff == "time":
            return False
        if self.liftoff == "min" and pf is not None:  # force branch active at the event?
            return float(self.durations[k]) - pf.s_end > 1e-9 * float(self.durations[k])
        return True

    def _dPi(self, k, ph, pf, xi, sel):
        """d Pi_k / d xi_j for the force lift-off guard ``g = lam_z(s, x; xi)``, whose gradient
        (and ``dg/ds``) depend on xi even on the orbit: with ``den = grad_g . f- + g_s``,
        ``dPi = -f- dgrad^T / den + f- grad^T d(den) / den^2``."""
        n = self.n
        st = self.xi_structure
        ev = self._evaluator(k, xi)
        d = self.cycle.domains[k]
        row = 3 * list(d.stance).index(self.cycle.edge_from(d.name).lift[0]) + 2
        s, xm = pf.s_end, pf.x_minus
        e = ev(s, xm)
        fm = e["f"]
        grad = e["dz"][n + row]
        gs = float(ph.dguard_ds(s, xm))
        den = float(grad @ fm) + gs
        rows, cols = st.row[sel], st.col[sel]
        kk, m = e["k"], e["m"]

        def kinv_out(ev_):
            E = np.zeros((n + kk + m, m))
            E[n + kk:] = np.eye(m)
            return sla.lu_solve(ev_["lu"], E, check_finite=False)

        Ko = kinv_out(e)
        C = e["dz"][:n] + np.hstack([self.eps**2 * np.eye(n), 2 * self.eps * np.eye(n)])
        dgrad = -Ko[n + row, rows][:, None] * C[cols]  # (p_k, 2n)

        def dlam(s_):  # d lam_row / d xi_j at (s_, xm): -Kinv[n+row, out_r] w_c
            e_ = ev(s_, xm)
            x_ = self.orbit.state(k, s_)
            w = (e_["qdd"] - self.orbit.ddq[k](s_) + 2 * self.eps * (xm[n:] - x_[n:])
                 + self.eps**2 * (xm[:n] - x_[:n]))
            return -kinv_out(e_)[n + row, rows] * w[cols]

        h = 1e-4 * float(self.durations[k])
        dgs = (dlam(s + h) - dlam(s - h)) / (2 * h)
        dden = dgrad @ fm + dgs
        out = -fm[None, :, None] * dgrad[:, None, :] / den
        out += (np.outer(fm, grad)[None] * (dden / den**2)[:, None, None])
        return out


# --------------------------------------------------------------------------- torque laws
class TorqueLawField:
    """Closed-loop field of a torque law ``u(s, x)`` (the PD laws ``vc`` and ``pd``,
    :class:`quadhzd.sim.control.OutputPD`) and its Jacobian.

    In domain ``v`` ``z = (qdd, lam)`` solves ``[[D, -J^T], [J, 0]] z = [B u(x, s) - H;
    -Jdot dq]`` (every motor on: ``B``, not the domain's ``B_v``).  With the residual
    ``R = R_dyn - [B u; 0]`` (``R_dyn`` the one of :func:`contact_residual_gradient`, the same
    CasADi ``contact_dynamics`` as the IO field) the implicit function theorem gives
    ``dz/dx = -K^-1 (dR_dyn/dx - [B du/dx; 0])``, ``K = [[D, -J^T], [J, 0]]``, with
    ``du/dx = -[Kp H_v, Kd H_v]`` on the motors whose clip is not active and 0 on the others
    (the clip makes the field only piecewise smooth: the Jacobian is that of the side the state
    is on).  ``eval(v, s, x, jac)`` -> dict with f, qdd, lam, u, free (+ J, dz)."""

    def __init__(self, robot, cycle, law):
        self.robot, self.cycle, self.law = robot, cycle, law
        self.n = robot.nq
        self.contact = list(law.contact)
        self._contact_data = [m.create_data() for m in self.contact]
        self._grad = [_Buffered(contact_residual_gradient(robot, d.stance)) for d in cycle.domains]
        compile_contact_gradients(robot)
        self.n_calls = 0

    def eval(self, v, s, x, jac=True):
        self.n_calls += 1
        n = self.n
        x = np.asarray(x, float).reshape(-1)
        q, dq = x[:n], x[n:]
        model = self.contact[v]
        data = model.calc(self._contact_data[v], q, dq)
        u, free = self.law.law(v, s, q, dq)
        qdd, lam = model.forward(data, u)
        out = dict(f=np.concatenate([dq, qdd]), qdd=qdd, lam=lam, u=u, free=free)
        if jac:
            G = self._grad[v](q, dq, qdd, lam)[0]
            G[:n] -= model.Bv @ self.law.torque_jacobian(v, free)
            dz = -model.solve(data, G)
            Jcl = np.zeros((2 * n, 2 * n))
            Jcl[:n, n:] = np.eye(n)
            Jcl[n:] = dz[:n]
            out.update(J=Jcl, dz=dz)
        return out


LAW_SWITCHING = {"vc": "contact", "vc+ff": "contact", "pd": "time"}
CORNER_TOL = 1e-6  # fraction of T_v: closer to the corner of a guard and its time rule is refused
CORNER_NEAR = 0.05  # fraction of T_v: a domain ending this close to its corner has two pieces


class LawPoincare(_EdgeMaps):
    """Phases of the half cycle under a PD law (:class:`TorqueLawField`), switched as in MuJoCo.

    ``switching="contact"`` (the ``vc`` law, :func:`quadhzd.playback.playback` with contact
    switching; the constants of :mod:`quadhzd.sim.control`): an edge that strikes a foot ends
    at the striking foot's height reaching 0 moving down, searched from ``CONTACT_MIN_FRAC
    T_v`` on, at ``CONTACT_MAX_FRAC T_v`` at the latest (the timeout); a pure lift-off at the
    lifting foot's normal force falling to ``LIFT_FORCE_FRAC m g`` (from ``CONTACT_MIN_FRAC
    T_v`` on), at ``T_v`` at the latest; a guard already crossed at ``CONTACT_MIN_FRAC T_v``
    (a swing foot below the ground, a force already low) fires there.  Each such end is
    ``min(g(s, x), cap - s)`` reaching 0: on an orbit one of the two is active and the map is
    smooth there (the state-triggered end with its event-time correction, or the time-triggered
    one with none); :meth:`branches` says which, and how far the orbit is from the corner where
    both fire at once (where the map is not differentiable).  ``switching="time"`` (the ``pd``
    law, eq. 9): every domain lasts its designed duration, a strike applies its impact then
    (the simulator's ``switching="time"``, playback's time-based pd).  Resets and section:
    those of :class:`RobotPoincare`.

    ``rule_override`` ``{domain index: "time" | "guard"}``: the other piece of the map at a
    corner (:meth:`pieces`): "time" ends that domain by its time rule alone, "guard" by its
    contact guard alone (no time rule).  ``ground`` ``{domain index: h}``: the strike ending that
    domain fires at foot height ``h`` (m) instead of 0, an unseen step at that touchdown (the
    finite-difference check of :meth:`~quadhzd.stability.law_bmi.LawSensitivity.evaluate`'s
    ground inputs).
    """

    def __init__(self, robot, cycle, law, switching=None, normalize=True, rule_override=None,
                 ground=None):
        switching = switching or LAW_SWITCHING.get(law.label, "contact")
        if switching not in ("contact", "time"):
            raise ValueError(f"switching: expected 'contact' or 'time', got {switching!r}")
        self.robot, self.cycle, self.law, self.switching = robot, cycle, law, switching
        self.durations = np.asarray(law.durations, float)
        self.normalize = bool(normalize)
        self.field = TorqueLawField(robot, cycle, law)
        self.n = robot.nq
        # every domain ended by time: no guard sees the ground, so moving the whole robot
        # vertically is a symmetry as well (the section then drops the base height too)
        self.vertical = switching == "time"
        self.keep = _keep(self.n, vertical=self.vertical)
        self.eps = None
        self.liftoff = "time" if switching == "time" else "force"
        self._impact_jac = {}
        self.rule_override = dict(rule_override or {})
        for v, r in self.rule_override.items():
            if r not in ("time", "guard"):
                raise ValueError(f"rule_override[{v}]: expected 'time' or 'guard', got {r!r}")
        self.ground = {int(v): float(h) for v, h in (ground or {}).items()}

    @classmethod
    def from_gait(cls, gait, law, robot=None, nominal=False, **kw):
        robot = robot or load_robot(gait.robot)
        return cls(robot, gait.cycle, law_controller(robot, gait, law, nominal=nominal), **kw)

    def _reset(self, edge, last):
        """The edge maps of :class:`_EdgeMaps`; with the vertical symmetry the last one also
        moves the robot vertically so that the first domain's stance feet are at height 0 on
        average (:meth:`level`): the section's base height is then a function of the rest."""
        reset, dreset = super()._reset(edge, last)
        if not (last and self.vertical):
            return reset, dreset
        n2 = 2 * self.n

        def reset_v(x):
            y = np.array(reset(x), float)
            y[IZ] -= self.level(y)[0]
            return y

        def dreset_v(x):
            y = np.asarray(reset(x), float)
            N = np.eye(n2)
            N[IZ] -= self.level(y)[1]  # d(y - e_z h(y))/dy
            return N @ np.asarray(dreset(x), float).reshape(n2, n2)
        return reset_v, dreset_v

    def level(self, x):
        """``(h, dh/dx)``: the mean height of the first domain's stance feet at ``x`` (the base
        height for a first domain without stance), the section's vertical reference under time
        switching."""
        n = self.n
        legs = list(self.cycle.domains[0].stance)
        q = np.asarray(x[:n], float)
        dh = np.zeros(2 * n)
        if not legs:
            dh[IZ] = 1.0
            return float(q[IZ]), dh
        pos = self.robot.foot_positions(q)
        h = float(np.mean([pos[LEGS.index(f), 2] for f in legs]))
        dh[:n] = np.asarray(self.robot.foot_jacobians(q, legs), float)[2::3].mean(axis=0)
        return h, dh

    def drift(self, flow_result):
        """What the vertical reduction removes on a flow of :meth:`phases`: ``{"climb"}`` the
        height (m) the stance feet rose over the half cycle (the robot moved up by as much), and
        ``{"strikes"}`` (foot, domain, height above the stance feet it joined) of every strike
        the time rule made; empty without the vertical symmetry."""
        if not self.vertical:
            return {}
        n = self.n
        strikes = []
        for d, pf in zip(self.cycle.domains, flow_result.phases):
            edge = self.cycle.edge_from(d.name)
            if edge.strike:
                foot = edge_guard(edge).foot
                pos = self.robot.foot_positions(np.asarray(pf.x_minus[:n], float))
                ref = float(np.mean([pos[LEGS.index(f), 2] for f in d.stance])) \
                    if d.stance else 0.0
                strikes.append({"foot": foot, "domain": d.name,
                                "height": float(pos[LEGS.index(foot), 2]) - ref})
        last = flow_result.phases[-1]
        edge = self.cycle.edge_from(self.cycle.domains[-1].name)
        y = np.asarray(super()._reset(edge, True)[0](last.x_minus), float)
        return {"climb": self.level(y)[0] - self.level(flow_result.phases[0].x_start)[0],
                "strikes": strikes}

    def _evaluator(self, v):
        fld = self.field
        return _cached_evaluator(lambda s, x, jac: fld.eval(v, s, x, jac=jac))

    def rules(self):
        """Per domain ``(kind, min_time, cap)``: kind "strike", "liftoff" or "time"."""
        out = []
        for v, d in enumerate(self.cycle.domains):
            edge, T = self.cycle.edge_from(d.name), float(self.durations[v])
            if self.switching == "time" or not (edge.strike or edge.lift):
                out.append(("time", 0.0, T))
            elif self.rule_override.get(v) == "time":
                out.append(("time", 0.0, CONTACT_MAX_FRAC * T if edge.strike else T))
            elif edge.strike:
                out.append(("strike", CONTACT_MIN_FRAC * T, CONTACT_MAX_FRAC * T))
            else:
                out.append(("liftoff", CONTACT_MIN_FRAC * T, T))
        return out

    def _guard(self, v, ev):
        """(g, dg/dx, dg/ds) of domain ``v``'s contact guard (without its time rule)."""
        rb, n, d = self.robot, self.n, self.cycle.domains[v]
        guard = edge_guard(self.cycle.edge_from(d.name))
        if guard.kind == "strike":
            li, leg, h = LEGS.index(guard.foot), guard.foot, self.ground.get(v, 0.0)
            return (lambda s, x: float(rb.foot_positions(x[:n])[li, 2]) - h,
                    lambda s, x: np.concatenate([rb.foot_jacobians(x[:n], [leg])[2], np.zeros(n)]),
                    lambda s, x: 0.0)
        row = 3 * list(d.stance).index(guard.foot) + 2
        level = LIFT_FORCE_FRAC * rb.mass * G
        h = 1e-4 * float(self.durations[v])

        def g(s, x):
            return float(ev(s, x, jac=False)["lam"][row]) - level

        def gs(s, x):
            # the force depends on s through the desired outputs and the feed-forward torque,
            # which is linear between samples (sim.runs.FeedForward): a kink at every sample,
            # the last one where the recording ended, at the lift-off itself.  The guard is
            # crossed as s grows, so its rate is the one from the left: a backward difference
            # (second order), not a central one that averages the slopes across the kink.
            return (3.0 * g(s, x) - 4.0 * g(s - h, x) + g(s - 2.0 * h, x)) / (2.0 * h)
        return g, (lambda s, x: ev(s, x)["dz"][n + row]), gs

    def phases(self):
        out = []
        V = len(self.cycle.domains)
        for v, (d, (kind, tmin, cap)) in enumerate(zip(self.cycle.domains, self.rules())):
            edge = self.cycle.edge_from(d.name)
            ev = self._evaluator(v)
            reset, dreset = self._reset(edge, last=(v == V - 1 and self.normalize))
            kw = dict(name=d.name, f=lambda s, x, ev=ev: ev(s, x, jac=False)["f"],
                      dfdx=lambda s, x, ev=ev: ev(s, x)["J"], reset=reset, dreset=dreset)
            if kind == "time":
                kw.update(duration=cap)
            else:
                g, gx, gs = self._guard(v, ev)
                tol = 1e-9 * float(self.durations[v])

                max_time = cap + 0.25 * float(self.durations[v])
                if self.rule_override.get(v) == "guard":  # no time rule
                    cap, max_time = math.inf, max_time + 0.25 * float(self.durations[v])

                def on_time(s, cap=cap, tol=tol):
                    return cap - s <= tol
                kw.update(guard=lambda s, x, g=g, cap=cap: min(g(s, x), cap - s),
                          dguard_dx=lambda s, x, gx=gx, on_time=on_time: (
                              np.zeros(2 * self.n) if on_time(s) else gx(s, x)),
                          dguard_ds=lambda s, x, gs=gs, on_time=on_time: (
                              -1.0 if on_time(s) else gs(s, x)),
                          min_time=tmin, max_time=max_time,
                          fire_at_min_time=True)
            out.append(hf.Phase(**kw))
        return out

    def branches(self, flow_result):
        """Per domain: ``{"domain", "rule", "end", "cap", "margin"}`` on the flow
        ``flow_result`` (:func:`~quadhzd.stability.core.hybrid_flow.flow` of :meth:`phases`):
        ``rule`` "strike"/"liftoff" (the contact guard fired first), "time" (the time rule
        did, or the domain is time-triggered), "early" (the guard had crossed by the time it
        is first checked); ``margin`` the distance to the corner as a
        fraction of ``T_v`` (the time the other rule is away, to first order; inf for a
        time-triggered domain)."""
        out = []
        for v, (pf, (kind, _tmin, cap)) in enumerate(zip(flow_result.phases, self.rules())):
            T = float(self.durations[v])
            entry = dict(domain=self.cycle.domains[v].name, rule="time", end=pf.s_end, cap=cap,
                         margin=math.inf)
            if kind != "time" and pf.time_triggered:  # fired at CONTACT_MIN_FRAC T_v
                entry.update(rule="early", margin=self._early_margin(v, pf))
            elif kind != "time":
                if cap - pf.s_end > 1e-9 * T:
                    entry.update(rule=kind, margin=(cap - pf.s_end) / T)
                else:
                    g, gx, gs = self._guard(v, self._evaluator(v))
                    xm = pf.x_minus
                    ev = self._evaluator(v)(pf.s_end, xm, jac=True)
                    rate = float(gx(pf.s_end, xm) @ ev["f"]) + float(gs(pf.s_end, xm))
                    gv = g(pf.s_end, xm)
                    entry["margin"] = gv / (-rate * T) if rate < 0 else math.inf
            out.append(entry)
        return out

    def pieces(self, branches, near=CORNER_NEAR):
        """The pieces of the map near its orbit's corners: ``rule_override`` dicts, first ``{}``
        (the orbit's own piece), then every combination of the other rule at the domains whose
        end is within ``near`` T_v of its corner (``branches`` from :meth:`branches`): a small
        perturbation moves the end from one rule to the other, so near a corner the map is
        piecewise smooth and a certificate must hold on every piece.  Each piece is linearized
        at the corner (:meth:`piece_jacobian`)."""
        import itertools

        near_v = []
        for v, (b, (kind, _t, _c)) in enumerate(zip(branches, self.rules())):
            if kind != "time" and b["rule"] in ("strike", "liftoff", "time") \
                    and b["margin"] < near:
                near_v.append((v, "guard" if b["rule"] == "time" else "time"))
        out = []
        for pick in itertools.product((False, True), repeat=len(near_v)):
            out.append({v: r for (v, r), on in zip(near_v, pick) if on})
        return out

    def end_rule(self, v, pf):
        """How domain ``v`` ended on its flow ``pf`` (a :class:`PhaseFlow` of :meth:`phases`):
        ``"guard"`` (its contact guard, with the event-time correction) or ``"time"`` (its time
        rule, a guard already crossed at its first check, or a time-triggered domain)."""
        kind, _tmin, cap = self.rules()[v]
        if kind == "time" or pf.time_triggered \
                or cap - pf.s_end <= 1e-9 * float(self.durations[v]):
            return "time"
        return "guard"

    def guard_terms(self, v, pf):
        """``(f-, dg/dx, dg/ds)`` of domain ``v``'s contact guard (:meth:`_guard`, without its
        time rule) at the end of its flow ``pf``, whichever rule ended it there."""
        ev = self._evaluator(v)
        s, xm = float(pf.s_end), np.asarray(pf.x_minus, float)
        _g, gx, gs = self._guard(v, ev)
        return (np.asarray(ev(s, xm, jac=False)["f"], float), np.asarray(gx(s, xm), float),
                float(gs(s, xm)))

    def corner_projection(self, v, pf, rule):
        """The saltation projection of domain ``v`` at the end of its flow ``pf`` had ``rule``
        ended it there: ``I`` for ``"time"``, ``I - f- dg^T / (dg . f- + g_s)`` for
        ``"guard"`` (the contact guard's event-time correction, even if the time rule fired)."""
        n2 = 2 * self.n
        if rule == "time":
            return np.eye(n2)
        if rule != "guard":
            raise ValueError(f"rule: expected 'time' or 'guard', got {rule!r}")
        fm, dg, gs = self.guard_terms(v, pf)
        den = float(dg @ fm) + gs
        if not den < 0.0:
            raise ValueError(f"domain {self.cycle.domains[v].name}: its contact guard is not "
                             f"falling at the end of its flow (rate {den:.3e}): no corner there")
        return np.eye(n2) - np.outer(fm, dg) / den

    def piece_jacobian(self, lin, rules):
        """The full Jacobian of the piece ``rules`` (a ``rule_override`` of :meth:`pieces`) at
        the corner, from ``lin`` (:func:`~quadhzd.stability.core.hybrid_flow.linearize` of this
        map's own piece at its fixed point): the same flow and transition matrices, the domains
        of ``rules`` with the other rule's saltation (:meth:`corner_projection`).

        At the corner both rules fire together and both pieces have the same flow; the orbit is
        within ``CORNER_NEAR`` T_v of it, so this is each piece's Jacobian to first order in
        that distance.  Integrating the other rule from the fixed point instead would follow
        the guard rule past the designed duration, where the deployed law never runs (its time
        rule ends the domain there) and a recorded feed-forward is only held."""
        n2 = 2 * self.n
        A = np.eye(n2)
        for k, (Phi, Pi, D, pf) in enumerate(zip(lin.Phi, lin.Pi, lin.DDelta, lin.orbit.phases)):
            if k in rules:
                Pi = self.corner_projection(k, pf, rules[k])
            A = D @ Pi @ Phi @ A
        return A

    def with_rules(self, rule_override=None, ground=None):
        """This map with ``rule_override`` (one piece of :meth:`pieces`) and ``ground`` (None:
        this map's own)."""
        return LawPoincare(self.robot, self.cycle, self.law, switching=self.switching,
                           normalize=self.normalize,
                           rule_override=self.rule_override if rule_override is None
                           else rule_override,
                           ground=self.ground if ground is None else ground)

    def _early_margin(self, v, pf):
        """How far (fraction of T_v, to first order) the guard of a domain that fired at its
        first check is from not having crossed yet: ``-g / (dg/ds along the flow)``."""
        g, gx, gs = self._guard(v, self._evaluator(v))
        s, xm = pf.s_end, pf.x_minus
        ev = self._evaluator(v)(s, xm, jac=True)
        rate = float(gx(s, xm) @ ev["f"]) + float(gs(s, xm))
        return -g(s, xm) / (abs(rate) * float(self.durations[v])) if rate != 0 else math.inf


def structural_generators(x, nq=18):
    """Generators of the symmetry group at ``x``: x translation, y translation, yaw rotation
    (about the world z axis through the origin)."""
    n2 = 2 * nq
    ex, ey, vpsi = np.zeros(n2), np.zeros(n2), np.zeros(n2)
    ex[IX], ey[IY] = 1.0, 1.0
    vpsi[IX], vpsi[IY], vpsi[IYAW] = -x[IY], x[IX], 1.0
    vpsi[nq + IX], vpsi[nq + IY] = -x[nq + IY], x[nq + IX]
    return ex, ey, vpsi


@dataclass
class Timer:
    times: dict = field(default_factory=dict)

    def __call__(self, name):
        timer = self

        class _Ctx:
            def __enter__(self):
                self.t = time.perf_counter()

            def __exit__(self, *a):
                timer.times[name] = timer.times.get(name, 0.0) + time.perf_counter() - self.t
        return _Ctx()


def _finite(x):
    return bool(np.all(np.isfinite(x))) and not math.isnan(float(np.sum(x)))

"""Flow, return map and first-order sensitivities of a periodic hybrid system.

Robot-independent numeric core (numpy + scipy only).  A cycle is an ordered list of
:class:`Phase` objects.  Each phase has its **own local clock** ``s`` that restarts at 0 when
the phase begins (time-based HZD controllers whose phase variable resets at each domain
start), a vector field ``xdot = f(s, x)`` and a reset ``x+ = Delta(x-)`` applied at its end.
A phase ends either at a fixed local time (``duration``) or at the first crossing of a guard
``g(s, x)`` from > 0 to < 0 after ``min_time``.

The Poincare section is "just after the last reset": the return map is
``P(x0) = Delta_N(phi_N(... Delta_1(phi_1(x0))))`` where ``phi_k`` flows phase ``k`` from
``s = 0`` to its end.

Jacobian of the return map (phase-local clocks)
-----------------------------------------------
Let ``x(s; x0)`` be the flow of phase ``k`` and ``Phi(s) = dx/dx0`` (``Phi' = J Phi``,
``Phi(0) = I``, ``J = df/dx`` along the orbit).  If the phase ends at ``tau(x0)`` with
``g(tau, x(tau; x0)) = 0``, implicit differentiation gives
``dtau/dx0 = -grad_g^T Phi / (grad_g . f- + dg/ds)``, hence the end state
``x-(x0) = x(tau(x0); x0)`` has

    dx-/dx0 = Pi Phi(tau),   Pi = I - f- grad_g^T / (grad_g . f- + dg/ds),

with ``f- = f(tau, x-)``.  For a time-triggered end ``tau`` is constant and ``Pi = I``.  The next
phase starts its own clock at 0 whatever ``tau`` was, so the shift of the event time does
**not** propagate (no ``f+`` term) and

    A = dP/dx0 = DDelta_N Pi_N Phi_N ... DDelta_1 Pi_1 Phi_1.

With a *global* clock (a monodromy map over a fixed total time, or a next phase whose vector
field depends on absolute time) the classical saltation matrix
``Xi = DDelta + (f+ - DDelta f-) grad_g^T / (grad_g . f-)`` would appear instead; it does not
apply here.  The formula above is checked against finite differences in
``tests/test_stability_core.py`` (including a non-autonomous phase after a state-triggered
transition, where the ``f+`` version would be wrong).

Structural eigenvalues of this section
--------------------------------------
No clock state is needed: every phase restarts its own clock.  If the last phase is
state-triggered with ``dg/ds = 0``, ``Pi_N f- = 0`` so ``A`` has an exact eigenvalue 0 (the
image of ``P`` lies in ``Delta_N(guard)``); with ``dg/ds != 0`` (time-varying guards) ``Pi`` is
invertible and no such eigenvalue appears.  States that do not return (horizontal position,
unregulated yaw) give eigenvalue 1 and must be removed by the caller before BMI design.

Sensitivity to controller parameters xi
---------------------------------------
If xi changes the feedback only off the orbit, the orbit, event times, ``f-``, guards, resets
and ``Pi`` are independent of xi, and ``dPhi_k/dxi_l = Psi_{k,l}`` with
``Psi' = J Psi + (dJ/dxi_l) Phi``, ``Psi(0) = 0``.  With ``M_k = DDelta_k Pi_k Phi_k`` and
``A = M_N ... M_1`` the product rule gives
``dA/dxi_l = sum_k M_N..M_{k+1} (DDelta_k Pi_k Psi_{k,l}) M_{k-1}..M_1``.

Numerics
--------
The state is integrated once with ``solve_ivp`` (DOP853 by default, Radau selectable) and
dense output; events are located by scipy's root finder on the dense output (``xtol`` about
``4 eps``).  The variational equations (``Phi`` and all ``Psi_l`` jointly) are then integrated
along the *stored* orbit, evaluating ``J(s, x(s))`` on the dense interpolant, with the same
``rtol``/``atol`` (defaults 1e-10); the interpolant error is of the order of the step error,
so the Jacobian is accurate to roughly ``1e2 * rtol`` times the conditioning of the flow.  Pass
``reintegrate_state=True`` to integrate ``(x, Phi, Psi)`` jointly instead (each phase over
the already-located ``[0, tau]``).  For finite differences use tight tolerances (1e-12).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

__all__ = [
    "Phase",
    "PhaseFlow",
    "FlowResult",
    "Linearization",
    "GuardNotReachedError",
    "HybridFlowError",
    "flow",
    "return_map",
    "linearize",
    "jacobian_variational",
    "jacobian_fd",
    "sensitivity",
    "jacobian_at",
    "make_evaluate",
    "fixed_point",
]


class HybridFlowError(RuntimeError):
    """A hybrid trajectory could not be computed (integration failure, grazing guard...)."""


class GuardNotReachedError(HybridFlowError):
    """A phase's guard did not cross zero (from > 0 to < 0) before ``max_time``."""


@dataclass(frozen=True)
class Phase:
    """One continuous phase of the cycle followed by its reset map.

    Exactly one of ``duration`` (time-triggered end at ``s = duration``) and ``guard``
    (state-triggered end at the first zero crossing of ``g(s, x)`` from > 0 to < 0 in
    ``[min_time, max_time]``) must be given.  ``g`` must be positive at ``s = min_time``
    (zero is tolerated; negative raises, unless ``fire_at_min_time``: then the phase ends at
    ``min_time`` at once, a time-triggered end with ``Pi = I``, as a switch that checks its
    guard only from ``min_time`` on and finds it already crossed).  ``dguard_dx`` defaults to central finite
    differences of ``guard``, ``dguard_ds`` to 0.  ``dJdxi(s, x)`` returns the ``(p, n, n)``
    derivative of ``dfdx`` w.r.t. the controller parameters, or the same blocks stacked
    vertically as ``(p * n, n)`` (reshaped in C order; a CasADi ``vertcat`` of the ``p``
    blocks works); all phases of a cycle must use the same ``p``; ``None`` means this phase
    does not depend on xi.  Any return type accepted by ``np.asarray`` works (CasADi DM too):
    vectors are flattened, ``f`` may return an ``(n, 1)`` column.
    """

    name: str
    f: Callable[[float, np.ndarray], np.ndarray]
    dfdx: Callable[[float, np.ndarray], np.ndarray]
    reset: Callable[[np.ndarray], np.ndarray]
    dreset: Callable[[np.ndarray], np.ndarray]
    duration: float | None = None
    guard: Callable[[float, np.ndarray], float] | None = None
    dguard_dx: Callable[[float, np.ndarray], np.ndarray] | None = None
    dguard_ds: Callable[[float, np.ndarray], float] | None = None
    min_time: float = 0.0
    max_time: float = 10.0
    dJdxi: Callable[[float, np.ndarray], np.ndarray] | None = None
    fire_at_min_time: bool = False

    def __post_init__(self):
        if (self.duration is None) == (self.guard is None):
            raise ValueError(f"phase {self.name!r}: give exactly one of duration= or guard=")
        if self.duration is not None and not self.duration > 0:
            raise ValueError(f"phase {self.name!r}: duration must be > 0, got {self.duration}")
        if self.guard is not None and not (0 <= self.min_time < self.max_time):
            raise ValueError(
                f"phase {self.name!r}: need 0 <= min_time < max_time, got "
                f"{self.min_time}, {self.max_time}"
            )

    @property
    def time_triggered(self) -> bool:
        return self.duration is not None

    def grad_guard(self, s: float, x: np.ndarray) -> np.ndarray:
        if self.dguard_dx is not None:
            return np.asarray(self.dguard_dx(s, x), dtype=float).reshape(-1)
        n = x.size
        out = np.empty(n)
        for i in range(n):
            h = 1e-6 * max(1.0, abs(x[i]))
            e = np.zeros(n)
            e[i] = h
            out[i] = (self.guard(s, x + e) - self.guard(s, x - e)) / (2 * h)
        return out


class _Piecewise:
    """Dense output over consecutive segments ``[(s0, s1, OdeSolution), ...]``."""

    def __init__(self, pieces):
        self.pieces = pieces
        self.breaks = np.array([p[1] for p in pieces])

    def __call__(self, s):
        i = int(np.searchsorted(self.breaks[:-1], s, side="left"))
        return self.pieces[i][2](s)


@dataclass
class PhaseFlow:
    """Trajectory of one phase: ``x_start -> x_minus`` over local time ``[0, s_end]``."""

    name: str
    s_end: float
    x_start: np.ndarray
    x_minus: np.ndarray
    x_plus: np.ndarray
    t: np.ndarray  # solver steps (local time)
    y: np.ndarray  # (n, len(t)) states at those steps
    dense: Callable[[float], np.ndarray]  # x(s) for s in [0, s_end]
    segments: list  # [(s0, s1)] integration segments (split at min_time)
    time_triggered: bool  # the end did not depend on a guard (a duration, or fire_at_min_time)

    def sample(self, num: int = 101) -> tuple[np.ndarray, np.ndarray]:
        """``(s, X)`` with ``num`` equally spaced local times and ``X`` of shape (n, num)."""
        s = np.linspace(0.0, self.s_end, num)
        return s, np.column_stack([self.dense(si) for si in s])


@dataclass
class FlowResult:
    phases: list[PhaseFlow]
    x_final: np.ndarray  # after the last reset (the Poincare section)

    @property
    def event_times(self) -> np.ndarray:
        """Local end time of every phase."""
        return np.array([p.s_end for p in self.phases])

    @property
    def period(self) -> float:
        return float(self.event_times.sum())


MAX_EVALS = 50_000  # right-hand-side evaluations per integration before giving up (a half
# cycle of the Vision 60 trot at rtol 1e-12 takes a few thousand)


class _Budget:
    """Counts evaluations of ``fun`` and stops an integration that crawls (a closed loop so
    unstable, or so stiff near a singular configuration, that the step size collapses)."""

    def __init__(self, fun, limit):
        self.fun, self.limit, self.n = fun, limit, 0

    def __call__(self, s, x):
        self.n += 1
        if self.n > self.limit:
            raise HybridFlowError(f"integration stopped after {self.limit} evaluations at "
                                  f"s = {s:.6g} (the step size collapsed)")
        if not np.all(np.isfinite(x)):
            raise HybridFlowError(f"the state became non-finite at s = {s:.6g} (the closed loop diverged)")
        try:
            out = self.fun(s, x)
        except (np.linalg.LinAlgError, FloatingPointError) as exc:  # e.g. a singular contact system
            raise HybridFlowError(f"the closed-loop dynamics failed at s = {s:.6g} ({exc})") from None
        return out


def _solve(fun, s0, s1, x0, method, rtol, atol, events=None, dense=True):
    sol = solve_ivp(_Budget(fun, MAX_EVALS), (s0, s1), x0, method=method, rtol=rtol, atol=atol,
                    dense_output=dense, events=events)
    if sol.status == -1:
        raise HybridFlowError(f"integration failed on [{s0}, {s1}]: {sol.message}")
    return sol


def _flow_phase(ph: Phase, x0, method, rtol, atol) -> PhaseFlow:
    fun = lambda s, x: np.asarray(ph.f(s, x), dtype=float).reshape(-1)  # noqa: E731
    pieces, ts, ys = [], [], []
    if ph.time_triggered:
        sol = _solve(fun, 0.0, float(ph.duration), x0, method, rtol, atol)
        pieces.append((0.0, float(ph.duration), sol.sol))
        ts.append(sol.t), ys.append(sol.y)
        s_end, x_minus = float(ph.duration), sol.y[:, -1].copy()
    else:
        x = x0
        if ph.min_time > 0:
            sol = _solve(fun, 0.0, ph.min_time, x0, method, rtol, atol)
            pieces.append((0.0, ph.min_time, sol.sol))
            ts.append(sol.t), ys.append(sol.y)
            x = sol.y[:, -1]
        g0 = float(ph.guard(ph.min_time, x))
        if g0 < 0 and ph.fire_at_min_time and ph.min_time > 0:
            s_end, x_minus = float(ph.min_time), np.asarray(x, dtype=float).copy()
            x_plus = np.asarray(ph.reset(x_minus), dtype=float).reshape(-1)
            return PhaseFlow(
                name=ph.name, s_end=s_end, x_start=np.array(x0, dtype=float), x_minus=x_minus,
                x_plus=x_plus, t=np.concatenate(ts), y=np.concatenate(ys, axis=1),
                dense=_Piecewise(pieces), segments=[(a, b) for a, b, _ in pieces],
                time_triggered=True)
        if g0 < 0:
            raise HybridFlowError(
                f"phase {ph.name!r}: guard is already negative ({g0:.3e}) at s = min_time = "
                f"{ph.min_time}; raise min_time or check the initial state"
            )
        ev = lambda s, x: float(ph.guard(s, x))  # noqa: E731
        ev.terminal, ev.direction = True, -1
        sol = _solve(fun, ph.min_time, ph.max_time, x, method, rtol, atol, events=[ev])
        if sol.status != 1 or len(sol.t_events[0]) == 0:
            raise GuardNotReachedError(
                f"phase {ph.name!r}: guard did not cross zero (from >0 to <0) for s in "
                f"[{ph.min_time}, {ph.max_time}] (g at the end = {ev(sol.t[-1], sol.y[:, -1]):.3e})"
            )
        s_end = float(sol.t_events[0][0])
        x_minus = np.asarray(sol.y_events[0][0], dtype=float).copy()
        pieces.append((ph.min_time, s_end, sol.sol))
        ts.append(sol.t), ys.append(sol.y)
    x_plus = np.asarray(ph.reset(x_minus), dtype=float).reshape(-1)
    return PhaseFlow(
        name=ph.name, s_end=s_end, x_start=np.array(x0, dtype=float), x_minus=x_minus,
        x_plus=x_plus, t=np.concatenate(ts), y=np.concatenate(ys, axis=1),
        dense=_Piecewise(pieces), segments=[(a, b) for a, b, _ in pieces],
        time_triggered=ph.time_triggered,
    )


def flow(phases: Sequence[Phase], x0, rtol=1e-10, atol=1e-10, method="DOP853") -> FlowResult:
    """Integrate one cycle from ``x0`` (on the section, i.e. at ``s = 0`` of phase 1).

    ``method`` is any ``solve_ivp`` method ("DOP853", "Radau", ...).  Raises
    :class:`GuardNotReachedError` naming the phase if a guard never fires.
    """
    x = np.asarray(x0, dtype=float).reshape(-1).copy()
    out = []
    for ph in phases:
        pf = _flow_phase(ph, x, method, rtol, atol)
        out.append(pf)
        x = pf.x_plus
    return FlowResult(phases=out, x_final=x.copy())


def return_map(phases: Sequence[Phase], x0, rtol=1e-10, atol=1e-10, method="DOP853"):
    """``P(x0)``: the state just after the last phase's reset."""
    return flow(phases, x0, rtol=rtol, atol=atol, method=method).x_final


@dataclass
class Linearization:
    """First-order data of the return map at ``x0``.

    ``A = M_N ... M_1`` with ``M_k = DDelta_k Pi_k Phi_k``; ``dA[l] = dA/dxi_l`` (or None).
    """

    A: np.ndarray
    dA: np.ndarray | None
    Phi: list[np.ndarray]
    Pi: list[np.ndarray]
    DDelta: list[np.ndarray]
    Psi: list[np.ndarray | None]  # per phase (p, n, n) or None
    orbit: FlowResult


def _variational(ph: Phase, pf: PhaseFlow, n, with_psi, p, method, rtol, atol, joint):
    """Integrate ``Phi`` (and ``Psi``, shape (p,n,n)) over the phase; returns (Phi, Psi)."""
    use_psi = with_psi and ph.dJdxi is not None and p > 0
    nn = n * n
    m = nn * (1 + (p if use_psi else 0))

    def rhs(s, z):
        if joint:
            x, z = z[:n], z[n:]
        else:
            x = pf.dense(s)
        J = np.asarray(ph.dfdx(s, x), dtype=float).reshape(n, n)
        Phi = z[:nn].reshape(n, n)
        dPhi = J @ Phi
        if not use_psi:
            out = dPhi.reshape(-1)
        else:
            Psi = z[nn:].reshape(p, n, n)
            dJ = np.asarray(ph.dJdxi(s, x), dtype=float).reshape(p, n, n)
            dPsi = np.matmul(J, Psi) + np.matmul(dJ, Phi)
            out = np.concatenate([dPhi.reshape(-1), dPsi.reshape(-1)])
        if joint:
            return np.concatenate([np.asarray(ph.f(s, x), dtype=float).reshape(-1), out])
        return out

    z = np.zeros(m)
    z[:nn] = np.eye(n).reshape(-1)
    if joint:
        z = np.concatenate([pf.x_start, z])
    for s0, s1 in pf.segments:
        if s1 <= s0:
            continue
        sol = _solve(rhs, s0, s1, z, method, rtol, atol, dense=False)
        z = sol.y[:, -1]
    if joint:
        z = z[n:]
    Phi = z[:nn].reshape(n, n)
    Psi = z[nn:].reshape(p, n, n) if use_psi else None
    return Phi, Psi


def _projection(ph: Phase, pf: PhaseFlow, n) -> np.ndarray:
    if pf.time_triggered:
        return np.eye(n)
    s, xm = pf.s_end, pf.x_minus
    fm = np.asarray(ph.f(s, xm), dtype=float).reshape(-1)
    dg = ph.grad_guard(s, xm)
    gs = 0.0 if ph.dguard_ds is None else float(ph.dguard_ds(s, xm))
    den = float(dg @ fm) + gs
    scale = np.linalg.norm(dg) * np.linalg.norm(fm) + abs(gs)
    if abs(den) <= 1e-9 * max(scale, 1e-300):
        raise HybridFlowError(
            f"phase {ph.name!r}: grazing guard at s = {s:.6g} (dg/ds along the flow = {den:.3e})"
        )
    return np.eye(n) - np.outer(fm, dg) / den


def _num_params(phases, orbit) -> int:
    for ph, pf in zip(phases, orbit.phases):
        if ph.dJdxi is not None:
            d = np.asarray(ph.dJdxi(0.0, pf.x_start), dtype=float)
            return int(d.shape[0]) if d.ndim == 3 else int(d.size // pf.x_start.size ** 2)
    return 0


def linearize(phases: Sequence[Phase], x0, *, sensitivities=False, saltation=True,
              rtol=1e-10, atol=1e-10, method="DOP853", reintegrate_state=False,
              orbit: FlowResult | None = None) -> Linearization:
    """Jacobian ``A`` of the return map at ``x0`` and, if asked, ``dA/dxi`` (shape (p,n,n)).

    One state integration (skipped if ``orbit`` from :func:`flow` at ``x0`` is passed), then
    one variational integration per phase along the stored orbit (see module docstring).
    """
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    n = x0.size
    if orbit is None:
        orbit = flow(phases, x0, rtol=rtol, atol=atol, method=method)
    p = _num_params(phases, orbit) if sensitivities else 0
    Phis, Pis, Ds, Psis, Ms = [], [], [], [], []
    for ph, pf in zip(phases, orbit.phases):
        Phi, Psi = _variational(ph, pf, n, sensitivities, p, method, rtol, atol,
                                reintegrate_state)
        Pi = _projection(ph, pf, n) if saltation else np.eye(n)
        D = np.asarray(ph.dreset(pf.x_minus), dtype=float).reshape(n, n)
        Phis.append(Phi), Pis.append(Pi), Ds.append(D), Psis.append(Psi)
        Ms.append(D @ Pi @ Phi)
    N = len(Ms)
    # right[k] = M_{k-1} ... M_1 (I for k = 0); left[k] = M_N ... M_{k+1}
    right = [np.eye(n)]
    for M in Ms:
        right.append(M @ right[-1])
    A = right[-1]
    dA = None
    if sensitivities:
        left = [np.eye(n)] * N
        acc = np.eye(n)
        for k in range(N - 1, -1, -1):
            left[k] = acc
            acc = acc @ Ms[k]
        dA = np.zeros((p, n, n))
        for k in range(N):
            if Psis[k] is not None:
                dM = np.matmul(Ds[k] @ Pis[k], Psis[k])  # (p, n, n)
                dA += np.matmul(np.matmul(left[k], dM), right[k])
    return Linearization(A=A, dA=dA, Phi=Phis, Pi=Pis, DDelta=Ds, Psi=Psis, orbit=orbit)


def jacobian_variational(phases: Sequence[Phase], x0, saltation=True, rtol=1e-10, atol=1e-10,
                         method="DOP853", reintegrate_state=False) -> np.ndarray:
    """``A = dP/dx0 = DDelta_N Pi_N Phi_N ... DDelta_1 Pi_1 Phi_1`` (phase-local clocks).

    ``saltation=False`` drops the event-time correction (``Pi = I``); that is wrong for any
    state-triggered phase and exists only to show the term matters.
    """
    return linearize(phases, x0, saltation=saltation, rtol=rtol, atol=atol, method=method,
                     reintegrate_state=reintegrate_state).A


def sensitivity(phases: Sequence[Phase], x0, rtol=1e-10, atol=1e-10, method="DOP853",
                reintegrate_state=False) -> np.ndarray:
    """``dA/dxi`` as an array of shape ``(p, n, n)`` (``dA[l] = dA/dxi_l``).

    Valid when xi changes the feedback only off the orbit (the orbit through ``x0`` does not
    depend on xi).  Use :func:`linearize` with ``sensitivities=True`` to get ``A`` as well.
    """
    return linearize(phases, x0, sensitivities=True, rtol=rtol, atol=atol, method=method,
                     reintegrate_state=reintegrate_state).dA


def jacobian_fd(phases: Sequence[Phase], x0, h=None, rtol=1e-12, atol=1e-12,
                method="DOP853") -> np.ndarray:
    """Central finite differences of :func:`return_map`.

    Step ``h_i = h * max(1, |x0_i|)`` with ``h`` defaulting to ``rtol ** (1/3)`` (balances
    truncation ``O(h^2)`` against integration error ``O(rtol / h)``).
    """
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    n = x0.size
    h = rtol ** (1.0 / 3.0) if h is None else h
    A = np.empty((n, n))
    for i in range(n):
        hi = h * max(1.0, abs(x0[i]))
        e = np.zeros(n)
        e[i] = hi
        xp = return_map(phases, x0 + e, rtol=rtol, atol=atol, method=method)
        xm = return_map(phases, x0 - e, rtol=rtol, atol=atol, method=method)
        A[:, i] = (xp - xm) / (2 * hi)
    return A


def jacobian_at(phases_factory: Callable[[np.ndarray], Sequence[Phase]], x0, xi,
                sensitivities=True, **kw):
    """``(A, dA)`` at parameters ``xi`` for cycles built by ``phases_factory(xi)``.

    ``x0`` is the fixed point, which must not depend on xi (check it with :func:`return_map`
    or :func:`fixed_point`).  ``dA`` is None when ``sensitivities=False``.  ``kw`` go to
    :func:`linearize` (rtol, atol, method, reintegrate_state).
    """
    lin = linearize(phases_factory(np.asarray(xi, dtype=float)), x0,
                    sensitivities=sensitivities, **kw)
    return lin.A, lin.dA


def make_evaluate(phases_factory: Callable[[np.ndarray], Sequence[Phase]], x0, **kw):
    """Callables for :func:`quadhzd.stability.core.bmi.stabilize`: ``evaluate(xi) -> (A, dA)`` and
    ``evaluate_jacobian(xi) -> A`` (no sensitivities: cheaper for trial points)."""

    def evaluate(xi):
        return jacobian_at(phases_factory, x0, xi, sensitivities=True, **kw)

    def evaluate_jacobian(xi):
        return jacobian_at(phases_factory, x0, xi, sensitivities=False, **kw)[0]

    return evaluate, evaluate_jacobian


@dataclass
class FixedPoint:
    x: np.ndarray
    residual: float
    iterations: int
    converged: bool
    history: list = field(default_factory=list)
    orbit: FlowResult | None = None  # the flow from ``x`` (at the fixed point's rtol) when converged


def fixed_point(phases: Sequence[Phase], x_guess, tol=1e-10, max_iter=30, rtol=1e-12,
                atol=1e-12, method="DOP853", jacobian_rtol=1e-9, damped=False) -> FixedPoint:
    """Newton's method on ``P(x) - x = 0`` with the variational Jacobian.

    ``damped``: a step that does not reduce the residual is halved (up to 6 times, and a flow
    that fails counts as no reduction); the last trial is taken anyway.  For a map that is
    only piecewise smooth (a guard or its time rule firing, a clipped torque) from a guess far
    from the fixed point, where a full step can land on another branch.

    The step solves ``(A - I) dx = -(P(x) - x)`` in the least-squares sense (``lstsq``), so
    neutral directions (eigenvalue 1 of ``A``) are left alone.  Stops at ``||P(x)-x|| < tol``.
    The residual comes from the flow at ``rtol``/``atol``; the Jacobian of each step from the
    variational equations along that flow at ``max(rtol, jacobian_rtol)`` (a step needs the
    Jacobian to a few digits only: Newton stays quadratic until the residual is near the
    Jacobian's error, far below ``tol`` here), and not at all once the residual meets ``tol``.
    A converged result keeps that last flow from ``x`` (``orbit``): a linearization at the fixed
    point can run along it (:func:`linearize` ``orbit=``) instead of integrating the cycle again.
    """
    x = np.asarray(x_guess, dtype=float).reshape(-1).copy()
    hist = []
    jrtol = max(rtol, jacobian_rtol)
    jatol = max(atol, jacobian_rtol)
    for it in range(max_iter + 1):
        orbit = flow(phases, x, rtol=rtol, atol=atol, method=method)
        r = orbit.x_final - x
        res = float(np.linalg.norm(r))
        hist.append(res)
        if res < tol:
            return FixedPoint(x, res, it, True, hist, orbit)
        if it == max_iter or not math.isfinite(res):
            break
        lin = linearize(phases, x, rtol=jrtol, atol=jatol, method=method, orbit=orbit)
        try:
            dx = np.linalg.lstsq(lin.A - np.eye(x.size), -r, rcond=None)[0]
        except np.linalg.LinAlgError:
            break
        if not np.all(np.isfinite(dx)):
            break
        if damped:
            step = 1.0
            for _ in range(6):
                try:
                    trial = flow(phases, x + step * dx, rtol=rtol, atol=atol, method=method)
                    if np.linalg.norm(trial.x_final - x - step * dx) < res:
                        break
                except HybridFlowError:
                    pass
                step *= 0.5
            dx = step * dx
        x = x + dx
    return FixedPoint(x, res, it, False, hist)

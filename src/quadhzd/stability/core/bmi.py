"""Iterative BMI stabilization of a fixed point: shrink the spectral radius of ``A(xi)``.

Linear model
------------
At the current parameters ``xi_k`` (true Jacobian ``A_k``, sensitivities ``dA_l``)
``A(xi_k + S Delta) ~ M(Delta) = A_k + sum_l Delta_l S_l dA_l`` where ``S = diag(scale)``
normalizes the parameters (the trust region and regularization live in ``Delta`` units) and
a boolean ``mask`` fixes structural zeros (``Delta_l = 0`` where ``mask[l]`` is False).

The BMI and its convex steps
----------------------------
``rho(M) < r  <=>  exists P > 0 : M^T P M < r^2 P  <=>  [[r^2 P, M^T P], [P M, P]] > 0``,
bilinear in ``(P, Delta)``.  We use three convex steps:

* **LMI step** (:func:`lmi_step`, ``P`` fixed): with ``W = P^(1/2)`` and
  ``N(Delta) = W M(Delta) W^-1`` (congruence of the LMI above with ``diag(W^-1, W^-1)``),
  ``M^T P M <= s^2 P  <=>  ||N(Delta)||_2 <= s  <=>  [[s I, N^T], [N, s I]] >= 0``.  We solve

      min  s + mu ||Delta||^2   (or max(s, r) + mu ||Delta||^2 if a goal rate r is given)
      s.t. [[s I, N(Delta)^T], [N(Delta), s I]] >= 0,  ||Delta||_2 <= radius,

  with cvxpy (Clarabel / SCS, see Solvers).  ``s`` is a certified rate:
  ``rho(M(Delta)) <= ||W M(Delta) W^-1||_2 <= s``.  The returned ``rate_cert`` is recomputed
  exactly from the returned ``Delta`` and ``P`` (not the solver's ``s``), so it is a rigorous
  upper bound on ``rho(M(Delta))`` regardless of solver tolerances.  (``s^2`` is the ``t`` of
  the form ``[[t P, M^T P], [P M, P]] >= 0``; the ``s``-form is better scaled.)
* **P step** (:func:`lyapunov_matrix`): ``P`` solves the discrete Lyapunov equation
  ``(M/rbar)^T P (M/rbar) - P + I = 0`` with ``rbar = (1 + margin) rho(M)``, so
  ``M^T P M = rbar^2 (P - I) < rbar^2 P``: the current ``Delta`` stays feasible with
  ``s < rbar`` in the next LMI step (near-monotone alternation).  Small ``margin`` gives a tight
  but ill-conditioned ``P`` (small steps); large ``margin`` the opposite.
* **Least-feedback step** (:func:`least_step`, after :func:`stabilize` reached its target):
  the convex-concave LMI of :func:`ccp_step` at a fixed rate ``r`` with the objective
  ``min ||xi_k + S Delta||^2``: the smallest parameters (in the norm of ``S^-1``) that the
  linear model still certifies at ``r``.  ``(X, Delta) = (I, 0)`` is feasible whenever the
  current certified rate is at most ``r``, so the step never leaves the certified set of the
  model; :func:`least_feedback` wraps it in a trust region that accepts a step only when the
  *true* maps' rate stays below the target and the norm went down.
* **Convex-concave step** (:func:`ccp_step`, the default refinement in :func:`stabilize`):
  joint in ``(P, Delta)`` using ``P^-1 >= 2 P_k^-1 - P_k^-1 P P_k^-1``, with bisection on the
  rate; monotone in the certified rate.  On synthetic problems it reaches rates the fixed-P
  alternation stalls above (the alternation crawls once several eigenvalues share the
  spectral radius), at the price of ~``bisect + 1`` SDPs per step.

Solvers: ``solver="auto"`` (default) uses Clarabel for ``n <= 20`` and SCS above (a first-order
method: far cheaper on the large LMIs of a full robot's map); the other one is the fallback when the first errors out or
returns an inaccurate / unknown status.  All reported certified rates are recomputed exactly
in numpy from the returned ``Delta`` and ``P``, so solver tolerances never enter them.

Trust region (:func:`stabilize`)
--------------------------------
Each outer iteration builds the model at ``xi_k``, alternates P/LMI steps on it (cheap) to get
``Delta`` inside ``||Delta|| <= delta_k``, evaluates the **true** ``rho(A(xi_k + S Delta))``
(expensive) and accepts only if it decreased.  With ``ratio = actual / predicted`` reduction:
accepted and ``ratio > 0.75`` on the boundary -> ``delta *= 2``; ``ratio < 0.25`` ->
``delta *= 0.5``; rejected -> ``delta = 0.5 ||Delta||``.  Stops when ``rho < target``, after
``max_iter`` outer iterations, when the model predicts no decrease (stationary point of the
linearization, e.g. all sensitivities zero), or when the trust region collapses.

``evaluate`` should return the Jacobian with structurally neutral directions removed (see
STABILITY_MATH.md: clock / horizontal position eigenvalues), since ``rho`` is taken over all
eigenvalues of what it returns.

Robust synthesis
----------------
``x+ = A(xi) x + B(xi) w`` at the section (``w``: pushes, ground heights, ... in the units the
caller chose), one or several maps ``(A_i, B_i)`` that share the parameters (the pieces of a
map at a corner of its switching rules).  Output ``z = C x`` (default: the whole section state).

One ``P > 0`` such that for every map and all ``x, w``

    V(A x + B w) <= r^2 V(x) - |C x|^2 + gamma^2 |w|^2,     V(x) = x^T P x,

i.e. ``[[A^T P A - r^2 P + C^T C, A^T P B], [B^T P A, B^T P B - gamma^2 I]] <= 0``.  With ``w = 0``
the error contracts at rate ``r`` in the norm of ``P``; summed over the steps, ``sum |z|^2 <=
gamma^2 sum |w|^2 + V(x_0)``: ``gamma`` bounds the l2 gain from the disturbance sequence to the
section error, switching among the pieces in any order included (bounded-real lemma, discrete
time).  :func:`gain_bound` finds the smallest ``gamma`` for given maps (an SDP in ``P`` and
``gamma^2``, Schur form ``[[r^2 P - C^T C, 0, A^T P], [0, gamma^2 I, B^T P], [P A, P B, P]] >=
0``); :func:`certified_gain` recomputes it exactly from ``P`` (``gamma^2 = lambda_max(B^T P B +
B^T P A Q^-1 A^T P B)``, ``Q = r^2 P - C^T C - A^T P A > 0``), so solver tolerances never enter
a reported figure.

:func:`robust_step`: the convex-concave step of :func:`quadhzd.stability.core.bmi.ccp_step`
with the disturbance block: ``P^-1 >= 2 P_k^-1 - P_k^-1 P P_k^-1``, and in the coordinates of
the current ``P_k`` (``W = P_k^(1/2)``, ``P = W X W``, ``N = W M(Delta) W^-1``, ``Bt = W
B(Delta)``, ``Ct = C W^-1``) the LMI

    [[r^2 X - Ct^T Ct, 0, N^T], [0, g I, Bt^T], [N, Bt, 2 I - X]] >= 0

is jointly linear in ``(X, Delta, g)``; ``(I, 0, gamma_k^2)`` is feasible, so the step is
monotone on the linear model.  :func:`robust_stabilize` wraps it in the same trust region as
the BMI (:func:`quadhzd.stability.core.bmi.stabilize`), accepting a step only when the
*true* maps' gain bound at the rate ``r`` decreased.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

try:
    import cvxpy as cp
except ImportError as exc:  # pragma: no cover
    raise ImportError("quadhzd.stability.core.bmi needs cvxpy (pip install cvxpy clarabel scs)") from exc

__all__ = [
    "spectral_radius",
    "common_rate",
    "measure",
    "certified_rate",
    "lyapunov_matrix",
    "lmi_step",
    "LMIStepResult",
    "ccp_step",
    "CCPStepResult",
    "stabilize",
    "StabilizeResult",
    "gain_bound",
    "certified_gain",
    "robust_step",
    "robust_stabilize",
    "RobustResult",
    "least_step",
    "least_feedback",
    "LeastResult",
]

_OK = ("optimal", "optimal_inaccurate")


def spectral_radius(A) -> float:
    """Largest eigenvalue modulus of a square matrix (``inf`` if it has non-finite entries)."""
    A = np.asarray(A, dtype=float)
    if not np.all(np.isfinite(A)):
        return float("inf")
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def _sqrtm_spd(P):
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    if w.min() <= 0:
        raise ValueError(f"P must be positive definite (min eigenvalue {w.min():.3e})")
    return (V * np.sqrt(w)) @ V.T, (V / np.sqrt(w)) @ V.T


def certified_rate(M, P) -> float:
    """``||P^(1/2) M P^(-1/2)||_2``: the smallest ``s`` with ``M^T P M <= s^2 P`` (>= rho(M))."""
    W, Wi = _sqrtm_spd(np.asarray(P, dtype=float))
    return float(np.linalg.norm(W @ np.asarray(M, dtype=float) @ Wi, 2))


def lyapunov_matrix(M, margin=0.05, floor=1e-3):
    """P step: ``(M/rbar)^T P (M/rbar) - P + I = 0``, ``rbar = max((1 + margin) rho, floor)``.

    Returns ``(P, rbar)``, ``P`` normalized to unit largest eigenvalue; ``certified_rate(M, P)
    < rbar``.
    """
    M = np.asarray(M, dtype=float)
    rbar = max((1.0 + margin) * spectral_radius(M), floor)
    P = sla.solve_discrete_lyapunov((M / rbar).T, np.eye(M.shape[0]))
    P = 0.5 * (P + P.T)
    return P / np.max(np.linalg.eigvalsh(P)), rbar


def _maps(A, dA):
    """``(As (k, n, n), dAs (k, p, n, n))``: one map ``(A (n, n), dA (p, n, n))`` or ``k`` maps
    ``(A (k, n, n), dA (k, p, n, n))`` that share the parameters."""
    A = np.asarray(A, dtype=float)
    As = A[None] if A.ndim == 2 else A
    k, n = As.shape[0], As.shape[-1]
    dA = np.asarray(dA, dtype=float)
    dAs = dA.reshape(k, -1, n, n)
    return As, dAs


def common_rate(As, P0=None, rounds=3, bisect=10, solver="auto"):
    """``(rate, P)``: a rate certified for every map ``As[i]`` by one Lyapunov matrix,
    ``rate = max_i ||P^(1/2) A_i P^(-1/2)||_2`` (so ``A_i^T P A_i <= rate^2 P`` for all ``i``),
    made small by convex steps in ``P``.  It bounds the joint spectral radius: a map that
    switches among the ``A_i`` in any order contracts at ``rate`` per step in the norm of ``P``
    (a piecewise-linear map at a corner, whose pieces are the ``A_i``, included).  For one map
    the rate tends to its spectral radius.

    Each round works in the coordinates of the current ``P`` (``N_i = W A_i W^-1``, ``W =
    P^(1/2)``), where ``X = I`` is feasible at the current rate, and bisects the rate ``r`` with
    the SDP ``max lam  s.t.  r^2 X - N_i^T X N_i >= lam I,  X >= lam I,  X <= I``.  ``P0``: the
    starting matrix (default: the Lyapunov matrix of the map with the largest spectral radius).
    The returned rate is recomputed exactly from the returned ``P``."""
    As = np.asarray(As, dtype=float)
    As = As[None] if As.ndim == 2 else As
    n = As.shape[-1]
    if P0 is None:
        worst = int(np.argmax([spectral_radius(A) for A in As]))
        P0 = lyapunov_matrix(As[worst])[0]
    P = np.asarray(P0, float)
    best = max(certified_rate(A, P) for A in As)
    lo0 = max(spectral_radius(A) for A in As)
    solver = _pick(solver, n)
    eye = np.eye(n)
    for _ in range(rounds):
        W, Wi = _sqrtm_spd(P)
        Ns = [W @ A @ Wi for A in As]
        X = cp.Variable((n, n), symmetric=True)
        lam = cp.Variable()
        r2 = cp.Parameter(nonneg=True)
        cons = [r2 * X - N.T @ X @ N - lam * eye >> 0 for N in Ns]
        cons += [X - lam * eye >> 0, eye - X >> 0]
        prob = cp.Problem(cp.Maximize(lam), cons)
        lo, hi, found = lo0, best, None
        for _ in range(bisect):
            if hi - lo <= 1e-4 * hi:
                break
            trial = 0.5 * (lo + hi)
            r2.value = trial**2
            status, _used = _solve(prob, solver)
            ok = status in _OK and lam.value is not None and float(lam.value) > 1e-9
            if ok:
                Pn = W @ (0.5 * (X.value + X.value.T)) @ W
                w = np.linalg.eigvalsh(Pn)
                ok = w.min() > 1e-12 * w.max()
                if ok:
                    Pn = Pn / w.max()
                    c = max(certified_rate(A, Pn) for A in As)
                    ok = c < best
            if ok:
                found, best, hi = Pn, c, min(trial, c)
            else:
                lo = trial
        if found is None:
            break
        P = found
    return float(best), P


def measure(As, P0=None, solver="auto"):
    """The rate the BMI drives down: the spectral radius of one map, :func:`common_rate` of
    several.  Returns ``(rate, P)`` (``P`` None for one map)."""
    As = np.asarray(As, dtype=float)
    if As.ndim == 2 or As.shape[0] == 1:
        return spectral_radius(As.reshape(As.shape[-2:])), None
    return common_rate(As, P0=P0, solver=solver)


@dataclass
class LMIStepResult:
    delta: np.ndarray  # full length p (zeros where masked)
    rate_solver: float  # s from the solver
    rate_cert: float  # ||W M(delta) W^-1||_2 recomputed exactly (>= rho_model)
    rho_model: float  # rho(M(delta))
    status: str
    solver: str
    solve_time: float


def _model(A, dA, delta):
    return A + np.tensordot(delta, dA, axes=1) if len(dA) else A.copy()


AUTO_SCS_ABOVE = 20  # solver="auto": Clarabel for n <= 20, SCS (first-order) above


SCS_EPS = 1e-3  # SCS's absolute and relative tolerance (cvxpy's default: 1e-5)
# Every certified rate is recomputed exactly from the returned Delta and P, so the tolerance
# only decides how good a step is, not what is certified: a loose one buys speed at no risk.


def _pick(solver, n):
    """Resolve ``solver="auto"``: interior-point Clarabel forms a dense KKT block of size
    ~(2n)^2/2 for the 2n x 2n LMI (about 20 s per solve at n = 36, p = 100), SCS solves the
    same problem in about 1 s; certificates are recomputed exactly, so SCS's lower accuracy
    does not affect what is certified."""
    if solver.upper() == "AUTO":
        return "CLARABEL" if n <= AUTO_SCS_ABOVE else "SCS"
    return solver.upper()


def _solve(prob, solver, verbose=False):
    """Solve with ``solver`` first, then the other of Clarabel / SCS; return (status, name)."""
    status, used = "not_solved", solver
    for name in [solver] + [x for x in ("CLARABEL", "SCS") if x != solver]:
        try:
            with warnings.catch_warnings():  # "solution may be inaccurate": status says so
                warnings.simplefilter("ignore", UserWarning)
                opts = dict(eps_abs=SCS_EPS, eps_rel=SCS_EPS) if name == "SCS" else {}
                prob.solve(solver=name, verbose=verbose, **opts)
        except (cp.error.SolverError, ValueError, ArithmeticError) as exc:
            status, used = f"error: {exc}".splitlines()[0][:120], name
            continue
        status, used = str(prob.status), name
        if prob.status in _OK or prob.status == "infeasible":  # a certified answer
            break
    return status, used


def _clip(d, radius):
    """Enforce the trust region exactly (solvers satisfy it only to tolerance)."""
    d = np.asarray(d, dtype=float).copy()
    nd = np.linalg.norm(d)
    return d * (radius / nd) if nd > radius else d


def _linear_maps(A, dA, mask):
    """Normalized arguments of a linear model ``A + sum_l Delta_l dA_l``, of one map or of ``k``
    maps that share the parameters: (As (k, n, n), dAs (k, p, n, n), n, p, mask, indices of the
    free parameters)."""
    As, dAs = _maps(A, dA)
    n, p = As.shape[-1], dAs.shape[1]
    mask = np.ones(p, bool) if mask is None else np.asarray(mask, bool)
    return As, dAs, n, p, mask, np.flatnonzero(mask)


def _rates(As, dAs, delta, P):
    """(largest certified rate in the norm of ``P``, largest spectral radius) of the maps'
    models at ``delta``."""
    Ms = [_model(A, dA, delta) for A, dA in zip(As, dAs)]
    return (max(certified_rate(M, P) for M in Ms), max(spectral_radius(M) for M in Ms))


def lmi_step(A, dA, P, radius, r=None, mu=1e-5, mask=None, solver="auto",
             verbose=False) -> LMIStepResult:
    """Fixed-P LMI step on ``M(Delta) = A + sum_l Delta_l dA[l]`` (see module docstring).

    ``dA``: sequence / array ``(p, n, n)``; ``radius``: bound on ``||Delta||_2``; ``r``: goal
    rate (do not push the certified rate below ``r``; the regularization then picks the
    smallest such step); ``mask``: bool ``(p,)``, True where ``Delta_l`` may change.
    ``solver``: "auto" (see module docstring), "CLARABEL" or "SCS"; the other is the fallback.
    On total failure ``delta = 0``.  Several maps (``A (k, n, n)``, ``dA (k, p, n, n)``): one
    ``Delta`` and one ``s`` for all, ``||W M_i(Delta) W^-1|| <= s`` for every ``i``;
    ``rate_cert`` and ``rho_model`` are then the largest over the maps.
    """
    As, dAs, n, p, mask, free = _linear_maps(A, dA, mask)
    solver = _pick(solver, n)
    W, Wi = _sqrtm_spd(np.asarray(P, dtype=float))
    t0 = time.perf_counter()
    delta = np.zeros(p)
    status, used = "no_free_parameters", "none"
    s_val = max(float(np.linalg.norm(W @ A @ Wi, 2)) for A in As)
    if free.size:
        d = cp.Variable(free.size)
        s = cp.Variable()
        eye = np.eye(n)
        cons = [cp.norm(d, 2) <= radius]
        for A, dA_ in zip(As, dAs):
            Nl = W @ dA_[free] @ Wi  # (q, n, n): W dA_l W^-1 (a batched matmul, not an einsum of
            # three operands, which has no contraction order)
            N = W @ A @ Wi + cp.reshape(Nl.reshape(free.size, -1).T @ d, (n, n), order="C")
            blk = cp.bmat([[s * eye, N.T], [N, s * eye]])
            cons.append(0.5 * (blk + blk.T) >> 0)
        obj = (s if r is None else cp.maximum(s, r)) + mu * cp.sum_squares(d)
        prob = cp.Problem(cp.Minimize(obj), cons)
        status, used = _solve(prob, solver, verbose)
        if status in _OK and d.value is not None:
            delta[free] = _clip(d.value, radius)
            s_val = float(s.value)
    cert, rho = _rates(As, dAs, delta, P)
    return LMIStepResult(delta=delta, rate_solver=s_val, rate_cert=cert, rho_model=rho,
                         status=status, solver=used, solve_time=time.perf_counter() - t0)


@dataclass
class CCPStepResult:
    delta: np.ndarray  # full length p (zeros where masked)
    P: np.ndarray  # new Lyapunov matrix (unit largest eigenvalue)
    r: float  # the rate the LMI was feasible for
    rate_cert: float  # certified_rate(M(delta), P) recomputed exactly (<= ~r)
    rho_model: float
    status: str
    solver: str
    solve_time: float
    n_solves: int


def ccp_step(A, dA, P, radius, r_goal=0.0, delta0=None, mask=None, bisect=7, mu=1e-5,
             solver="auto", verbose=False) -> CCPStepResult:
    """Convex-concave step, joint in ``(P, Delta)``, with bisection on the rate ``r``.

    ``M^T P M < r^2 P  <=>  [[r^2 P, M^T], [M, P^-1]] > 0`` and, for ``P, P_k > 0``,
    ``P^-1 >= 2 P_k^-1 - P_k^-1 P P_k^-1`` (convexity of the inverse), so
    ``[[r^2 P, M(Delta)^T], [M(Delta), 2 P_k^-1 - P_k^-1 P P_k^-1]] >= 0`` is a conservative
    LMI in ``(P, Delta)``.  With ``P = W X W`` (``W = P_k^(1/2)``) and ``N = W M W^-1`` it reads
    ``[[r^2 X, N^T], [N, 2 I - X]] >= 0``: ``(X, Delta) = (I, delta0)`` is feasible for
    ``r = certified_rate(M(delta0), P_k)``, so the step is monotone in the certified rate.
    For each trial ``r`` we maximize the margin ``lam - mu ||Delta||^2`` subject to
    ``LMI >= lam I``, ``X >= lam I``, ``lam <= 1``, ``||Delta|| <= radius`` (always feasible, so
    no infeasibility detection is needed); ``r`` is feasible when ``lam > 0``.  ``r`` is bisected
    between ``r_goal`` and the current certificate.  Several maps (as :func:`lmi_step`): one
    LMI per map with the same ``(X, Delta)``, a common Lyapunov matrix.
    Cost: ``bisect + 1`` SDPs with ``n (n + 1) / 2 + p`` unknowns.
    """
    As, dAs, n, p, mask, free = _linear_maps(A, dA, mask)
    d_prev = np.zeros(p) if delta0 is None else np.asarray(delta0, float).copy()
    solver = _pick(solver, n)
    W, Wi = _sqrtm_spd(np.asarray(P, dtype=float))
    hi = _rates(As, dAs, d_prev, P)[0]
    t0 = time.perf_counter()
    best = (d_prev, np.asarray(P, float), hi)
    status, used, n_solves = "no_improvement", "none", 0
    if free.size:
        d = cp.Variable(free.size)
        X = cp.Variable((n, n), symmetric=True)
        lam = cp.Variable()
        r2 = cp.Parameter(nonneg=True)
        eye, eye2 = np.eye(n), np.eye(2 * n)
        cons = [X - lam * eye >> 0, cp.norm(d, 2) <= radius, lam <= 1.0]
        for A, dA_ in zip(As, dAs):
            Nl = (W @ dA_[free] @ Wi).reshape(free.size, -1).T
            N = W @ A @ Wi + cp.reshape(Nl @ d, (n, n), order="C")
            blk = cp.bmat([[r2 * X, N.T], [N, 2 * eye - X]])
            cons.append(0.5 * (blk + blk.T) - lam * eye2 >> 0)
        prob = cp.Problem(cp.Maximize(lam - mu * cp.sum_squares(d)), cons)
        lo = max(float(r_goal), 0.0)
        trial = lo
        for _ in range(bisect + 1):
            if hi - lo <= 1e-4 * hi:
                break
            r2.value = trial**2
            st, used = _solve(prob, solver, verbose)
            n_solves += 1
            ok = st in _OK and lam.value is not None and float(lam.value) > 1e-7
            if ok:
                delta = np.zeros(p)
                delta[free] = _clip(d.value, radius)
                Pn = W @ (0.5 * (X.value + X.value.T)) @ W
                w = np.linalg.eigvalsh(Pn)
                ok = w.min() > 1e-12 * w.max()
                if ok:
                    Pn /= w.max()
                    c = _rates(As, dAs, delta, Pn)[0]
                    ok = c < best[2]
            if ok:
                best, status = (delta, Pn, c), st
                hi = min(trial, c) if trial > lo else c
                if trial <= lo:
                    break
            else:
                lo = trial
            trial = 0.5 * (lo + hi)
    delta, Pn, c = best
    return CCPStepResult(delta=delta, P=Pn, r=c, rate_cert=c,
                         rho_model=_rates(As, dAs, delta, Pn)[1], status=status,
                         solver=used, solve_time=time.perf_counter() - t0, n_solves=n_solves)


def _model_descent(A, dA, radius, r_goal, mu, mask, solver, inner_iter, margin, method,
                   bisect=6, P0=None):
    """Minimize ``rho(M(Delta))`` over the trust region on the linear model (cheap steps).

    ``method="lyapunov"``: alternate fixed-P LMI steps and Lyapunov P steps; when a step does
    not lower ``rho(M)`` (the certificate gap of ``P`` exceeds the available decrease) the P
    step is retried with tighter margins (``margin / 5``, ``margin / 25``).
    ``method="ccp"``: the same first step, then convex-concave (P, Delta) steps
    (:func:`ccp_step`), each monotone in the certified rate.  Returns
    ``(delta, rho_model, rate_cert, steps)`` for the step with the smallest model rho.
    Several maps (``A (k, n, n)``): the measure is the common certified rate, from ``P0`` (the
    common Lyapunov matrix at ``Delta = 0``), one fixed-P LMI step and convex-concave steps;
    ``rho_model`` is then that rate.
    """
    As, dAs = _maps(A, dA)
    if As.shape[0] > 1:
        return _model_descent_maps(As, dAs, radius, r_goal, mu, mask, solver, inner_iter,
                                   bisect, P0)
    A, dA = As[0], dAs[0]
    p = dA.shape[0]
    best = np.zeros(p)
    best_rho = spectral_radius(A)
    best_cert = best_rho
    margins = (margin, margin / 5.0, margin / 25.0)
    steps = []

    def done():
        return r_goal is not None and best_rho <= r_goal

    for _ in range(max(1, inner_iter if method == "lyapunov" else 1)):
        improved = False
        M = _model(A, dA, best)
        for mg in margins:
            P, _ = lyapunov_matrix(M, mg)
            st = lmi_step(A, dA, P, radius, r=r_goal, mu=mu, mask=mask, solver=solver)
            steps.append(st)
            if st.status in _OK and st.rho_model < best_rho - 1e-9 * max(1.0, best_rho):
                best, best_rho, best_cert = st.delta, st.rho_model, st.rate_cert
                improved = True
                break
        if not improved or done():
            break
    if method == "ccp" and not done():
        P, _ = lyapunov_matrix(_model(A, dA, best), margin)
        delta = best
        cert = certified_rate(_model(A, dA, delta), P)
        for _ in range(max(1, inner_iter)):
            st = ccp_step(A, dA, P, radius, r_goal=r_goal or 0.0, delta0=delta, mask=mask,
                          mu=mu, solver=solver, bisect=bisect)
            steps.append(st)
            if st.rate_cert >= cert * (1 - 1e-4):
                break
            delta, P, cert = st.delta, st.P, st.rate_cert
            if st.rho_model < best_rho:
                best, best_rho, best_cert = st.delta, st.rho_model, st.rate_cert
            if done():
                break
    elif method not in ("lyapunov", "ccp"):
        raise ValueError(f"method must be 'lyapunov' or 'ccp', got {method!r}")
    return best, best_rho, best_cert, steps


def _model_descent_maps(As, dAs, radius, r_goal, mu, mask, solver, inner_iter, bisect, P0):
    """:func:`_model_descent` of several maps: the common certified rate is the measure."""
    p = dAs.shape[1]
    P = P0 if P0 is not None else common_rate(As, solver=solver)[1]
    best, best_cert = np.zeros(p), _rates(As, dAs, np.zeros(p), P)[0]
    steps = []
    st = lmi_step(As, dAs, P, radius, r=r_goal, mu=mu, mask=mask, solver=solver)
    steps.append(st)
    if st.status in _OK and st.rate_cert < best_cert:
        best, best_cert = st.delta, st.rate_cert
    delta, cert = best, best_cert
    for _ in range(max(1, inner_iter)):
        if r_goal is not None and best_cert <= r_goal:
            break
        st = ccp_step(As, dAs, P, radius, r_goal=r_goal or 0.0, delta0=delta, mask=mask,
                      mu=mu, solver=solver, bisect=bisect)
        steps.append(st)
        if st.rate_cert >= cert * (1 - 1e-4):
            break
        delta, P, cert = st.delta, st.P, st.rate_cert
        if cert < best_cert:
            best, best_cert = delta, cert
    return best, best_cert, best_cert, steps


@dataclass
class StabilizeResult:
    xi: np.ndarray
    rho: float
    success: bool
    message: str
    rho_history: list  # true rho of the initial and every accepted iterate
    A_final: np.ndarray
    dA_final: np.ndarray | None
    eig_initial: np.ndarray
    eig_final: np.ndarray
    log: list = field(default_factory=list)  # one dict per outer iteration
    n_evaluations: int = 0
    iterations: int = 0


def _fmt(e):
    return (f"[bmi] it {e['iter']:2d}  rho {e['rho']:.5f}  pred {e['rho_pred']:.5f}  "
            f"true {e['rho_true']:.5f}  |step| {e['step_norm']:.3e}  radius {e['radius']:.3e}  "
            f"{'accepted' if e['accepted'] else 'rejected'}  ({e['wall_time']:.2f} s)")


def stabilize(evaluate: Callable, xi0, target=0.9, max_iter=20, radius0=1.0, log=print,
              scale=None, mask=None, evaluate_jacobian: Callable | None = None, mu=1e-5,
              inner_iter=5, margin=0.05, goal_factor=0.95, radius_min=1e-8, radius_max=1e3,
              solver="auto", method="ccp", bisect=6) -> StabilizeResult:
    """Trust-region iterative BMI: find ``xi`` with ``rho(A(xi)) < target``.

    ``evaluate(xi) -> (A, dA)`` returns the true Jacobian and its sensitivities ``(p, n, n)``.
    ``evaluate_jacobian(xi) -> A`` (optional, cheaper) is used for trial points; ``evaluate``
    is then called only at accepted points.  ``scale`` (p,) normalizes parameters:
    ``xi = xi_k + scale * Delta``, and ``radius0`` / ``radius_max`` are in ``Delta`` units.
    ``mask`` (p,) bool marks the parameters that may change.  The LMI step aims at the rate
    ``goal_factor * target`` (smallest step that the model says suffices).  ``method``:
    "ccp" (fixed-P warm start then up to ``inner_iter`` convex-concave steps) or "lyapunov"
    (up to ``inner_iter`` fixed-P / Lyapunov alternations, cheaper, weaker); ``bisect`` is
    the number of bisections on the rate per convex-concave step.  ``log`` is a
    callable receiving one line per iteration (``None`` = silent); the same information is
    stored as dicts in ``result.log`` with keys iter, rho, rho_pred, rho_cert, rho_true,
    step_norm, radius, ratio, accepted, solver_status, solve_time, eval_time, wall_time.

    Several maps: ``evaluate`` may return ``A (k, n, n)`` and ``dA (k, p, n, n)`` (and
    ``evaluate_jacobian`` ``(k, n, n)``), for example the pieces of a return map at a corner
    of its switching rules.  ``rho`` is then :func:`common_rate` of the ``k`` maps (one
    Lyapunov matrix for all: a bound on the joint spectral radius) and ``eig_initial``,
    ``eig_final`` are the first map's.
    """
    xi = np.array(xi0, dtype=float).reshape(-1)
    p = xi.size
    scale = np.ones(p) if scale is None else np.broadcast_to(np.asarray(scale, float), (p,))
    mask = np.ones(p, bool) if mask is None else np.asarray(mask, bool).reshape(p)
    say = log if log is not None else (lambda _m: None)

    def full(x):
        A_, dA_ = evaluate(x)
        A_ = np.asarray(A_, float)
        if A_.ndim == 3:
            return A_, np.asarray(dA_, float).reshape(A_.shape[0], p, *A_.shape[1:])
        return A_, np.asarray(dA_, float).reshape(p, *A_.shape)

    A, dA = full(xi)
    multi = A.ndim == 3
    n_eval = 1
    rho, P_cur = measure(A, solver=solver)
    eig0 = np.linalg.eigvals(A[0] if multi else A)
    hist, entries = [rho], []
    radius = float(radius0)
    r_goal = goal_factor * target if goal_factor is not None else None
    message, it = "", 0
    say(f"[bmi] start: rho = {rho:.6f}"
        + (f" (the rate of one Lyapunov function for {A.shape[0]} maps)" if multi else "")
        + f", target {target}, {int(mask.sum())}/{p} free parameters")
    while True:
        if rho < target:
            message = f"rho = {rho:.6f} < target {target} after {it} iteration(s)"
            break
        if it >= max_iter:
            message = (f"max_iter = {max_iter} reached; best rho = {rho:.6f} "
                       f"(target {target} not met)")
            break
        it += 1
        t_start = time.perf_counter()
        dAs = dA * (scale[None, :, None, None] if multi else scale[:, None, None])
        delta, rho_pred, rho_cert, steps = _model_descent(
            A, dAs, radius, r_goal, mu, mask, solver, inner_iter, margin, method, bisect,
            P0=P_cur)
        step_norm = float(np.linalg.norm(delta))
        pred_red = rho - rho_pred
        entry = dict(iter=it, rho=rho, rho_pred=rho_pred, rho_cert=rho_cert,
                     rho_true=float("nan"), step_norm=step_norm, radius=radius,
                     ratio=float("nan"), accepted=False,
                     solver_status=steps[-1].status if steps else "none",
                     solve_time=sum(s.solve_time for s in steps), eval_time=0.0,
                     wall_time=0.0, n_lmi=len(steps), error=None)
        if pred_red <= 1e-10 * max(1.0, rho) or step_norm == 0.0:
            entry["wall_time"] = time.perf_counter() - t_start
            entries.append(entry)
            say(_fmt(entry))
            message = (f"the linear model predicts no decrease of rho within trust radius "
                       f"{radius:.3g}: no LMI/BMI step lowers rho of A + sum Delta_l dA_l "
                       f"(sensitivities zero or too weak, or a local minimum of the BMI; "
                       f"LMI status {entry['solver_status']}); best rho = {rho:.6f}, "
                       f"target {target} not met")
            break
        xi_t = xi + scale * delta
        t_eval = time.perf_counter()
        dA_t = None
        try:
            if evaluate_jacobian is not None:
                A_t = np.asarray(evaluate_jacobian(xi_t), float)
            else:
                A_t, dA_t = full(xi_t)
            n_eval += 1
            rho_t, P_t = measure(A_t, P0=P_cur, solver=solver)
        except Exception as exc:  # a failed trial is a rejected step, not a crash
            n_eval += 1
            rho_t, P_t, entry["error"] = float("inf"), None, f"{type(exc).__name__}: {exc}"
        entry["eval_time"] = time.perf_counter() - t_eval
        ratio = (rho - rho_t) / pred_red
        accepted = rho_t < rho
        entry.update(rho_true=rho_t, ratio=ratio, accepted=accepted)
        if accepted and dA_t is None:
            try:
                A_t, dA_t = full(xi_t)
            except Exception as exc:  # sensitivities failed there: reject the step
                accepted, entry["error"] = False, f"{type(exc).__name__}: {exc}"
                entry["accepted"] = False
            n_eval += 1
        if accepted:
            xi, A, dA, rho, P_cur = xi_t, A_t, dA_t, rho_t, P_t
            hist.append(rho)
            if ratio > 0.75 and step_norm > 0.9 * radius:
                radius = min(2.0 * radius, radius_max)
            elif ratio < 0.25:
                radius *= 0.5
        else:
            radius = 0.5 * min(radius, step_norm)
        entry["wall_time"] = time.perf_counter() - t_start
        entries.append(entry)
        say(_fmt(entry) + (f"  [{entry['error']}]" if entry["error"] else ""))
        if radius < radius_min:
            message = (f"trust region collapsed (radius {radius:.2e} < {radius_min:.0e}); "
                       f"best rho = {rho:.6f}, target {target} not met")
            break
    success = rho < target
    say(f"[bmi] {'success' if success else 'FAILED'}: {message}")
    return StabilizeResult(xi=xi, rho=rho, success=success, message=message, rho_history=hist,
                           A_final=A, dA_final=dA, eig_initial=eig0,
                           eig_final=np.linalg.eigvals(A[0] if multi else A), log=entries,
                           n_evaluations=n_eval,
                           iterations=it)


# --------------------------------------------------------------------------- robust synthesis
def _stack(A, B):
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    As = A[None] if A.ndim == 2 else A
    Bs = B[None] if B.ndim == 2 else B
    if Bs.shape[:2] != As.shape[:2]:
        raise ValueError(f"B: expected {As.shape[0]} map(s) of {As.shape[1]} rows, got shape "
                         f"{B.shape}")
    return As, Bs


def _output(C, n):
    return np.eye(n) if C is None else np.asarray(C, float).reshape(-1, n)


def certified_gain(A, B, P, rate, C=None) -> float:
    """The smallest ``gamma`` that ``P`` certifies at ``rate`` for every map (module
    docstring); ``inf`` when ``P`` does not certify the rate (``Q`` not positive definite)."""
    As, Bs = _stack(A, B)
    n = As.shape[-1]
    C = _output(C, n)
    P = np.asarray(P, float)
    worst = 0.0
    for Ai, Bi in zip(As, Bs):
        Q = rate**2 * P - C.T @ C - Ai.T @ P @ Ai
        Q = 0.5 * (Q + Q.T)
        try:
            L = np.linalg.cholesky(Q)
        except np.linalg.LinAlgError:
            return float("inf")
        PB = P @ Bi
        Y = np.linalg.solve(L, Ai.T @ PB)
        G = Bi.T @ PB + Y.T @ Y
        worst = max(worst, float(np.linalg.eigvalsh(0.5 * (G + G.T)).max()))
    return float(np.sqrt(max(worst, 0.0)))


def gain_bound(A, B, rate, C=None, solver="CLARABEL", P0=None):
    """``(gamma, P)``: the smallest l2 gain bound at contraction rate ``rate`` with one
    Lyapunov matrix for every map (module docstring).  ``(inf, None)`` when no ``P`` certifies
    ``rate``.  The SDP is solved in the coordinates of ``P0`` (default: the Lyapunov matrix of
    the map with the largest spectral radius), where it is well scaled, and the gain
    recomputed exactly.  Clarabel by default: an interior-point method converges on these
    ill-conditioned SDPs, where SCS's first-order iterations stall."""
    As, Bs = _stack(A, B)
    n, m = As.shape[-1], Bs.shape[-1]
    C = _output(C, n)
    if P0 is None:
        worst = int(np.argmax([spectral_radius(Ai) for Ai in As]))
        P0 = lyapunov_matrix(As[worst])[0]
    W, Wi = _sqrtm_spd(np.asarray(P0, float))
    X = cp.Variable((n, n), symmetric=True)
    g = cp.Variable()
    Ct = C @ Wi
    cons = [X >> 1e-9 * np.eye(n)]
    for Ai, Bi in zip(As, Bs):
        N, Bt = W @ Ai @ Wi, W @ Bi
        blk = cp.bmat([[rate**2 * X - Ct.T @ Ct, np.zeros((n, m)), N.T @ X],
                       [np.zeros((m, n)), g * np.eye(m), Bt.T @ X],
                       [X @ N, X @ Bt, X]])
        cons.append(0.5 * (blk + blk.T) >> 0)
    prob = cp.Problem(cp.Minimize(g), cons)
    status, _used = _solve(prob, _pick(solver, n))
    if status not in _OK or X.value is None:
        return float("inf"), None
    P = W @ (0.5 * (X.value + X.value.T)) @ W
    return certified_gain(As, Bs, P, rate, C), P


@dataclass
class RobustStepResult:
    delta: np.ndarray
    P: np.ndarray
    gain_model: float  # certified_gain of the linear model at delta with P
    status: str
    solver: str
    solve_time: float


def _linear(As, dAs, Bs, dBs, delta):
    M = As + np.tensordot(delta, dAs, axes=([0], [1])) if delta.size else As.copy()
    Bm = Bs + np.tensordot(delta, dBs, axes=([0], [1])) if delta.size else Bs.copy()
    return M, Bm


def robust_step(A, dA, B, dB, P, radius, rate, C=None, mu=1e-5, solver="CLARABEL"
                ) -> RobustStepResult:
    """One convex-concave step in ``(P, Delta)`` that lowers the gain bound at ``rate`` on the
    linear model ``A + sum Delta_l dA_l``, ``B + sum Delta_l dB_l`` within ``||Delta|| <=
    radius`` (module docstring).  ``A (k, n, n)``, ``dA (k, p, n, n)``, ``B (k, n, m)``,
    ``dB (k, p, n, m)`` or one map without the leading ``k``."""
    As, Bs = _stack(A, B)
    k, n, m = As.shape[0], As.shape[-1], Bs.shape[-1]
    dAs = np.asarray(dA, float).reshape(k, -1, n, n)
    dBs = np.asarray(dB, float).reshape(k, -1, n, m)
    p = dAs.shape[1]
    C = _output(C, n)
    W, Wi = _sqrtm_spd(np.asarray(P, float))
    Ct = C @ Wi
    t0 = time.perf_counter()
    d = cp.Variable(p)
    X = cp.Variable((n, n), symmetric=True)
    g = cp.Variable()
    eye = np.eye(n)
    cons = [cp.norm(d, 2) <= radius, X >> 1e-6 * eye]
    for Ai, dAi, Bi, dBi in zip(As, dAs, Bs, dBs):
        Nl = (W @ dAi @ Wi).reshape(p, -1).T
        N = W @ Ai @ Wi + cp.reshape(Nl @ d, (n, n), order="C")
        Bl = (W @ dBi).reshape(p, -1).T
        Bt = W @ Bi + cp.reshape(Bl @ d, (n, m), order="C")
        blk = cp.bmat([[rate**2 * X - Ct.T @ Ct, np.zeros((n, m)), N.T],
                       [np.zeros((m, n)), g * np.eye(m), Bt.T],
                       [N, Bt, 2 * eye - X]])
        cons.append(0.5 * (blk + blk.T) >> 0)
    prob = cp.Problem(cp.Minimize(g + mu * cp.sum_squares(d)), cons)
    status, used = _solve(prob, _pick(solver, n))
    delta, Pn = np.zeros(p), np.asarray(P, float)
    if status in _OK and d.value is not None and X.value is not None:
        delta = _clip(d.value, radius)
        Pn = W @ (0.5 * (X.value + X.value.T)) @ W
    M, Bm = _linear(As, dAs, Bs, dBs, delta)
    gm = certified_gain(M, Bm, Pn, rate, C)
    g0 = certified_gain(As, Bs, P, rate, C)
    if not gm < g0:  # the solver's step is no better than where it started
        delta, Pn, gm = np.zeros(p), np.asarray(P, float), g0
    return RobustStepResult(delta=delta, P=Pn, gain_model=gm, status=status, solver=used,
                            solve_time=time.perf_counter() - t0)


@dataclass
class RobustResult:
    xi: np.ndarray
    rate: float
    gain: float  # the true maps' certified gain bound at xi
    gain_initial: float
    success: bool  # the gain bound went down
    message: str
    gain_history: list
    P: np.ndarray | None
    log: list = field(default_factory=list)
    iterations: int = 0
    n_evaluations: int = 0


def robust_stabilize(evaluate: Callable, xi0, rate, *, C=None, max_iter=5, radius0=0.5,
                     scale=None, rtol=0.01, radius_min=1e-6, solver="CLARABEL",
                     log=None) -> RobustResult:
    """Trust-region descent of the l2 gain bound at contraction rate ``rate`` (module
    docstring).  ``evaluate(xi, sensitivities) -> (A, dA, B, dB)`` (``dA``, ``dB`` None
    without sensitivities; one map or stacked maps as in :func:`robust_step`).  A step is
    accepted when the true maps' :func:`gain_bound` went down; the descent stops after
    ``max_iter`` outer iterations, when an accepted step gains less than ``rtol`` (relative),
    or when the trust region collapses.  ``scale`` (p,): ``xi = xi_k + scale * Delta``."""
    say = log or (lambda _m: None)
    xi = np.array(xi0, float).reshape(-1)
    p = xi.size
    scale = np.ones(p) if scale is None else np.broadcast_to(np.asarray(scale, float), (p,))
    A, dA, B, dB = evaluate(xi, True)
    n_eval = 1
    gain, P = gain_bound(A, B, rate, C=C, solver=solver)
    gain0, hist, entries = gain, [gain], []
    radius, it, message = float(radius0), 0, ""
    say(f"[robust] start: l2 gain bound {gain:.5g} at rate {rate:g}")
    if not np.isfinite(gain):
        return RobustResult(xi=xi, rate=rate, gain=gain, gain_initial=gain0, success=False,
                            message=f"no Lyapunov function certifies the rate {rate:g}: "
                                    "lower the spectral radius first",
                            gain_history=hist, P=None, n_evaluations=n_eval)
    while True:
        if it >= max_iter:
            message = f"max_iter = {max_iter} reached"
            break
        it += 1
        t0 = time.perf_counter()
        As, Bs = _stack(A, B)
        k, (n, m) = As.shape[0], Bs.shape[1:]
        dAs = np.asarray(dA, float).reshape(k, p, n, n) * scale[None, :, None, None]
        dBs = np.asarray(dB, float).reshape(k, p, n, m) * scale[None, :, None, None]
        step = robust_step(As, dAs, Bs, dBs, P, radius, rate, C=C, solver=solver)
        step_norm = float(np.linalg.norm(step.delta))
        entry = dict(iter=it, gain=gain, gain_pred=step.gain_model, gain_true=float("nan"),
                     step_norm=step_norm, radius=radius, accepted=False, status=step.status,
                     solve_time=step.solve_time)
        if step_norm == 0.0 or not step.gain_model < gain * (1 - 1e-6):
            entry["wall_time"] = time.perf_counter() - t0
            entries.append(entry)
            message = ("the linear model predicts no lower gain bound within trust radius "
                       f"{radius:.3g} (SDP status {step.status})")
            break
        xi_t = xi + scale * step.delta
        try:
            A_t, _, B_t, _ = evaluate(xi_t, False)
            n_eval += 1
            gain_t, P_t = gain_bound(A_t, B_t, rate, C=C, solver=solver, P0=step.P)
        except Exception as exc:  # a failed trial is a rejected step
            gain_t, P_t, entry["error"] = float("inf"), None, f"{type(exc).__name__}: {exc}"
        pred = gain - step.gain_model
        ratio = (gain - gain_t) / pred if pred > 0 else float("nan")
        accepted = gain_t < gain
        entry.update(gain_true=gain_t, accepted=accepted)
        if accepted:
            try:
                A, dA, B, dB = evaluate(xi_t, True)
                n_eval += 1
            except Exception as exc:
                accepted, entry["accepted"] = False, False
                entry["error"] = f"{type(exc).__name__}: {exc}"
        if accepted:
            rel = (gain - gain_t) / gain
            xi, gain, P = xi_t, gain_t, P_t
            hist.append(gain)
            if ratio > 0.75 and step_norm > 0.9 * radius:
                radius *= 2.0
            elif ratio < 0.25:
                radius *= 0.5
        else:
            radius = 0.5 * min(radius, step_norm)
        entry["wall_time"] = time.perf_counter() - t0
        entries.append(entry)
        say(f"[robust] it {it:2d}  gain {entry['gain']:.5g}  pred {entry['gain_pred']:.5g}  "
            f"true {entry['gain_true']:.5g}  |step| {step_norm:.3e}  radius {entry['radius']:.3e}"
            f"  {'accepted' if accepted else 'rejected'}  ({entry['wall_time']:.1f} s)")
        if accepted and rel < rtol:
            message = f"the last step lowered the gain bound by {100 * rel:.2f} % (< {100 * rtol:g} %)"
            break
        if radius < radius_min:
            message = f"trust region collapsed (radius {radius:.2e})"
            break
    success = gain < gain0
    say(f"[robust] {'lowered' if success else 'not lowered'}: l2 gain bound {gain0:.5g} -> "
        f"{gain:.5g} at rate {rate:g}; {message}")
    return RobustResult(xi=xi, rate=rate, gain=gain, gain_initial=gain0, success=success,
                        message=message, gain_history=hist, P=P, log=entries, iterations=it,
                        n_evaluations=n_eval)


# --------------------------------------------------------------------------- least feedback
@dataclass
class LeastStepResult:
    delta: np.ndarray
    P: np.ndarray
    norm_model: float  # ||xi + S delta|| of the step
    status: str
    solver: str
    solve_time: float


def least_step(A, dA, xi, P, radius, rate, scale=None, mask=None, margin=1e-6, floor=1e-3,
               solver="CLARABEL") -> LeastStepResult:
    """One convex-concave step in ``(P, Delta)`` that shrinks ``||xi + S Delta||`` while the
    linear model ``A + sum Delta_l S_l dA_l`` stays certified at ``rate`` with one Lyapunov
    matrix for every map (module docstring).  In the coordinates of ``P`` (``W = P^(1/2)``,
    ``N = W M W^-1``): ``[[r^2 X, N^T], [N, 2 I - X]] >= margin I``, ``X >= margin I``,
    ``||Delta|| <= radius``.  ``(I, 0)`` is feasible when ``P`` certifies ``rate`` for ``A``
    (up to ``margin``); when the solver fails, ``Delta = 0``.  ``X >= floor I``: nothing in the
    objective holds ``X`` away from singular, and a new ``P`` whose smallest eigenvalue is
    ``1e-16`` of its largest is no Lyapunov matrix in floating point (``X <= 2 I`` follows from
    the LMI)."""
    As, dAs, n, p, mask, free = _linear_maps(A, dA, mask)
    xi = np.asarray(xi, float).reshape(p)
    scale = np.ones(p) if scale is None else np.broadcast_to(np.asarray(scale, float), (p,))
    W, Wi = _sqrtm_spd(np.asarray(P, float))
    t0 = time.perf_counter()
    delta, Pn = np.zeros(p), np.asarray(P, float)
    status, used = "no_free_parameters", "none"
    if free.size:
        d = cp.Variable(free.size)
        X = cp.Variable((n, n), symmetric=True)
        eye, eye2 = np.eye(n), np.eye(2 * n)
        cons = [X - max(margin, floor) * eye >> 0, cp.norm(d, 2) <= radius]
        for Ai, dAi in zip(As, dAs):
            Nl = (W @ dAi[free] @ Wi).reshape(free.size, -1).T
            N = W @ Ai @ Wi + cp.reshape(Nl @ d, (n, n), order="C")
            blk = cp.bmat([[rate**2 * X, N.T], [N, 2 * eye - X]])
            cons.append(0.5 * (blk + blk.T) - margin * eye2 >> 0)
        prob = cp.Problem(cp.Minimize(cp.sum_squares(xi[free] + cp.multiply(scale[free], d))), cons)
        status, used = _solve(prob, _pick(solver, n))
        if status in _OK and d.value is not None and X.value is not None:
            delta[free] = _clip(d.value, radius)
            Pn = W @ (0.5 * (X.value + X.value.T)) @ W
            Pn /= np.linalg.eigvalsh(Pn).max()
    return LeastStepResult(delta=delta, P=Pn, norm_model=float(np.linalg.norm(xi + scale * delta)),
                           status=status, solver=used, solve_time=time.perf_counter() - t0)


def _least_measure(As, P0, solver):
    """``(rate, P)`` of :func:`least_feedback`: the rate :func:`stabilize` measures (the
    spectral radius of one map, :func:`common_rate` of several) and a Lyapunov matrix for the
    next step (:func:`common_rate`'s, from ``P0`` when that is positive definite)."""
    if P0 is not None:
        w = np.linalg.eigvalsh(0.5 * (P0 + P0.T))
        if not w.min() > 1e-9 * w.max():
            P0 = None
    rate, P = common_rate(As, P0=P0, solver=solver)
    if As.shape[0] == 1:
        rate = spectral_radius(As[0])
    return rate, P


@dataclass
class LeastResult:
    xi: np.ndarray
    rate: float  # the true maps' certified rate at xi (common_rate, or rho of one map)
    norm: float
    norm_initial: float
    target: float
    success: bool  # the norm went down and the rate stayed below the target
    message: str
    norm_history: list
    log: list = field(default_factory=list)
    iterations: int = 0
    n_evaluations: int = 0
    xi_history: list = field(default_factory=list)  # the start and every accepted iterate
    rate_history: list = field(default_factory=list)  # their true rates (each below target)


def least_feedback(evaluate: Callable, xi0, target, *, evaluate_jacobian: Callable | None = None,
                   goal_factor=0.97, max_iter=6, radius0=None, scale=None, mask=None, rtol=0.02,
                   radius_min=1e-6, solver="auto", log=None) -> LeastResult:
    """The smallest parameters near ``xi0`` that still certify ``rate < target`` (``xi0``
    must): trust-region steps of :func:`least_step` at the rate ``goal_factor * target`` (or
    the current rate when it is higher), each accepted only when the true maps' rate
    (:func:`measure`) is below ``target`` and ``||xi||`` (in the norm of ``scale^-1``) went
    down.  ``evaluate(xi) -> (A, dA)`` as in :func:`stabilize` (one map or stacked maps);
    ``evaluate_jacobian(xi) -> A`` for the trial points.  Stops after ``max_iter`` outer
    iterations, when an accepted step shrinks the norm by less than ``rtol`` (relative), or when
    the trust region collapses.  ``radius0`` defaults to half of ``||xi0||``.

    Why: a rate below the target is the certificate; feedback beyond what it needs is gain
    taken only because it lowers the rate, and a larger gain multiplies whatever the model
    leaves out (an engine's own orbit, its soft contacts) by more."""
    say = log or (lambda _m: None)
    xi = np.array(xi0, float).reshape(-1)
    p = xi.size
    scale = np.ones(p) if scale is None else np.broadcast_to(np.asarray(scale, float), (p,))

    def full(x):
        A_, dA_ = evaluate(x)
        A_ = np.asarray(A_, float)
        lead = A_.shape[:-2]
        return A_, np.asarray(dA_, float).reshape(*lead, p, *A_.shape[-2:])

    A, dA = full(xi)
    n_eval = 1
    As = A[None] if A.ndim == 2 else A
    rate, P = _least_measure(As, None, solver)
    norm0 = float(np.linalg.norm(xi / scale))
    norm, hist, entries = norm0, [norm0], []
    xis, rates = [xi.copy()], [rate]
    radius = float(radius0) if radius0 is not None else max(0.5 * norm0, 1e-3)
    it, message = 0, ""
    say(f"[least] start: |xi| = {norm0:.5g} at rate {rate:.5f} (target {target:g})")
    if not rate < target:
        return LeastResult(xi=xi, rate=rate, norm=norm0, norm_initial=norm0, target=target,
                           success=False, message=f"the rate {rate:.5f} is not below the target "
                           f"{target:g}: nothing to keep", norm_history=hist, n_evaluations=n_eval,
                           xi_history=xis, rate_history=rates)
    while True:
        if it >= max_iter:
            message = f"max_iter = {max_iter} reached"
            break
        it += 1
        t0 = time.perf_counter()
        dAs = (dA.reshape(As.shape[0], p, *As.shape[1:]) * scale[None, :, None, None])
        # (I, 0) must be feasible: the step's rate is at least what P certifies now
        r_step = max(goal_factor * target, max(certified_rate(Ai, P) for Ai in As) * (1 + 1e-6))
        step = least_step(As, dAs, xi / scale, P, radius, r_step, scale=np.ones(p), mask=mask,
                          solver=_pick(solver, As.shape[-1]))
        step_norm = float(np.linalg.norm(step.delta))
        entry = dict(iter=it, norm=norm, norm_pred=step.norm_model, rate_true=float("nan"),
                     norm_true=float("nan"), step_norm=step_norm, radius=radius,
                     accepted=False, status=step.status, solve_time=step.solve_time, error=None)
        if step_norm == 0.0 or not step.norm_model < norm * (1 - 1e-6):
            entry["wall_time"] = time.perf_counter() - t0
            entries.append(entry)
            message = (f"the linear model keeps no smaller parameters certified within trust "
                       f"radius {radius:.3g} (SDP status {step.status})")
            break
        xi_t = xi + scale * step.delta
        norm_t = float(np.linalg.norm(xi_t / scale))
        try:
            if evaluate_jacobian is not None:
                A_t, dA_t = np.asarray(evaluate_jacobian(xi_t), float), None
            else:
                A_t, dA_t = full(xi_t)
            n_eval += 1
            At = A_t[None] if A_t.ndim == 2 else A_t
            rate_t, P_t = _least_measure(At, step.P, solver)
        except Exception as exc:  # a failed trial is a rejected step
            rate_t, P_t, entry["error"] = float("inf"), None, f"{type(exc).__name__}: {exc}"
        accepted = rate_t < target and norm_t < norm
        entry.update(rate_true=rate_t, norm_true=norm_t, accepted=accepted)
        if accepted and dA_t is None:
            try:
                A_t, dA_t = full(xi_t)
                n_eval += 1
            except Exception as exc:
                accepted, entry["accepted"] = False, False
                entry["error"] = f"{type(exc).__name__}: {exc}"
        if accepted:
            rel = (norm - norm_t) / norm
            xi, A, dA, rate, P, norm = xi_t, A_t, dA_t, rate_t, P_t, norm_t
            As = A[None] if A.ndim == 2 else A
            hist.append(norm)
            xis.append(xi.copy())
            rates.append(rate)
            if step_norm > 0.9 * radius:
                radius *= 2.0
        else:
            radius = 0.5 * min(radius, step_norm)
        entry["wall_time"] = time.perf_counter() - t0
        entries.append(entry)
        say(f"[least] it {it:2d}  |xi| {entry['norm']:.5g}  pred {entry['norm_pred']:.5g}  "
            f"true {norm_t:.5g} at rate {entry['rate_true']:.5f}  |step| {step_norm:.3e}  "
            f"radius {entry['radius']:.3e}  {'accepted' if accepted else 'rejected'}  "
            f"({entry['wall_time']:.1f} s)" + (f"  [{entry['error']}]" if entry["error"] else ""))
        if accepted and rel < rtol:
            message = f"the last step shrank |xi| by {100 * rel:.2f} % (< {100 * rtol:g} %)"
            break
        if radius < radius_min:
            message = f"trust region collapsed (radius {radius:.2e})"
            break
    success = norm < norm0 and rate < target
    say(f"[least] {'shrunk' if success else 'not shrunk'}: |xi| {norm0:.5g} -> {norm:.5g} at "
        f"rate {rate:.5f} (target {target:g}); {message}")
    return LeastResult(xi=xi, rate=rate, norm=norm, norm_initial=norm0, target=target,
                       success=success, message=message, norm_history=hist, log=entries,
                       iterations=it, n_evaluations=n_eval, xi_history=xis, rate_history=rates)

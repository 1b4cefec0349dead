"""Public API of the robot stability layer: :func:`analyze` and :func:`stabilize` a gait file.

``analyze(gait)`` builds the half-cycle Poincare map of the file's own closed loop (the
stabilized controller ``y = H0(xi)(q - q*(s))`` when the file stores one, else the time-based
Bezier IO controller; section just after the relabeling, planar symmetry removed; see
:mod:`.poincare`), refines the fixed point by Newton's method, and returns the Jacobian of the
reduced map (33 x 33) by the variational equations (and, with ``fd=True``, by central finite
differences of the return map) with its spectrum.

``law`` picks the feedback law whose map is analyzed: ``"io"`` (the IO linearization above),
or one of the PD laws that run in MuJoCo (:func:`quadhzd.sim.runs.law_controller`): ``"vc"``
(PD on the file's outputs, contact switching), ``"vc+ff"`` (the same plus the designed
torques) and ``"pd"`` (eq. 9 on the joints, time switching), on
:class:`~quadhzd.stability.poincare.LawPoincare`.  A PD law does not track its outputs
exactly, so its orbit is not the designed one (under ``vc`` far from it: no torque without an
error; under ``vc+ff`` within the collocation's interpolation): its fixed point is found by
Newton's method from the gait's first state (a stabilized file's ``x_star`` for ``vc``).  The default
law is the one the file is certified for (:attr:`quadhzd.io.gaitfile.Gait.law`), else ``"io"``.

Guards: those of :class:`quadhzd.hybrid.Guard`, the same in the NLP, the simulator and here:
a strike at the striking foot's height reaching 0, a lift-off at the lifting foot's normal
force reaching 0 (``liftoff="force"``, default; ``"time"`` is time-triggered switching).  The
old non-smooth rule ``min(force, duration)`` (``"min"``) is refused.

``stabilize(gait)`` chooses the IO gain, records the orbit, runs the trust-region iterative BMI
of :func:`quadhzd.stability.core.bmi.stabilize` on ``A(xi)`` (sensitivities ``dA/dxi`` along the
fixed orbit) when the gain alone does not meet the target, and then checks the result where it
matters: the controller, rebuilt from what would be written, runs in :mod:`quadhzd.sim.simulate` from
pushes (:func:`quadhzd.sim.runs.push_state`) and must converge (:func:`converged`); a region of
attraction is estimated (:func:`region_estimate`).  Only then does it write a gait file whose
controller (:class:`~quadhzd.io.parts.StabilizedController`, law ``"io"``) holds ``xi``,
``xi_structure`` (p x 3: domain, actuated joint, q column), ``H0`` (V x nu x nq; rows of
inactive motors are zero), ``eig_before``, ``eig_after``, ``bmi_log_json``, ``x_star``, the
recorded ``orbit`` (:class:`~quadhzd.io.parts.RecordedOrbit`) and the ``certificate`` (status,
``stable``, the gain scan, the check runs, the region estimate); its IO gain is the gait's
``epsilon``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import ComputationFailed, OptionsError, QuadhzdError
from ..io.parts import RecordedOrbit, StabilizedController
from ..sim import runs as sim_runs
from ..sim.runs import (
    OUTPUT_LAWS,
    gait_controller,
    push_state,
    section_errors,
)
from ..sim.simulate import SAMPLE_DT, simulate
from .blas import single_threaded
from .core import hybrid_flow as hf
from .core.bmi import spectral_radius
from .core.bmi import stabilize as bmi_stabilize
from .poincare import RobotPoincare, _keep, normalize_state

__all__ = [
    "Analysis",
    "StabilizeReport",
    "analyze",
    "converged",
    "region_estimate",
    "ClosedLoopRuns",
    "default_workers",
    "run_stored",
    "default_output",
    "find_fixed_point",
    "format_spectrum",
    "load_gait",
    "stabilize",
]


def load_gait(gait):
    from ..io.gaitfile import Gait

    if isinstance(gait, Gait):
        return gait, None
    return Gait.load(gait), Path(gait)


def format_spectrum(eig, k=8):
    eig = np.asarray(eig)
    order = np.argsort(-np.abs(eig))
    parts = []
    for e in eig[order][:k]:
        if abs(e.imag) < 1e-12:
            parts.append(f"{e.real:+.4f}")
        else:
            parts.append(f"{e.real:+.4f}{e.imag:+.4f}i")
    return "{" + ", ".join(parts) + (", ..." if eig.size > k else "") + "}"


@dataclass
class Analysis:
    model: RobotPoincare
    x_guess: np.ndarray
    x_star: np.ndarray
    residual_before: float
    residual_after: float
    newton_iterations: int
    converged: bool
    A: np.ndarray  # reduced (33 x 33), variational
    eig: np.ndarray
    rho: float
    event_times: np.ndarray
    A_fd: np.ndarray | None = None
    fd_rel_error: float | None = None
    rho_fd: float | None = None
    A_full: np.ndarray | None = None
    times: dict = field(default_factory=dict)
    controller: str = "nominal"  # or "stabilized" (the file's y = H0(xi)(q - q*(s)))
    xi: np.ndarray | None = None
    law: str = "io"  # or "vc", "pd" (LawPoincare)
    switching: list = field(default_factory=list)  # PD laws: LawPoincare.branches per domain
    # PD laws near a corner of their switching rules: the map's other pieces there
    # ({"rules": {domain: rule}, "rho"}) and the rate of one Lyapunov function for all pieces
    pieces: list = field(default_factory=list)
    rate: float | None = None
    # time switching (pd): the vertical motion the reduction removes (LawPoincare.drift:
    # "climb" m per half cycle, "strikes" heights of the feet the time rule put down)
    drift: dict = field(default_factory=dict)

    @property
    def contraction(self):
        """The certified rate: the spectral radius of a smooth map, the common rate of the
        pieces at a corner (:func:`~quadhzd.stability.core.bmi.common_rate`)."""
        return self.rho if self.rate is None else self.rate

    def as_dict(self):
        """What ``quadhzd analyze --json`` prints."""
        order = np.argsort(-np.abs(self.eig))
        return {"law": self.law, "rho": float(self.rho),
                "eigenvalues": [[float(e.real), float(e.imag)] for e in self.eig[order]],
                "controller": self.controller, "liftoff": self.model.liftoff,
                "epsilon": self.model.eps, "linearly_stable": bool(self.rho < 1),
                "fixed_point_residual": float(self.residual_after),
                "event_times": [float(t) for t in self.event_times],
                "rho_fd": None if self.rho_fd is None else float(self.rho_fd),
                "fd_rel_error": None if self.fd_rel_error is None else float(self.fd_rel_error),
                "switching": [{k: (_num(v) if isinstance(v, float) else v) for k, v in b.items()}
                              for b in self.switching],
                "pieces": [{"rules": dict(pc["rules"]), "rho": float(pc["rho"])}
                           for pc in self.pieces],
                "rate": None if self.rate is None else float(self.rate),
                "drift": ({"climb": float(self.drift["climb"]),
                           "strikes": [dict(st) for st in self.drift["strikes"]]}
                          if self.drift else None)}

    def lines(self):
        section = ("section: just after the relabeling, "
                   + ("symmetry (x, y, z, yaw) removed, stance feet at height 0"
                      if self.drift else "planar symmetry (x, y, yaw) removed")
                   + f": {self.A.shape[0]} coordinates")
        if self.law == "io":
            out = [f"law: io, controller: {self.controller} (epsilon {self.model.eps:g}); "
                   f"{section}; lift-off guard: {self.model.liftoff}"]
        else:
            lw = self.model.law
            out = [f"law: {self.law} ({self.controller} outputs, kp {lw.kp[0]:g}, kd "
                   f"{lw.kd[0]:g}, clip {lw.lim.max():g} N m); {section}; switching: "
                   f"{self.model.switching}"]
            out += [f"  {b['domain']}: ends by {b['rule']} at {b['end']:.5f} s"
                    + ("" if b["rule"] == "time" and not np.isfinite(b["margin"]) else
                       f" (distance to the corner with the other rule: {b['margin']:.2e} T_v)")
                    for b in self.switching]
        out += [
               f"fixed point: |P(x0) - x0| = {self.residual_before:.3e} at the initial guess, "
               f"{self.residual_after:.3e} after {self.newton_iterations} Newton "
               f"iteration(s)",
               f"event times [s]: {np.array2string(self.event_times, precision=5)} "
               f"(period {self.event_times.sum():.5f} s)",
               f"spectral radius {self.rho:.5f}; dominant eigenvalues "
               f"{format_spectrum(self.eig)}"]
        if self.drift:
            out.append(f"relative periodic orbit: every domain ends by time, so the robot climbs "
                       f"{1e3 * self.drift['climb']:+.3f} mm per half cycle (strikes: "
                       + ", ".join(f"{st['foot']} {1e3 * st['height']:+.2f} mm above the stance "
                                   f"feet in {st['domain']}" for st in self.drift["strikes"])
                       + "); the spectrum is that of the map modulo that vertical motion")
        if self.pieces:
            out.append(f"near a corner the map has {len(self.pieces) + 1} pieces: "
                       + ", ".join(f"{' '.join(f'{d} by {r}' for d, r in pc['rules'].items())}"
                                   f" rho {pc['rho']:.5f}" for pc in self.pieces)
                       + f"; one Lyapunov function for all contracts at {self.rate:.5f}")
        if self.A_fd is not None:
            out.append(f"finite differences: spectral radius {self.rho_fd:.5f}, "
                       f"|A_var - A_fd| / |A_fd| = {self.fd_rel_error:.2e}")
        if self.rate is None:
            out.append("linearly stable (spectral radius < 1; the nonlinear check is `quadhzd "
                       "simulate`)" if self.rho < 1 else "UNSTABLE (spectral radius >= 1)")
        else:
            out.append("linearly stable on every piece (common rate < 1; the nonlinear check is "
                       "`quadhzd simulate`)" if self.rate < 1 else
                       "not certified: no common Lyapunov function contracts every piece")
        return out


def stored_controller(gait):
    """``(xi, structure kind)`` of a stabilized gait file, or None for a file with the nominal
    Bezier controller only (which files count as stabilized: :func:`quadhzd.sim.runs.controller_kind`)."""
    from ..sim.runs import controller_kind

    try:
        kind = controller_kind(gait)
    except ValueError as exc:
        raise QuadhzdError(str(exc)) from None
    if kind != "stabilized":
        return None
    c = gait.controller
    missing = [k for k in ("xi", "x_star") if getattr(c, k) is None]
    if missing:
        raise QuadhzdError(f"gait file: has a stabilized controller but no {', '.join(missing)}; "
                           "rewrite it with `quadhzd stabilize`")
    structure = (c.certificate or {}).get("structure", "body+leg")
    return np.asarray(c.xi, float).reshape(-1), structure


def _linearize(gait, phases, x, rtol):
    try:
        return hf.linearize(phases, x, rtol=rtol, atol=rtol)
    except hf.HybridFlowError:  # e.g. a near-grazing event missed at the looser tolerance
        try:
            return hf.linearize(phases, x, rtol=1e-12, atol=1e-12)
        except hf.HybridFlowError as exc:
            raise QuadhzdError(f"gait '{gait.gait}': the Jacobian at the fixed point cannot be "
                               f"computed ({exc})") from None


LAWS = ("io", "vc", "vc+ff", "pd")


@single_threaded
def analyze(gait, *, law=None, epsilon=None, liftoff=None, structure="body+leg", fd=False,
            tol=1e-10, max_newton=20, rtol=1e-10, log=None, robot=None, nominal=False,
            x_guess=None) -> Analysis:
    """Fixed point and spectrum of the reduced half-cycle Poincare map of ``gait`` (path or
    :class:`~quadhzd.io.gaitfile.Gait`) under the feedback law ``law`` (default: the law the
    file is certified for, :attr:`~quadhzd.io.gaitfile.Gait.law`, else ``"io"``; see the
    module docstring) on the file's own outputs: the stabilized ones (``y = H0(xi)(q -
    q*(s))``, the file's ``xi`` and, for io, epsilon) when the file stores them, else (or
    with ``nominal=True``) the Bezier ones.  ``epsilon`` and
    ``liftoff`` (default "force") belong to the io law; the PD laws switch as in MuJoCo."""
    gait, _ = load_gait(gait)
    law = law or getattr(gait, "law", None) or "io"  # the certified law (Gait.law), else io
    if law not in LAWS:
        raise OptionsError("law", f"law: expected one of {', '.join(LAWS)}, got {law!r}")
    if law != "io":
        for name, val in (("epsilon", epsilon), ("liftoff", liftoff)):
            if val is not None:
                raise OptionsError(name, f"{name}: an option of the io law; the {law} law has "
                                         "the PD gains of playback and switches as in MuJoCo")
        return _analyze_law(gait, law, fd=fd, tol=tol, max_newton=max_newton, rtol=rtol,
                            log=log, robot=robot, nominal=nominal, x_guess=x_guess)
    liftoff = liftoff or "force"
    if liftoff == "min":
        raise OptionsError("liftoff", "liftoff 'min': the corner rule min(force zero, designed duration) is "
                           "not differentiable at an orbit whose lift-off force vanishes at the "
                           "designed time; analyze linearizes the smooth guards only (force, time)")
    say = log or (lambda _m: None)
    stored = None if nominal else stored_controller(gait)
    xi = None
    if stored is not None:
        xi, structure = stored
    rp = RobotPoincare.from_gait(gait, robot=robot, epsilon=epsilon, liftoff=liftoff,
                                 structure=structure)
    times = {}
    if stored is not None:
        c = gait.controller
        if xi.size != rp.xi_structure.size or (
                c.xi_structure is not None
                and not np.array_equal(c.xi_structure, rp.xi_structure.as_array())):
            raise QuadhzdError(f"gait '{gait.gait}': its xi ({xi.size} values) does not match the "
                               f"'{structure}' output structure of this cycle")
        x0 = np.asarray(c.x_star, float)
        t = time.perf_counter()
        rp.set_orbit(x0)
        times["orbit"] = time.perf_counter() - t
        phases = rp.phases(xi, with_dJ=False)
    else:
        x0 = (normalize_state(np.concatenate([gait.q[0], gait.dq[0]])) if x_guess is None
              else np.asarray(x_guess, float))
        phases = rp.phases(None)
    t = time.perf_counter()
    fp = _fixed_point(gait, phases, x0, tol, max_newton, epsilon=rp.eps)
    times["fixed_point"] = time.perf_counter() - t
    say(f"[analyze] fixed point: {fp.history[0]:.3e} -> {fp.residual:.3e} in {fp.iterations} "
        f"Newton iteration(s) ({times['fixed_point']:.1f} s)")
    if not fp.converged:
        say(f"[analyze] warning: Newton did not converge (|P(x) - x| = {fp.residual:.3e})")
    t = time.perf_counter()
    lin = _linearize(gait, phases, fp.x, rtol)
    times["jacobian_variational"] = time.perf_counter() - t
    res = _analysis(rp, x0, fp, lin, times,
                    controller="nominal" if xi is None else "stabilized", xi=xi, law="io")
    if fd:
        _add_fd(res, phases, 1e-12)
    return res


def _analysis(model, x0, fp, lin, times, **fields):
    """The :class:`Analysis` of a fixed point ``fp`` and its linearization ``lin``."""
    A = model.reduce(lin.A)
    eig = np.linalg.eigvals(A)
    return Analysis(model=model, x_guess=x0, x_star=fp.x, residual_before=fp.history[0],
                    residual_after=fp.residual, newton_iterations=fp.iterations,
                    converged=fp.converged, A=A, eig=eig, rho=spectral_radius(A),
                    event_times=lin.orbit.event_times, A_full=lin.A, times=times, **fields)


def _add_fd(res, phases, rtol):
    """``res`` with the Jacobian by central differences of the return map beside it."""
    t = time.perf_counter()
    A_fd = res.model.reduce(hf.jacobian_fd(phases, res.x_star, h=1e-5, rtol=rtol, atol=rtol))
    res.times["jacobian_fd"] = time.perf_counter() - t
    res.A_fd, res.rho_fd = A_fd, spectral_radius(A_fd)
    res.fd_rel_error = float(np.linalg.norm(res.A - A_fd) / np.linalg.norm(A_fd))


def _fixed_point(gait, phases, x0, tol=1e-10, max_newton=20, rtol=1e-12, law="io", epsilon=None):
    """Newton's method on the return map (:func:`hf.fixed_point`; damped for the PD laws,
    whose maps switch between a guard and its time rule far from their fixed points);
    :class:`ComputationFailed` (exit 1) if a flow fails, with a hint that names a higher IO gain
    than ``epsilon`` (the one used) only if there is one to try."""
    try:
        return hf.fixed_point(phases, x0, tol=tol, max_iter=max_newton, rtol=rtol, atol=rtol,
                              damped=law != "io")
    except hf.HybridFlowError as exc:
        raise ComputationFailed(f"gait '{gait.gait}': the {law} closed loop"
                                f"{'' if epsilon is None else f' (epsilon {epsilon:g})'} does not "
                                f"complete a half cycle from the initial guess or a Newton step "
                                f"from it ({exc})", _gain_hint(law, [] if epsilon is None else [epsilon])) from None


def _gain_hint(law, tried):
    """What to try after the io closed loop failed at the gains ``tried``: a higher one of
    :data:`EPSILONS` if some is left, else a new solve (never a gain already tried)."""
    if law != "io":
        return "under its PD gains"
    higher = [e for e in EPSILONS if not tried or e > max(tried)]
    if higher:
        return (f"its IO gain may be too low: try --epsilon {higher[-1]:g} or the file written by "
                "`quadhzd stabilize`")
    return (f"the highest gain tried ({max(tried):g}) does not track its orbit: solve the "
            "gait again (quadhzd optimize, e.g. more --nodes or another speed) or try a higher "
            "--epsilon")


LAW_RTOL = 1e-10  # the PD laws' flows: DOP853 at 1e-10 is within 1e-12 of 1e-13 on the trot
# the PD laws' fixed points: |P(x) - x| below this ends Newton's method.  Their stiff joint PD
# limits the flow's accuracy, and below it a Newton step costs a flow and a Jacobian and gains
# nothing
LAW_TOL = 1e-8


def _law_guess(gait, law, outputs):
    """Where Newton starts for a PD law: a stabilized file's stored fixed point (a vc+ff
    file's own law's, ``law_x_star``; else an io file's ``x_star``) for the output laws, else
    the gait's first state."""
    c = gait.controller
    if law in OUTPUT_LAWS and outputs == "stabilized" and c is not None:
        for x_star in (c.law_x_star, c.x_star):
            if x_star is not None:
                return np.asarray(x_star, float)
    return normalize_state(np.concatenate([gait.q[0], gait.dq[0]]))


def _analyze_law(gait, law, *, fd, tol, max_newton, rtol, log, robot, nominal, x_guess):
    """:func:`analyze` for the PD laws ``vc`` and ``pd`` (:class:`LawPoincare`)."""
    from ..sim.runs import controller_kind
    from .poincare import CORNER_TOL, LawPoincare

    say = log or (lambda _m: None)
    lp = LawPoincare.from_gait(gait, law, robot=robot, nominal=nominal)
    outputs = "nominal" if law == "pd" else controller_kind(gait, nominal=nominal)
    x0 = np.asarray(x_guess, float) if x_guess is not None else _law_guess(gait, law, outputs)
    phases = lp.phases()
    times = {}
    frtol = min(rtol, LAW_RTOL)
    t = time.perf_counter()
    fp = _fixed_point(gait, phases, x0, max(tol, LAW_TOL), max_newton, rtol=frtol, law=law)
    times["fixed_point"] = time.perf_counter() - t
    say(f"[analyze] {law} fixed point: {fp.history[0]:.3e} -> {fp.residual:.3e} in "
        f"{fp.iterations} Newton iteration(s) ({times['fixed_point']:.1f} s)")
    if not fp.converged:
        say(f"[analyze] warning: Newton did not converge (|P(x) - x| = {fp.residual:.3e})")
    t = time.perf_counter()
    lin = _linearize(gait, phases, fp.x, rtol)
    times["jacobian_variational"] = time.perf_counter() - t
    branches = lp.branches(lin.orbit)
    for b in branches:
        if b["margin"] < CORNER_TOL:
            raise QuadhzdError(
                f"gait '{gait.gait}': under the {law} law domain {b['domain']} ends by "
                f"{b['rule']} within {b['margin']:.1e} T_v of the corner where its contact guard "
                "and its time rule fire together: the map is not differentiable there")
    res = _analysis(lp, x0, fp, lin, times, controller=outputs, law=law, switching=branches,
                    drift=lp.drift(lin.orbit))
    if res.drift:
        say(f"[analyze] {law}: a relative periodic orbit (time switching: moving the robot "
            f"vertically is a symmetry), climbing {1e3 * res.drift['climb']:+.3f} mm per half "
            "cycle; strikes " + ", ".join(f"{st['foot']} at {1e3 * st['height']:+.2f} mm in "
                                           f"{st['domain']}" for st in res.drift["strikes"]))
    t = time.perf_counter()
    _add_pieces(res, lin)
    if res.pieces:
        times["pieces"] = time.perf_counter() - t
        say(f"[analyze] {law}: {len(res.pieces) + 1} pieces near the corners, common rate "
            f"{res.rate:.5f} ({times['pieces']:.1f} s)")
    if fd:
        _add_fd(res, phases, frtol)
    return res


def _add_pieces(res, lin):
    """``res`` (a PD law's :class:`Analysis`) with the other pieces of its map at the corners
    its orbit is near (:meth:`LawPoincare.pieces`), linearized at the corner from ``lin`` (the
    own piece's linearization at the fixed point, :meth:`LawPoincare.piece_jacobian`), and
    the common rate of all pieces."""
    from .core.bmi import common_rate

    lp = res.model
    others = lp.pieces(res.switching)[1:]
    if not others:
        return res
    names = [d.name for d in lp.cycle.domains]
    As = [res.A]
    for rules in others:
        A = lp.reduce(lp.piece_jacobian(lin, rules))
        As.append(A)
        res.pieces.append({"rules": {names[v]: r for v, r in rules.items()},
                           "rho": spectral_radius(A), "override": rules, "A": A})
    res.rate = common_rate(np.stack(As))[0]
    return res


@single_threaded
def find_fixed_point(gait, *, robot=None, tol=1e-10, max_newton=20):
    """The fixed point of the half-cycle map of ``gait``'s nominal closed loop, in section
    coordinates (just after the relabeling, x = y = yaw = 0): the stored ``x_star`` of a
    stabilized file (the orbit does not depend on the controller parameters), else Newton's
    method from the gait's first state."""
    gait, _ = load_gait(gait)
    if gait.controller is not None and gait.controller.x_star is not None:
        return np.asarray(gait.controller.x_star, float)
    rp = RobotPoincare.from_gait(gait, robot=robot)
    x0 = normalize_state(np.concatenate([gait.q[0], gait.dq[0]]))
    return _fixed_point(gait, rp.phases(None), x0, tol, max_newton).x


EPSILONS = (10.0, 20.0, 40.0, 70.0, 100.0)  # IO gains tried when --epsilon is not given


@dataclass
class Run:
    """One closed-loop run of the stored controller in :mod:`quadhzd.sim.simulate` from a push."""

    push: float
    seed: int
    status: str
    reason: str
    errors: list  # reduced distance to x* at each section crossing (first: the initial one)
    converged: bool
    q: np.ndarray | None = None
    dq: np.ndarray | None = None

    def as_dict(self):
        return {"push": self.push, "seed": self.seed, "status": self.status,
                "reason": self.reason, "half_cycles": len(self.errors) - 1,
                "errors": [float(e) for e in self.errors], "converged": self.converged}


@dataclass
class StabilizeReport:
    # "already_stable" (xi = 0 suffices), "stabilized", "failed" (BMI budget ran out),
    # "not_converged" (the linear result did not hold in the nonlinear closed loop),
    # "worse_in_physics" (it held, but the result measured less robust in MuJoCo than its input),
    # "not_physical" (--law vc: the law's fixed point needs a stance foot to pull on the ground)
    status: str
    analysis: Analysis
    xi: np.ndarray | None = None
    epsilon: float = float("nan")
    epsilon_scan: list = field(default_factory=list)  # [(epsilon, rho)] of the nominal outputs
    rho_before: float = float("nan")  # the file's own IO gain, nominal outputs (NaN: not
    # computed, when the gain scan stopped above the file's gain or that gain failed)
    rho_xi0: float = float("nan")  # the chosen IO gain, nominal outputs (xi = 0)
    rho_after: float = float("nan")
    eig_after: np.ndarray | None = None
    iterations: int = 0
    bmi: object = None
    output: Path | None = None
    fixed_point_check: dict = field(default_factory=dict)
    times: dict = field(default_factory=dict)
    plots: list = field(default_factory=list)
    checks: list = field(default_factory=list)  # Run per push of the nonlinear check
    region: dict = field(default_factory=dict)  # region-of-attraction estimate
    gait: object = None  # the gait written (or that would be written)
    workers: int = 1  # processes of the check and region runs
    physics: object = None  # quadhzd.playback.validate.PhysicsCheck (None: not run)
    robust: dict = field(default_factory=dict)  # the l2 gain bound before/after (robust=)
    least: dict = field(default_factory=dict)  # the BMI's |xi| shrunk at the target (vc+ff)

    @property
    def ok(self):
        return self.status in ("already_stable", "stabilized")

    @property
    def exit_code(self):
        return 0 if self.ok else 1

    def as_dict(self):
        return {"status": self.status, "rho_before": _num(self.rho_before),
                "rho_xi0": _num(self.rho_xi0),
                "rho_after": _num(self.rho_after), "epsilon": _num(self.epsilon),
                "epsilon_scan": [[float(e), float(r)] for e, r in self.epsilon_scan],
                "iterations": self.iterations,
                "eigenvalues": ([] if self.eig_after is None else
                                [[float(e.real), float(e.imag)] for e in
                                 self.eig_after[np.argsort(-np.abs(self.eig_after))]]),
                "checks": [r.as_dict() for r in self.checks], "region": self.region,
                "output": None if self.output is None else str(self.output),
                "workers": self.workers,
                "physics": None if self.physics is None else self.physics.as_dict(),
                "robust": self.robust or None, "least": self.least or None,
                "times": {k: v for k, v in self.times.items() if not isinstance(v, list)}}


def _num(x):
    """A float for JSON (None where it was not computed)."""
    x = float(x)
    return x if np.isfinite(x) else None


def default_output(path):
    """``<stem>_stable.npz`` in the current folder (never next to the input: a shipped gait's
    folder is not where results go)."""
    return Path(Path(path).stem + "_stable.npz")


def _check_output(src, out, option="output"):
    """The one output check of every command (:func:`quadhzd.io.paths.check_output`): never the
    input, not a folder, in a writable folder; an existing file named here is replaced."""
    if out is not None:
        from ..io.paths import check_output

        check_output(out, option, [src])


def converged(errors, steps):
    """The convergence rule of the nonlinear checks: all ``steps`` half cycles done, and the
    last error either at the integration floor (at most 1e-4 of the first) or at most a quarter
    of the first and below every error of the first half of the run (still falling)."""
    e = np.asarray(errors, float)
    if e.size != steps + 1 or not np.all(np.isfinite(e)):
        return False
    if e[-1] <= 1e-4 * e[0]:
        return True
    return bool(e[-1] <= 0.25 * e[0] and e[-1] < np.min(e[: e.size // 2 + 1]))


def stored_law_controller(robot, gait):
    """``(cycle, controller, switching)`` of the law ``gait`` records: a PD law on the outputs
    (``vc``, ``vc+ff``) with playback's contact switching, else the stored IO controller with
    the hybrid model's state guards."""
    law = getattr(gait, "law", None)
    if law in OUTPUT_LAWS:
        cycle, ctl = gait_controller(robot, gait, law)
        return cycle, ctl, "contact"
    cycle, ctl = gait_controller(robot, gait)
    return cycle, ctl, "state"


def run_stored(gait, x_star, push, seed=0, steps=20, robot=None, early_stop=None, record=False):
    """Run ``gait``'s stored controller (:func:`stored_law_controller`: the law it records) in
    :func:`quadhzd.sim.simulate` for ``steps`` half cycles from ``x_star`` pushed by ``push``
    (:func:`quadhzd.sim.runs.push_state`); returns a
    :class:`Run`.  ``early_stop``: stop (as converged) once the error is below ``early_stop``
    times the initial one, after at least 10 half cycles (used by the region estimate, whose
    runs are long)."""
    from ..model.robot import load_robot

    robot = robot or load_robot(gait.robot)
    cycle, ctl, switching = stored_law_controller(robot, gait)
    x = push_state(robot, cycle, np.asarray(x_star, float), push, seed)
    errors = [float(np.linalg.norm((normalize_state(x) - x_star)[_keep(robot.nq)]))]
    status, reason, qs, dqs = "completed", "", [], []
    done = 0
    while done < steps:
        # with early_stop: the first 10 half cycles, then one at a time (a run stops at the
        # first half cycle below the threshold)
        n = steps - done if early_stop is None else min(10 if done == 0 else 1, steps - done)
        tr = simulate(robot, cycle, ctl, x, steps=n, switching=switching,
                      sample_dt=SAMPLE_DT if record else None)
        if record and len(tr.t):
            ph_x = tr.physical().x
            if done % 2:  # odd start: the chunk's labels are mirrored with respect to the gait's
                ph_x = robot.mirror.x(ph_x)
            qs.append(ph_x[:, :robot.nq]), dqs.append(ph_x[:, robot.nq:])
        errors += [float(e) for e in section_errors(tr, x_star, n)[1:]]
        done += n
        if not tr.ok:
            status, reason = tr.status, tr.reason
            break
        x = tr.x_final
        if early_stop is not None and errors[-1] < early_stop * errors[0] and done >= 10:
            return Run(push, seed, "completed", f"converged to {early_stop:g} of the initial "
                       f"error after {done} half cycles", errors, True)
    run = Run(push, seed, status, reason, errors, status == "completed" and converged(errors, steps))
    if record:
        run.q = np.concatenate(qs) if qs else np.zeros((0, robot.nq))
        run.dq = np.concatenate(dqs) if dqs else np.zeros((0, robot.nq))
    return run


def _positive_int(value, option):
    """``value`` as an int >= 1, else an OptionsError naming ``option``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise OptionsError(option, f"{option}: expected an integer >= 1, got {value!r}")
    return int(value)


class ClosedLoopRuns:
    """Runs of ``gait``'s stored controller from pushes of ``x_star`` (:func:`run_stored`), done
    here (``workers=1``) or in ``workers`` processes, with the same results.  On Linux the
    workers are forked and use this process's robot object itself; elsewhere they are spawned and
    load the robot again from its URDF, feet and standing height (:func:`_worker_robot`, which
    checks the URDF's hash).  The gait goes to them pickled.
    ``submit(push, seed, steps, early_stop, record)`` returns a
    :class:`concurrent.futures.Future` of the :class:`Run`.  Use it as a context manager."""

    def __init__(self, gait, x_star, robot=None, workers=1):
        from ..model.robot import load_robot

        self.workers, self._pool = _positive_int(workers, "workers"), None
        self.gait, self.x_star = gait, np.asarray(x_star, float)
        self.robot = robot or load_robot(gait.robot)
        if self.workers > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            from ..model.robot import robot_ref

            rb = self.robot
            self._key = f"{id(self)}"
            _WORKER_ROBOTS[self._key] = rb  # what a forked worker finds (overwritten, never stale)
            self._spec = (robot_ref(rb), rb.foot_frame_names, rb.standing_height, rb.urdf_sha256)
            self._pool = ProcessPoolExecutor(self.workers, mp_context=_worker_context(mp))

    def submit(self, push, seed=0, steps=20, early_stop=None, record=False):
        from concurrent.futures import Future

        if self._pool is not None:
            return self._pool.submit(_worker_run, self.gait, self._key, self._spec, self.x_star,
                                     push, seed, steps, early_stop, record)
        fut = Future()
        try:
            fut.set_result(run_stored(self.gait, self.x_star, push, seed=seed, steps=steps,
                                      robot=self.robot, early_stop=early_stop, record=record))
        except Exception as exc:  # as a worker's would be: raised by result()
            fut.set_exception(exc)
        return fut

    def close(self, abort=False):
        """End the pool: wait for its runs, or (``abort``: an exception is on its way, e.g.
        SIGTERM) cancel them and end the worker processes now."""
        if self._pool is not None:
            from ..sim.pools import shutdown_pool

            pool, self._pool = self._pool, None
            try:
                shutdown_pool(pool, abort=abort)
            finally:
                _WORKER_ROBOTS.pop(self._key, None)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        self.close(abort=exc_type is not None)


_WORKER_ROBOTS: dict = {}


def _worker_context(mp):
    """Forked workers on Linux: a spawned worker imports the caller's main module again, which
    re-runs a script without an ``if __name__ == "__main__"`` guard (and fails).  The workers
    only simulate (numpy, scipy, Pinocchio: OpenBLAS re-creates its threads after a fork; no
    OpenMP or CasADi thread pool is used there).  Elsewhere (macOS, where forking a process
    with system frameworks loaded is unsafe, and Windows) spawned: a script that calls
    :func:`stabilize` there needs the guard."""
    import sys

    return mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")


def _worker_robot(key, spec):
    """The robot of a worker: the parent's object when forked, else loaded from ``spec`` (its
    reference, feet, height and URDF hash) once per process."""
    from ..model.robot import load_robot

    if key not in _WORKER_ROBOTS:
        ref, feet, height, sha = spec
        rb = load_robot(ref, feet=feet, height=height)
        if rb.urdf_sha256 != sha:
            raise QuadhzdError(f"worker process: the robot loaded from {ref} is not the caller's "
                               "(its URDF differs); run with workers=1")
        _WORKER_ROBOTS[key] = rb
    return _WORKER_ROBOTS[key]


def _worker_run(gait, key, spec, x_star, push, seed, steps, early_stop, record):
    """One :func:`run_stored` in a worker process of :class:`ClosedLoopRuns`."""
    return run_stored(gait, x_star, push, seed=seed, steps=steps, robot=_worker_robot(key, spec),
                      early_stop=early_stop, record=record)


def default_workers(tasks):
    """Processes for ``tasks`` independent runs: one per core this process may use, at most
    ``tasks``; 1 in a daemonic process (a pool's worker, which may not have children)."""
    import multiprocessing as mp
    import os

    if mp.current_process().daemon:
        return 1
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, min(int(tasks), cores or 1))


def region_estimate(gait, x_star, directions=3, sizes=(0.01, 0.02, 0.04, 0.08, 0.16, 0.32), steps=50,
                    robot=None, log=None, workers=1, runs: ClosedLoopRuns | None = None):
    """The largest push (relative size, :func:`quadhzd.sim.runs.push_state`) from which ``steps``
    half cycles converge, for each of ``directions`` seeded random directions (sizes tried in
    increasing order until one fails; a run stops early, as converged, at 1 % of its initial
    error).  Returns ``{"sizes_tried", "per_direction", "estimate" (the smallest over the
    directions), "steps", "rule"}``.

    The directions are independent: with ``workers > 1`` (or ``runs``, a
    :class:`ClosedLoopRuns` of this gait and ``x_star``) they run side by side in worker
    processes; each still tries its sizes in order, so the result is the same."""
    from concurrent.futures import FIRST_COMPLETED, wait

    say = log or (lambda _m: None)
    sizes = list(sizes)
    directions = _positive_int(directions, "directions")
    best = [0.0] * directions
    own = runs is None
    runs = runs or ClosedLoopRuns(gait, x_star, robot, min(_positive_int(workers, "workers"), directions))
    try:
        def submit(d, k):
            return runs.submit(sizes[k], seed=100 + d, steps=steps, early_stop=0.01)
        pending = {submit(d, 0): (d, 0) for d in range(directions)}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in sorted(done, key=lambda f: pending[f]):
                d, k = pending.pop(fut)
                r = fut.result()
                say(f"[region] direction {d}: push {100 * sizes[k]:g} % -> "
                    f"{'converged' if r.converged else r.status + ' ' + r.reason}"
                    f" ({len(r.errors) - 1} half cycles)")
                if r.converged:
                    best[d] = sizes[k]
                    if k + 1 < len(sizes):
                        pending[submit(d, k + 1)] = (d, k + 1)
    except BaseException:
        if own:
            runs.close(abort=True)
        raise
    if own:
        runs.close()
    return {"sizes_tried": sizes, "per_direction": best, "estimate": float(min(best)),
            "steps": steps, "directions": directions,
            "rule": f"largest push converging over {steps} half cycles (stopped early at 1 % of "
                    "the initial error); 0 means below the smallest size tried"}


@single_threaded
def stabilize(gait, *, target=0.9, max_iter=20, epsilon=None, epsilons=EPSILONS, output=None,
              record=False, liftoff="force", structure="body+leg", radius0=0.5, scale=1.0,
              log=print, check_steps=20, check_pushes=(0.001, 0.01),
              region=True, region_directions=3, analysis: Analysis | None = None,
              bmi_options=None, save=True, save_failed=None, robot=None,
              workers=None, physics=None, allow_worse=False, law="io",
              x_guess=None, robust=None, robust_iter=3) -> StabilizeReport:
    """Stabilize ``gait`` (path or Gait): spectral radius < ``target`` *and* convergence of the
    nonlinear closed loop (see module doc).

    1. Fixed point and spectrum (:func:`analyze`, nominal outputs).
    2. The IO gain: with ``epsilon`` None, the fixed point and reduced Jacobian of the nominal
       controller at each of ``epsilons`` (the designed orbit is a closed-loop solution only up
       to the collocation error, so the fixed point moves slightly with epsilon), from the
       largest gain down, until a gain does not meet ``target`` after a higher one did; the
       smallest gain whose spectral radius meets ``target`` is kept (the gentlest feedback),
       else the one with the smallest spectral radius.
    3. If that is below ``target``: xi = 0 ("already_stable").  Otherwise the iterative BMI on
       ``y = H0(xi)(q - q*(s))``.
    4. The nonlinear check: the controller as it would be written runs in
       :func:`quadhzd.sim.simulate` for ``check_steps`` half cycles from each push of
       ``check_pushes`` (:func:`quadhzd.sim.runs.push_state`); every run must converge
       (:func:`converged`).  If one does not, the status is "not_converged" and nothing that
       claims stability is written (``save_failed`` may name a file whose metadata says so).
    5. ``region``: :func:`region_estimate`, stored in the file.
    6. ``physics``: a check of the result against its input in an engine we did not write,
       ``physics(input, result, robot, law=, workers=, log=)`` returning an object with
       ``worse``, ``lines()`` and ``as_dict()`` (:func:`quadhzd.playback.validate.physics_for`:
       both played side by side in MuJoCo under the result's law), stored in
       the certificate's ``"physics"``.  A result that measures worse than its input gets the
       status "worse_in_physics" and is not written as stabilized, unless ``allow_worse``.
       None: nothing measured, nothing claimed.

    ``law="vc"`` or ``"vc+ff"`` certifies a deployed PD on the outputs instead
    (:func:`_certify_law`): its own fixed point and spectrum (:func:`analyze`), a check that the
    orbit's stance forces push and stay in the friction cone (:func:`orbit_contact`), the
    check runs of step 4 under that law with playback's contact switching, step 6, and
    the controller's ``law`` in the file, the region estimate of step 5 under that law; no gain
    scan.  When ``vc+ff`` misses ``target``, the BMI of :mod:`.law_bmi` (pitch and roll in the
    outputs of the active motors, on the recorded orbit) runs and the certificate is the written controller's own fixed
    point and spectrum; ``vc`` has no BMI (its orbit moves with the parameters): at or above
    ``target`` it fails.  ``"pd"`` is not certified here: its time-switched map has only a
    relative fixed point, which climbs or sinks every half cycle by the heights its feet strike
    at (:func:`analyze` reports it and its spectrum), and no BMI exists for it.

    ``x_guess``: where Newton's method starts looking for a PD law's fixed point (default the
    gait's first state; a known fixed point saves the search).

    ``robust`` (``vc+ff`` only; a sequence of input families, "push" and/or "ground"): once the
    rate is below ``target``, ``robust_iter`` iterations lower the l2 gain bound from those
    disturbances (a base impulse at the section, the ground height at each touchdown) to the
    section state, at the rate ``target`` (:func:`.core.bmi.robust_stabilize`); the report and the file hold
    the gain bound before and after (the certificate's ``"robust"``).

    The check runs and the region's directions are independent closed-loop runs: they go to
    ``workers`` processes (default: one per usable core, at most one per run; 1 runs them
    here), with the same results (:class:`ClosedLoopRuns`).

    ``record`` keeps the check runs' trajectories (``rep.checks[i].q``, ``.dq``) for pictures
    (:func:`quadhzd.viz.plots.convergence_plots`; ``quadhzd stabilize --plot DIR``).

    Writes ``output`` (default ``<name>_stable.npz`` in the current folder; never the input)
    only when 3 and 4 succeed.
    """
    say = log or (lambda _m: None)
    if not (np.isfinite(target) and target > 0):
        raise OptionsError("target", f"target: must be a number > 0, got {target}")
    if max_iter < 0:
        raise OptionsError("max_iter", f"max_iter: must be >= 0, got {max_iter}")
    if epsilon is not None and not (np.isfinite(epsilon) and epsilon > 0):
        raise OptionsError("epsilon", f"epsilon: must be a number > 0, got {epsilon}")
    if check_steps < 1:
        raise OptionsError("check_steps", f"check_steps: must be >= 1, got {check_steps}")
    if workers is not None:
        workers = _positive_int(workers, "workers")
    if physics is not None and not callable(physics):
        raise OptionsError("physics", f"physics: expected a function or None, got {physics!r}")
    g, src = load_gait(gait)
    if output is None and src is not None and save:
        output = Path.cwd() / default_output(src)
    _check_output(src, output)
    _check_output(src, save_failed, "save_failed")
    if law not in LAWS:
        raise OptionsError("law", f"law: expected one of {', '.join(LAWS)}, got {law!r}")
    if robust:
        from .law_bmi import ROBUST_INPUTS

        if law != "vc+ff":
            raise OptionsError("robust", f"robust: the robust BMI is built for law 'vc+ff', not "
                                         f"{law!r}")
        robust = (robust,) if isinstance(robust, str) else tuple(robust)
        bad = [f for f in robust if f not in ROBUST_INPUTS]
        if bad:
            raise OptionsError("robust", f"robust: expected some of {', '.join(ROBUST_INPUTS)}, "
                                         f"got {', '.join(map(str, bad))}")
        robust_iter = _positive_int(robust_iter, "robust_iter")
    if law != "io":
        return _certify_law(g, law, target=target, output=output, check_steps=check_steps,
                            check_pushes=check_pushes, save=save, save_failed=save_failed,
                            robot=robot, physics=physics, allow_worse=allow_worse, say=say,
                            workers=workers, max_iter=max_iter, bmi_options=bmi_options,
                            x_guess=x_guess, region=region, region_directions=region_directions,
                            robust=robust, robust_iter=robust_iter)
    t_all = time.perf_counter()
    # 1-2. fixed point, spectrum and the IO gain.  The designed orbit solves the closed loop
    # only up to the collocation error, so the true fixed point (with its small output errors)
    # moves with epsilon: each gain gets its own fixed point and Jacobian.  The scan runs from
    # the largest gain down, each Newton continued from the previous fixed point (a low gain
    # can be so unstable that Newton from the gait's first state crawls).
    file_eps = float(g.epsilon)
    if epsilon is not None or not epsilons or analysis is not None:
        an = analysis or analyze(g, law="io", epsilon=epsilon, liftoff=liftoff, structure=structure,
                                 log=say, robot=robot, nominal=True)
        scan, rho_file = [(an.model.eps, an.rho)], (an.rho if an.model.eps == file_eps else np.nan)
    else:
        t = time.perf_counter()
        gains = sorted(set(float(v) for v in epsilons) | {file_eps}, reverse=True)
        an, scan, rho_file, x_prev, x_of = None, [], np.nan, None, {}
        for e in gains:
            t_e = time.perf_counter()
            try:
                if an is None:
                    an = analyze(g, law="io", epsilon=e, liftoff=liftoff, structure=structure, log=say,
                                 robot=robot, nominal=True)
                    fx, rho_e, steps = an.x_star, an.rho, an.newton_iterations
                else:
                    rp_e = RobotPoincare(an.model.robot, an.model.cycle, an.model.alpha,
                                         an.model.durations, e, liftoff=liftoff,
                                         structure=structure)
                    ph = rp_e.phases(None)
                    fp = _fixed_point(g, ph, x_prev, tol=1e-9, max_newton=6, epsilon=e)
                    if not fp.residual < 1e-7:
                        say(f"[epsilon] {e:g}: no fixed point (|P(x) - x| = "
                            f"{fp.residual:.1e}); skipped")
                        continue
                    fx, steps = fp.x, fp.iterations
                    rho_e = spectral_radius(rp_e.reduce(_linearize(g, ph, fx, 1e-10).A))
            except QuadhzdError as exc:  # the reason only: the hint comes once, at the end
                say(f"[epsilon] {e:g}: {getattr(exc, 'reason', exc)}")
                if scan:  # lower gains only get worse: stop the scan here
                    say(f"[epsilon] gains below {e:g} not tried")
                    break
                continue
            scan.append((e, rho_e))
            x_prev = x_of[e] = fx
            if e == file_eps:
                rho_file = rho_e
            say(f"[epsilon] {e:g}: spectral radius {rho_e:.4f} ({steps} Newton step(s), "
                f"{time.perf_counter() - t_e:.1f} s)")
            if rho_e >= target and any(r < target for _, r in scan):
                # a higher gain met the target and this one does not: the gentlest gain that
                # meets it is found (lower gains only get worse, and their Newton steps along an
                # unstable loop are slow)
                say(f"[epsilon] {e:g} does not meet the target that a higher gain met: gains "
                    f"below {e:g} not tried")
                break
        if not scan:  # valid input, a computation that did not succeed: exit 1
            raise ComputationFailed(f"stabilization failed: gait '{g.gait}': no IO gain of "
                                    f"{', '.join(f'{e:g}' for e in gains)} gives a closed loop that "
                                    "completes a half cycle", _gain_hint("io", gains))
        scan.sort()
        # the smallest gain that meets the target (a gentler feedback unloads the stance feet
        # less after a push: on the Vision 60 amble, epsilon 40 (rho 0.50) rather than 70
        # (rho 0.29) widened the region estimate from below 1 % to 2 %); else the smallest rho
        meets = [e for e, r in scan if r < target]
        e_best = min(meets) if meets else min(scan, key=lambda er: (er[1], er[0]))[0]
        say("[epsilon] spectral radius of the nominal outputs: "
            + ", ".join(f"{e:g}: {r:.4f}" for e, r in scan) + f" -> epsilon {e_best:g}")
        if e_best != an.model.eps:
            an = analyze(g, law="io", epsilon=e_best, liftoff=liftoff, structure=structure, robot=robot,
                         nominal=True, x_guess=x_of[e_best])
        rep_times = {"epsilon_scan": time.perf_counter() - t}
    for line in an.lines():
        say(line)
    rep = StabilizeReport(status="", analysis=an, rho_before=rho_file, times=dict(an.times),
                          epsilon_scan=scan)
    if len(scan) > 1:
        rep.times.update(rep_times)
    rp, xs = an.model, an.x_star
    rep.epsilon = rp.eps
    t = time.perf_counter()
    rp.set_orbit(xs)
    rep.times["orbit"] = time.perf_counter() - t
    p = rp.xi_structure.size
    A0 = rp.reduce(_linearize(g, rp.phases(np.zeros(p), with_dJ=False), xs, 1e-10).A)
    rho0 = rep.rho_xi0 = spectral_radius(A0)
    res0 = hf.flow(rp.phases(np.zeros(p)), xs, rtol=1e-12, atol=1e-12)
    rep.fixed_point_check["xi0_residual"] = float(np.linalg.norm(res0.x_final - xs))
    # 3. the BMI
    if rho0 < target:
        rep.status = "already_stable"
        xi, rho, eig = np.zeros(p), rho0, np.linalg.eigvals(A0)
        say(f"spectral radius {rho0:.5f} < target {target} with the nominal outputs (epsilon "
            f"{rp.eps:g}): xi = 0")
        res = None
    else:
        say(f"outputs y = H0(xi)(q - q*(s)), structure '{rp.xi_structure.kind}': {p} parameters; "
            f"|P_xi=0(x*) - x*| = {rep.fixed_point_check['xi0_residual']:.2e}")
        sens_times, jac_times = [], []

        def evaluate(xi_):
            t0 = time.perf_counter()
            out = rp.eval_xi(xs, xi_, sensitivities=True)
            sens_times.append(time.perf_counter() - t0)
            return out

        def evaluate_jacobian(xi_):
            t0 = time.perf_counter()
            out = rp.eval_xi(xs, xi_, sensitivities=False)[0]
            jac_times.append(time.perf_counter() - t0)
            return out

        opts = dict(radius0=radius0, scale=scale, solver="auto")
        opts.update(bmi_options or {})
        t = time.perf_counter()
        res = bmi_stabilize(evaluate, np.zeros(p), target=target, max_iter=max_iter,
                            evaluate_jacobian=evaluate_jacobian, log=say, **opts)
        rep.times["bmi"] = time.perf_counter() - t
        rep.times["sensitivity_each"] = float(np.mean(sens_times)) if sens_times else 0.0
        rep.times["jacobian_each"] = float(np.mean(jac_times)) if jac_times else 0.0
        rep.times["lmi_each"] = [e["solve_time"] for e in res.log]
        rep.bmi, rep.iterations = res, res.iterations
        xi, rho, eig = res.xi, res.rho, res.eig_final
        if not res.success:
            rep.status = "failed"
            rep.xi, rep.rho_after, rep.eig_after = xi, rho, eig
            say(f"FAILED: {res.message}; best spectral radius {res.rho:.5f} (target {target}); "
                f"no stable gait written")
            rep.times["total"] = time.perf_counter() - t_all
            return rep
        rep.status = "stabilized"
        resx = hf.flow(rp.phases(xi), xs, rtol=1e-12, atol=1e-12)
        rep.fixed_point_check["xi_residual"] = float(np.linalg.norm(resx.x_final - xs))
        rep.fixed_point_check["period_shift"] = float(abs(resx.period - an.event_times.sum()))
        say(f"stabilized in {res.iterations} iteration(s): spectral radius {rho0:.5f} -> "
            f"{rho:.5f}; eigenvalues {format_spectrum(eig)}; fixed point with xi: "
            f"|P(x*) - x*| = {rep.fixed_point_check['xi_residual']:.2e}")
    rep.xi, rep.rho_after, rep.eig_after = xi, rho, eig
    out = _stable_gait(g, rp, an, xi, rho, eig, res, rep)
    rep.gait = out
    # 4. the nonlinear check, on the controller exactly as it would be written
    workers = _check_runs(out, xs, rp.robot, rep, check_pushes=check_pushes,
                          check_steps=check_steps, region=region,
                          region_directions=region_directions, workers=workers, record=record,
                          rho=rho, say=say)
    if not all(r.converged for r in rep.checks):
        rep.status = "not_converged"
    rep.workers = workers
    out = rep.gait = _record_checks(out, rep)
    _finish(g, out, rep, rp.robot, physics, allow_worse, save, output, save_failed, say)
    rep.times["total"] = time.perf_counter() - t_all
    return rep


def _check_runs(out, x_star, robot, rep, *, check_pushes, check_steps, region,
                region_directions, workers, record, rho, say, law=None):
    """Steps 4 and 5 of :func:`stabilize` on the file as written (``out``, its recorded law):
    the check runs from ``check_pushes`` into ``rep.checks`` and, if they all converge and
    ``region``, the region estimate into ``rep.region``, side by side in worker processes
    (:class:`ClosedLoopRuns`).  Returns the number of workers used."""
    n_runs = max(len(check_pushes), region_directions if region else 1)
    workers = default_workers(n_runs) if workers is None else min(workers, n_runs)
    tag = f"{law}, " if law else ""
    with ClosedLoopRuns(out, x_star, robot, workers) as runs:
        t = time.perf_counter()
        futures = [runs.submit(push, seed=0, steps=check_steps, record=record)
                   for push in check_pushes]
        for push, fut in zip(check_pushes, futures):
            run = fut.result()
            rep.checks.append(run)
            e = run.errors
            say(f"[check] {tag}push {100 * push:g} %: {run.status} {run.reason}; error at the "
                f"section {e[0]:.3e} -> {e[-1]:.3e} after {len(e) - 1} half cycles: "
                f"{'converged' if run.converged else 'NOT converged'}")
        rep.times["check"] = time.perf_counter() - t
        if not all(r.converged for r in rep.checks):
            say(f"FAILED: spectral radius {rho:.5f}, but the {tag[:-2] or 'nonlinear'} closed "
                "loop did not converge from every push; no stable gait written")
        elif region:
            t = time.perf_counter()
            rep.region = region_estimate(out, x_star, directions=region_directions, log=say,
                                         runs=runs)
            rep.times["region"] = time.perf_counter() - t
            say(f"region of attraction: pushes up to {100 * rep.region['estimate']:g} % converge "
                f"over {rep.region['steps']} half cycles in all {region_directions} directions "
                f"(per direction {[f'{100 * v:g} %' for v in rep.region['per_direction']]})")
    return workers


def _certify_law(g, law, *, target, output, check_steps, check_pushes, save, save_failed, robot,
                 physics, allow_worse, say, workers, max_iter=20, bmi_options=None,
                 x_guess=None, region=True, region_directions=3, robust=None, robust_iter=3):
    """:func:`stabilize` for a deployed PD law (``vc``, ``vc+ff``): analysis, the BMI of
    :mod:`.law_bmi` (``vc+ff`` only, when the law misses ``target``), check runs, physics,
    file."""
    t_all = time.perf_counter()
    an = analyze(g, law=law, robot=robot, log=say, nominal=True, x_guess=x_guess)
    rep = StabilizeReport(status="failed", analysis=an, rho_before=an.contraction,
                          rho_xi0=an.contraction, rho_after=an.contraction, eig_after=an.eig,
                          workers=workers or 1)
    rep.times["analysis"] = time.perf_counter() - t_all
    say(f"[{law}] spectral radius {an.rho:.5f} at the law's own fixed point"
        + (f", {len(an.pieces) + 1} pieces near its corners with common rate {an.rate:.5f}"
           if an.pieces else "") + f" (target {target:g})")
    written, an_w, bmi = None, an, None
    if not an.contraction < target or robust:
        if law != "vc+ff" or (max_iter == 0 and not an.contraction < target):
            why = ("the BMI over the vc law's parameters is not built (its orbit moves with "
                   "them; --law vc+ff has one)" if law != "vc+ff" else "max_iter is 0")
            say(f"FAILED: the {law} law's rate {an.contraction:.5f} is not below {target:g}; "
                f"{why}, so nothing is certified")
            rep.times["total"] = time.perf_counter() - t_all
            return rep
        from .law_bmi import stabilize_vcff

        robot = an.model.robot
        t = time.perf_counter()
        r = stabilize_vcff(g, robot, an, target=target, max_iter=max_iter, log=say,
                           bmi_options=bmi_options, robust=robust, robust_iter=robust_iter)
        rep.times["bmi"] = time.perf_counter() - t
        rep.times.update({f"bmi_{k}": v for k, v in r["times"].items()})
        bmi = rep.bmi = r["bmi"]
        rep.iterations, rep.xi = bmi.iterations, bmi.xi
        if r["gait"] is None or not r["analysis"].contraction < target:
            rho = bmi.rho if r["analysis"] is None else r["analysis"].contraction
            rep.rho_after = rho
            say(f"FAILED: {bmi.message if not bmi.success else 'the written controller misses'}"
                f" the target: spectral radius {rho:.5f} (target {target:g}); nothing certified")
            rep.times["total"] = time.perf_counter() - t_all
            return rep
        written, an_w = r["gait"], r["analysis"]
        rep.rho_after, rep.eig_after = an_w.contraction, an_w.eig
        if r.get("least") is not None:
            lf = r["least"]
            rep.least = {"norm_before": float(lf.norm_initial), "norm_after": float(lf.norm),
                         "rate_recorded": float(lf.rate), "target": float(target),
                         "iterations": int(lf.iterations), "message": lf.message}
        if r["robust"] is not None:
            rob = r["robust"]
            rep.robust = {"inputs": r["inputs"], "rate": float(target),
                          "units": {"push": "10 N s", "ground": "1 cm"},
                          "output": "the section state (reduced)",
                          "gain_before": _num(rob.gain_initial),
                          "gain_recorded": _num(rob.gain), "gain_after": _num(r["gain_written"]),
                          "iterations": int(rob.iterations), "message": rob.message}
    robot = an.model.robot
    # the map is of bilateral stance constraints: an orbit whose stance feet pull on the ground,
    # or need more friction than the ground has, is no physical orbit (the check runs,
    # unilateral, would stop at once; MuJoCo's feet would lift or slip)
    contact = orbit_contact(an_w.model, an_w.x_star, g.solve.mu)
    say(f"[{law}] orbit contact: smallest normal force {contact['min_normal']:+.1f} N "
        f"({contact['min_normal_at']}), largest |f_t|/f_n {contact['max_friction_ratio']:.3f} "
        f"(ground mu {contact['mu']:g})")
    if not contact["physical"]:
        why = (f"its stance feet pull on the ground ({contact['min_normal']:+.1f} N at "
               f"{contact['min_normal_at']})" if contact["min_normal"] < 0 else
               f"it needs friction {contact['max_friction_ratio']:.3f} > mu {contact['mu']:g}")
        say(f"FAILED: the {law} law's orbit in the rigid model is not physical: {why}, so "
            "nothing is certified")
        rep.status = "not_physical"
        rep.times["total"] = time.perf_counter() - t_all
        return rep
    x_star = an_w.x_star
    outputs = ("y = H0(xi) (q - q*(s)) on the recorded orbit (law_xi: pitch and roll in the "
               "active motors' outputs), torques along it (orbit_u)" if written is not None
               else "the file's Bezier outputs")
    certificate = {
        "law": law, "section": "after the relabeling; x, y, yaw removed (normalized)",
        "switching": "contact (playback's rule)", "rho_after": float(an_w.contraction),
        "rho_before": float(an.contraction),
        "iterations": 0 if bmi is None else int(bmi.iterations),
        "spectral_radius": float(an_w.rho),
        "pieces": [{"rules": pc["rules"], "rho": float(pc["rho"])} for pc in an_w.pieces],
        "xi_zero": written is None,
        "outputs": outputs + ", PD gains of default_gains"
                   + (", plus the feed-forward torques" if law == "vc+ff" else ""),
        "branches": an_w.as_dict()["switching"], "orbit_contact": contact,
    }
    if rep.robust:
        certificate["robust"] = dict(rep.robust)
    if rep.least:
        certificate["least"] = dict(rep.least)
    fixed = dict(law=law, certificate=certificate, law_x_star=x_star,
                 eig_after=np.asarray(an_w.eig, complex))
    if written is not None:  # the BMI's controller (law_bmi.law_gait), its record beside it
        controller = replace(written.controller, eig_before=np.asarray(an.eig, complex),
                             bmi_log_json=json.dumps(
                                 [{k: (float(v) if isinstance(v, (np.floating, float)) else v)
                                   for k, v in e.items()} for e in bmi.log], default=str), **fixed)
    else:
        # the certified controller is the Bezier one: an io-stabilized input's outputs and
        # orbit go
        controller = StabilizedController(**fixed)
    out = rep.gait = replace(g, controller=controller)
    # the check runs and the region estimate: the controller as written (its recorded law,
    # contact switching)
    workers = _check_runs(out, x_star, robot, rep, check_pushes=check_pushes,
                          check_steps=check_steps, region=region,
                          region_directions=region_directions, workers=workers, record=False,
                          rho=an_w.contraction, say=say, law=law)
    ok = all(r.converged for r in rep.checks)
    rep.workers = workers
    rep.status = ("stabilized" if written is not None else "already_stable") if ok else \
        "not_converged"
    out = rep.gait = certified(out, status=rep.status, stable=ok,
                               checks=[r.as_dict() for r in rep.checks], region=rep.region)
    _finish(g, out, rep, robot, physics, allow_worse, save, output, save_failed, say)
    rep.times["total"] = time.perf_counter() - t_all
    return rep


def orbit_contact(lp, x_star, mu, samples=41):
    """The stance forces along the orbit of a PD law from ``x_star`` (:class:`LawPoincare`
    ``lp``, bilateral constraints): ``{"min_normal" [N], "min_normal_at" ("FR in D1 at 0.12
    s"), "max_friction_ratio" (|f_t| / f_n), "mu", "physical"}``, ``physical`` when every
    normal force is >= 0 and within the friction cone of ``mu``, at ``samples`` points of each
    domain."""
    res = hf.flow(lp.phases(), x_star, rtol=LAW_RTOL, atol=LAW_RTOL)
    worst, where, ratio = math.inf, "", 0.0
    for v, pf in enumerate(res.phases):
        stance = lp.cycle.domains[v].stance
        for s in np.linspace(0.0, pf.s_end, samples):
            lam = np.asarray(lp.field.eval(v, s, pf.dense(s), jac=False)["lam"], float)
            f = lam.reshape(-1, 3)
            for leg, (fx, fy, fz) in zip(stance, f):
                if fz < worst:
                    worst, where = float(fz), f"{leg} in {pf.name} at {s:.3f} s"
                if fz > 0:
                    ratio = max(ratio, float(math.hypot(fx, fy) / fz))
    return {"min_normal": worst, "min_normal_at": where, "max_friction_ratio": ratio,
            "mu": float(mu), "physical": bool(worst >= 0 and ratio <= mu)}


def certified(gait, **entries):
    """``gait`` with ``entries`` added to its controller's certificate (a new gait: its parts are
    frozen; the entries go after those it has, a key it has keeps its place)."""
    c = gait.controller
    return replace(gait, controller=replace(c, certificate={**(c.certificate or {}), **entries}))


def _finish(g, out, rep, robot, physics, allow_worse, save, output, save_failed, say):
    """The last steps of both stabilize paths: the physics check of a result that held, then
    ``output`` if it is stabilized, else ``save_failed`` (its metadata says why).  ``rep.gait``
    is the gait with the physics check in its certificate."""
    if rep.ok and physics is not None:
        out = rep.gait = _validate(g, out, rep, robot, physics, allow_worse, say)
    if rep.ok and save and output is not None:
        out.save(output)
        rep.output = Path(output)
        say(f"wrote {output}")
    elif not rep.ok and save_failed is not None:
        out.save(save_failed)
        what = {"worse_in_physics": "measured worse in MuJoCo than its input",
                "not_converged": "not converged, not stable"}.get(rep.status,
                                                                  f"{rep.status}, not stable")
        say(f"wrote {save_failed} (its metadata says: {what})")


def _validate(g, out, rep, robot, physics, allow_worse, say):
    """Step 6 of :func:`stabilize`: the physics check of ``out`` against its input ``g``;
    returns ``out`` with the check in its certificate."""
    law = out.controller.law or "io"
    before = law  # both under the certified law: did stabilizing it make it worse?
    chk = physics(g, out, robot, law=law, law_before=before, workers=rep.workers or 1, log=say)
    for line in chk.lines():
        say(line)
    rep.physics = chk
    entries = {"physics": chk.as_dict()}
    if chk.worse and not allow_worse:
        rep.status = entries["status"] = "worse_in_physics"
        entries["stable"] = False  # not written as stabilized: a --save-failed file certifies nothing
        say("FAILED: the stabilized controller measures less robust in MuJoCo than its input; "
            "not written as stabilized (allow_worse writes it)")
    return certified(out, **entries)


def _record_checks(out, rep):
    """``out`` with the verdict of the check runs in its certificate."""
    return certified(out, status=rep.status,
                     stable=rep.ok,  # the linear result AND the nonlinear runs below
                     checks=[r.as_dict() for r in rep.checks], region=rep.region,
                     epsilon_scan=[[float(e), float(r)] for e, r in rep.epsilon_scan])


def _stable_gait(g, rp, an, xi, rho, eig, res, rep):
    """``g`` with the io controller of ``xi`` (on the orbit recorded from ``an``'s fixed point)
    and its certificate before the check runs.  An input's own controller goes whole (its law,
    outputs, orbit, gains): this one is certified alone."""
    V = len(rp.cycle.domains)
    H0s = rp.xi_structure.H0(rp.field, xi)
    H0 = np.zeros((V, rp.robot.nu, rp.n))
    for v in range(V):
        act = np.flatnonzero(rp.field.masks[v])
        H0[v, act] = H0s[v]
    t, q, dq, ddq, dom = rp.orbit.sample(200)
    log = [] if res is None else [{k: (float(v) if isinstance(v, (np.floating, float)) else v)
                                   for k, v in e.items()} for e in res.log]
    certificate = {
        "section": "after the relabeling; x, y, yaw removed (normalized)",
        "liftoff_guard": rp.liftoff, "structure": rp.xi_structure.kind,
        "rho_nominal": _num(rep.rho_before), "epsilon_nominal": float(g.epsilon),
        "rho_before": _num(rep.rho_xi0),
        "rho_after": float(rho), "iterations": 0 if res is None else res.iterations,
        "epsilon": rp.eps, "outputs": "y = H0(xi) (q - q*(s)), q* = orbit_q",
        "xi_zero": bool(not np.any(xi)),
    }
    controller = StabilizedController(
        law="io", certificate=certificate, H0=H0,
        orbit=RecordedOrbit(t=t, q=q, dq=dq, ddq=ddq, domain=dom.astype(np.int64)),
        xi=np.asarray(xi, float), xi_structure=rp.xi_structure.as_array(), x_star=an.x_star,
        eig_before=np.asarray(an.eig, complex), eig_after=np.asarray(eig, complex),
        bmi_log_json=json.dumps(log, default=str))
    return replace(g, epsilon=rp.eps, controller=controller)


# --------------------------------------------------------------------------- simulate FILE
def run_gait(robot, gait, steps=50, perturb=0.0, controller="io", seed=0, switching="state",
             epsilon=None, nominal=False, x_star=None):
    """``steps`` half cycles of ``gait``'s controller from its fixed point pushed by
    ``perturb``: the closed-loop runner :func:`quadhzd.sim.runs.run_gait` (``quadhzd
    simulate FILE``), with the fixed point :func:`find_fixed_point` finds when ``x_star`` is not
    given; returns a :class:`~quadhzd.sim.runs.GaitRun`.  If the fixed point cannot be found,
    the run starts from the gait's first state (``start="first_state"``, noted) and the errors
    are distances to that state."""
    return sim_runs.run_gait(robot, gait, steps=steps, perturb=perturb, controller=controller, seed=seed,
                             switching=switching, epsilon=epsilon, nominal=nominal, x_star=x_star,
                             fixed_point=find_fixed_point)

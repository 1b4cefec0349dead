"""Analysis, the first stage of :func:`~quadhzd.stability.gait_stability.stabilize`: the fixed
point of a gait's half-cycle Poincare map and its linearization.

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
Near a corner of a PD law's switching rules the map's other pieces are linearized too
(:func:`_add_pieces`) with the common rate of one Lyapunov function for all.

Guards: those of :class:`quadhzd.hybrid.Guard`, the same in the NLP, the simulator and here:
a strike at the striking foot's height reaching 0, a lift-off at the lifting foot's normal
force reaching 0 (``liftoff="force"``, default; ``"time"`` is time-triggered switching).  The
old non-smooth rule ``min(force, duration)`` (``"min"``) is refused.

Also here: :func:`find_fixed_point` (the nominal closed loop's fixed point, which ``quadhzd
simulate`` starts from) and :func:`orbit_contact` (the stance forces along a PD law's orbit:
is it physical?).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ComputationFailed, OptionsError, QuadhzdError
from ..io.gaitfile import Gait
from ..sim.runs import OUTPUT_LAWS, controller_kind
from .blas import single_threaded
from .core import hybrid_flow as hf
from .core.bmi import common_rate, spectral_radius
from .poincare import CORNER_TOL, LawPoincare, RobotPoincare, normalize_state

__all__ = [
    "Analysis",
    "EPSILONS",
    "LAWS",
    "analyze",
    "find_fixed_point",
    "format_spectrum",
    "load_gait",
    "orbit_contact",
    "stored_controller",
]


def load_gait(gait):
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


def _num(x):
    """A float for JSON (None where it was not computed)."""
    x = float(x)
    return x if np.isfinite(x) else None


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


def _linearize(gait, phases, x, rtol, orbit=None):
    """The Jacobian of the return map at ``x`` (:func:`hf.linearize` at ``rtol``), along
    ``orbit`` (a flow from ``x``, e.g. the converged one of a Newton solve) when given, else
    along a flow at ``rtol``; at 1e-12 on a new flow if that fails."""
    try:
        return hf.linearize(phases, x, rtol=rtol, atol=rtol, orbit=orbit)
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
    if xi is not None:  # a stored controller (stored_controller gives its xi as an array)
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
    fp, lin = _solve_and_linearize(gait, phases, x0, rtol, times, say, "fixed point",
                                   tol=tol, max_newton=max_newton, epsilon=rp.eps)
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


def _solve_and_linearize(gait, phases, x0, jac_rtol, times, say, label, **newton):
    """``analyze``'s two steps at a fixed point, timed into ``times`` and logged: Newton from
    ``x0`` (:func:`_fixed_point` with ``newton``, its own ``rtol`` among them), then the
    Jacobian there at ``jac_rtol``."""
    t = time.perf_counter()
    fp = _fixed_point(gait, phases, x0, **newton)
    times["fixed_point"] = time.perf_counter() - t
    say(f"[analyze] {label}: {fp.history[0]:.3e} -> {fp.residual:.3e} in {fp.iterations} "
        f"Newton iteration(s) ({times['fixed_point']:.1f} s)")
    if not fp.converged:
        say(f"[analyze] warning: Newton did not converge (|P(x) - x| = {fp.residual:.3e})")
    t = time.perf_counter()
    lin = _linearize(gait, phases, fp.x, jac_rtol)
    times["jacobian_variational"] = time.perf_counter() - t
    return fp, lin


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
    say = log or (lambda _m: None)
    lp = LawPoincare.from_gait(gait, law, robot=robot, nominal=nominal)
    outputs = "nominal" if law == "pd" else controller_kind(gait, nominal=nominal)
    x0 = np.asarray(x_guess, float) if x_guess is not None else _law_guess(gait, law, outputs)
    phases = lp.phases()
    times = {}
    frtol = min(rtol, LAW_RTOL)
    fp, lin = _solve_and_linearize(gait, phases, x0, rtol, times, say, f"{law} fixed point",
                                   tol=max(tol, LAW_TOL), max_newton=max_newton, rtol=frtol,
                                   law=law)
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

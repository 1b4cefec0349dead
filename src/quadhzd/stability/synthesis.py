"""Synthesis, the middle stage of :func:`~quadhzd.stability.gait_stability.stabilize`: the
controller's parameters.

For the io law: the IO gain (:func:`one_gain`, or :func:`scan_gains` over a list of gains,
each with its own fixed point and spectrum), the map of the nominal outputs at that gain on the
recorded orbit (:func:`nominal_map`), and ``xi`` of ``y = H0(xi)(q - q*(s))``: zero when the
gain alone meets the target, else the trust-region iterative BMI of
:func:`quadhzd.stability.core.bmi.stabilize` on ``A(xi)`` (:func:`io_bmi`); the controller as it
would be written (:func:`_stable_gait`).  For a deployed PD law (``vc``, ``vc+ff``):
:func:`_certify_law`, its analysis, the BMI of :mod:`.law_bmi` when ``vc+ff`` misses the target,
and its verification.  :class:`StabilizeReport` is what a stabilization returns.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import ComputationFailed, QuadhzdError
from ..io.parts import RecordedOrbit, StabilizedController
from .analysis import (
    Analysis,
    _fixed_point,
    _gain_hint,
    _linearize,
    _num,
    analyze,
    format_spectrum,
    orbit_contact,
)
from .core import hybrid_flow as hf
from .core.bmi import spectral_radius
from .core.bmi import stabilize as bmi_stabilize
from .law_bmi import stabilize_vcff
from .poincare import RobotPoincare
from .verification import _finish, certified, check_runs

__all__ = ["GainChoice", "StabilizeReport", "io_bmi", "io_report", "nominal_map", "one_gain",
           "scan_gains"]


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
    choice: dict = field(default_factory=dict)  # the certified candidates' MuJoCo scores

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
                "choice": self.choice or None,
                "times": {k: v for k, v in self.times.items() if not isinstance(v, list)}}


class GainChoice(NamedTuple):
    """The IO gain chosen: its analysis (nominal outputs), the scan ``[(epsilon, rho)]``, the
    spectral radius at the file's own gain (NaN: not computed) and the scan's times."""

    analysis: Analysis
    scan: list
    rho_file: float
    times: dict


def one_gain(g, an):
    """The gain of the analysis ``an`` (the one given, or the file's), without a scan."""
    file_eps = float(g.epsilon)
    scan, rho_file = [(an.model.eps, an.rho)], (an.rho if an.model.eps == file_eps else np.nan)
    return GainChoice(an, scan, rho_file, {})


def scan_gains(g, *, target, epsilons, liftoff, structure, robot, say):
    """The IO gain from ``epsilons`` (and the file's own): the fixed point and reduced Jacobian
    of the nominal controller at each gain, from the largest down, until a gain does not meet
    ``target`` after a higher one did; the smallest gain whose spectral radius meets ``target``
    is kept (the gentlest feedback), else the one with the smallest spectral radius.  The
    designed orbit solves the closed loop only up to the collocation error, so the true fixed
    point (with its small output errors) moves with epsilon: each gain gets its own fixed point
    and Jacobian, each Newton continued from the previous fixed point (a low gain can be so
    unstable that Newton from the gait's first state crawls)."""
    file_eps = float(g.epsilon)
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
                # along the Newton solve's last flow (from fx, at 1e-12): no flow of its own
                # (at 1e-10 the low gains' flows can collapse their step size, 50,000
                # evaluations before the 1e-12 retry)
                rho_e = spectral_radius(rp_e.reduce(_linearize(g, ph, fx, 1e-10, fp.orbit).A))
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
    return GainChoice(an, scan, rho_file, {"epsilon_scan": time.perf_counter() - t})


def io_report(gain):
    """The :class:`StabilizeReport` of the io law at the gain chosen."""
    an, scan = gain.analysis, gain.scan
    rep = StabilizeReport(status="", analysis=an, rho_before=gain.rho_file, times=dict(an.times),
                          epsilon_scan=scan)
    if len(scan) > 1:
        rep.times.update(gain.times)
    return rep


def nominal_map(g, rep):
    """The orbit recorded from the fixed point of ``rep.analysis`` and the reduced Jacobian
    ``A0`` of the nominal outputs (xi = 0) on it (returned; its spectral radius is
    ``rep.rho_xi0``), with the residual of that fixed point under xi = 0."""
    an = rep.analysis
    rp, xs = an.model, an.x_star
    rep.epsilon = rp.eps
    t = time.perf_counter()
    rp.set_orbit(xs)
    rep.times["orbit"] = time.perf_counter() - t
    p = rp.xi_structure.size
    A0 = rp.reduce(_linearize(g, rp.phases(np.zeros(p), with_dJ=False), xs, 1e-10).A)
    rep.rho_xi0 = spectral_radius(A0)
    res0 = hf.flow(rp.phases(np.zeros(p)), xs, rtol=1e-12, atol=1e-12)
    rep.fixed_point_check["xi0_residual"] = float(np.linalg.norm(res0.x_final - xs))
    return A0


def io_bmi(A0, rep, *, target, max_iter, radius0, scale, bmi_options, say):
    """``xi`` into ``rep`` (with ``rho_after``, ``eig_after``, and the BMI's result in ``bmi``):
    zero ("already_stable") when ``A0`` meets ``target``, else the iterative BMI on ``y =
    H0(xi)(q - q*(s))`` ("stabilized"; "failed", returning False, when its budget runs out)."""
    an = rep.analysis
    rp, xs = an.model, an.x_star
    p = rp.xi_structure.size
    rho0 = rep.rho_xi0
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
            return False
        rep.status = "stabilized"
        resx = hf.flow(rp.phases(xi), xs, rtol=1e-12, atol=1e-12)
        rep.fixed_point_check["xi_residual"] = float(np.linalg.norm(resx.x_final - xs))
        rep.fixed_point_check["period_shift"] = float(abs(resx.period - an.event_times.sum()))
        say(f"stabilized in {res.iterations} iteration(s): spectral radius {rho0:.5f} -> "
            f"{rho:.5f}; eigenvalues {format_spectrum(eig)}; fixed point with xi: "
            f"|P(x*) - x*| = {rep.fixed_point_check['xi_residual']:.2e}")
    rep.xi, rep.rho_after, rep.eig_after = xi, rho, eig
    return True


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


def choose_by_physics(g, candidates, robot, physics, rep, say):
    """The index of the controller to write among ``candidates`` (controllers the rigid model
    certifies below the target: the BMI's result and each step of the least-feedback stage,
    :func:`~quadhzd.stability.law_bmi.stabilize_vcff`): the one that survives the most of the
    physics check's scenarios in MuJoCo (``physics``, the check :func:`stabilize` runs last;
    the input played once), ties to the smallest feedback.  One rule for every gait: the rate
    certifies, the engine we did not write chooses among what is certified (on the Vision 60
    trot the BMI's larger feedback falls where the least walks; on the amble the larger one
    survives two scenarios more).  ``rep.choice`` records every candidate's score."""
    law = "vc+ff"
    first, scored = None, []
    for k, c in enumerate(candidates):
        chk = physics(g, c["gait"], robot, law=law, law_before=law, workers=rep.workers or 1,
                      log=None, reuse=first)
        first = first or chk
        a, b = chk.score()
        scored.append((b, -c["norm"], k))
        say(f"[choose] candidate {k}: |xi| {c['norm']:.4g}, rate {c['rate']:.5f}: MuJoCo "
            f"({chk.mode}) {b} against the input's {a}")
    best = max(scored)[2]
    rep.choice = {"mode": first.mode if first else None, "chosen": int(best),
                  "candidates": [{"norm": float(c["norm"]), "rate": float(c["rate"]),
                                  "score": int(sc[0])} for c, sc in zip(candidates, scored)]}
    say(f"[choose] writes candidate {best} (|xi| {candidates[best]['norm']:.4g})")
    return best


def _certify_law(g, law, *, target, output, check_steps, check_pushes, save, save_failed, robot,
                 physics, allow_worse, say, workers, max_iter=20, bmi_options=None,
                 x_guess=None, region=True, region_directions=3, region_search="bisect",
                 robust=None, robust_iter=3, executor=None):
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
        robot = an.model.robot
        t = time.perf_counter()
        choose = None if physics is None else (
            lambda cands: choose_by_physics(g, cands, robot, physics, rep, say))
        r = stabilize_vcff(g, robot, an, target=target, max_iter=max_iter, log=say,
                           bmi_options=bmi_options, robust=robust, robust_iter=robust_iter,
                           choose=choose)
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
                         "iterations": int(lf.iterations), "message": lf.message,
                         "norm_written": float(np.linalg.norm(r["xi"]))}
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
    if rep.choice:
        certificate["choice"] = dict(rep.choice)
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
    workers = check_runs(out, x_star, robot, rep, check_pushes=check_pushes,
                         check_steps=check_steps, region=region,
                         region_directions=region_directions, workers=workers, record=False,
                         rho=an_w.contraction, say=say, law=law, executor=executor,
                         region_search=region_search)
    ok = all(r.converged for r in rep.checks)
    rep.workers = workers
    rep.status = ("stabilized" if written is not None else "already_stable") if ok else \
        "not_converged"
    out = rep.gait = certified(out, status=rep.status, stable=ok,
                               checks=[r.as_dict() for r in rep.checks], region=rep.region)
    _finish(g, out, rep, robot, physics, allow_worse, save, output, save_failed, say)
    rep.times["total"] = time.perf_counter() - t_all
    return rep

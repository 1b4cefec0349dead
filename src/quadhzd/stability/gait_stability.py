"""Public API of the robot stability layer: :func:`analyze` and :func:`stabilize` a gait file.

``analyze(gait)`` builds the half-cycle Poincare map of the closed loop (time-based IO
controller of the gait, section just after the relabeling, planar symmetry removed; see
:mod:`.poincare`), measures ``||P(x0) - x0||`` at the gait's first state, refines the fixed point
by Newton's method, and returns the Jacobian of the reduced map (33 x 33) by the variational
equations (and, with ``fd=True``, by central finite differences of the return map) with its
spectrum.

Lift-off guard (``liftoff``): ``"sim"`` (default) is the rule of :func:`quadhzd.sim.simulate`
(the lifting foot leaves when its normal force reaches 0, at the latest at the designed
duration), so the analysed map is the simulated one; ``"force"`` and ``"time"`` are the two
smooth branches (see :mod:`.poincare`).  Convergence runs (``plot_dir``) use the simulator with
``"sim"`` and iterate the analysed map otherwise (``engine``).

``stabilize(gait)`` then records the orbit, parameterizes the outputs
``y = H0(xi)(q - q*(s))`` (:class:`.poincare.XiStructure`), and runs the trust-region iterative
BMI of :func:`quadhzd.stability.bmi.stabilize` on ``A(xi)`` with the sensitivities ``dA/dxi``
computed along the fixed orbit.  On success it writes a new gait file with the extras ``xi``,
``xi_structure`` (p x 3: domain, actuated joint, q column), ``H0`` (V x 12 x 18; rows of
inactive motors are zero), ``eig_before``, ``eig_after``, ``bmi_log_json``, ``x_star`` and the
recorded orbit (``orbit_t``, ``orbit_q``, ``orbit_dq``, ``orbit_ddq``, ``orbit_domain``).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import QuadhzdError
from . import hybrid_flow as hf
from .bmi import spectral_radius
from .bmi import stabilize as bmi_stabilize
from .poincare import RobotPoincare, normalize_state

__all__ = [
    "Analysis",
    "StabilizeReport",
    "analyze",
    "convergence_runs",
    "default_output",
    "find_fixed_point",
    "format_spectrum",
    "load_gait",
    "stabilize",
]


def load_gait(gait):
    from ..gaitfile import Gait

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

    def lines(self):
        out = [f"section: just after the relabeling, planar symmetry (x, y, yaw) removed: "
               f"{self.A.shape[0]} coordinates; lift-off guard: {self.model.liftoff}",
               f"fixed point: |P(x0) - x0| = {self.residual_before:.3e} at the gait's first "
               f"state, {self.residual_after:.3e} after {self.newton_iterations} Newton "
               f"iteration(s)",
               f"event times [s]: {np.array2string(self.event_times, precision=5)} "
               f"(period {self.event_times.sum():.5f} s)",
               f"spectral radius {self.rho:.5f}; dominant eigenvalues "
               f"{format_spectrum(self.eig)}"]
        if self.A_fd is not None:
            out.append(f"finite differences: spectral radius {self.rho_fd:.5f}, "
                       f"|A_var - A_fd| / |A_fd| = {self.fd_rel_error:.2e}")
        out.append("stable" if self.rho < 1 else "UNSTABLE (spectral radius >= 1)")
        return out


def analyze(gait, *, epsilon=None, liftoff="sim", structure="body+leg", fd=False, tol=1e-10,
            max_newton=20, rtol=1e-10, log=None, robot=None) -> Analysis:
    """Fixed point and spectrum of the reduced half-cycle Poincare map of ``gait`` (path or
    :class:`~quadhzd.gaitfile.Gait`)."""
    gait, _ = load_gait(gait)
    say = log or (lambda _m: None)
    rp = RobotPoincare.from_gait(gait, robot=robot, epsilon=epsilon, liftoff=liftoff,
                                 structure=structure)
    times = {}
    x0 = normalize_state(np.concatenate([gait.q[0], gait.dq[0]]))
    phases = rp.phases(None)
    t = time.perf_counter()
    fp = _fixed_point(gait, phases, x0, tol, max_newton)
    times["fixed_point"] = time.perf_counter() - t
    say(f"[analyze] fixed point: {fp.history[0]:.3e} -> {fp.residual:.3e} in {fp.iterations} "
        f"Newton iteration(s) ({times['fixed_point']:.1f} s)")
    if not fp.converged:
        say(f"[analyze] warning: Newton did not converge (|P(x) - x| = {fp.residual:.3e})")
    t = time.perf_counter()
    try:
        lin = hf.linearize(phases, fp.x, rtol=rtol, atol=rtol)
    except hf.HybridFlowError:  # e.g. a near-grazing event missed at the looser tolerance
        try:
            lin = hf.linearize(phases, fp.x, rtol=1e-12, atol=1e-12)
        except hf.HybridFlowError as exc:
            raise QuadhzdError(f"gait '{gait.gait}': the Jacobian at the fixed point cannot be "
                               f"computed ({exc})") from None
    times["jacobian_variational"] = time.perf_counter() - t
    A = rp.reduce(lin.A)
    eig = np.linalg.eigvals(A)
    res = Analysis(model=rp, x_guess=x0, x_star=fp.x, residual_before=fp.history[0],
                   residual_after=fp.residual, newton_iterations=fp.iterations,
                   converged=fp.converged, A=A, eig=eig, rho=spectral_radius(A),
                   event_times=lin.orbit.event_times, A_full=lin.A, times=times)
    if fd:
        t = time.perf_counter()
        A_fd = rp.reduce(hf.jacobian_fd(phases, fp.x, h=1e-5, rtol=1e-12, atol=1e-12))
        times["jacobian_fd"] = time.perf_counter() - t
        res.A_fd, res.rho_fd = A_fd, spectral_radius(A_fd)
        res.fd_rel_error = float(np.linalg.norm(A - A_fd) / np.linalg.norm(A_fd))
    return res


def _fixed_point(gait, phases, x0, tol=1e-10, max_newton=20):
    try:
        return hf.fixed_point(phases, x0, tol=tol, max_iter=max_newton, rtol=1e-12, atol=1e-12)
    except hf.HybridFlowError as exc:
        raise QuadhzdError(f"gait '{gait.gait}': the closed loop does not complete a half "
                           f"cycle from the gait's first state ({exc})") from None


def find_fixed_point(gait, *, robot=None, tol=1e-10, max_newton=20):
    """The fixed point of the half-cycle map of ``gait``'s nominal closed loop, in section
    coordinates (just after the relabeling, x = y = yaw = 0): the stored ``x_star`` of a
    stabilized file (the orbit does not depend on the controller parameters), else Newton's
    method from the gait's first state."""
    gait, _ = load_gait(gait)
    if "x_star" in gait.extras:
        return np.asarray(gait.extras["x_star"], float)
    rp = RobotPoincare.from_gait(gait, robot=robot)
    x0 = normalize_state(np.concatenate([gait.q[0], gait.dq[0]]))
    return _fixed_point(gait, rp.phases(None), x0, tol, max_newton).x


@dataclass
class StabilizeReport:
    status: str  # "already_stable", "stabilized", "failed"
    analysis: Analysis
    xi: np.ndarray | None = None
    rho_before: float = float("nan")
    rho_after: float = float("nan")
    eig_after: np.ndarray | None = None
    iterations: int = 0
    bmi: object = None
    output: Path | None = None
    fixed_point_check: dict = field(default_factory=dict)
    times: dict = field(default_factory=dict)
    plots: list = field(default_factory=list)
    convergence: dict = field(default_factory=dict)

    @property
    def exit_code(self):
        return 1 if self.status == "failed" else 0


def default_output(path):
    path = Path(path)
    return path.with_name(path.stem + "_stable.npz")


def _check_output(src, out):
    if src is not None and out is not None:
        if Path(out).resolve() == Path(src).resolve():
            raise QuadhzdError(f"-o/--output: {out} is the input gait file; refusing to "
                               "overwrite it (choose another path)")
    if out is not None and Path(out).exists() and Path(out).is_dir():
        raise QuadhzdError(f"-o/--output: {out} is a directory")
    if out is not None and not Path(out).resolve().parent.is_dir():
        raise QuadhzdError(f"-o/--output: folder {Path(out).parent} does not exist")


def stabilize(gait, *, target=0.9, max_iter=20, epsilon=None, output=None, plot_dir=None,
              liftoff="sim", structure="body+leg", radius0=0.5, scale=1.0, log=print,
              n_steps=50, perturbation=0.01, analysis: Analysis | None = None,
              bmi_options=None, save=True, engine="auto") -> StabilizeReport:
    """Stabilize ``gait`` (path or Gait) to spectral radius < ``target`` (see module doc).

    Writes ``output`` (default ``<name>_stable.npz`` next to the input; never the input) only
    on success.  Returns a :class:`StabilizeReport` (``exit_code`` 1 when the budget ran out).
    """
    say = log or (lambda _m: None)
    if not target > 0:
        raise QuadhzdError(f"--target: must be > 0, got {target}")
    if max_iter < 0:
        raise QuadhzdError(f"--max-iter: must be >= 0, got {max_iter}")
    if epsilon is not None and not epsilon > 0:
        raise QuadhzdError(f"--epsilon: must be > 0, got {epsilon}")
    g, src = load_gait(gait)
    if output is None and src is not None:
        output = default_output(src)
    _check_output(src, output)
    if plot_dir is not None and not Path(plot_dir).is_dir():
        raise QuadhzdError(f"--plot: folder {plot_dir} does not exist")
    t_all = time.perf_counter()
    an = analysis or analyze(g, epsilon=epsilon, liftoff=liftoff, structure=structure, log=say)
    for line in an.lines():
        say(line)
    rep = StabilizeReport(status="", analysis=an, rho_before=an.rho, times=dict(an.times))
    if an.rho < target:
        rep.status, rep.rho_after, rep.eig_after = "already_stable", an.rho, an.eig
        say(f"already stable: spectral radius {an.rho:.5f} < target {target}; gait left "
            f"unchanged, nothing written")
        rep.times["total"] = time.perf_counter() - t_all
        return rep
    rp, xs = an.model, an.x_star
    t = time.perf_counter()
    rp.set_orbit(xs)
    rep.times["orbit"] = time.perf_counter() - t
    p = rp.xi_structure.size
    res0 = hf.flow(rp.phases(np.zeros(p)), xs, rtol=1e-12, atol=1e-12)
    rep.fixed_point_check["xi0_residual"] = float(np.linalg.norm(res0.x_final - xs))
    say(f"outputs y = H0(xi)(q - q*(s)), structure '{rp.xi_structure.kind}': {p} parameters; "
        f"|P_xi=0(x*) - x*| = {rep.fixed_point_check['xi0_residual']:.2e}")
    sens_times, jac_times = [], []

    def evaluate(xi):
        t0 = time.perf_counter()
        out = rp.eval_xi(xs, xi, sensitivities=True)
        sens_times.append(time.perf_counter() - t0)
        return out

    def evaluate_jacobian(xi):
        t0 = time.perf_counter()
        out = rp.eval_xi(xs, xi, sensitivities=False)[0]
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
    rep.xi, rep.rho_after, rep.eig_after = res.xi, res.rho, res.eig_final
    if not res.success:
        rep.status = "failed"
        say(f"FAILED: {res.message}; best spectral radius {res.rho:.5f} (target {target}); "
            f"nothing written")
        rep.times["total"] = time.perf_counter() - t_all
        return rep
    rep.status = "stabilized"
    resx = hf.flow(rp.phases(res.xi), xs, rtol=1e-12, atol=1e-12)
    rep.fixed_point_check["xi_residual"] = float(np.linalg.norm(resx.x_final - xs))
    rep.fixed_point_check["period_shift"] = float(abs(resx.period - an.event_times.sum()))
    say(f"stabilized in {res.iterations} iteration(s): spectral radius {an.rho:.5f} -> "
        f"{res.rho:.5f}; eigenvalues {format_spectrum(res.eig_final)}; fixed point with xi: "
        f"|P(x*) - x*| = {rep.fixed_point_check['xi_residual']:.2e}")
    if engine == "auto":  # the simulator when the analysed guards are the simulator's
        engine = "sim" if rp.liftoff == "sim" else "map"
    if plot_dir is not None:
        t = time.perf_counter()
        rep.plots, rep.convergence = convergence_plots(g, rp, xs, res.xi, plot_dir,
                                                       n_steps=n_steps, size=perturbation,
                                                       log=say, engine=engine)
        rep.times["plots"] = time.perf_counter() - t
    if save and output is not None:
        out = _stable_gait(g, rp, an, res, rep)
        out.save(output)
        rep.output = Path(output)
        say(f"wrote {output}")
    rep.times["total"] = time.perf_counter() - t_all
    return rep


def _stable_gait(g, rp, an, res, rep):
    from ..gaitfile import Gait

    V = len(rp.cycle.domains)
    H0s = rp.xi_structure.H0(rp.field, res.xi)
    H0 = np.zeros((V, 12, rp.n))
    for v in range(V):
        act = np.flatnonzero(rp.field.masks[v])
        H0[v, act] = H0s[v]
    t, q, dq, ddq, dom = rp.orbit.sample(200)
    log = [{k: (float(v) if isinstance(v, (np.floating, float)) else v)
            for k, v in e.items()} for e in res.log]
    extras = dict(g.extras)
    extras.update(
        xi=np.asarray(res.xi, float), xi_structure=rp.xi_structure.as_array(), H0=H0,
        eig_before=np.asarray(an.eig, complex), eig_after=np.asarray(res.eig_final, complex),
        bmi_log_json=np.array(json.dumps(log, default=str)), x_star=an.x_star,
        orbit_t=t, orbit_q=q, orbit_dq=dq, orbit_ddq=ddq, orbit_domain=dom.astype(np.int64))
    meta = dict(g.meta)
    meta["stability"] = {
        "section": "after the relabeling; x, y, yaw removed (normalized)",
        "liftoff_guard": rp.liftoff, "structure": rp.xi_structure.kind,
        "rho_before": an.rho, "rho_after": res.rho, "iterations": res.iterations,
        "epsilon": rp.eps, "outputs": "y = H0(xi) (q - q*(s)), q* = orbit_q",
    }
    return Gait(robot=g.robot, gait=g.gait, urdf_sha256=g.urdf_sha256, t=g.t, q=g.q,
                dq=g.dq, ddq=g.ddq, u=g.u, domain=g.domain, lam=g.lam, alpha=g.alpha,
                epsilon=rp.eps, meta=meta, extras=extras)


# --------------------------------------------------------------------------- convergence
def perturbed_state(rp, x_star, size=0.01, seed=0, mode="velocity"):
    """``x*`` perturbed by ``size`` relative to each coordinate (random signs): the velocities
    only (``mode="velocity"``, default) or the whole state (``"state"``); then the stance feet
    of the first domain are put back on their positions (leg IK) and their velocities
    projected to zero, so the perturbation is physical."""
    rng = np.random.default_rng(seed)
    n, rb = rp.n, rp.robot
    x = np.array(x_star, float)
    d = size * np.abs(x) * rng.choice([-1.0, 1.0], x.size)
    d[[0, 1, 3]] = 0.0
    if mode == "velocity":
        d[:n] = 0.0
    xp = x + d
    legs = list(rp.cycle.domains[0].stance)
    feet = rb.foot_positions(x[:n])
    q = xp[:n]
    for leg in legs:
        q = rb.leg_ik(q, leg, feet[["FL", "FR", "RL", "RR"].index(leg)])
    J = rb.foot_jacobians(q, legs)
    dq = xp[n:] - J.T @ np.linalg.solve(J @ J.T, J @ xp[n:])
    return np.concatenate([q, dq])


def _map_run(rp, phases, x0, n_steps, x_star):
    """Iterate the half-cycle map itself (the hybrid model of the analysis: same guards,
    resets and section) and keep samples of every phase (physical labels)."""
    keep, n = rp.keep, rp.n
    x, errs, qs, dqs = np.array(x0, float), [], [], []
    status, reason = "completed", ""
    for h in range(n_steps + 1):
        errs.append(float(np.linalg.norm((x - x_star)[keep])))
        if h == n_steps:
            break
        try:
            fr = hf.flow(phases, x, rtol=1e-9, atol=1e-9)
        except hf.HybridFlowError as exc:
            status, reason = "stopped", str(exc)
            break
        for pf in fr.phases:
            _, X = pf.sample(25)
            X = X.T
            if h % 2:
                X = rp.robot.mirror.x(X)
            qs.append(X[:, :n]), dqs.append(X[:, n:])
        x = fr.x_final
        if not np.all(np.isfinite(x)) or errs[-1] > 1e3:
            status, reason = "diverged", "state diverged"
            break
    q = np.concatenate(qs) if qs else np.zeros((0, n))
    dq = np.concatenate(dqs) if dqs else np.zeros((0, n))
    return dict(q=q, dq=dq, status=status, reason=reason), np.array(errs)


def convergence_runs(g, rp, x_star, xi, n_steps=50, size=0.01, seed=0, log=None,
                     engine="map"):
    """``n_steps`` half cycles from a perturbed fixed point with the nominal (Bezier) and the
    xi controller.  ``engine="map"`` (default) iterates the analysed hybrid model (the
    Poincare map's phases, guards and resets); ``engine="sim"`` uses
    ``quadhzd.sim.simulate(switching="state")`` (whose lift-off fires at the force zero *or at
    the latest at the designed duration*, a non-smooth rule the smooth map does not model).
    Returns ``{label: (run, errors)}``, ``run`` a dict with physical-label ``q``, ``dq``,
    ``status``, ``reason``; ``errors[h]`` = reduced distance to ``x*`` at section ``h``."""
    say = log or (lambda _m: None)
    x0 = perturbed_state(rp, x_star, size, seed)
    out = {}
    if engine == "map":
        for label, ph in (("nominal", rp.phases(None)),
                          ("stabilized", rp.phases(np.asarray(xi, float), with_dJ=False))):
            run, errs = _map_run(rp, ph, x0, n_steps, x_star)
            out[label] = (run, errs)
            say(f"[map] {label}: {run['status']} {run['reason']}; error at the section "
                f"{errs[0]:.3e} -> {errs[-1]:.3e} after {len(errs) - 1} half cycles")
        return out
    from ..control import BezierOutputs, IOController
    from ..sim import simulate

    outs = BezierOutputs(rp.alpha, rp.durations)
    H0s = rp.xi_structure.H0(rp.field, xi)
    orb = rp.orbit

    def desired(v, s):
        return orb.desired(v, s, H0s[v])
    ctrls = {"nominal": IOController(rp.robot, rp.cycle, outs, rp.eps),
             "stabilized": IOController(rp.robot, rp.cycle, outs, rp.eps, H0=H0s,
                                        desired=desired)}
    keep = rp.keep
    for label, c in ctrls.items():
        tr = simulate(rp.robot, rp.cycle, c, x0, steps=n_steps, switching="state")
        errs = []
        for h in range(n_steps + 1):
            idx = np.flatnonzero(tr.half_cycle == h)
            xh = tr.x[idx[0]] if idx.size else (tr.x_final if h == n_steps and tr.ok else None)
            if xh is None:
                break
            errs.append(float(np.linalg.norm((normalize_state(xh) - x_star)[keep])))
        ph = tr.physical()
        run = dict(q=ph.x[:, :rp.n], dq=ph.x[:, rp.n:], status=tr.status, reason=tr.reason)
        out[label] = (run, np.array(errs))
        say(f"[sim] {label}: {tr.status} {tr.reason}; error at the section "
            f"{errs[0]:.3e} -> {errs[-1]:.3e} after {len(errs) - 1} half cycles")
    return out


def convergence_plots(g, rp, x_star, xi, outdir, n_steps=50, size=0.01, seed=0, log=None,
                      engine="map"):
    from matplotlib.figure import Figure

    from ..plots import compare_phase_portraits, save_figure

    runs = convergence_runs(g, rp, x_star, xi, n_steps, size, seed, log, engine=engine)
    outdir = Path(outdir)
    paths = []
    for label, (run, _) in runs.items():
        fig = compare_phase_portraits(g, [(run["q"], run["dq"])],
                                      run_label=f"{label}, {n_steps} half cycles from "
                                                f"{100 * size:g}% off")
        paths.append(save_figure(fig, outdir / f"{g.gait}_phase_{label}.png"))
    fig = Figure(figsize=(6, 3.2), layout="constrained")
    ax = fig.subplots()
    for label, (_, e) in runs.items():
        ax.semilogy(np.arange(e.size), np.maximum(e, 1e-16), "o-", ms=3, label=label)
    ax.set_xlabel("half cycle")
    ax.set_ylabel("|x_k - x*| (reduced)")
    ax.grid(True, lw=0.3)
    ax.legend()
    ax.set_title(f"{g.gait}: convergence to the fixed point")
    paths.append(save_figure(fig, outdir / f"{g.gait}_convergence.png"))
    conv = {label: e.tolist() for label, (_, e) in runs.items()}
    return paths, conv

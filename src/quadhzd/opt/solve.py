"""Solve strategy for the gait NLP and conversion of the solution into a :class:`Gait`.

Two strategies, both from the built-in seeds.  Direct (the default): the closed-loop (HZD) problem
from the seed.  The paper's heuristic (``open_loop_first``): an open-loop problem (no output
dynamics) warm starts the closed-loop one, whose Bezier coefficients are first fitted to the
open-loop joint trajectories.  On the Vision 60 gaits the direct solve is faster and reaches
lower costs (benchmarks/bench_gaits.py): after the open-loop stage the closed-loop stage needs
more iterations than from the seed.  Ipopt (MUMPS) through CasADi, exact Hessians, assembled per
collocation point (:mod:`.structured`) from compiled C where a compiler is present
(:mod:`.compiled`).
"""

from __future__ import annotations

import contextlib
import functools
import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from .._version import __version__
from ..hybrid import builtin_cycle
from ..io.gaitfile import Gait, contact_summary
from ..io.parts import SOLVER_TIMES, Layout, Provenance, SolveInfo
from ..model.bezier import fit_bezier
from ..model.robot import FOOT_ROWS, LEGS
from .callbacks import Iteration, Note, StageDone, emitter
from .fatrop import _Fatrop, fatrop_options
from .options import ProblemOptions, SolverOptions
from .problem import GaitProblem, collocation
from .stats import SolveStats


class _Progress(ca.Callback):
    """Ipopt iteration callback: emits an :class:`~quadhzd.opt.callbacks.Iteration` per iterate
    (objective, constraint violation, elapsed time)."""

    def __init__(self, problem, label, emit, t0):
        ca.Callback.__init__(self)
        self.nx, self.ng = problem.x.shape[0], problem.g.shape[0]
        _, _, _, self.lbg, self.ubg = problem.bounds()
        self.start(label, emit, t0)
        self.construct("progress_" + label.replace("-", "_"), {})

    def start(self, label, emit, t0):
        """A new solve: events go to ``emit`` under ``label``, times count from ``t0``."""
        self.emit, self.label, self.t0 = emit, label, t0
        self.iteration = 0
        self.interrupted = False
        self.t_first = None  # time of the first iterate: solver construction + derivative generation

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        try:
            if self.t_first is None:
                self.t_first = time.perf_counter() - self.t0
            if self.emit.active:
                g = np.array(arg[ca.nlpsol_out().index("g")]).ravel()
                viol = float(np.max(np.maximum(np.maximum(self.lbg - g, g - self.ubg), 0.0), initial=0.0))
                f = float(arg[ca.nlpsol_out().index("f")])
                self.emit(Iteration(self.label, self.iteration, f, viol, time.perf_counter() - self.t0))
            self.iteration += 1
        except KeyboardInterrupt:  # Ctrl-C arrives here (Python runs between iterations)
            self.interrupted = True
            return [1]  # stop Ipopt; the solve re-raises it
        return [0]


def _ipopt_options(options: SolverOptions, problem, callback, timing):
    opts = {
        "ipopt.max_iter": options.max_iter,
        "ipopt.tol": options.tol,
        "ipopt.constr_viol_tol": 1e-6,
        "ipopt.acceptable_tol": 1e-4,
        "ipopt.acceptable_iter": 10,
        "ipopt.acceptable_constr_viol_tol": 1e-6,  # "acceptable" must still be feasible (default 1e-2)
        "ipopt.mu_strategy": "adaptive",
        "ipopt.linear_solver": "mumps",
        "ipopt.mumps_pivot_order": 5,  # METIS: the fastest ordering measured on these KKT systems
        # no MUMPS scaling (Ipopt's default lets MUMPS choose one each factorization): fewer
        # iterations and faster KKT solves on these problems, at the same optima
        "ipopt.mumps_scaling": 0,
        # a lower pivot tolerance than Ipopt's 1e-6: fewer delayed pivots, fewer factorizations
        # in all over the gaits and robots (Ipopt raises it again when a solve is inaccurate)
        "ipopt.mumps_pivtol": 1e-8,
        # Ipopt returns f, g and the multipliers itself: CasADi's "nlp_grad" (the Lagrangian's
        # gradient, for multipliers it would recompute) costs a reverse sweep of the whole
        # expanded g when the solver is built, a large part of the setup
        "no_nlp_grad": True, "calc_f": False, "calc_g": False, "calc_lam_x": False, "calc_lam_p": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
        "expand": True,
    }
    if timing:
        opts["ipopt.print_timing_statistics"] = "yes"
        opts["ipopt.print_level"] = 5
    if options.max_time is not None:
        opts["ipopt.max_wall_time"] = options.max_time
    if callback is not None:
        opts["iteration_callback"] = callback
    opts.update({k if k.startswith("ipopt.") or k in ("expand", "jit") else f"ipopt.{k}": v
                 for k, v in options.ipopt.items()})
    return opts


@functools.lru_cache(maxsize=1)
def _thread_pools():
    """CasADi's bundled thread pools under Ipopt: [(get, set)] for the OpenBLAS that MUMPS calls
    (its own pthreads, not OpenMP) and the OpenMP runtime; those not found are left out."""
    import ctypes
    import glob
    import os

    here = os.path.dirname(ca.__file__)
    pools = []
    # the wheel holds three copies of OpenBLAS (.so, .so.0, .so.0.3: files, not links); MUMPS
    # loads the one named by its soname, libcasadi-tp-openblas.so.0, so that is the one to open
    # (opened under another name it is another copy with threads of its own, and the setting
    # reaches MUMPS only if ours was loaded first)
    for pattern, get, put in (("libcasadi-tp-openblas.so.[0-9]", "openblas_get_num_threads",
                               "openblas_set_num_threads"),
                              ("libgomp*.so*", "omp_get_max_threads", "omp_set_num_threads")):
        for path in sorted(glob.glob(os.path.join(here, pattern))):
            try:
                lib = ctypes.CDLL(path)
                pools.append((getattr(lib, get), getattr(lib, put)))
                break
            except (OSError, AttributeError):
                continue
    return pools


@contextlib.contextmanager
def _solver_threads(n):
    """Run Ipopt with n threads in its linear algebra (then restore the previous counts).

    On these KKT systems (3,000-8,000 rows) extra threads cost far more than they give: the
    sparse factorizations are small, and the idle OpenBLAS threads spin in the kernel.  One
    thread is faster, and makes the iterates independent of the machine's core count:
    floating-point reductions in another order lead Ipopt down another path.
    """
    pools = _thread_pools() if n else []
    before = [get() for get, _ in pools]
    for _, put in pools:
        put(int(n))
    try:
        yield
    finally:
        for (_, put), b in zip(pools, before):
            put(int(b))


@contextlib.contextmanager
def _recording_interrupts():
    """Note every SIGINT while Ipopt runs (then let the handler before ours act on it): CasADi
    catches the KeyboardInterrupt and ends the solve as "failed", so the caller re-raises it."""
    import signal
    import threading

    seen = []
    if threading.current_thread() is not threading.main_thread():
        yield seen
        return
    before = signal.getsignal(signal.SIGINT)

    def handler(signum, frame):
        seen.append(signum)
        if callable(before):
            before(signum, frame)  # the default raises KeyboardInterrupt (so does the CLI's)
        elif before != signal.SIG_IGN:
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    try:
        yield seen
    finally:
        signal.signal(signal.SIGINT, before)


WARM_OPTIONS = {"ipopt.mu_init": 1e-4, "ipopt.warm_start_init_point": "yes",
                "ipopt.warm_start_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6,
                "ipopt.bound_push": 1e-6}


class _Ipopt:
    """Ipopt (through ``nlpsol``) for the structure of one :class:`GaitProblem`: built once, it
    solves that problem and every :meth:`GaitProblem.retarget` of it (same variables and rows,
    other bounds and initial point)."""

    def __init__(self, problem, solver: SolverOptions, label, emit, timing=False, warm=False):
        self.t_build0 = time.perf_counter()
        self.callback = _Progress(problem, label, emit, self.t_build0)
        opts = _ipopt_options(solver, problem, self.callback, timing)
        if warm:
            opts.update({k: v for k, v in WARM_OPTIONS.items() if k not in solver.ipopt})
        self.derivatives = "automatic (CasADi, whole NLP)"
        nlp = {"x": problem.x, "f": problem.f, "g": problem.g}
        if solver.derivatives == "structured":
            sd = problem.structured(solver.compile, lambda text: emit(Note(label, text)))
            g_fun = ca.Function("nlp_g", [problem.x], [problem.g]).expand()
            opts["grad_f"] = sd.grad_f()
            opts["jac_g"] = sd.jac_g(g_fun)
            opts["hess_lag"] = sd.hess_lag()
            # f and g are calls of their expanded SX functions, so the solver need not expand the
            # NLP again (0.5 s of its setup) and evaluates exactly what it would after expanding
            nlp = {"x": problem.x, "f": sd.cost(problem.x), "g": g_fun(problem.x)}
            opts["expand"] = bool(solver.ipopt.get("expand", False))
            n_fun = 2 * len(sd.functions)
            self.derivatives = (f"per point, compiled C ({len(sd.compiled)} of {n_fun} functions)"
                                if sd.compiled else "per point, CasADi virtual machine")
            if sd.background:
                self.derivatives += f" ({len(sd.background)} compiling in the background)"
        self.nlpsol = ca.nlpsol("gait_" + label.replace("-", "_"), "ipopt", nlp, opts)
        self.threads = solver.threads
        self.runs = 0

    def run(self, problem, label, emit):
        """Solve ``problem``; returns (x (unscaled), g, SolveStats).  The first run's times count
        from the construction of the solver (its setup included), later runs' from their start."""
        t0 = self.t_build0 if self.runs == 0 else time.perf_counter()
        self.runs += 1
        self.callback.start(label, emit, t0)
        x0, lbx, ubx, lbg, ubg = problem.bounds()
        with _solver_threads(self.threads), _recording_interrupts() as seen:
            sol = self.nlpsol(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        if seen or self.callback.interrupted:  # CasADi reports a Ctrl-C as a failed solve: not one
            raise KeyboardInterrupt
        stats = self.nlpsol.stats()
        wall = time.perf_counter() - t0
        t_fun = sum(v for k, v in stats.items() if k.startswith("t_wall_nlp_"))
        g = np.array(sol["g"]).ravel()
        worst = [b for b in problem.block_violations(g) if b[1] > 0][:8]
        t_setup = self.callback.t_first if self.callback.t_first is not None else wall
        result = SolveStats(label, stats.get("return_status", "unknown"), bool(stats.get("success", False)),
                            int(stats.get("iter_count", 0)), wall, t_setup, t_fun,
                            max(0.0, wall - t_setup - t_fun), _cost(problem, sol),
                            problem.x.shape[0], problem.g.shape[0], worst, self.derivatives)
        emit(StageDone(label, result))
        return problem.unscale(sol["x"]), g, result


def solve_problem(problem, solver: SolverOptions | None = None, label="solve", callbacks=None,
                  timing=False, warm=False):
    """Run the solver of ``solver`` (Ipopt, or FATROP) on a :class:`GaitProblem`; returns (x
    (unscaled), g, SolveStats).

    ``callbacks``: see :mod:`quadhzd.opt.callbacks` (one callable, a sequence, or None).
    ``warm``: the initial point is a solution of a nearby problem: start with a small barrier
    parameter and do not push it away from its bounds.
    """
    solver = solver if solver is not None else SolverOptions()
    emit = emitter(callbacks)
    return _solver_class(solver)(problem, solver, label, emit, timing, warm).run(problem, label, emit)


def _solver_class(solver: SolverOptions):
    """The class that solves with ``solver.solver``: :class:`_Ipopt`, or FATROP on the
    stage-wise NLP (:class:`quadhzd.opt.fatrop._Fatrop`)."""
    return _Fatrop if solver.solver == "fatrop" else _Ipopt


def _cost(problem, sol):
    fun = ca.Function("cost", [problem.x], [problem.cost_expr])
    return float(fun(sol["x"]))


def _value(problem, expr, x_scaled):
    return np.array(ca.Function("v", [problem.x], [expr])(x_scaled))


def extract(problem, x):
    """Per-domain arrays (q, dq, ddq, u, lam, T, alpha, t) from an unscaled solution vector."""
    scale = np.concatenate(problem.b.scale)
    xs = x / scale
    robot, opt = problem.robot, problem.options
    out = []
    t0 = 0.0
    for v, domain in enumerate(problem.cycle.domains):
        V = problem.vars[v]
        mask = domain.motor_mask()
        q = _value(problem, V["q"], xs).T
        dq = _value(problem, V["dq"], xs).T
        ddq = _value(problem, V["ddq"], xs).T
        u = np.zeros((q.shape[0], problem.robot.nu))
        u[:, mask] = _value(problem, V["u"], xs).T
        lam = np.zeros((q.shape[0], FOOT_ROWS))
        lv = _value(problem, V["lam"], xs).T
        for i, leg in enumerate(domain.stance):
            j = LEGS.index(leg)
            lam[:, 3 * j:3 * j + 3] = lv[:, 3 * i:3 * i + 3]
        T = float(_value(problem, V["T"], xs).ravel()[0])
        alpha = fit_bezier(problem.taus[v], q[:, robot.actuated], opt.degree)
        if V["alpha"] is not None:
            alpha[mask] = _value(problem, V["alpha"], xs)
        out.append({"q": q, "dq": dq, "ddq": ddq, "u": u, "lam": lam, "T": T, "alpha": alpha,
                    "t": t0 + problem.taus[v] * T, "lam_stance": lv})
        t0 += T
    return out


def _warm_from(problem, parts):
    warm = []
    for v, _domain in enumerate(problem.cycle.domains):
        p = parts[v]
        warm.append({"q": p["q"], "dq": p["dq"], "ddq": p["ddq"], "u": p["u"], "lam": p["lam_stance"],
                     "T": p["T"], "alpha": p["alpha"]})
    return warm


@functools.lru_cache(maxsize=1)
def _versions():
    import glob
    import os
    import platform
    import re
    from importlib import metadata

    def dist(name):
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return None

    ipopt = [re.search(r"libipopt\.so\.(\d+\.\d+\.\d+)$", p) for p in glob.glob(os.path.join(
        os.path.dirname(ca.__file__), "libipopt.so.*"))]
    return {"quadhzd": __version__, "casadi": ca.__version__, "ipopt": next((m[1] for m in ipopt if m), None),
            "pinocchio": dist("pin"), "numpy": np.__version__, "python": platform.python_version(),
            "platform": platform.platform()}


def provenance(solver: SolverOptions, problem, stats) -> dict:
    """What produced a gait, for reproducing it: versions, the solver and its options (Ipopt's,
    or FATROP's), the derivative route and the thread settings (the linear algebra's thread count
    and the environment's)."""
    import os

    if solver.solver == "fatrop":
        options = {"fatrop_options": fatrop_options(solver)}
    else:
        options = {"ipopt_options": {k: v for k, v in _ipopt_options(solver, problem, None, False).items()
                                     if isinstance(v, (str, int, float, bool))}}
    env = {k: os.environ[k] for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                      "QUADHZD_COMPILE") if k in os.environ}
    return {"versions": _versions(), "solver": solver.solver, **options,
            "derivatives": [s.derivatives for s in stats], "linear_algebra_threads": solver.threads,
            "environment": env}


def _finite(x):
    """``x`` as a float, None when it is not a finite number (a failed solve's cost)."""
    return float(x) if x is not None and np.isfinite(x) else None


def to_gait(problem, parts, stats, robot_name=None, solver=None, success=None) -> Gait:
    """The :class:`Gait` of a solution: its rows and Bezier outputs per domain (``parts``), the
    problem's robot, cycle and options, the solve's record (``stats`` of each stage; ``success``
    the strategy's verdict, default the last stage's)."""
    robot, cycle, opt = problem.robot, problem.cycle, problem.options
    solver = solver if solver is not None else SolverOptions()
    t = np.concatenate([p["t"] for p in parts])

    def cat(key):
        return np.concatenate([p[key] for p in parts])
    domain = np.concatenate([np.full(len(p["t"]), v) for v, p in enumerate(parts)])
    q = cat("q")
    lam = cat("lam")
    min_normal, max_ratio = contact_summary(lam, lam[:, 2::3] > 1e-9)
    u = cat("u")
    groups = robot.joint_groups
    last = stats[-1].as_dict()
    last_success = last.pop("success")
    info = SolveInfo(
        status=last.pop("status"), success=bool(last_success if success is None else success),
        speed=problem.speed, mu=opt.mu, transcription=problem.tr.name,
        iterations=int(sum(s.iterations for s in stats)), wall_time=float(sum(s.wall_time for s in stats)),
        cost=_finite(last.pop("cost")), times={k: v for k in SOLVER_TIMES if (v := _finite(last.pop(k))) is not None},
        stages=tuple(s.as_dict() for s in stats),
        record={k: v for k, v in last.items() if k not in ("iterations", "wall_time")},
        effort_limit=tuple(float(x) for x in problem.torque_limit),
        nodes=tuple(int(n) for n in problem.nodes),
        # ProblemOptions(**options) is the problem again; its digest names it
        options=opt.as_dict(), options_digest=opt.digest(),
        solver_options={**solver.as_dict(), "seed": problem.seed},
        summary={"max_abs_u": {g: float(np.abs(u[:, idx]).max()) for g, idx in groups.items()},
                 "min_normal_force": min_normal, "max_friction_ratio": max_ratio})
    return Gait(robot=robot_name or robot.name, gait=cycle.name, urdf_sha256=robot.urdf_sha256, t=t,
                q=q, dq=cat("dq"), ddq=cat("ddq"), u=u, domain=domain, lam=lam,
                alpha=np.stack([p["alpha"] for p in parts]), epsilon=opt.epsilon,
                durations=tuple(float(p["T"]) for p in parts), layout=Layout.of_robot(robot), cycle=cycle,
                mirror=robot.mirror, solve=info, provenance=Provenance(build=provenance(solver, problem, stats)))


@dataclass
class OptimizationResult:
    gait: Gait
    success: bool
    stats: list
    worst: list

    @property
    def status(self):
        return self.stats[-1].status


class GaitSolver:
    """One robot, gait cycle and problem options, solved at any target speed.

    The NLP and its Ipopt instance are built on the first :meth:`solve` and reused by the next
    ones: the speed is a fixed variable of the NLP (:meth:`GaitProblem.retarget`), so another
    speed changes only bounds and the initial point.  This is what a speed sweep wants (a
    continuation solves each speed from its neighbour's gait): on the Vision 60 trot with 4
    nodes per domain, building is 0.3-0.4 s of a 0.9-1.1 s warm-started solve.

    ``options.speed`` is only the default speed of :meth:`solve`; the other options are fixed.
    Seeds and warm starts use separate Ipopt instances (their Ipopt options differ).  The
    open-loop-first strategy (``solver.open_loop_first``, from seeds) builds its two problems
    per solve.
    """

    def __init__(self, robot, gait="trot", options: ProblemOptions | None = None,
                 solver: SolverOptions | None = None, *, cycle=None, timing=False):
        options = options if options is not None else ProblemOptions()
        solver = solver if solver is not None else SolverOptions()
        for name, value, kind in (("options", options, ProblemOptions), ("solver", solver, SolverOptions)):
            if not isinstance(value, kind):
                raise TypeError(f"{name}: expected a {kind.__name__}, got {type(value).__name__}")
        self.robot, self.options, self.solver, self.timing = robot, options, solver, timing
        self.cycle = cycle or builtin_cycle(gait)
        self.label = "closed-loop" if options.closed_loop else "open-loop"
        self._problem = None  # the first problem built: its structure is every solve's
        self._ipopt: dict = {}  # warm? -> _Ipopt (or _Fatrop)

    def problem(self, speed=None, warm=None):
        """The :class:`GaitProblem` at ``speed`` (None: the options' or the gait's default) from
        ``warm`` (a :class:`Gait`; None: the built-in seed)."""
        options = self.options if speed is None else replace(self.options, speed=float(speed))
        taus = collocation(self.cycle, self.options)[2]
        guess = None if warm is None else warm_start_from_gait(warm, self.cycle, taus)
        if self._problem is None:
            self._problem = GaitProblem(self.robot, self.cycle, options, warm=guess, seed=self.solver.seed)
            return self._problem
        return self._problem.retarget(options, guess)

    def solve(self, speed=None, warm=None, *, callbacks=None) -> OptimizationResult:
        """The gait at ``speed`` from ``warm`` (a solved :class:`Gait` of this robot and cycle,
        e.g. a neighbouring speed's) or from the built-in seed (directly, or open loop first
        when ``solver.open_loop_first``)."""
        emit = emitter(callbacks)
        if warm is None and self.solver.open_loop_first and self.options.closed_loop:
            return self._open_loop_first(speed, emit)
        problem = self.problem(speed, warm)
        emit(Note(self.label, f"quadhzd: {self.robot.name} {self.cycle.name}: {self.label} stage, "
                              f"{problem.x.shape[0]} variables, {problem.g.shape[0]} constraints"))
        key = warm is not None
        if key not in self._ipopt:
            self._ipopt[key] = _solver_class(self.solver)(self._problem, self.solver, self.label, emit, self.timing,
                                                          warm=key)
        x, _, st = self._ipopt[key].run(problem, self.label, emit)
        gait_obj = to_gait(problem, extract(problem, x), [st], solver=self.solver, success=st.success)
        return OptimizationResult(gait_obj, st.success, [st], st.worst)

    def _open_loop_first(self, speed, emit):
        """The paper's heuristic: an open-loop stage from the seed, then the closed loop from its
        solution (two problems of their own, built for this solve)."""
        robot, cycle, solver = self.robot, self.cycle, self.solver
        options = self.options if speed is None else replace(self.options, speed=float(speed))
        stats = []

        def stage(opts, initial, label):
            problem = GaitProblem(robot, cycle, opts, warm=initial, seed=solver.seed)
            emit(Note(label, f"quadhzd: {robot.name} {cycle.name}: {label} stage, "
                             f"{problem.x.shape[0]} variables, {problem.g.shape[0]} constraints"))
            x, _, st = solve_problem(problem, solver, label, emit, self.timing)
            stats.append(st)
            return problem, extract(problem, x), st

        final_problem, parts, st = stage(replace(options, closed_loop=False), None, "open-loop")
        if st.success:
            final_problem, parts, st = stage(options, _warm_from(final_problem, parts), "closed-loop")
        success = st.success and final_problem.options.closed_loop
        gait_obj = to_gait(final_problem, parts, stats, solver=solver, success=success)
        return OptimizationResult(gait_obj, success, stats, st.worst)


def optimize(robot, gait="trot", options: ProblemOptions | None = None,
             solver: SolverOptions | None = None, *, callbacks=None, timing=False, cycle=None,
             warm=None) -> OptimizationResult:
    """Optimize a periodic HZD gait from the built-in seed (directly, or open loop first).

    ``options`` (:class:`ProblemOptions`) is what is solved, ``solver``
    (:class:`SolverOptions`) how; ``callbacks`` receive the progress events of
    :mod:`quadhzd.opt.callbacks` (e.g. ``[Verbose()]`` prints, ``[History()]`` records; none by
    default).  ``timing``: Ipopt prints its timing statistics.
    ``warm`` (a :class:`Gait`) replaces the built-in seed and skips the open-loop stage.
    ``cycle`` (a :class:`quadhzd.hybrid.GaitCycle`) replaces ``builtin_cycle(gait)``: the seed
    (:mod:`.seed`) is sketched from the cycle's own contact sequence, so any valid cycle can be
    solved; the default durations and speed are those of the built-in gait of the cycle's name
    when it has as many domains, else 0.2 s per domain at 0.3 m/s (``ProblemOptions.durations``
    and ``speed`` override them).  The gait file is named after the cycle and stores it.
    Many speeds of one gait: :class:`GaitSolver` builds the NLP once.
    """
    solver_ = GaitSolver(robot, gait, options, solver, cycle=cycle, timing=timing)
    return solver_.solve(solver_.options.speed, warm, callbacks=callbacks)


def warm_start_from_gait(gait, cycle, taus):
    """Per-domain initial guess interpolated from a gait file onto other collocation points.

    Lets a solution seed a finer grid or another transcription (e.g. Hermite-Simpson ->
    trapezoidal), so that both solve from the same basin.
    """
    warm = []
    for v, domain in enumerate(cycle.domains):
        rows = np.flatnonzero(gait.domain == v)
        t = gait.t[rows]
        dur = gait.durations[v]
        tau = (t - t[0]) / dur
        keep = np.concatenate([[True], np.diff(tau) > 1e-12])
        tau, rows = tau[keep], rows[keep]

        def interp(a, tau=tau, rows=rows, v=v):
            return np.stack([np.interp(taus[v], tau, a[rows, j]) for j in range(a.shape[1])], axis=1)

        lam = interp(gait.lam)
        stance = np.concatenate([lam[:, 3 * LEGS.index(f):3 * LEGS.index(f) + 3] for f in domain.stance], axis=1) \
            if domain.stance else np.zeros((len(taus[v]), 0))
        warm.append({"q": interp(gait.q), "dq": interp(gait.dq), "ddq": interp(gait.ddq), "u": interp(gait.u),
                     "lam": stance, "T": dur, "alpha": gait.alpha[v]})
    return warm

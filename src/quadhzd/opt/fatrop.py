"""FATROP on the stage-wise gait NLP (:mod:`.stagewise`): ``SolverOptions(solver="fatrop")``.

FATROP is an interior-point solver that factorizes the KKT system stage by stage (a generalized
Riccati recursion over the stages' states, controls and equality constraints) instead of as
one sparse matrix (Ipopt with MUMPS).  CasADi ships it as the ``fatrop`` nlpsol plugin; the
NLP's structure is given by hand (``structure_detection="manual"``: the stages' numbers of
states, controls and constraints, which :class:`~.stagewise.StagewiseNLP` knows), and its
derivatives are the same per-point assembly as Ipopt's (:mod:`.structured`, compiled where a
compiler is present), handed to the plugin through the nlpsol function cache.

What was measured on the Vision 60 gaits (docs/results.md): FATROP 1.1.8 needs
``linsol_lu_fact_tol`` raised to 1e-3 before its first step succeeds at all (its LU takes the
rank of a stage's equality block with an absolute pivot threshold that these rows fall under),
it then converges on the smallest problems only (2 intervals per domain), in several times
Ipopt's iterations, and on the gaits' default sizes its inertia correction loops inside one
iteration without an end (the loop has no limit).  So the solve runs in a child process (a
fork of this one, where the platform has it) that is ended at ``SolverOptions.max_time`` (default
:data:`FATROP_TIME_LIMIT`); a solve that does not finish is a failed solve, not a hang.  Even
where it converges, one Riccati factorization of these stages costs several times the flops of
MUMPS's sparse factorization of the whole KKT matrix (benchmarks/bench_solvers.py prints both):
the Bezier coefficients and the periodicity's carry are 100 or more constant states in every
stage, and a Riccati recursion treats them as dense states.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import signal
import time

import casadi as ca
import numpy as np

from .callbacks import Note, StageDone
from .options import SolverOptions
from .stagewise import StagewiseNLP
from .stats import SolveStats

FATROP_TIME_LIMIT = 600.0  # s: a solve's limit when SolverOptions.max_time is None

# FATROP's options for every solve: its rank test of the stages' equality blocks needs 1e-3
# (at its default the first step's inertia correction never ends); Ipopt's tolerances
BASE_OPTIONS = {"linsol_lu_fact_tol": 1e-3, "constr_viol_tol": 1e-6, "tol_acceptable": 1e-4,
                "acceptable_iter": 10, "print_level": 0}
# a warm start (a solution of a nearby problem): a small barrier parameter, iterates kept near
# their bounds (what solve.WARM_OPTIONS asks of Ipopt)
WARM_OPTIONS = {"mu_init": 1e-4, "bound_push": 1e-6, "bound_frac": 1e-6}

STATUS = {0: "Solve_Succeeded"}
VIOLATION_LIMIT = 1e-5  # largest violation of the original NLP's rows of a successful solve


def fatrop_options(solver: SolverOptions, warm=False) -> dict:
    """The FATROP options of a solve (plain values, for the gait file's provenance too)."""
    opts = {**BASE_OPTIONS, "tolerance": solver.tol, "max_iter": solver.max_iter}
    if warm:
        opts.update(WARM_OPTIONS)
    opts.update(solver.fatrop)
    return opts


def stage_functions(nlp: StagewiseNLP, compile="never", say=None):
    """(nlp_grad_f, nlp_jac_g, nlp_hess_l, nlp_g, structured derivatives) as the fatrop plugin
    calls them: the gradient alone; g and its Jacobian; the Lagrangian's gradient and its full
    (symmetric) Hessian, block diagonal by stage (checked)."""
    sd = nlp.structured(compile, say)
    g_fun = ca.Function("nlp_g", [nlp.z], [nlp.g]).expand()
    x, p = ca.MX.sym("x", nlp.nz), ca.MX.sym("p", 0)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", nlp.ng)
    jac = sd.jac_g(g_fun)
    grad = sd.grad_f()(x, p)[1]
    grad_f = ca.Function("nlp_grad_f", [x, p], [grad], ["x", "p"], ["grad_f_x"])
    J = jac(x, p)[1]
    H = ca.triu2symm(sd.hess_lag()(x, p, lam_f, lam_g))
    hess = ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [lam_f * grad + ca.mtimes(J.T, lam_g), H],
                       ["x", "p", "lam_f", "lam_g"], ["grad_gamma_x", "hess_gamma_x_x"])
    nlp.check_structure(jac.sparsity_out(1), hess.sparsity_out(1))
    return grad_f, jac, hess, g_fun, sd


def _solve_in_child(nlpsol, args, limit):
    """Run ``nlpsol(**args)`` in a forked child, ended after ``limit`` s: (solution, stats) or
    None at the limit.  Where the platform cannot fork, in this process (no limit)."""
    if "fork" not in multiprocessing.get_all_start_methods():
        sol = nlpsol(**args)
        return {k: np.array(v).ravel() for k, v in sol.items()}, nlpsol.stats()
    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)

    def child():
        _end_with_parent()
        try:
            sol = nlpsol(**args)
            send.send(({k: np.array(v).ravel() for k, v in sol.items()}, _plain(nlpsol.stats())))
        except BaseException as exc:  # noqa: BLE001 (the parent re-raises it)
            send.send(RuntimeError(f"fatrop: {type(exc).__name__}: {exc}"))
        finally:
            send.close()

    proc = ctx.Process(target=child, daemon=True)
    proc.start()
    send.close()
    try:
        ready = recv.poll(limit)
        out = recv.recv() if ready else None
    except EOFError:  # the child died without an answer
        out = RuntimeError(f"fatrop: the solver process ended with code {proc.exitcode}")
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join()
        recv.close()
    if isinstance(out, BaseException):
        raise out
    return out


def _end_with_parent():
    """Linux: the kernel ends this (child) process when its parent dies, even by SIGKILL (a
    FATROP solve left behind could loop for ever); elsewhere nothing."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _plain(stats):
    """nlpsol stats as picklable plain data."""
    out = {}
    for k, v in stats.items():
        if isinstance(v, dict):
            out[k] = _plain(v)
        elif isinstance(v, (bool, int, float, str)) or v is None:
            out[k] = v
        else:
            try:
                out[k] = [float(e) for e in v]
            except TypeError:
                out[k] = str(v)
    return out


class _Fatrop:
    """FATROP (through ``nlpsol``) on the stage-wise form of one :class:`GaitProblem`: built
    once, it solves that problem and every :meth:`GaitProblem.retarget` of it (the same stages,
    other bounds and initial point).  The interface of :class:`quadhzd.opt.solve._Ipopt`."""

    def __init__(self, problem, solver: SolverOptions, label, emit, timing=False, warm=False):
        self.t_build0 = time.perf_counter()
        self.nlp = StagewiseNLP(problem)
        nlp = self.nlp
        opts = {"structure_detection": "manual", "N": len(nlp.stages) - 1, "nx": nlp.nx, "nu": nlp.nu,
                "ng": nlp.ng_stage, "print_time": False,
                "fatrop": {**fatrop_options(solver, warm), **({"print_level": 5} if timing else {})}}
        if solver.derivatives == "structured":
            grad_f, jac, hess, g_fun, sd = stage_functions(nlp, solver.compile, lambda text: emit(Note(label, text)))
            opts["cache"] = {"nlp_grad_f": grad_f, "nlp_jac_g": jac, "nlp_hess_l": hess}
            oracle = {"x": nlp.z, "f": sd.cost(nlp.z), "g": g_fun(nlp.z)}
            n_fun = 2 * len(sd.functions)
            self.derivatives = (f"per point, compiled C ({len(sd.compiled)} of {n_fun} functions)"
                                if sd.compiled else "per point, CasADi virtual machine")
            if sd.background:
                self.derivatives += f" ({len(sd.background)} compiling in the background)"
        else:
            oracle = {"x": nlp.z, "f": nlp.f, "g": nlp.g}
            opts["expand"] = True
            self.derivatives = "automatic (CasADi, whole NLP)"
        self.derivatives += f"; FATROP, {len(nlp.stages)} stages"
        self.original_g = ca.Function("g", [problem.x], [problem.g]).expand()
        self.cost = ca.Function("cost", [problem.x], [problem.cost_expr])
        self.nlpsol = ca.nlpsol("gait_fatrop_" + label.replace("-", "_"), "fatrop", oracle, opts)
        self.limit = FATROP_TIME_LIMIT if solver.max_time is None else solver.max_time
        self.max_iter = int(opts["fatrop"]["max_iter"])
        self.runs = 0

    def run(self, problem, label, emit):
        """Solve ``problem``; returns (x (unscaled), g, SolveStats) like ``_Ipopt.run``: x and g
        of the original NLP (its rows evaluated at the solution, the certificate's input)."""
        t0 = self.t_build0 if self.runs == 0 else time.perf_counter()
        self.runs += 1
        t_setup = time.perf_counter() - t0
        z0, lbz, ubz, lbg, ubg = self.nlp.bounds(problem)
        out = _solve_in_child(self.nlpsol, {"x0": z0, "lbx": lbz, "ubx": ubz, "lbg": lbg, "ubg": ubg},
                              self.limit)
        wall = time.perf_counter() - t0
        if out is None:
            emit(Note(label, f"quadhzd: FATROP did not finish within {self.limit:g} s; the solve is ended"))
            z, stats = z0, {"return_status": "Time_Limit_Exceeded", "success": False}
        else:
            sol, stats = out
            z = sol["x"]
        x_scaled = self.nlp.original(z)
        g = np.array(self.original_g(x_scaled)).ravel()
        worst = [b for b in problem.block_violations(g) if b[1] > 0][:8]
        fat = stats.get("fatrop", {})
        t_fun = sum(v for k, v in stats.items() if k.startswith("t_wall_nlp_"))
        status = stats.get("return_status")
        iterations = int(stats.get("iter_count", 0) or 0)
        if isinstance(status, (int, float)):
            status = STATUS.get(int(status), f"Fatrop_Return_{int(status)}")
            if status != "Solve_Succeeded" and iterations >= self.max_iter:
                status = "Maximum_Iterations_Exceeded"
        # FATROP's word, and the original NLP's rows at the home copies (a copy that drifted from
        # the others would show here)
        success = bool(stats.get("success", False)) and (not worst or worst[0][1] <= VIOLATION_LIMIT)
        result = SolveStats(label, str(status), success, iterations, wall, t_setup,
                            t_fun, max(0.0, wall - t_setup - t_fun), float(self.cost(x_scaled)),
                            problem.x.shape[0], problem.g.shape[0], worst, self.derivatives, solver="fatrop",
                            t_linear=fat.get("compute_sd_time"))
        emit(StageDone(label, result))
        return problem.unscale(x_scaled), g, result

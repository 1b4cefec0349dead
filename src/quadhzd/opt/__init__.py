"""HZD gait optimization (paper eq. 7): collocation NLP over the domains of a gait cycle.

:mod:`.options` (what is solved, how), :mod:`.builder` (variables and rows in order),
:mod:`.problem` (the NLP, built in stages: state bounds, per-domain variables and dynamics,
swing and guards, apex, edges), :mod:`.transcription` (swappable: Hermite-Simpson, trapezoidal),
:mod:`.seed` (the built-in initial guesses), :mod:`.structured` and :mod:`.compiled` (the
derivatives, per collocation point, in C where a compiler is present), :mod:`.solve` (Ipopt and
the solve strategy), :mod:`.stagewise` and :mod:`.fatrop` (the same NLP ordered by stages, and
FATROP on it: ``SolverOptions(solver="fatrop")``), :mod:`.stats` (what a solve reports),
:mod:`.callbacks` (progress events), :mod:`.verify` (the independent Pinocchio re-check).
"""

from ..errors import OptionsError
from .callbacks import History, Iteration, Note, StageDone, Verbose
from .options import ProblemOptions, SolverOptions
from .problem import GaitProblem
from .solve import GaitSolver, OptimizationResult, optimize
from .transcription import HermiteSimpson, Trapezoidal, get_transcription

__all__ = ["GaitProblem", "ProblemOptions", "SolverOptions", "OptionsError", "OptimizationResult",
           "optimize", "GaitSolver", "Verbose", "History", "Note", "Iteration", "StageDone", "HermiteSimpson",
           "Trapezoidal", "get_transcription", "summary_lines"]


def summary_lines(result):
    """The end-of-solve report: status, time, iterations, cost, torques, contact, speed, period."""
    g = result.gait
    sol = g.solve
    s = sol.summary or {}
    cost = "not recorded" if sol.cost is None else f"{sol.cost:.4g}"
    lines = [
        f"status       {'success' if result.success else 'FAILED'} ({result.status})",
        f"wall time    {sol.wall_time or 0.0:.1f} s   iterations {sol.iterations} "
        f"(" + ", ".join(f"{st['label']} {st['iterations']} it, {st['wall_time']:.1f} s" for st in sol.stages) + ")",
        f"derivatives  {sol.record.get('derivatives', 'unknown')}",
        f"cost         {cost} (integral of |u|^2 [N^2 m^2 s])",
        "max |u|      " + ", ".join(f"{k.replace('_', ' ')} {v:.1f}" for k, v in s["max_abs_u"].items()) + " N m",
        f"contact      min normal force {s['min_normal_force']:.2f} N, max friction ratio "
        f"{s['max_friction_ratio']:.3f} (mu {sol.mu:g}, pyramid mu/sqrt2 = {sol.mu / 2**0.5:.3f})",
        f"speed        mean {g.mean_speed:.3f} m/s (target {sol.speed:.3f})",
        f"step period  {g.step_period:.4f} s (half cycle; durations "
        + ", ".join(f"{d.name} {T:.3f}" for d, T in zip(g.cycle.domains, g.durations)) + " s)",
    ]
    if not result.success and result.worst:
        lines.append("largest constraint violations:")
        lines += [f"  {name:<32} {viol:.3e} (row {row})" for name, viol, row in result.worst[:8]]
    return lines

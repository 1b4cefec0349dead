"""Stability-aware gait design: NLP -> stabilizer -> (if it fails) NLP with stronger margins.

:func:`optimize_stable` is the one-command route from a gait name to a gait *and* a controller
that keeps the robot on it: it solves the HZD NLP (:func:`quadhzd.opt.optimize`), stabilizes the
result (:func:`quadhzd.stability.gait_stability.stabilize`: IO gain, iterative BMI, and the
nonlinear check in the simulator), and, when that fails, re-solves with stronger robustness
margins, warm-started from the last nominal gait the NLP solved: a larger stance normal-force
margin (a push must not unload a stance foot), steeper lift-off force and touchdown speed bounds
(event times that move less under perturbations).  The margins of a round are never weaker than
the options given or the round before.  Every round is logged and returned.

Library route::

    from quadhzd.model.robot import load_robot
    from quadhzd.opt import ProblemOptions, Verbose
    from quadhzd.stability.design import optimize_stable

    design = optimize_stable(load_robot("vision60"), "walk", ProblemOptions(nodes=4),
                             callbacks=[Verbose()])
    if design.success:
        design.gait.save("walk.npz"); design.stable.save("walk_stable.npz")

It lives in the stability layer (it calls the optimizer, never the other way round).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import opt  # opt.optimize looked up at each call: a caller (or a test) may replace it
from ..errors import OptionsError, QuadhzdError
from ..opt import Note, ProblemOptions, SolverOptions
from ..opt.callbacks import emitter
from . import gait_stability
from .gait_stability import stabilize
from .verification import certified

if TYPE_CHECKING:  # the names of the hints only
    from ..hybrid import GaitCycle
    from ..io.gaitfile import Gait
    from ..model.robot import Robot
    from ..opt.solve import OptimizationResult
    from .synthesis import StabilizeReport

__all__ = ["MARGIN_SCHEDULE", "MARGINS", "StableDesign", "optimize_stable"]

MARGINS = ("min_normal_force", "liftoff_rate", "strike_speed")  # ProblemOptions fields

# the margins of round k > 0 (ProblemOptions fields): each round at least as strong as the options
# given and the previous round
MARGIN_SCHEDULE = (
    {"min_normal_force": 0.08, "liftoff_rate": 4.0, "strike_speed": 0.15},
    {"min_normal_force": 0.15, "liftoff_rate": 6.0, "strike_speed": 0.25},
)


@dataclass
class StableDesign:
    """What :func:`optimize_stable` returns.

    ``success``: a round's stabilized controller met the target and converged in the simulator;
    then ``gait``, ``result`` and ``report`` are that round's and ``stable`` its stabilized gait.
    Otherwise ``stable`` is None and ``gait``/``result``/``report`` are those of the last round
    whose NLP succeeded (``report`` None if its stabilization raised), or, if no NLP succeeded,
    the last round's result with its failed iterate (``result.success`` False, ``report`` None).
    """

    success: bool
    gait: Gait | None  # the nominal gait (see above)
    stable: Gait | None  # the stabilized gait
    report: StabilizeReport | None
    result: OptimizationResult | None  # None: no round ran
    rounds: list = field(default_factory=list)  # one dict per round (JSON-ready)

    def as_dict(self):
        return {"success": bool(self.success), "rounds": self.rounds}


def _plain(v):
    """JSON-ready copy: numpy scalars to Python, non-finite floats to None."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    return v


def _check(options, solver, target, rounds, stabilize_options):
    if not (isinstance(target, (int, float, np.floating)) and math.isfinite(target) and target > 0):
        raise OptionsError("target", f"target: must be a number > 0, got {target}")
    n = len(MARGIN_SCHEDULE)
    if rounds is None:
        rounds = n
    if isinstance(rounds, bool) or not isinstance(rounds, (int, np.integer)) or not 0 <= rounds <= n:
        raise OptionsError("rounds", f"rounds: expected an integer from 0 to {n} (re-solves with the "
                           f"margins of MARGIN_SCHEDULE), got {rounds!r}")
    for name, value, kind in (("options", options, ProblemOptions), ("solver", solver, SolverOptions)):
        if not isinstance(value, kind):
            raise TypeError(f"{name}: expected a {kind.__name__}, got {type(value).__name__}")
    allowed = set(inspect.signature(gait_stability.stabilize).parameters) - {"gait"}
    bad = sorted(set(stabilize_options) - allowed)
    if bad:
        raise QuadhzdError(f"stabilize_options: unknown option(s) {', '.join(bad)}")
    return int(rounds)


def optimize_stable(robot: Robot, gait: str = "trot", options: ProblemOptions | None = None,
                    solver: SolverOptions | None = None, *, target: float = 0.9, rounds: int | None = None,
                    callbacks: Callable[[Any], Any] | Iterable[Callable[[Any], Any]] | None = None,
                    stabilize_options: Mapping[str, Any] | None = None, cycle: GaitCycle | None = None,
                    warm: Gait | None = None) -> StableDesign:
    """A gait whose stabilized controller meets ``target`` and converges in the simulator.

    ``options``: :class:`quadhzd.opt.ProblemOptions` of the first round (``solver``: its
    :class:`quadhzd.opt.SolverOptions`, every round); ``rounds``: how many
    re-solves with the margins of :data:`MARGIN_SCHEDULE` (0 to ``len(MARGIN_SCHEDULE)``,
    default all of them); ``stabilize_options``: keyword arguments of ``stabilize`` (e.g.
    ``max_iter``, ``region``, ``check_steps``).  Nothing is written.  Bad arguments raise
    :class:`QuadhzdError` before any solve.  Returns a :class:`StableDesign`; ``success``
    False if no round passed.  ``cycle`` (a :class:`quadhzd.hybrid.GaitCycle`) replaces the
    built-in cycle of ``gait``, as in :func:`quadhzd.opt.optimize`; ``warm`` (a :class:`Gait` of
    this robot and cycle) starts the first round instead of the seed.  ``callbacks`` receive the
    events of every NLP solve (:mod:`quadhzd.opt.callbacks`) and this function's own lines as
    :class:`~quadhzd.opt.callbacks.Note` s of stage ``"stable"`` (the stabilizer's as stage
    ``"stabilize"``).
    """
    emit = emitter(callbacks)
    say = lambda text: emit(Note("stable", text))  # noqa: E731
    options = options if options is not None else ProblemOptions()
    solver = solver if solver is not None else SolverOptions()
    stabilize_options = dict(stabilize_options or {})
    n_rounds = _check(options, solver, target, rounds, stabilize_options)
    kw = dict(target=target, log=(lambda text: emit(Note("stabilize", text))) if emit.active else None,
              save=False, robot=robot)
    kw.update(stabilize_options)
    margins = {n: float(getattr(options, n)) for n in MARGINS}
    log = []
    # the nominal gait of the last round whose NLP succeeded (first: the caller's warm start)
    best = None  # (result, report) of that round
    res = None
    for k in range(n_rounds + 1):
        opts = options
        if k:
            # never weaker than the options given nor the round before
            margins = {n: max(margins[n], float(MARGIN_SCHEDULE[k - 1][n])) for n in MARGINS}
            opts = replace(options, **margins)
            say(f"[stable] round {k}: re-solving with stronger margins "
                + ", ".join(f"{n} {v:g}" for n, v in margins.items())
                + ("" if warm is None else ", warm-started from the last solved gait"))
        res = opt.optimize(robot, gait, opts, solver, callbacks=emit, warm=warm, cycle=cycle)
        entry = {"round": k, "margins": dict(margins), "warm_start": warm is not None,
                 "nlp": res.status, "nlp_success": bool(res.success),
                 "cost": res.stats[-1].cost,
                 "iterations": int(sum(s.iterations for s in res.stats))}
        if not res.success:
            entry["stabilize"] = "skipped (NLP failed)"
            log.append(_plain(entry))
            say(f"[stable] round {k}: the NLP failed ({res.status})")
            continue
        warm, best = res.gait, (res, None)
        try:
            rep = stabilize(res.gait, **kw)
        except QuadhzdError as exc:  # e.g. the closed loop does not complete a half cycle
            entry["stabilize"] = f"error: {exc}"
            log.append(_plain(entry))
            say(f"[stable] round {k}: {exc}")
            continue
        best = (res, rep)
        entry.update(stabilize=rep.status, rho_before=rep.rho_before, rho_after=rep.rho_after,
                     epsilon=rep.epsilon, checks=[r.as_dict() for r in rep.checks],
                     region=rep.region)
        log.append(_plain(entry))
        before = (f"{rep.rho_before:.4f}" if np.isfinite(rep.rho_before)
                  else "not computed")  # the gain scan stopped above the gait's own gain
        say(f"[stable] round {k}: {rep.status}, spectral radius {before} -> {rep.rho_after:.4f}")
        if rep.ok:
            rep.gait = certified(rep.gait, design_round=k,
                                                design_rounds=[dict(e) for e in log])
            return StableDesign(True, res.gait, rep.gait, rep, res, log)
    if best is None:  # no NLP succeeded: the last round's failed iterate
        return StableDesign(False, None if res is None else res.gait, None, None, res, log)
    res, rep = best
    return StableDesign(False, res.gait, None, rep, res, log)

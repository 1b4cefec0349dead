"""Stability-aware gait design: NLP -> stabilizer -> (if it fails) NLP with stronger margins.

:func:`optimize_stable` is the one-command route from a gait name to a gait *and* a controller
that keeps the robot on it: it solves the HZD NLP (:func:`quadhzd.opt.optimize`), stabilizes the
result (:func:`quadhzd.stability.gait_stability.stabilize`: IO gain, iterative BMI, and the
nonlinear check in the simulator), and, when that fails, re-solves with stronger robustness
margins, warm-started from the previous round: a larger stance normal-force margin (a push
must not unload a stance foot), steeper lift-off force and touchdown speed bounds (event times
that move less under perturbations).  Every round is logged and returned.

It lives in the stability layer (it calls the optimizer, never the other way round).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from ..errors import QuadhzdError
from .gait_stability import stabilize

__all__ = ["MARGIN_SCHEDULE", "StableDesign", "optimize_stable"]

# the margins of round k > 0 (OptOptions fields): each round at least as strong as the options
# given and the previous round
MARGIN_SCHEDULE = (
    {"min_normal_force": 0.08, "liftoff_rate": 4.0, "strike_speed": 0.15},
    {"min_normal_force": 0.15, "liftoff_rate": 6.0, "strike_speed": 0.25},
)


@dataclass
class StableDesign:
    success: bool
    gait: object  # the nominal gait of the last round (Gait)
    stable: object  # its stabilized gait (Gait) or None
    report: object  # the StabilizeReport of the last round
    result: object  # the OptimizationResult of the last round
    rounds: list = field(default_factory=list)  # one dict per round


def optimize_stable(robot, gait="trot", options=None, *, target=0.9, rounds=None, printer=print,
                    stabilize_options=None) -> StableDesign:
    """A gait whose stabilized controller meets ``target`` and converges in the simulator.

    ``options``: :class:`quadhzd.opt.OptOptions` of the first round; ``rounds``: how many
    re-solves with the margins of :data:`MARGIN_SCHEDULE` (default all of them);
    ``stabilize_options``: keyword arguments of ``stabilize`` (e.g. ``max_iter``,
    ``region``).  Returns a :class:`StableDesign`; ``success`` False if no round passed.
    """
    from ..opt import OptOptions, optimize

    say = printer or (lambda _m: None)
    options = options or OptOptions()
    schedule = MARGIN_SCHEDULE if rounds is None else MARGIN_SCHEDULE[:max(0, int(rounds))]
    kw = dict(target=target, log=say, save=False)
    kw.update(stabilize_options or {})
    log, warm, last = [], None, None
    for k in range(len(schedule) + 1):
        opts = options
        if k:
            stronger = {name: max(getattr(options, name), value)
                        for name, value in schedule[k - 1].items()}
            opts = replace(options, **stronger)
            say(f"[stable] round {k}: re-solving with stronger margins "
                + ", ".join(f"{n} {v:g}" for n, v in stronger.items()))
        res = optimize(robot, gait, opts, printer=say, warm=warm)
        entry = {"round": k, "margins": {n: getattr(opts, n) for n in
                                         ("min_normal_force", "liftoff_rate", "strike_speed")},
                 "nlp": res.status, "cost": res.stats[-1].cost,
                 "iterations": res.stats[-1].iterations}
        if not res.success:
            entry["stabilize"] = "skipped (NLP failed)"
            log.append(entry)
            say(f"[stable] round {k}: the NLP failed ({res.status})")
            continue
        try:
            rep = stabilize(res.gait, **kw)
        except QuadhzdError as exc:  # e.g. the closed loop does not complete a half cycle
            entry["stabilize"] = f"error: {exc}"
            log.append(entry)
            say(f"[stable] round {k}: {exc}")
            warm = res.gait
            continue
        entry.update(stabilize=rep.status, rho_before=rep.rho_before, rho_after=rep.rho_after,
                     epsilon=rep.epsilon, checks=[r.as_dict() for r in rep.checks],
                     region=rep.region)
        log.append(entry)
        say(f"[stable] round {k}: {rep.status}, spectral radius {rep.rho_before:.4f} -> "
            f"{rep.rho_after:.4f}")
        last = (res, rep)
        if rep.ok:
            rep.gait.meta.setdefault("stability", {})["design_rounds"] = log
            return StableDesign(True, res.gait, rep.gait, rep, res, log)
        warm = res.gait
    if last is None:
        return StableDesign(False, None, None, None, None, log)
    res, rep = last
    return StableDesign(False, res.gait, None, rep, res, log)

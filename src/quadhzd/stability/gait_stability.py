"""The stability layer's entry points: :func:`analyze` and :func:`stabilize` a gait file.

:func:`stabilize` is a short pipeline of named stages, each in its own module:

- analysis (:mod:`.analysis`): the fixed point of the half-cycle Poincare map of the file's
  closed loop and its linearization, :func:`analyze` (re-exported here, with the names of the
  analysis the package documents: :class:`Analysis`, :func:`find_fixed_point`,
  :func:`format_spectrum`, :func:`load_gait`);
- synthesis (:mod:`.synthesis`): the controller's parameters: the IO gain (a scan over
  gains, each with its own fixed point and spectrum), ``xi`` by the trust-region iterative BMI
  of :func:`quadhzd.stability.core.bmi.stabilize` on ``A(xi)`` (sensitivities ``dA/dxi``
  along the fixed orbit) when the gain alone does not meet the target, and the controller as
  it would be written; for a deployed PD law (``vc``, ``vc+ff``) its certification, with the
  BMI of :mod:`.law_bmi`;
- verification (:mod:`.verification`): the controller, rebuilt from what would be written,
  runs in :mod:`quadhzd.sim.simulate` from pushes (:func:`quadhzd.sim.runs.push_state`) and
  must converge (:func:`converged`); a region of attraction is estimated
  (:func:`region_estimate`); the runs go to a :class:`concurrent.futures.Executor`
  (:class:`ClosedLoopRuns`: a process pool by default); then the physics check and the file.

Only when the checks hold does it write a gait file whose controller
(:class:`~quadhzd.io.parts.StabilizedController`, law ``"io"``) holds ``xi``, ``xi_structure``
(p x 3: domain, actuated joint, q column), ``H0`` (V x nu x nq; rows of inactive motors are
zero), ``eig_before``, ``eig_after``, ``bmi_log_json``, ``x_star``, the recorded ``orbit``
(:class:`~quadhzd.io.parts.RecordedOrbit`) and the ``certificate`` (status, ``stable``, the
gain scan, the check runs, the region estimate); its IO gain is the gait's ``epsilon``.

:func:`run_gait` (``quadhzd simulate FILE``) is :func:`quadhzd.sim.runs.run_gait` from the
fixed point :func:`find_fixed_point` finds (:mod:`.verification`).  The public API
(:mod:`quadhzd.api`) calls :func:`analyze`, :func:`stabilize` and :func:`run_gait` through this
module.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..errors import OptionsError
from ..io.paths import check_output
from .analysis import (
    EPSILONS,
    LAWS,
    Analysis,
    analyze,
    find_fixed_point,
    format_spectrum,
    load_gait,
)
from .blas import single_threaded
from .law_bmi import ROBUST_INPUTS
from .synthesis import (
    StabilizeReport,
    _certify_law,
    _stable_gait,
    io_bmi,
    io_report,
    nominal_map,
    one_gain,
    scan_gains,
)
from .verification import (
    ClosedLoopRuns,
    _finish,
    _positive_int,
    _record_checks,
    check_runs,
    converged,
    default_workers,
    region_estimate,
    run_gait,
    run_stored,
)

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
    "run_gait",
    "stabilize",
]


def default_output(path):
    """``<stem>_stable.npz`` in the current folder (never next to the input: a shipped gait's
    folder is not where results go)."""
    return Path(Path(path).stem + "_stable.npz")


def _check_output(src, out, option="output"):
    """The one output check of every command (:func:`quadhzd.io.paths.check_output`): never the
    input, not a folder, in a writable folder; an existing file named here is replaced."""
    if out is not None:
        check_output(out, option, [src])


def _checked_outputs(src, output, save_failed, save):
    """``output`` (default ``<name>_stable.npz`` in the current folder, for a gait read from a
    file and saved) and ``save_failed``, checked; returns ``output``."""
    if output is None and src is not None and save:
        output = Path.cwd() / default_output(src)
    _check_output(src, output)
    _check_output(src, save_failed, "save_failed")
    return output


def _checked_numbers(*, target, max_iter, epsilon, check_steps, workers, physics):
    """The numeric options of :func:`stabilize`, checked before the gait is read; returns
    ``workers`` (None, or an int >= 1)."""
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
    return workers


def _checked_law(law, robust, robust_iter):
    """``law`` and the robust options of :func:`stabilize`, checked; returns ``(robust,
    robust_iter)`` (``robust`` a tuple of input families, or as given when empty)."""
    if law not in LAWS:
        raise OptionsError("law", f"law: expected one of {', '.join(LAWS)}, got {law!r}")
    if robust:
        if law != "vc+ff":
            raise OptionsError("robust", f"robust: the robust BMI is built for law 'vc+ff', not "
                                         f"{law!r}")
        robust = (robust,) if isinstance(robust, str) else tuple(robust)
        bad = [f for f in robust if f not in ROBUST_INPUTS]
        if bad:
            raise OptionsError("robust", f"robust: expected some of {', '.join(ROBUST_INPUTS)}, "
                                         f"got {', '.join(map(str, bad))}")
        robust_iter = _positive_int(robust_iter, "robust_iter")
    return robust, robust_iter


@single_threaded
def stabilize(gait, *, target=0.9, max_iter=20, epsilon=None, epsilons=EPSILONS, output=None,
              record=False, liftoff="force", structure="body+leg", radius0=0.5, scale=1.0,
              log=print, check_steps=20, check_pushes=(0.001, 0.01),
              region=True, region_directions=3, region_search="bisect",
              analysis: Analysis | None = None,
              bmi_options=None, save=True, save_failed=None, robot=None,
              workers=None, physics=None, allow_worse=False, law="io",
              x_guess=None, robust=None, robust_iter=3, executor=None) -> StabilizeReport:
    """Stabilize ``gait`` (path or Gait): spectral radius < ``target`` *and* convergence of the
    nonlinear closed loop (see module doc), in stages: analysis (:mod:`.analysis`), synthesis
    (:mod:`.synthesis`), verification (:mod:`.verification`).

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
    5. ``region``: :func:`region_estimate` (``region_directions`` directions, its sizes by
       ``region_search``: "bisect", or "sweep" every size up to the first that fails), stored
       in the file.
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
    here), or to ``executor`` (any :class:`concurrent.futures.Executor`: a thread pool, a
    process pool of the caller's; ``workers`` is then only what the report says and the physics
    check gets), with the same results (:class:`ClosedLoopRuns`).

    ``record`` keeps the check runs' trajectories (``rep.checks[i].q``, ``.dq``) for pictures
    (:func:`quadhzd.viz.plots.convergence_plots`; ``quadhzd stabilize --plot DIR``).

    Writes ``output`` (default ``<name>_stable.npz`` in the current folder; never the input)
    only when 3 and 4 succeed.
    """
    say = log or (lambda _m: None)
    workers = _checked_numbers(target=target, max_iter=max_iter, epsilon=epsilon,
                               check_steps=check_steps, workers=workers, physics=physics)
    g, src = load_gait(gait)
    output = _checked_outputs(src, output, save_failed, save)
    robust, robust_iter = _checked_law(law, robust, robust_iter)
    if law != "io":
        return _certify_law(g, law, target=target, output=output, check_steps=check_steps,
                            check_pushes=check_pushes, save=save, save_failed=save_failed,
                            robot=robot, physics=physics, allow_worse=allow_worse, say=say,
                            workers=workers, max_iter=max_iter, bmi_options=bmi_options,
                            x_guess=x_guess, region=region, region_directions=region_directions,
                            region_search=region_search, robust=robust,
                            robust_iter=robust_iter, executor=executor)
    t_all = time.perf_counter()
    # 1-2. analysis and the IO gain: the analysis at the one gain given, or a scan of gains
    if epsilon is not None or not epsilons or analysis is not None:
        gain = one_gain(g, analysis or analyze(g, law="io", epsilon=epsilon, liftoff=liftoff,
                                               structure=structure, log=say, robot=robot,
                                               nominal=True))
    else:
        gain = scan_gains(g, target=target, epsilons=epsilons, liftoff=liftoff,
                          structure=structure, robot=robot, say=say)
    an = gain.analysis
    for line in an.lines():
        say(line)
    rep = io_report(gain)
    # 3. synthesis: the orbit, the nominal outputs' map, xi (zero, or the BMI's)
    A0 = nominal_map(g, rep)
    if not io_bmi(A0, rep, target=target, max_iter=max_iter, radius0=radius0, scale=scale,
                  bmi_options=bmi_options, say=say):
        rep.times["total"] = time.perf_counter() - t_all
        return rep
    rep.gait = _stable_gait(g, an.model, an, rep.xi, rep.rho_after, rep.eig_after, rep.bmi, rep)
    # 4-5. verification, on the controller exactly as it would be written
    rep.workers = check_runs(rep.gait, an.x_star, an.model.robot, rep, check_pushes=check_pushes,
                             check_steps=check_steps, region=region,
                             region_directions=region_directions, workers=workers,
                             record=record, rho=rep.rho_after, say=say, executor=executor,
                             region_search=region_search)
    if not all(r.converged for r in rep.checks):
        rep.status = "not_converged"
    rep.gait = _record_checks(rep.gait, rep)
    # 6. the physics check, then the file
    _finish(g, rep.gait, rep, an.model.robot, physics, allow_worse, save, output, save_failed, say)
    rep.times["total"] = time.perf_counter() - t_all
    return rep

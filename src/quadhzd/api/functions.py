"""The public functions: one convention for all of them,
``f(gait, robot=None, *, options=..., callbacks=...)``.

* ``gait``: a :class:`~quadhzd.io.gaitfile.Gait`, the path of a gait file (``.npz``), or a
  result that holds one (:class:`OptimizeResult`, :class:`StabilizeResult`, ...), so that one
  step's result is the next step's input.  For :func:`optimize` it is the gait to design: a
  preset name (``"trot"``), a :class:`~quadhzd.hybrid.GaitCycle`, or a cycle JSON file.
* ``robot``: a loaded robot, a built-in name or a URDF path; None: the gait's own (the robot a
  result ran on, else the one the gait file names; :func:`optimize`: the Vision 60).
* ``options``: the function's frozen option class (or a mapping of its fields; None: the
  defaults).  Bad values raise :class:`~quadhzd.errors.OptionsError` naming the class and
  the field.
* ``callbacks``: callables receiving :class:`~quadhzd.api.progress.Progress` events; None:
  silent.

Nothing is printed, and nothing is written unless an option names a file or folder
(``StabilizeOptions.output``, ``PlaybackOptions.csv`` / ``png``, ``RobustnessOptions.output``,
``PlotOptions.output``); the results have ``save`` / ``plot(path=)`` for that.

The heavy layers (CasADi, the stability layer, MuJoCo, matplotlib) are imported inside the
functions that need them, so that ``import quadhzd`` and the option classes stay cheap.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import fields
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, TypeAlias

import numpy as np

from ..errors import OptionsError, QuadhzdError
from ..io.gaitfile import Gait
from ..io.paths import check_distinct, check_folder, check_output
from .options import (
    AnalyzeOptions,
    PlaybackOptions,
    PlotOptions,
    RobustnessOptions,
    SimulateOptions,
    StabilizeOptions,
    coerce,
)
from .progress import Emitter, Progress
from .results import (
    AnalyzeResult,
    OptimizeResult,
    PlaybackResult,
    PlotResult,
    RobustnessResult,
    SimulateResult,
    StabilizeResult,
    gait_figure,
)

if TYPE_CHECKING:  # the names of the hints only (Pinocchio and CasADi load with them)
    from ..hybrid import GaitCycle
    from ..model.robot import Robot
    from ..opt import ProblemOptions, SolverOptions

GaitLike: TypeAlias = "Gait | str | os.PathLike | Any"  # a Gait, a .npz path, a result with a gait
RobotLike: TypeAlias = "Robot | str | os.PathLike | None"
Callbacks: TypeAlias = "Callable[[Progress], Any] | Iterable[Callable[[Progress], Any]] | None"


# ------------------------------------------------------------------------------ arguments
def _gait(value: GaitLike, where: str = "gait") -> tuple[Gait, Path | None, Robot | None]:
    """``(Gait, source path or None, robot of a result or None)`` of a ``gait`` argument."""
    if isinstance(value, Gait):
        return value, None, None
    if isinstance(value, (str, os.PathLike)):
        return Gait.load(value), Path(value), None
    if hasattr(value, "gait") and not isinstance(value, type):
        inner = value.gait
        if isinstance(inner, Gait):
            return inner, None, getattr(value, "robot", None)
        if inner is None:
            raise QuadhzdError(f"{where}: this {type(value).__name__} holds no gait (status "
                               f"{getattr(value, 'status', '?')})")
    raise QuadhzdError(f"{where}: expected a Gait, the path of a .npz gait file or a result "
                       f"holding a gait, got {type(value).__name__}")


def _robot(robot: RobotLike, gait: Gait, hint: Robot | None, emit: Emitter) -> Robot:
    """The robot to run ``gait`` on: ``robot`` (loaded, a name or a URDF path) or, if None, the
    result's ``hint`` or the gait's own; a gait of another robot is refused."""
    from ..model.robot import Robot, load_robot  # Pinocchio: only once a robot is needed

    if robot is None:
        if hint is not None and getattr(hint, "name", None) == gait.robot:
            robot = hint
        else:
            from ..model.robot import BUILTINS  # Pinocchio (as above)

            if gait.robot not in BUILTINS:
                raise QuadhzdError(f"robot: the gait's robot {gait.robot!r} is not a built-in one "
                                   f"({', '.join(BUILTINS)}); pass robot= (its URDF path or the "
                                   "loaded robot)")
            robot = load_robot(gait.robot)
    elif isinstance(robot, (str, os.PathLike)):
        robot = load_robot(robot)
    elif not isinstance(robot, Robot):
        raise QuadhzdError(f"robot: expected a robot (load_robot), a built-in name or a URDF "
                           f"path, got {type(robot).__name__}")
    if robot.name != gait.robot or gait.q.shape[1] != robot.nq:
        raise QuadhzdError(f"robot: the gait '{gait.gait}' was designed for {gait.robot!r} "
                           f"({gait.q.shape[1]} coordinates), not for {robot.name!r} ({robot.nq})")
    if gait.urdf_sha256 and robot.urdf_sha256 != gait.urdf_sha256:
        who = gait.source if gait.source != "<Gait>" else f"the gait '{gait.gait}'"  # its file
        emit(f"{who} was designed on another version of the {gait.robot} URDF", kind="warning")
    return robot


@contextlib.contextmanager
def _named(kind):
    """Errors of the lower layers about a field of the option class ``kind`` (``"target:
    ..."``) named as that class's field (``"StabilizeOptions.target: ..."``)."""
    names = {f.name for f in fields(kind)}
    try:
        yield
    except OptionsError as exc:
        msg = str(exc)
        if exc.field in names and msg.startswith(f"{exc.field}:"):
            raise OptionsError(exc.field, f"{kind.__name__}.{msg}") from None
        raise


def _output(path, where, inputs):
    """``path`` (a file to write, or None) checked before any work."""
    if path is None:
        return None
    return check_output(path, where, [p for p in inputs if p is not None])


def _existing_folder(path, where, inputs):
    """``path`` (a folder that must exist, to write pictures in, or None) checked before any
    work."""
    if path is None:
        return None
    if not Path(path).is_dir():
        raise OptionsError(where.rpartition(".")[2], f"{where}: folder {path} does not exist")
    return check_folder(path, where, [p for p in inputs if p is not None])


# ------------------------------------------------------------------------------ optimize
def _cycle(gait):
    """``(preset name, cycle or None)`` of :func:`optimize`'s ``gait``."""
    from ..hybrid import GAITS, GaitCycle  # CasADi and Pinocchio: only once a gait is optimized
    from ..io.cycles import cycle_from  # the same (it imports the hybrid layer)

    if isinstance(gait, GaitCycle):
        return gait.name, gait
    if isinstance(gait, str) and gait in GAITS:
        return gait, None
    if isinstance(gait, (str, os.PathLike)):
        text = os.fspath(gait)
        if text == "stand" or text.endswith((".json", ".npz")) or Path(text).is_file():
            cycle = cycle_from(text)
            return cycle.name, cycle
        raise QuadhzdError(f"gait: {text!r} is not a built-in gait ({', '.join(GAITS)}), a cycle "
                           "JSON file or a .npz gait file")
    raise QuadhzdError(f"gait: expected a gait name, a GaitCycle or a cycle file, got "
                       f"{type(gait).__name__}")


def _opt_events(emit):
    """The optimizer's events (:mod:`quadhzd.opt.callbacks`) as Progress (None: no callback)."""
    if not emit.active:
        return None
    from ..opt.callbacks import Iteration, Note, StageDone  # CasADi: only once a gait is optimized

    def forward(event):
        if isinstance(event, Iteration):
            emit(f"  {event.stage:<11} iter {event.iteration:4d}  objective {event.objective:11.5e}"
                 f"  violation {event.violation:9.2e}  {event.elapsed:7.1f} s", None, "iteration", event)
        elif isinstance(event, Note):
            emit(event.text, None, "message", event)
        elif isinstance(event, StageDone):
            st = event.stats
            emit(f"{event.stage}: {st.status}, {st.iterations} iterations, {st.wall_time:.1f} s",
                 None, "message", event)
    return forward


def optimize(gait: str | GaitCycle | os.PathLike = "trot", robot: RobotLike = None, *,
             options: ProblemOptions | Mapping | None = None,
             solver: SolverOptions | Mapping | None = None, warm: GaitLike | None = None,
             callbacks: Callbacks = None) -> OptimizeResult:
    """Design a periodic HZD gait: the collocation NLP from the built-in seed (or from ``warm``,
    a solved gait of the same robot and cycle).

    ``gait``: a preset name (walk, amble, trot, pace, bound, gallop, pronk), a
    :class:`~quadhzd.hybrid.GaitCycle` or a cycle JSON file; ``robot`` default the Vision 60;
    ``options``: :class:`~quadhzd.opt.ProblemOptions` (what is solved), ``solver``:
    :class:`~quadhzd.opt.SolverOptions` (how).  Nothing is written: ``result.save(path)``."""
    # Pinocchio and CasADi (the robot, the optimizer): only once a gait is optimized
    from ..model.robot import Robot, load_robot
    from ..opt import ProblemOptions, SolverOptions  # the same
    from ..opt import optimize as solve  # the same

    emit = Emitter("optimize", callbacks)
    options = coerce(ProblemOptions, options, "options")
    solver = coerce(SolverOptions, solver, "solver")
    name, cycle = _cycle(gait)
    warm_gait, hint = None, None
    if warm is not None:
        warm_gait, _, hint = _gait(warm, "warm")
    rob: Robot
    if robot is None and warm_gait is not None:
        rob = _robot(None, warm_gait, hint, emit)
    elif robot is None:
        rob = load_robot()
    elif isinstance(robot, (str, os.PathLike)):
        rob = load_robot(robot)
    elif isinstance(robot, Robot):
        rob = robot
    else:
        raise QuadhzdError(f"robot: expected a robot (load_robot), a built-in name or a URDF "
                           f"path, got {type(robot).__name__}")
    if warm_gait is not None:
        _robot(rob, warm_gait, None, emit)
        from ..hybrid import builtin_cycle  # CasADi and Pinocchio (as above)

        want = cycle if cycle is not None else builtin_cycle(name)
        domains = [d.name for d in warm_gait.cycle.domains]
        if warm_gait.gait != want.name or domains != [d.name for d in want.domains]:
            raise QuadhzdError(f"warm: a {warm_gait.gait} gait with domains {domains}; expected "
                               f"{want.name} with {[d.name for d in want.domains]}")
    emit.start(f"{rob.name} {name}: optimizing")
    res = solve(rob, name, options, solver, callbacks=_opt_events(emit), cycle=cycle,
                warm=warm_gait)
    out = OptimizeResult(gait=res.gait, success=bool(res.success), status=res.status,
                         iterations=int(sum(s.iterations for s in res.stats)),
                         wall_time=float(sum(s.wall_time for s in res.stats)),
                         cost=float(res.stats[-1].cost), worst=tuple(res.worst or ()),
                         stats=tuple(res.stats), robot=rob)
    emit.done(f"{rob.name} {name}: {'success' if out.success else 'FAILED'} ({out.status})")
    return out


# ------------------------------------------------------------------------------ analyze
def analyze(gait: GaitLike, robot: RobotLike = None, *, options: AnalyzeOptions | Mapping | None = None,
            callbacks: Callbacks = None) -> AnalyzeResult:
    """Fixed point and spectrum of the reduced half-cycle Poincare map of ``gait``'s closed
    loop under ``options.law`` (default: the law it is certified for, else io); with
    ``options.measure`` also the contraction measured in MuJoCo (``result.measured``)."""
    from ..stability import gait_stability as gs  # the stability layer (CasADi, cvxpy)

    opts = coerce(AnalyzeOptions, options, "options")
    emit = Emitter("analyze", callbacks)
    if opts.measure is not None:
        from ..playback.validate import require_mujoco  # MuJoCo: only when asked

        require_mujoco("AnalyzeOptions.measure")  # before the work
    g, _, hint = _gait(gait)
    robot = _robot(robot, g, hint, emit)
    emit.start(f"{g.robot} {g.gait}: analyzing")
    with _named(AnalyzeOptions):
        an = gs.analyze(g, law=opts.law, epsilon=opts.epsilon, liftoff=opts.liftoff, fd=opts.fd,
                        tol=opts.tol, max_newton=opts.max_newton, log=emit.log, robot=robot,
                        nominal=opts.nominal)
    measured = None
    if opts.measure is not None:
        from ..playback import measure  # MuJoCo

        measured = measure.measure_contraction(g, robot, an.law, push=opts.measure_push)
    eig = np.asarray(an.eig)[np.argsort(-np.abs(an.eig))]
    io = an.law == "io"
    out = AnalyzeResult(law=an.law, controller=an.controller,
                        epsilon=float(an.model.eps) if io else None,
                        liftoff=an.model.liftoff if io else None, rho=float(an.rho),
                        eigenvalues=eig, x_star=np.asarray(an.x_star), converged=bool(an.converged),
                        residual=float(an.residual_after), newton_iterations=int(an.newton_iterations),
                        period=float(np.sum(an.event_times)),
                        rho_fd=None if an.rho_fd is None else float(an.rho_fd),
                        fd_rel_error=None if an.fd_rel_error is None else float(an.fd_rel_error),
                        measured=measured, gait=g, robot=robot, analysis=an)
    emit.done(f"{g.robot} {g.gait}: spectral radius {out.rho:.5f}")
    return out


# ------------------------------------------------------------------------------ stabilize
def stabilize(gait: GaitLike, robot: RobotLike = None, *, options: StabilizeOptions | Mapping | None = None,
              callbacks: Callbacks = None) -> StabilizeResult:
    """A controller that makes ``gait`` stable: spectral radius below ``options.target`` and
    convergence of the nonlinear closed loop from pushes (io law: the gain scan, then the BMI
    when the gain alone misses the target; see :func:`quadhzd.stability.gait_stability.stabilize`).
    Returns the stabilized gait in the result; writes ``options.output`` only when given (and
    the check runs' pictures into ``options.plot_dir``)."""
    from ..stability import gait_stability as gs  # the stability layer (CasADi, cvxpy)

    opts = coerce(StabilizeOptions, options, "options")
    emit = Emitter("stabilize", callbacks)
    g, src, hint = _gait(gait)
    output = _output(opts.output, "StabilizeOptions.output", [src])
    failed = _output(opts.save_failed, "StabilizeOptions.save_failed", [src])
    plot_dir = _existing_folder(opts.plot_dir, "StabilizeOptions.plot_dir", [src])
    physics = None
    if opts.validate != "none":
        from ..playback.validate import physics_for, require_mujoco  # MuJoCo: only when asked

        require_mujoco("StabilizeOptions.validate")
        physics = physics_for(opts.validate, opts.validate_seconds)
    robot = _robot(robot, g, hint, emit)
    emit.start(f"{g.robot} {g.gait}: stabilizing ({opts.law} law, target {opts.target:g})")
    with _named(StabilizeOptions):
        rep = gs.stabilize(g, target=opts.target, max_iter=opts.max_iter, epsilon=opts.epsilon,
                           epsilons=opts.epsilons, output=output,
                           record=opts.record or plot_dir is not None,
                           liftoff=opts.liftoff, structure=opts.structure, log=emit.log,
                           check_steps=opts.check_steps, check_pushes=opts.check_pushes,
                           region=opts.region, region_directions=opts.region_directions,
                           save=output is not None, save_failed=failed, robot=robot,
                           workers=opts.workers, physics=physics, allow_worse=opts.allow_worse,
                           law=opts.law, robust=opts.robust or None, robust_iter=opts.robust_iter)
    plots = ()
    if plot_dir is not None and rep.checks:
        from ..viz.plots import convergence_plots  # matplotlib: only when pictures are asked

        plots = tuple(convergence_plots(g, rep.checks, plot_dir, opts.check_steps))
    eps = rep.epsilon if opts.law == "io" and np.isfinite(rep.epsilon) else None
    out = StabilizeResult(
        status=rep.status, ok=bool(rep.ok), gait=rep.gait if rep.ok else None, law=opts.law,
        epsilon=None if eps is None else float(eps), target=opts.target,
        rho_before=float(rep.rho_before), rho_after=float(rep.rho_after),
        iterations=int(rep.iterations),
        eigenvalues=None if rep.eig_after is None else
        np.asarray(rep.eig_after)[np.argsort(-np.abs(rep.eig_after))],
        checks=tuple(r.as_dict() for r in rep.checks),
        region=float(rep.region["estimate"]) if rep.region else None,
        physics=None if rep.physics is None else rep.physics.as_dict(),
        output=rep.output, saved_failed=failed if not rep.ok and rep.gait is not None else None,
        plots=plots, robust=dict(rep.robust) if rep.robust else None, report=rep, robot=robot)
    emit.done(f"{g.robot} {g.gait}: {out.status}, spectral radius {out.rho_after:.4f}")
    return out


# ------------------------------------------------------------------------------ simulate
def simulate(gait: GaitLike, robot: RobotLike = None, *, options: SimulateOptions | Mapping | None = None,
             callbacks: Callbacks = None) -> SimulateResult:
    """A run of ``gait``'s controller (default: the law it is certified for, else io) in the
    hybrid simulator, from its fixed point pushed by ``options.perturb``."""
    from ..stability.gait_stability import run_gait  # the stability layer (fixed points)

    opts = coerce(SimulateOptions, options, "options")
    emit = Emitter("simulate", callbacks)
    g, _, hint = _gait(gait)
    robot = _robot(robot, g, hint, emit)
    controller = opts.controller or (g.law if g.law in ("io", "vc", "vc+ff") else "io")
    emit.start(f"{g.robot} {g.gait}: simulating {opts.steps} half cycles under {controller}")
    with _named(SimulateOptions):
        try:
            run = run_gait(robot, g, steps=opts.steps, perturb=opts.perturb, controller=controller,
                           seed=opts.seed, switching=opts.switching, epsilon=opts.epsilon,
                           nominal=opts.nominal)
        except QuadhzdError:
            raise
        except ValueError as exc:  # the controller cannot be built for this gait
            raise QuadhzdError(str(exc)) from None
    for note in run.notes:  # what the run did instead of what was asked (result.notes too)
        emit(note)
    tr = run.trajectory
    out = SimulateResult(controller=controller, outputs=run.controller, epsilon=run.epsilon,
                         ok=bool(tr.ok),
                         status=tr.status, reason=tr.reason, half_cycles=run.half_cycles,
                         steps=run.steps, start=run.start, perturb=run.perturb, seed=run.seed,
                         errors=np.asarray(run.errors, float),
                         duration=float(tr.t[-1] - tr.t[0]) if len(tr.t) else 0.0,
                         notes=tuple(run.notes), trajectory=tr, run=run, gait=g, robot=robot)
    emit.done(f"{g.robot} {g.gait}: {out.status}, {out.half_cycles} half cycles")
    return out


# ------------------------------------------------------------------------------ playback
def playback(gait: GaitLike, robot: RobotLike = None, *, options: PlaybackOptions | Mapping | None = None,
             callbacks: Callbacks = None) -> PlaybackResult:
    """``gait``'s controller (default: the law it is certified for, else pd) in MuJoCo (the
    ``mujoco`` extra); writes ``options.csv`` / ``png`` only when given."""
    from ..playback import playback as play  # MuJoCo

    opts = coerce(PlaybackOptions, options, "options")
    emit = Emitter("playback", callbacks)
    g, src, hint = _gait(gait)
    csv = _output(opts.csv, "PlaybackOptions.csv", [src])
    png = _output(opts.png, "PlaybackOptions.png", [src])
    check_distinct([("PlaybackOptions.png", png), ("PlaybackOptions.csv", csv)])
    robot = _robot(robot, g, hint, emit)
    controller = opts.controller or g.law or "pd"
    emit.start(f"{g.robot} {g.gait}: {opts.seconds:g} s in MuJoCo under {controller}")
    with _named(PlaybackOptions):
        res = play(g, robot, seconds=opts.seconds, kp=opts.kp, kd=opts.kd, log_csv=csv,
                   plot_png=png, feedforward=opts.feedforward, mu=opts.mu, controller=controller,
                   switching=opts.switching, rate=opts.rate, io_model=opts.io_model,
                   engine=opts.engine)
    out = PlaybackResult(survived=bool(res.survived), controller=res.controller,
                         switching=res.switching, seconds=float(res.seconds), t_end=float(res.t_end),
                         fall_reason=res.fall_reason, mean_speed=float(res.mean_speed),
                         designed_speed=float(res.designed_speed),
                         lateral_drift_per_m=float(res.lateral_drift_per_m),
                         yaw_drift_per_m=float(res.yaw_drift_per_m),
                         max_abs_torque=float(res.max_abs_torque_all),
                         tracking_rms=float(res.tracking_rms),
                         files=tuple(p for p in (csv, png) if p is not None), run=res, gait=g,
                         robot=robot)
    emit.done(f"{g.robot} {g.gait}: " + ("survived" if out.survived else f"fell at {out.t_end:.2f} s"))
    return out


# ------------------------------------------------------------------------------ robustness
def robustness(gait: GaitLike, robot: RobotLike = None, *, options: RobustnessOptions | Mapping | None = None,
               callbacks: Callbacks = None) -> RobustnessResult:
    """The fixed suite of disturbances in MuJoCo (pushes, ground steps, payload, friction,
    mass mismatch, sensor noise), or with ``options.margins`` the largest disturbance of each
    family survived; writes a CSV and a picture into ``options.output`` only when given."""
    # the playback package (CasADi, Pinocchio, SciPy; MuJoCo in its runs): only when asked
    from ..playback.margins import check_families, find_margins, parse_scenarios, write_margins_csv
    from ..playback.robustness import CONTROLLERS, run_suite, select_scenarios  # the same

    opts = coerce(RobustnessOptions, options, "options")
    emit = Emitter("robustness", callbacks)
    g, src, hint = _gait(gait)
    controllers = opts.controllers or ((g.law,) if g.law else CONTROLLERS)
    kind = "margins" if opts.margins else "suite"
    stem = src.with_suffix("").name if src is not None else g.gait
    names = ([f"{stem}_margins.csv", f"{stem}_margins.png"] if opts.margins
             else [f"{stem}_robustness.csv", f"{stem}_robustness.png"])
    folder = None
    if opts.output is not None:
        folder = check_folder(opts.output, "RobustnessOptions.output",
                              [p for p in [src] if p is not None], names)
    robot = _robot(robot, g, hint, emit)
    emit.start(f"{g.robot} {g.gait}: {kind} under {', '.join(controllers)}")
    where = "RobustnessOptions.scenarios"
    with _named(RobustnessOptions):
        if opts.margins:
            families = None if opts.scenarios is None else check_families(opts.scenarios, option=where)
            res = find_margins(src if src is not None else g, robot, controllers=controllers,
                               families=families, seconds=opts.seconds, workers=opts.workers,
                               progress=emit.log)
        else:
            scenarios = (None if opts.scenarios is None else
                         parse_scenarios(opts.scenarios, g, opts.seconds, option=where))
            total = len(select_scenarios(scenarios)) * len(controllers)
            done = [0]

            def progress(line):
                done[0] += 1
                emit(line, min(done[0] / total, 1.0))
            res = run_suite(g, robot, controllers=controllers, scenarios=scenarios,
                            seconds=opts.seconds, workers=opts.workers,
                            progress=progress if emit.active else None)
    files = ()
    if folder is not None:
        folder.mkdir(exist_ok=True)
        paths = [folder / n for n in names]
        if opts.margins:
            from ..playback.margins import plot_margins  # the playback package (as above)

            write_margins_csv([res], paths[0])
            plot_margins([res], paths[1])
        else:
            res.write_csv(paths[0])
            res.plot(paths[1])
        files = tuple(paths)
    out = RobustnessResult(kind=kind, seconds=float(opts.seconds), controllers=tuple(res.controllers),
                           rows=tuple(res.rows), margins=tuple(getattr(res, "margins", ())),
                           files=files, result=res, gait=g, robot=robot)
    emit.done(f"{g.robot} {g.gait}: {len(out.rows)} runs")
    return out


# ------------------------------------------------------------------------------ plot
def plot(gait: GaitLike, robot: RobotLike = None, *, options: PlotOptions | Mapping | None = None,
         callbacks: Callbacks = None) -> PlotResult:
    """Figures of ``gait`` (:mod:`quadhzd.viz.plots`): ``options.kind`` "all" (every figure of
    ``quadhzd plot``), "phase" (one phase portrait per actuated joint) or one of joints,
    torques, contact_forces, footfall, body.  ``robot`` is not needed (the figures come from
    the gait's arrays) and is ignored.  Saves into ``options.output`` only when given."""
    from ..viz import plots  # matplotlib: only when a picture is drawn

    opts = coerce(PlotOptions, options, "options")
    emit = Emitter("plot", callbacks)
    g, src, _ = _gait(gait)
    folder = None
    if opts.output is not None:
        folder = check_folder(opts.output, "PlotOptions.output", [p for p in [src] if p is not None])
    emit.start(f"{g.robot} {g.gait}: drawing {opts.kind}")
    if opts.kind == "all":
        figs = plots.all_figures(g, None, opts.n_half)
    elif opts.kind == "phase":
        figs = plots.phase_portraits(g, opts.n_half)
    else:
        figs = {opts.kind: gait_figure(g, opts.kind, opts.n_half)}
    paths = []
    if folder is not None:
        paths = plots.save_all(g, folder, opts.format, n_half=opts.n_half, dpi=opts.dpi,
                               figures=figs)
        for k, path in enumerate(paths):
            emit(f"wrote {path}", (k + 1) / len(paths))
    out = PlotResult(figures=MappingProxyType(dict(figs)), paths=tuple(paths))
    emit.done(f"{g.robot} {g.gait}: {len(figs)} figure(s)")
    return out


__all__ = ["optimize", "analyze", "stabilize", "simulate", "playback", "robustness", "plot"]

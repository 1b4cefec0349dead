"""Verification, the last stage of :func:`~quadhzd.stability.gait_stability.stabilize`: the
controller as it would be written runs in the closed loop, from pushes, and must converge.

- :func:`run_stored`: one run of a gait's stored controller (the law it records) in
  :func:`quadhzd.sim.simulate` from its fixed point pushed (:func:`quadhzd.sim.runs.push_state`),
  a :class:`Run`; :func:`converged` is the rule a run must meet.
- :class:`ClosedLoopRuns`: such runs submitted to a :class:`concurrent.futures.Executor`: by
  default here (``workers=1``) or in a process pool of ``workers`` processes that keeps the
  caller's robot (forked) or loads it once per process; any executor a caller passes
  (``executor=``: a thread pool, a process pool, one that runs each task at once), with the
  same results.
- :func:`check_runs`: the check runs of :func:`~quadhzd.stability.gait_stability.stabilize`
  and, when they converge, :func:`region_estimate` (the largest push that still converges, per
  seeded direction).
- :func:`certified` (entries in the controller's certificate), ``_record_checks`` (the verdict
  of the checks there), ``_validate`` (the physics check against the input) and ``_finish``
  (that check, then the file), the last steps of both stabilize paths.
- :func:`run_gait`: ``quadhzd simulate FILE`` (the runner of :mod:`quadhzd.sim.runs` from the
  fixed point :func:`~quadhzd.stability.analysis.find_fixed_point` finds).
"""

from __future__ import annotations

import itertools
import multiprocessing as mp
import os
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import OptionsError, QuadhzdError
from ..model.robot import load_robot, robot_ref
from ..sim import runs as sim_runs
from ..sim.pools import shutdown_pool
from ..sim.runs import OUTPUT_LAWS, gait_controller, push_state, section_errors
from ..sim.simulate import SAMPLE_DT, simulate
from .analysis import find_fixed_point
from .poincare import _keep, normalize_state

__all__ = [
    "ClosedLoopRuns",
    "Run",
    "certified",
    "check_runs",
    "converged",
    "default_workers",
    "region_estimate",
    "run_gait",
    "run_stored",
    "stored_law_controller",
]


@dataclass
class Run:
    """One closed-loop run of the stored controller in :mod:`quadhzd.sim.simulate` from a push."""

    push: float
    seed: int
    status: str
    reason: str
    errors: list  # reduced distance to x* at each section crossing (first: the initial one)
    converged: bool
    q: np.ndarray | None = None
    dq: np.ndarray | None = None

    def as_dict(self):
        return {"push": self.push, "seed": self.seed, "status": self.status,
                "reason": self.reason, "half_cycles": len(self.errors) - 1,
                "errors": [float(e) for e in self.errors], "converged": self.converged}


def converged(errors, steps):
    """The convergence rule of the nonlinear checks: all ``steps`` half cycles done, and the
    last error either at the integration floor (at most 1e-4 of the first) or at most a quarter
    of the first and below every error of the first half of the run (still falling)."""
    e = np.asarray(errors, float)
    if e.size != steps + 1 or not np.all(np.isfinite(e)):
        return False
    if e[-1] <= 1e-4 * e[0]:
        return True
    return bool(e[-1] <= 0.25 * e[0] and e[-1] < np.min(e[: e.size // 2 + 1]))


def stored_law_controller(robot, gait):
    """``(cycle, controller, switching)`` of the law ``gait`` records: a PD law on the outputs
    (``vc``, ``vc+ff``) with playback's contact switching, else the stored IO controller with
    the hybrid model's state guards."""
    law = getattr(gait, "law", None)
    if law in OUTPUT_LAWS:
        cycle, ctl = gait_controller(robot, gait, law)
        return cycle, ctl, "contact"
    cycle, ctl = gait_controller(robot, gait)
    return cycle, ctl, "state"


def run_stored(gait, x_star, push, seed=0, steps=20, robot=None, early_stop=None, record=False):
    """Run ``gait``'s stored controller (:func:`stored_law_controller`: the law it records) in
    :func:`quadhzd.sim.simulate` for ``steps`` half cycles from ``x_star`` pushed by ``push``
    (:func:`quadhzd.sim.runs.push_state`); returns a
    :class:`Run`.  ``early_stop``: stop (as converged) once the error is below ``early_stop``
    times the initial one, after at least 10 half cycles (used by the region estimate, whose
    runs are long)."""
    robot = robot or load_robot(gait.robot)
    cycle, ctl, switching = stored_law_controller(robot, gait)
    x = push_state(robot, cycle, np.asarray(x_star, float), push, seed)
    errors = [float(np.linalg.norm((normalize_state(x) - x_star)[_keep(robot.nq)]))]
    status, reason, qs, dqs = "completed", "", [], []
    done = 0
    while done < steps:
        # with early_stop: the first 10 half cycles, then one at a time (a run stops at the
        # first half cycle below the threshold)
        n = steps - done if early_stop is None else min(10 if done == 0 else 1, steps - done)
        tr = simulate(robot, cycle, ctl, x, steps=n, switching=switching,
                      sample_dt=SAMPLE_DT if record else None)
        if record and len(tr.t):
            ph_x = tr.physical().x
            if done % 2:  # odd start: the chunk's labels are mirrored with respect to the gait's
                ph_x = robot.mirror.x(ph_x)
            qs.append(ph_x[:, :robot.nq]), dqs.append(ph_x[:, robot.nq:])
        errors += [float(e) for e in section_errors(tr, x_star, n)[1:]]
        done += n
        if not tr.ok:
            status, reason = tr.status, tr.reason
            break
        x = tr.x_final
        if early_stop is not None and errors[-1] < early_stop * errors[0] and done >= 10:
            return Run(push, seed, "completed", f"converged to {early_stop:g} of the initial "
                       f"error after {done} half cycles", errors, True)
    run = Run(push, seed, status, reason, errors, status == "completed" and converged(errors, steps))
    if record:
        run.q = np.concatenate(qs) if qs else np.zeros((0, robot.nq))
        run.dq = np.concatenate(dqs) if dqs else np.zeros((0, robot.nq))
    return run


def _positive_int(value, option):
    """``value`` as an int >= 1, else an OptionsError naming ``option``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise OptionsError(option, f"{option}: expected an integer >= 1, got {value!r}")
    return int(value)


class ClosedLoopRuns:
    """Runs of ``gait``'s stored controller from pushes of ``x_star`` (:func:`run_stored`),
    submitted to an executor, with the same results wherever they run.

    ``executor`` (any :class:`concurrent.futures.Executor`, or an object with its ``submit``):
    a caller's thread pool, process pool or one that runs each task at once; it stays the
    caller's (not shut down here).  Each
    run needs a robot of its own while it runs: one in the caller's thread or in a worker
    process forked after this object was made uses this object's robot, any other thread or
    process loads the robot from its URDF, feet and standing height once (:func:`_worker_robot`,
    which checks the URDF's hash).  Without one, the runs are done here (``workers=1``) or in a
    process pool of ``workers`` processes made and ended here: on Linux forked (they use this
    process's robot object itself), elsewhere spawned (they load the robot).  The gait goes to
    worker processes pickled.

    ``submit(push, seed, steps, early_stop, record)`` returns a
    :class:`concurrent.futures.Future` of the :class:`Run`.  Use it as a context manager: on
    the way out it waits for the runs, or (through an exception) cancels those not started and
    ends its own pool's workers."""

    def __init__(self, gait, x_star, robot=None, workers=1, executor: Executor | None = None):
        self.workers, self._pool = _positive_int(workers, "workers"), None
        if executor is not None and not callable(getattr(executor, "submit", None)):
            raise OptionsError("executor", "executor: expected a concurrent.futures.Executor or "
                                           f"None, got {executor!r}")
        self.gait, self.x_star = gait, np.asarray(x_star, float)
        self.robot = robot or load_robot(gait.robot)
        self._executor = executor
        self._futures: list[Future] = []  # submitted to the caller's executor
        if executor is not None or self.workers > 1:
            rb = self.robot
            self._key = f"{os.getpid()}.{next(_KEYS)}"  # never reused (a caller's pool lives on)
            # what a forked worker or this thread finds (overwritten, never stale)
            _WORKER_ROBOTS[self._key] = (rb, os.getpid(), threading.get_ident())
            self._spec = (robot_ref(rb), rb.foot_frame_names, rb.standing_height, rb.urdf_sha256)
        if executor is None and self.workers > 1:
            self._pool = ProcessPoolExecutor(self.workers, mp_context=_worker_context(mp))

    def submit(self, push, seed=0, steps=20, early_stop=None, record=False):
        runner = self._pool if self._pool is not None else self._executor
        if runner is not None:
            fut = runner.submit(_worker_run, self.gait, self._key, self._spec, self.x_star,
                                push, seed, steps, early_stop, record)
            if self._executor is not None:
                self._futures.append(fut)
            return fut
        fut = Future()
        try:
            fut.set_result(run_stored(self.gait, self.x_star, push, seed=seed, steps=steps,
                                      robot=self.robot, early_stop=early_stop, record=record))
        except Exception as exc:  # as a worker's would be: raised by result()
            fut.set_exception(exc)
        return fut

    def close(self, abort=False):
        """End the runs: wait for them, or (``abort``: an exception is on its way, e.g. SIGTERM)
        cancel those not started and end this object's own worker processes now (a caller's
        executor is left to its caller: its running tasks finish there, unwaited for)."""
        if self._pool is not None:
            pool, self._pool = self._pool, None
            try:
                shutdown_pool(pool, abort=abort)
            finally:
                _WORKER_ROBOTS.pop(self._key, None)
        elif self._executor is not None:
            futures, self._futures, self._executor = self._futures, [], None
            try:
                if abort:  # the runs not started go; the running ones end in the caller's pool
                    for fut in futures:
                        fut.cancel()
                else:
                    wait(futures)
            finally:
                _WORKER_ROBOTS.pop(self._key, None)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        self.close(abort=exc_type is not None)


_WORKER_ROBOTS: dict = {}  # ClosedLoopRuns key -> (robot, pid, thread id) of its caller
_KEYS = itertools.count()
_THREAD_ROBOT = threading.local()  # .robot: (spec, robot) last loaded in this thread


def _worker_context(mp):
    """Forked workers on Linux: a spawned worker imports the caller's main module again, which
    re-runs a script without an ``if __name__ == "__main__"`` guard (and fails).  The workers
    only simulate (numpy, scipy, Pinocchio: OpenBLAS re-creates its threads after a fork; no
    OpenMP or CasADi thread pool is used there).  Elsewhere (macOS, where forking a process
    with system frameworks loaded is unsafe, and Windows) spawned: a script that calls
    :func:`stabilize` there needs the guard."""
    return mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")


def _worker_robot(key, spec):
    """The robot of a run of :class:`ClosedLoopRuns` ``key``: the caller's object in the
    caller's thread and in a process forked from it (its own copy), else (another thread, whose
    runs would share the robot's Pinocchio data with the caller's, or a spawned process) loaded
    from ``spec`` (its reference, feet, height and URDF hash) once per thread."""
    own = _WORKER_ROBOTS.get(key)
    if own is not None and (own[1] != os.getpid() or own[2] == threading.get_ident()):
        return own[0]
    held = getattr(_THREAD_ROBOT, "robot", None)
    if held is None or held[0] != spec:
        ref, feet, height, sha = spec
        rb = load_robot(ref, feet=feet, height=height)
        if rb.urdf_sha256 != sha:
            raise QuadhzdError(f"worker process: the robot loaded from {ref} is not the caller's "
                               "(its URDF differs); run with workers=1")
        held = _THREAD_ROBOT.robot = (spec, rb)
    return held[1]


def _worker_run(gait, key, spec, x_star, push, seed, steps, early_stop, record):
    """One :func:`run_stored` in a worker (process or thread) of :class:`ClosedLoopRuns`."""
    return run_stored(gait, x_star, push, seed=seed, steps=steps, robot=_worker_robot(key, spec),
                      early_stop=early_stop, record=record)


def default_workers(tasks):
    """Processes for ``tasks`` independent runs: one per core this process may use, at most
    ``tasks``; 1 in a daemonic process (a pool's worker, which may not have children)."""
    if mp.current_process().daemon:
        return 1
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, min(int(tasks), cores or 1))


REGION_SEARCHES = ("bisect", "sweep")


def region_estimate(gait, x_star, directions=3, sizes=(0.01, 0.02, 0.04, 0.08, 0.16, 0.32), steps=50,
                    robot=None, log=None, workers=1, runs: ClosedLoopRuns | None = None,
                    executor: Executor | None = None, search="bisect"):
    """The largest push (relative size, :func:`quadhzd.sim.runs.push_state`) from which ``steps``
    half cycles converge, for each of ``directions`` seeded random directions (a run stops
    early, as converged, at 1 % of its initial error).  Returns ``{"sizes_tried",
    "per_direction", "estimate" (the smallest over the directions), "steps", "directions",
    "search", "runs" (per direction the ``[size, converged]`` of each run, in the order run),
    "rule"}``.

    ``search``: how the sizes of a direction are run.  ``"sweep"`` in increasing order until one
    fails (every size up to the result is run).  ``"bisect"`` (default) by bisection over the
    sorted sizes: the size halfway between the largest known to converge and the smallest known
    not to (the larger of two middle ones), until they are neighbours; the same result as the
    sweep when convergence along a direction has one threshold (every size below one that
    converges converges, every size above one that fails fails), in at most 3 runs instead of
    up to 6 for the 6 default sizes, and the runs it saves are the slow ones (a converging run
    lasts until 1 % of its error, at least 10 half cycles; the failing runs of the shipped gaits
    end in their first half cycle): 8 % first, then 32 % or 2 %.

    The directions are independent: with ``workers > 1`` they run side by side in worker
    processes, with ``executor`` (any :class:`concurrent.futures.Executor`) wherever it runs
    them, with ``runs`` (a :class:`ClosedLoopRuns` of this gait and ``x_star``) where it does;
    each still runs its sizes in its own order, so the result is the same."""
    say = log or (lambda _m: None)
    if search not in REGION_SEARCHES:
        raise OptionsError("region_search", f"region_search: expected one of "
                                            f"{', '.join(REGION_SEARCHES)}, got {search!r}")
    sizes = list(sizes)
    if search == "bisect" and sorted(sizes) != sizes:
        raise OptionsError("sizes", f"sizes: a bisection needs increasing push sizes, got {sizes}")
    directions = _positive_int(directions, "directions")
    # per direction: the index of the largest size known to converge (-1: none) and of the
    # smallest known not to (len(sizes): none); done when they are neighbours
    lo, hi = [-1] * directions, [len(sizes)] * directions
    tried: list[list] = [[] for _ in range(directions)]

    def next_size(d):
        if hi[d] - lo[d] <= 1:
            return None
        # bisection rounds up: of two middle sizes the larger (a larger push more often fails,
        # and most failing runs end in their first half cycle while a converging one lasts
        # until 1 % of its error)
        return lo[d] + 1 if search == "sweep" else (lo[d] + hi[d] + 1) // 2

    own = runs is None
    runs = runs or ClosedLoopRuns(gait, x_star, robot, min(_positive_int(workers, "workers"), directions),
                                  executor=executor)
    try:
        pending = {}

        def submit(d):
            k = next_size(d)
            if k is not None:
                fut = runs.submit(sizes[k], seed=100 + d, steps=steps, early_stop=0.01)
                pending[fut] = (d, k)

        for d in range(directions):
            submit(d)
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in sorted(done, key=lambda f: pending[f]):
                d, k = pending.pop(fut)
                r = fut.result()
                say(f"[region] direction {d}: push {100 * sizes[k]:g} % -> "
                    f"{'converged' if r.converged else r.status + ' ' + r.reason}"
                    f" ({len(r.errors) - 1} half cycles)")
                tried[d].append([sizes[k], bool(r.converged)])
                if r.converged:
                    lo[d] = k
                else:
                    hi[d] = k
                submit(d)
    except BaseException:
        if own:
            runs.close(abort=True)
        raise
    if own:
        runs.close()
    best = [sizes[k] if k >= 0 else 0.0 for k in lo]
    how = ("sizes in increasing order until one fails" if search == "sweep" else
           "sizes by bisection per direction (taken to have one threshold: a size between two "
           "that converge, or above one that fails, is not run)")
    return {"sizes_tried": sizes, "per_direction": best, "estimate": float(min(best)),
            "steps": steps, "directions": directions, "search": search, "runs": tried,
            "rule": f"largest push converging over {steps} half cycles (stopped early at 1 % of "
                    f"the initial error), {how}; 0 means below the smallest size tried"}


def check_runs(out, x_star, robot, rep, *, check_pushes, check_steps, region,
               region_directions, workers, record, rho, say, law=None, executor=None,
               region_search="bisect"):
    """Steps 4 and 5 of :func:`stabilize` on the file as written (``out``, its recorded law):
    the check runs from ``check_pushes`` into ``rep.checks`` and, if they all converge and
    ``region``, the region estimate into ``rep.region`` (its sizes searched by
    ``region_search``, :func:`region_estimate`), side by side (:class:`ClosedLoopRuns`:
    in ``executor``, a :class:`concurrent.futures.Executor`, when given, else in ``workers``
    processes, by default one per usable core and at most one per run).  Returns ``workers``
    (as chosen: with an executor, the number the report shows and the physics check gets)."""
    n_runs = max(len(check_pushes), region_directions if region else 1)
    workers = default_workers(n_runs) if workers is None else min(workers, n_runs)
    tag = f"{law}, " if law else ""
    with ClosedLoopRuns(out, x_star, robot, workers, executor=executor) as runs:
        t = time.perf_counter()
        futures = [runs.submit(push, seed=0, steps=check_steps, record=record)
                   for push in check_pushes]
        for push, fut in zip(check_pushes, futures):
            run = fut.result()
            rep.checks.append(run)
            e = run.errors
            say(f"[check] {tag}push {100 * push:g} %: {run.status} {run.reason}; error at the "
                f"section {e[0]:.3e} -> {e[-1]:.3e} after {len(e) - 1} half cycles: "
                f"{'converged' if run.converged else 'NOT converged'}")
        rep.times["check"] = time.perf_counter() - t
        if not all(r.converged for r in rep.checks):
            say(f"FAILED: spectral radius {rho:.5f}, but the {tag[:-2] or 'nonlinear'} closed "
                "loop did not converge from every push; no stable gait written")
        elif region:
            t = time.perf_counter()
            rep.region = region_estimate(out, x_star, directions=region_directions, log=say,
                                         runs=runs, search=region_search)
            rep.times["region"] = time.perf_counter() - t
            say(f"region of attraction: pushes up to {100 * rep.region['estimate']:g} % converge "
                f"over {rep.region['steps']} half cycles in all {region_directions} directions "
                f"(per direction {[f'{100 * v:g} %' for v in rep.region['per_direction']]})")
    return workers


def certified(gait, **entries):
    """``gait`` with ``entries`` added to its controller's certificate (a new gait: its parts are
    frozen; the entries go after those it has, a key it has keeps its place)."""
    c = gait.controller
    return replace(gait, controller=replace(c, certificate={**(c.certificate or {}), **entries}))


def _record_checks(out, rep):
    """``out`` with the verdict of the check runs in its certificate."""
    return certified(out, status=rep.status,
                     stable=rep.ok,  # the linear result AND the nonlinear runs below
                     checks=[r.as_dict() for r in rep.checks], region=rep.region,
                     epsilon_scan=[[float(e), float(r)] for e, r in rep.epsilon_scan])


def _finish(g, out, rep, robot, physics, allow_worse, save, output, save_failed, say):
    """The last steps of both stabilize paths: the physics check of a result that held, then
    ``output`` if it is stabilized, else ``save_failed`` (its metadata says why).  ``rep.gait``
    is the gait with the physics check in its certificate."""
    if rep.ok and physics is not None:
        out = rep.gait = _validate(g, out, rep, robot, physics, allow_worse, say)
    if rep.ok and save and output is not None:
        out.save(output)
        rep.output = Path(output)
        say(f"wrote {output}")
    elif not rep.ok and save_failed is not None:
        out.save(save_failed)
        what = {"worse_in_physics": "measured worse in MuJoCo than its input",
                "not_converged": "not converged, not stable"}.get(rep.status,
                                                                  f"{rep.status}, not stable")
        say(f"wrote {save_failed} (its metadata says: {what})")


def _validate(g, out, rep, robot, physics, allow_worse, say):
    """Step 6 of :func:`stabilize`: the physics check of ``out`` against its input ``g``;
    returns ``out`` with the check in its certificate."""
    law = out.controller.law or "io"
    before = law  # both under the certified law: did stabilizing it make it worse?
    chk = physics(g, out, robot, law=law, law_before=before, workers=rep.workers or 1, log=say)
    for line in chk.lines():
        say(line)
    rep.physics = chk
    entries = {"physics": chk.as_dict()}
    if chk.worse and not allow_worse:
        rep.status = entries["status"] = "worse_in_physics"
        entries["stable"] = False  # not written as stabilized: a --save-failed file certifies nothing
        say("FAILED: the stabilized controller measures less robust in MuJoCo than its input; "
            "not written as stabilized (allow_worse writes it)")
    return certified(out, **entries)



def run_gait(robot, gait, steps=50, perturb=0.0, controller="io", seed=0, switching="state",
             epsilon=None, nominal=False, x_star=None):
    """``steps`` half cycles of ``gait``'s controller from its fixed point pushed by
    ``perturb``: the closed-loop runner :func:`quadhzd.sim.runs.run_gait` (``quadhzd
    simulate FILE``), with the fixed point :func:`find_fixed_point` finds when ``x_star`` is not
    given; returns a :class:`~quadhzd.sim.runs.GaitRun`.  If the fixed point cannot be found,
    the run starts from the gait's first state (``start="first_state"``, noted) and the errors
    are distances to that state."""
    return sim_runs.run_gait(robot, gait, steps=steps, perturb=perturb, controller=controller, seed=seed,
                             switching=switching, epsilon=epsilon, nominal=nominal, x_star=x_star,
                             fixed_point=find_fixed_point)

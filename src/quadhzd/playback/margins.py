"""Robustness margins in MuJoCo: for each disturbance family, the largest magnitude a controller
survives for the whole run (``quadhzd robustness FILE --margins``).

::

    res = find_margins(Gait.load("gaits/vision60_trot.npz"), load_robot("vision60"),
                       controllers=("vc", "io"), seconds=20.0, workers=2)
    print(res.table()); res.write_csv("trot_margins.csv"); plot_margins([res], "trot.png")

Families (:data:`FAMILIES`; name, unit, what the magnitude ``m`` is):

==================  =====  ========================================================================
``push_forward``    N s    a shove of the base of ``m`` forward over 0.1 s, at four phases of the
                           cycle (below); the margin is the smallest over the phases
``push_backward``   N s    the same, backward
``push_lateral``    N s    the same, to the robot's left
``step_up``         m      an unseen ground step up of ``m``, 0.3 m ahead of the front feet
``step_down``       m      an unseen ground step down of ``m``
``friction``        --     ground friction ``mu = m``: the margin is the *lowest* mu survived
``payload``         --     ``m`` x the body (root link) mass added to the body
``noise``           rad    sensor noise, std ``m`` on each joint angle and on roll and pitch
``mass_mismatch``   --     every link mass and inertia x (1 + U(-m, m))
==================  =====  ========================================================================

The pushes act at ``t_k = t0 + (k / 4) T`` for ``k = 0..3``, ``T`` the full cycle (two half
cycles for a gait that relabels left/right, else one), ``t0 = min(5 s, seconds / 4)``.  Random
draws (noise, mass mismatch) use seed 0, so a run is a pure function of its scenario.

**Survived** means: did not fall for the whole run *and* kept at least half the designed mean
forward speed (:func:`kept_walking`).

**Search.**  Each family's magnitude lives on a grid ``m_k = k r`` (friction: ``mu_k =
mu_design - k r``), ``k = 0..N``, with the resolution ``r`` and the range of :class:`Family`.
``k = 0`` is the undisturbed run.  The search runs ``k = N``; if that survives the margin is
reported as *at least* ``m_N`` (``bound = "range"``); else it bisects between the last
survived and the first failed grid point until they are adjacent and reports the survived one
(``bound = "exact"``: the true threshold lies within one resolution above it, for a survival
that is monotone in the magnitude, which the search assumes).  A controller that falls
undisturbed has no margin (``value`` None, ``bound = "none"``).  A push magnitude survives only
if it survives at every phase (phases tried in order, stopping at the first fall).

The searches of all (controller, family) pairs advance together in rounds: each round gathers
the next run every unfinished search needs, runs the distinct ones (in ``workers`` processes),
and feeds the results back, so the answers are the same for every worker count.
"""

from __future__ import annotations

import csv
import functools
import math
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import QuadhzdError
from ..io.files import atomic_write
from ..io.gaitfile import Gait
from ..model.robot import robot_ref
from ..sim.pools import shutdown_pool
from .robustness import CONTROLLERS, SCENARIOS, Scenario, _task, check_controllers
from .scene import CONTROL_RATE, PHYSICS_TIMESTEP

MARGIN_PUSH_WINDOW = 0.1  # s: a margin push acts over 0.1 s
MARGIN_PUSH_START = 5.0  # s: the first push phase (at most a quarter of the run)
PUSH_PHASES = (0.0, 0.25, 0.5, 0.75)  # fractions of the full cycle
MU_MIN = 0.01  # the lowest ground friction tried
MIN_SPEED_RATIO = 0.5  # a run that does not fall but keeps less of its designed speed fails


@dataclass(frozen=True)
class Family:
    """A disturbance family: ``high`` the largest magnitude tried, ``resolution`` the grid step
    (friction: the grid runs down from the design mu in steps of ``resolution`` to its last
    point at or above :data:`MU_MIN`)."""

    name: str
    unit: str
    high: float
    resolution: float
    description: str
    lower_is_harder: bool = False

    @property
    def phased(self):
        return self.name.startswith("push_")


FAMILIES = {f.name: f for f in (
    Family("push_forward", "N s", 128.0, 2.0, "shove of the base forward over 0.1 s, 4 phases"),
    Family("push_backward", "N s", 128.0, 2.0, "shove of the base backward over 0.1 s, 4 phases"),
    Family("push_lateral", "N s", 128.0, 2.0, "shove of the base to the left over 0.1 s, 4 phases"),
    Family("step_up", "m", 0.12, 0.005, "unseen step up 0.3 m ahead of the front feet"),
    Family("step_down", "m", 0.16, 0.005, "unseen step down 0.3 m ahead of the front feet"),
    Family("friction", "", MU_MIN, 0.025, "ground friction mu (lowest survived)",
           lower_is_harder=True),
    Family("payload", "body mass", 3.0, 0.1, "payload on the body, fraction of its mass"),
    Family("noise", "rad", 0.256, 0.004, "sensor noise std on joints, roll and pitch"),
    Family("mass_mismatch", "", 0.95, 0.05, "link masses and inertias x (1 + U(-m, m))"),
)}


def _fmt(x):
    return f"{float(x):.6g}"


def cycle_period(gait):
    """[s] the full cycle: two half cycles when the gait relabels left/right, else one."""
    half = float(gait.step_period)
    try:
        relabels = gait.cycle.relabels
    except Exception:  # a file without a stored cycle: the built-in gaits all relabel
        relabels = True
    return 2.0 * half if relabels else half


PUSH_SETTLE = 1.0  # s: a run goes on at least this long after a push's window


def push_time(gait, seconds, phase, option="seconds"):
    """[s] the start of a push at ``phase`` (a fraction of the cycle) in a run of ``seconds``:
    ``t0 + phase T``, ``t0 = min(5 s, seconds / 4)``; a push that would not end
    :data:`PUSH_SETTLE` before the run does raises a :class:`QuadhzdError` naming ``option``.
    (Times, not the gait's own phase: under contact switching its phase drifts from them.)"""
    t = min(MARGIN_PUSH_START, 0.25 * float(seconds)) + float(phase) * cycle_period(gait)
    if t + MARGIN_PUSH_WINDOW + PUSH_SETTLE > float(seconds):
        raise QuadhzdError(f"{option}: runs of {float(seconds):g} s are too short for a push at "
                           f"{t:.3f} s (phase {float(phase):g} of the cycle): it must end "
                           f"{PUSH_SETTLE:g} s before the run does")
    return t


def push_times(gait, seconds, option="seconds"):
    """The push start times [s] of the four phases of a run of ``seconds`` (:func:`push_time`)."""
    return tuple(push_time(gait, seconds, p, option) for p in PUSH_PHASES)


def family_scenario(family, magnitude, push_time=MARGIN_PUSH_START, phase=None):
    """The :class:`Scenario` of ``family`` (a name) at ``magnitude``; pushes at ``push_time``
    (``phase``, a fraction of the cycle, only names it)."""
    fam = FAMILIES[family]
    m = float(magnitude)
    name = f"{family}={_fmt(m)}" + ("" if phase is None else f"@{_fmt(phase)}")
    desc = f"{fam.description}: {_fmt(m)}{(' ' + fam.unit) if fam.unit else ''}"
    if fam.phased:
        vec = {"push_forward": (m, 0.0), "push_backward": (-m, 0.0), "push_lateral": (0.0, m)}
        return Scenario(name, desc + f" at {push_time:.3f} s", push=vec[family],
                        push_time=float(push_time), push_window=MARGIN_PUSH_WINDOW)
    kwargs = {"step_up": {"step": m}, "step_down": {"step": -m}, "friction": {"mu": m},
              "payload": {"payload": m}, "noise": {"noise_joint": m, "noise_attitude": m},
              "mass_mismatch": {"mass_mismatch": m, "mass_seed": 0}}[family]
    return Scenario(name, desc, **kwargs)


def _magnitude(text, family, option):
    try:
        m = float(text)
    except ValueError:
        m = math.nan
    fam = FAMILIES[family]
    limits = {"friction": (0.0, 10.0), "mass_mismatch": (0.0, 1.0), "step_up": (0.0, 1.0),
              "step_down": (0.0, 1.0), "payload": (0.0, 100.0), "noise": (0.0, 1.0)}
    lo, hi = limits.get(family, (0.0, 1e4))
    ok = math.isfinite(m) and (m > lo if family in ("friction",) else m >= lo) and m < hi
    if not ok:
        raise QuadhzdError(f"{option}: {family}={text!r}: expected a number "
                           f"{'>' if family == 'friction' else '>='} {lo:g} and < {hi:g}"
                           f"{' ' + fam.unit if fam.unit else ''}")
    return m


def _phase(text, spec, option):
    try:
        p = float(text)
    except ValueError:
        p = math.nan
    if not (math.isfinite(p) and 0.0 <= p < 1.0):
        raise QuadhzdError(f"{option}: {spec!r}: the phase after @ must be a fraction of the cycle "
                           f"in [0, 1), got {text!r}")
    return p


def parse_scenarios(names, gait=None, seconds=20.0, option="scenarios"):
    """Scenarios from names: the fixed suite's (``push_fwd_10Ns``, ...) or ``family=magnitude``
    (``push_forward=20``, ``step_up=0.03``, ``friction=0.35``; a push takes ``@phase``, a
    fraction of the cycle, default 0: ``push_lateral=8@0.5``).  Errors name ``option``."""
    out, seen = [], set()
    for raw in names:
        text = str(raw).strip()
        if isinstance(raw, Scenario):
            s = raw
        elif "=" in text:
            family, _, value = text.partition("=")
            family = family.strip()
            if family not in FAMILIES:
                raise QuadhzdError(f"{option}: unknown family {family!r} in {text!r}; allowed: "
                                   + ", ".join(FAMILIES))
            value, _, phase = value.partition("@")
            m = _magnitude(value.strip(), family, option)
            if phase and not FAMILIES[family].phased:
                raise QuadhzdError(f"{option}: {text!r}: only a push takes @phase")
            p = None
            if FAMILIES[family].phased:
                p = 0.0 if not phase else _phase(phase.strip(), text, option)
                if gait is None:
                    raise QuadhzdError(f"{option}: {text!r}: a push needs the gait (its cycle)")
                s = family_scenario(family, m, push_time=push_time(gait, seconds, p, option),
                                    phase=p)
            else:
                s = family_scenario(family, m)
        else:
            s = SCENARIOS.get(text)
            if s is None:
                raise QuadhzdError(f"{option}: unknown scenario {text!r}; allowed: "
                                   + ", ".join(SCENARIOS) + ", or FAMILY=MAGNITUDE with FAMILY "
                                   "one of " + ", ".join(FAMILIES))
        if s.name not in seen:
            seen.add(s.name)
            out.append(s)
    if not out:
        raise QuadhzdError(f"{option}: no scenario given")
    return tuple(out)


def check_families(names=None, option="scenarios"):
    """``names`` (None: all of :data:`FAMILIES`) as a tuple of family names."""
    if names is None:
        return tuple(FAMILIES)
    if isinstance(names, str):
        names = [names]
    out = []
    for n in names:
        n = str(n).strip()
        if n not in FAMILIES:
            raise QuadhzdError(f"{option}: unknown family {n!r}; allowed: " + ", ".join(FAMILIES))
        if n not in out:
            out.append(n)
    if not out:
        raise QuadhzdError(f"{option}: no family given; allowed: " + ", ".join(FAMILIES))
    return tuple(out)


# ============================================================================ results
@dataclass(frozen=True)
class Margin:
    """One family's margin under one controller.  ``value`` in ``unit`` (None: the controller
    fails undisturbed: falls, or keeps less than half its designed speed); ``bound``:
    ``"exact"`` (the threshold lies in [value, value + resolution), for friction in (value -
    resolution, value]), ``"range"`` (survived the whole range: at least ``value``, friction at
    most), ``"none"``; ``runs`` the playbacks it took, ``wall`` their summed wall time [s]."""

    controller: str
    family: str
    unit: str
    value: float | None
    resolution: float
    bound: str
    runs: int
    wall: float
    weakest: str = ""  # push: the phase that set the margin (the first that fell above it)

    def as_dict(self):
        return {"controller": self.controller, "family": self.family, "unit": self.unit,
                "value": None if self.value is None else float(self.value),
                "resolution": float(self.resolution), "bound": self.bound, "runs": int(self.runs),
                "wall": float(self.wall), "weakest": self.weakest}

    def text(self):
        if self.value is None:
            return "fails undisturbed"
        sign = {"range": ("<= " if self.family == "friction" else ">= ")}.get(self.bound, "")
        unit = f" {self.unit}" if self.unit else ""
        return f"{sign}{self.value:.4g}{unit}"


MARGIN_FIELDS = ["controller", "family", "unit", "value", "resolution", "bound", "runs", "wall",
                 "weakest"]


@dataclass
class MarginsResult:
    """Margins of one gait file: one :class:`Margin` per (controller, family), controller-major,
    and every run as a :class:`~quadhzd.playback.robustness.SuiteRow`."""

    gait: str
    robot: str
    file: str
    seconds: float
    controllers: tuple
    families: tuple
    margins: list = field(default_factory=list)
    rows: list = field(default_factory=list)
    wall: float = 0.0
    workers: int = 1
    timestep: float = PHYSICS_TIMESTEP  # MuJoCo's physics step [s] of every run
    rate: float = CONTROL_RATE  # the controllers' rate [Hz]

    def margin(self, controller, family):
        for m in self.margins:
            if m.controller == controller and m.family == family:
                return m
        raise KeyError((controller, family))

    def as_dict(self):
        return {"gait": self.gait, "robot": self.robot, "file": self.file,
                "seconds": float(self.seconds), "controllers": list(self.controllers),
                "families": [{"name": f, "unit": FAMILIES[f].unit,
                              "resolution": FAMILIES[f].resolution,
                              "description": FAMILIES[f].description} for f in self.families],
                "margins": [m.as_dict() for m in self.margins],
                "rows": [r.as_dict() for r in self.rows], "wall": float(self.wall),
                "workers": int(self.workers), "physics_timestep": float(self.timestep),
                "control_rate": float(self.rate)}

    def table(self):
        w = max(len(f) for f in self.families)
        head = f"{'family':<{w}}  " + "  ".join(f"{c:>18}" for c in self.controllers)
        lines = [f"margins of gait '{self.gait}' on {self.robot} in MuJoCo ({self.file}; "
                 f"{self.timestep * 1e3:.3g} ms steps, control {self.rate:g} Hz), "
                 f"{self.seconds:g} s per run, {len(self.rows)} runs, {self.wall:.0f} s wall "
                 f"on {self.workers} worker(s)", head]
        for f in self.families:
            cells = [self.margin(c, f).text() for c in self.controllers]
            lines.append(f"{f:<{w}}  " + "  ".join(f"{x:>18}" for x in cells))
        res = ", ".join(f"{f} {FAMILIES[f].resolution:g}" for f in self.families)
        lines.append(f"resolution: {res}; '>=' survived the whole range tried")
        return "\n".join(lines)

    def write_csv(self, path):
        """The margins as CSV (:func:`write_margins_csv`), atomically."""
        return write_margins_csv([self], path)


def write_margins_csv(results, path):
    """The margins of every result in one CSV (a ``file`` column, then :data:`MARGIN_FIELDS`;
    an empty cell for none), atomically."""
    def write(fh):
        wr = csv.writer(fh)
        wr.writerow(["file"] + MARGIN_FIELDS)
        for res in results:
            for m in res.margins:
                d = m.as_dict()
                wr.writerow([res.file] + ["" if d[k] is None else d[k] for k in MARGIN_FIELDS])
    return atomic_write(path, write, "w")


def plot_margins(results, path):
    """PNG of :func:`margins_figure`, atomic; returns the path."""
    fig = margins_figure(results)
    return atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=90), "wb")


def margins_figure(results):
    """One panel per family, bars per controller, the files side by side within a controller
    (e.g. nominal and stabilized); a bar that survived the whole range is hatched, a controller
    that fails undisturbed is marked x."""
    from matplotlib.figure import Figure

    families = list(dict.fromkeys(f for r in results for f in r.families))
    controllers = list(dict.fromkeys(c for r in results for c in r.controllers))
    ncol = min(3, len(families))
    nrow = math.ceil(len(families) / ncol)
    fig = Figure(figsize=(3.4 * ncol, 2.6 * nrow + 0.6), constrained_layout=True)
    axes = np.atleast_1d(fig.subplots(nrow, ncol)).ravel()
    colors = ["#4c72b0", "#dd8452", "#55a868", "#c44e52"]
    width = 0.8 / max(1, len(results))
    for ax, fam in zip(axes, families):
        f = FAMILIES[fam]
        for i, res in enumerate(results):
            for j, c in enumerate(controllers):
                try:
                    m = res.margin(c, fam)
                except KeyError:
                    continue
                x = j - 0.4 + width * (i + 0.5)
                if m.value is None:
                    ax.plot([x], [0.0], "x", color="k")
                    continue
                ax.bar([x], [m.value], width=width * 0.95, color=colors[i % len(colors)],
                       hatch="//" if m.bound == "range" else None, edgecolor="k", linewidth=0.4,
                       label=Path(res.file).name if j == 0 else None)
        ax.set_xticks(range(len(controllers)), controllers)
        label = "lowest mu survived" if fam == "friction" else (f"[{f.unit}]" if f.unit else "")
        ax.set_title(f"{fam} (res {f.resolution:g})", fontsize=9)
        ax.set_ylabel(label, fontsize=8)
        ax.tick_params(labelsize=8)
    for ax in axes[len(families):]:
        ax.set_visible(False)
    if len(results) > 1:
        axes[0].legend(fontsize=7)
    r0 = results[0]
    fig.suptitle(f"{r0.robot} / {r0.gait}: MuJoCo margins, {r0.seconds:g} s runs "
                 "(hatched: whole range survived, x: fails undisturbed)", fontsize=9)
    return fig


# ============================================================================ search
def kept_walking(row):
    """A run counts as survived for a margin if it did not fall *and* kept at least
    :data:`MIN_SPEED_RATIO` of its designed mean forward speed (a robot stopped in front of a
    step it cannot climb, or crushed to a crawl by a payload, has not survived it); a gait
    designed to stand still is judged by the fall alone."""
    r = row.speed_ratio
    return bool(row.survived) and (not np.isfinite(r) or r >= MIN_SPEED_RATIO)


def _search(family, grid_top, survive_at):
    """Bisection over grid points 0..grid_top of one family (a generator of run requests).

    ``survive_at(k)`` is a generator that yields scenarios and returns whether grid point k
    survived.  Returns ``(k_survived or None, bound, weakest)``."""
    ok, weakest = yield from survive_at(0)
    if not ok:
        return None, "none", weakest
    if grid_top == 0:
        return 0, "range", ""
    ok, weakest = yield from survive_at(grid_top)
    if ok:
        return grid_top, "range", ""
    lo, hi = 0, grid_top
    while hi - lo > 1:
        mid = (lo + hi) // 2
        ok, w = yield from survive_at(mid)
        if ok:
            lo = mid
        else:
            hi, weakest = mid, w
    return lo, "exact", weakest


class _Spec:
    """One (controller, family) search: the grid and the scenarios of a grid point."""

    def __init__(self, controller, family, design_mu, times):
        self.controller, self.family = controller, FAMILIES[family]
        f = self.family
        self.top = (int(math.floor((design_mu - MU_MIN) / f.resolution + 1e-9))
                    if f.lower_is_harder else int(round(f.high / f.resolution)))
        self.design_mu, self.times = float(design_mu), times

    def magnitude(self, k):
        f = self.family
        value = (self.design_mu - k * f.resolution) if f.lower_is_harder else k * f.resolution
        return round(value, 12)

    def scenarios(self, k):
        if k == 0:
            return [SCENARIOS["nominal"]]
        m = self.magnitude(k)
        if self.family.phased:
            return [family_scenario(self.family.name, m, push_time=t, phase=p)
                    for t, p in zip(self.times, PUSH_PHASES)]
        return [family_scenario(self.family.name, m)]

    def survive_at(self, k):
        for s in self.scenarios(k):
            row = yield (self.controller, s)
            if not kept_walking(row):
                return False, s.name
        return True, ""


def _drive(specs, evaluate, workers, progress):
    """Run the searches of ``specs`` in rounds; returns ({spec index: (k, bound, weakest, runs,
    wall)}, rows in the order run)."""
    from concurrent.futures import ProcessPoolExecutor

    cache, order = {}, []
    gens = {i: _search(sp.family.name, sp.top, sp.survive_at) for i, sp in enumerate(specs)}
    stats = {i: [0, 0.0] for i in gens}
    want, done = {}, {}
    for i, g in gens.items():
        want[i] = next(g)
    pool = ProcessPoolExecutor(max_workers=workers) if workers > 1 else None
    try:
        while want:
            todo = list(dict.fromkeys(req for req in want.values() if req not in cache))
            if pool is None:
                results = (evaluate(c, s) for c, s in todo)
            else:
                results = pool.map(evaluate, [c for c, _ in todo], [s for _, s in todo])
            for req, (row, wall) in zip(todo, results):
                cache[req] = (row, wall)
                order.append(row)
                if progress is not None:
                    res = (f"survived {row.time:.2f} s" if kept_walking(row) else
                           f"too slow ({100 * row.speed_ratio:.0f} % of design)" if row.survived
                           else f"fell at {row.time:.2f} s")
                    progress(f"margins [{len(order)} runs] {row.controller} {row.scenario}: {res} "
                             f"({wall:.1f} s)")
            for i in list(want):
                row, wall = cache[want[i]]
                stats[i][0] += 1
                stats[i][1] += wall
                try:
                    want[i] = gens[i].send(row)
                except StopIteration as stop:
                    done[i] = (*stop.value, *stats[i])
                    del want[i]
    except BaseException:  # SIGTERM, Ctrl-C, a failed run: end the workers, not wait for them
        shutdown_pool(pool, abort=True)
        raise
    shutdown_pool(pool)
    return done, order


def _evaluate_playback(gait_path, ref, seconds, controller, scenario):
    """One MuJoCo run (:func:`quadhzd.playback.robustness._task`): (SuiteRow, wall seconds)."""
    t = time.perf_counter()
    row = _task(gait_path, ref, scenario, controller, seconds)
    return row, time.perf_counter() - t


def find_margins(gait, robot, controllers=CONTROLLERS, families=None, seconds=20.0, workers=1,
                 progress=None, evaluate=None):
    """The margin of every family (:data:`FAMILIES`, or the names ``families``) under every
    controller of ``controllers``; a :class:`MarginsResult`.

    ``gait``: a gait file path or :class:`~quadhzd.io.gaitfile.Gait` (saved to a temporary file
    for the workers); ``workers`` processes run the playbacks of a round side by side, with the
    same answers for every count.  ``progress(line)`` after every run.  ``evaluate(controller,
    scenario) -> (row, wall)`` replaces the MuJoCo run (a picklable function, for tests)."""
    controllers = check_controllers(controllers)
    families = check_families(families)
    if not (isinstance(seconds, (int, float)) and math.isfinite(seconds) and seconds > 0):
        raise QuadhzdError(f"seconds must be a positive number, got {seconds!r}")
    if isinstance(workers, bool) or int(workers) != workers or workers < 1:
        raise QuadhzdError(f"workers must be a positive integer, got {workers!r}")
    workers = int(workers)
    path = Path(gait) if isinstance(gait, (str, os.PathLike)) else None
    gait_obj = Gait.load(path) if path is not None else gait
    design_mu = gait_obj.solve.mu
    if design_mu <= MU_MIN:
        raise QuadhzdError(f"gait's design mu {design_mu:g} is not above the lowest mu tried "
                           f"({MU_MIN:g})")
    phased = any(FAMILIES[f].phased for f in families)
    times = push_times(gait_obj, seconds, option="seconds") if phased else ()
    specs = [_Spec(c, f, design_mu, times) for c in controllers for f in families]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="quadhzd_margins_") as tmp:
        if evaluate is None:
            if path is None:
                path = gait_obj.save(Path(tmp) / "gait.npz")
            evaluate = functools.partial(_evaluate_playback, str(path), robot_ref(robot),
                                         float(seconds))
        done, rows = _drive(specs, evaluate, workers, progress)
    margins = []
    for i, sp in enumerate(specs):
        k, bound, weakest, runs, wall = done[i]
        margins.append(Margin(sp.controller, sp.family.name, sp.family.unit,
                              None if k is None else sp.magnitude(k), sp.family.resolution,
                              bound, runs, wall, weakest))
    return MarginsResult(str(getattr(gait_obj, "gait", "gait")), robot.name,
                         str(path) if isinstance(gait, (str, os.PathLike)) else "",
                         float(seconds), controllers, families, margins, rows,
                         time.perf_counter() - t0, workers)


__all__ = ["FAMILIES", "Family", "Margin", "MarginsResult", "MIN_SPEED_RATIO", "find_margins",
           "kept_walking", "margins_figure", "plot_margins", "write_margins_csv", "parse_scenarios", "check_families",
           "family_scenario", "push_times", "cycle_period"]

"""The results of the public functions (:mod:`quadhzd.api`): frozen dataclasses with a
one-screen ``repr`` (at most 25 lines of at most 100 characters), ``_repr_html_`` (a small
table, for notebooks) and, where a picture fits, ``plot(path=None)``, which returns the
:class:`matplotlib.figure.Figure` and saves it only when ``path`` is given.

Each keeps what a next step needs without its repr showing it: the gait, the robot it ran on,
and the lower layer's own object (``analysis``, ``report``, ``run``, ``result``) with every detail.
"""

from __future__ import annotations

import html
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import QuadhzdError

if TYPE_CHECKING:  # the names of the hints only (the lower layers load Pinocchio, CasADi, MuJoCo)
    from matplotlib.figure import Figure

    from ..io.gaitfile import Gait
    from ..model.robot import Robot
    from ..opt.solve import SolveStats
    from ..playback.margins import Margin, MarginsResult
    from ..playback.measure import Contraction
    from ..playback.robustness import RobustnessResult as Suite
    from ..playback.robustness import SuiteRow
    from ..playback.run import PlaybackResult as Engine
    from ..sim.simulate import Trajectory
    from ..stability.analysis import Analysis
    from ..stability.synthesis import StabilizeReport
    from ..stability.verification import Run

MAX_LINES = 25
MAX_WIDTH = 100


def _num(x: object, fmt: str = ".4g") -> str:
    """A number for a line (``-`` where it was not computed)."""
    if x is None:
        return "-"
    try:
        v = float(x)  # type: ignore[arg-type]  # anything float() takes; else shown as text
    except (TypeError, ValueError):
        return str(x)
    return "-" if not np.isfinite(v) else format(v, fmt)


def _spectrum(eig: Any, k: int = 4) -> str:
    """The ``k`` largest eigenvalues by modulus, on one short line."""
    eig = np.asarray(eig, complex).ravel()
    if not eig.size:
        return "-"
    parts = []
    for e in eig[np.argsort(-np.abs(eig))][:k]:
        parts.append(f"{e.real:+.3f}" if abs(e.imag) < 1e-12 else f"{e.real:+.3f}{e.imag:+.3f}i")
    return ", ".join(parts) + (", ..." if eig.size > k else "")


def _save(fig: Figure, path: str | os.PathLike | None) -> Figure:
    if path is not None:
        from ..viz.plots import save_figure  # matplotlib: only when a picture is saved

        save_figure(fig, path)
    return fig


def _fit(text: str) -> str:
    return text if len(text) <= MAX_WIDTH else text[:MAX_WIDTH - 3] + "..."


class _Shown:
    """``__repr__`` and ``_repr_html_`` from :meth:`_rows`: (label, text) pairs under a title."""

    def _title(self) -> str:
        return type(self).__name__

    def _rows(self) -> list[tuple[str, str]]:
        return []

    def __repr__(self) -> str:
        rows = self._rows()
        w = max([len(k) for k, _ in rows] + [0])
        lines = [self._title()] + [f"  {k:<{w}}  {v}" for k, v in rows]
        if len(lines) > MAX_LINES:
            lines = lines[:MAX_LINES - 1] + [f"  ... ({len(lines) - MAX_LINES + 1} more)"]
        return "\n".join(_fit(line) for line in lines)

    __str__ = __repr__

    def _repr_html_(self) -> str:
        cells = "".join(f"<tr><th style='text-align:left'>{html.escape(k)}</th>"
                        f"<td style='text-align:left'>{html.escape(str(v))}</td></tr>"
                        for k, v in self._rows())
        return (f"<table><caption style='text-align:left'><b>{html.escape(self._title())}</b>"
                f"</caption>{cells}</table>")


def _gait_line(g: Gait) -> str:
    return (f"{g.robot} {g.gait}: {len(g.cycle.domains)} domains, step period "
            f"{g.step_period:.4g} s, epsilon {g.epsilon:g}")


@dataclass(frozen=True, repr=False)
class OptimizeResult(_Shown):
    """:func:`quadhzd.optimize`: the solved (or, when it failed, last) gait and the solve."""

    gait: Gait
    success: bool
    status: str  # Ipopt's return status of the last stage
    iterations: int
    wall_time: float  # s
    cost: float  # integral of |u|^2 [N^2 m^2 s]
    worst: tuple[tuple[str, float, int], ...] = ()  # (constraint, violation, row): the largest
    # violations (a failed solve)
    stats: tuple[SolveStats, ...] = field(default=(), compare=False)  # per stage
    robot: Robot | None = field(default=None, compare=False)  # the robot it was solved for

    def _title(self) -> str:
        return f"OptimizeResult: {'success' if self.success else 'FAILED'} ({self.status})"

    def _rows(self) -> list[tuple[str, str]]:
        g = self.gait
        rows = [("gait", _gait_line(g)),
                ("solve", f"{self.iterations} iterations, {self.wall_time:.1f} s, cost "
                          f"{_num(self.cost, '.4g')}"),
                ("speed", f"mean {g.mean_speed:.3f} m/s (target {g.solve.speed:.3f})")]
        s = g.solve.summary or {}
        if "max_abs_u" in s:
            rows.append(("max |u| [N m]", ", ".join(f"{k.replace('_', ' ')} {v:.1f}"
                                                     for k, v in s["max_abs_u"].items())))
        if "min_normal_force" in s:
            rows.append(("contact", f"min normal force {s['min_normal_force']:.2f} N, max "
                                    f"friction ratio {s['max_friction_ratio']:.3f} (mu {g.solve.mu:g})"))
        rows += [(f"violation {k + 1}", f"{name} {viol:.2e} (row {row})")
                 for k, (name, viol, row) in enumerate(self.worst[:5])] if not self.success else []
        return rows

    def save(self, path: str | os.PathLike) -> Path:
        """Write the gait file (atomically); returns the path."""
        return self.gait.save(path)

    def plot(self, kind: str = "joints", path: str | os.PathLike | None = None) -> Figure:
        """One figure of the gait (:func:`quadhzd.plot`'s kinds but "all" and "phase")."""
        return _save(gait_figure(self.gait, kind), path)


def gait_figure(gait: Gait, kind: str, n_half: int = 2) -> Figure:
    """One figure of :mod:`quadhzd.viz.plots` by ``kind``."""
    from ..viz import plots  # matplotlib: only when a picture is drawn

    makers = {"joints": plots.joint_trajectories, "torques": plots.torques,
              "contact_forces": plots.contact_forces, "footfall": plots.footfall_diagram,
              "body": plots.body_states}
    if kind not in makers:
        raise QuadhzdError(f"kind: expected one of {', '.join(makers)}, got {kind!r}")
    return makers[kind](gait, n_half)


@dataclass(frozen=True, repr=False)
class AnalyzeResult(_Shown):
    """:func:`quadhzd.analyze`: fixed point and spectrum of the reduced half-cycle Poincare map
    of the gait's closed loop under ``law``."""

    law: str
    controller: str  # "nominal" (Bezier outputs) or "stabilized" (the gait's H0(xi) outputs)
    epsilon: float | None  # the io law's output gain (None for the PD laws)
    liftoff: str | None
    rho: float  # spectral radius
    eigenvalues: np.ndarray = field(compare=False)  # largest modulus first
    x_star: np.ndarray = field(compare=False)  # the fixed point (section coordinates)
    converged: bool = True  # Newton's method met its tolerance
    residual: float = float("nan")  # |P(x*) - x*|
    newton_iterations: int = 0
    period: float = float("nan")  # of the half cycle [s]
    rho_fd: float | None = None  # by finite differences (options.fd)
    fd_rel_error: float | None = None
    measured: Contraction | None = field(default=None, compare=False)  # options.measure: the
    # MuJoCo measurement, None if not asked
    gait: Gait | None = field(default=None, compare=False)
    robot: Robot | None = field(default=None, compare=False)
    analysis: Analysis | None = field(default=None, compare=False)  # quadhzd.stability's

    @property
    def stable(self) -> bool:
        """Linearly stable: spectral radius below 1 (the nonlinear check is :func:`simulate`)."""
        return bool(self.rho < 1)

    def _title(self) -> str:
        return (f"AnalyzeResult: spectral radius {self.rho:.5f} "
                f"({'linearly stable' if self.stable else 'UNSTABLE'})")

    def _rows(self) -> list[tuple[str, str]]:
        law = f"{self.law}, {self.controller} outputs"
        if self.epsilon is not None:
            law += f", epsilon {self.epsilon:g}, lift-off {self.liftoff}"
        rows = [("gait", "-" if self.gait is None else _gait_line(self.gait)),
                ("law", law),
                ("eigenvalues", f"{self.eigenvalues.size}: {_spectrum(self.eigenvalues)}"),
                ("fixed point", f"|P(x) - x| {_num(self.residual, '.2e')} after "
                                f"{self.newton_iterations} Newton iteration(s)"
                                + ("" if self.converged else " (NOT converged)")),
                ("period", f"{_num(self.period, '.5f')} s")]
        if self.rho_fd is not None:
            rows.append(("finite diff.", f"spectral radius {self.rho_fd:.5f}, relative error "
                                         f"{_num(self.fd_rel_error, '.2e')}"))
        if self.measured is not None:
            m = self.measured
            rows.append(("measured", f"MuJoCo, {m.push:g} N s shove: " + (
                f"the {m.fell} run fell" if m.fell else
                f"contraction {_num(m.contraction, '.3f')} per half cycle")))
        return rows

    def plot(self, path: str | os.PathLike | None = None) -> Figure:
        """The eigenvalues against the unit circle."""
        from ..viz.plots import spectrum  # matplotlib: only when a picture is drawn

        name = "" if self.gait is None else f"{self.gait.gait}: "
        return _save(spectrum({f"{self.law} law": self.eigenvalues},
                              title=f"{name}Poincare map spectrum"), path)


@dataclass(frozen=True, repr=False)
class StabilizeResult(_Shown):
    """:func:`quadhzd.stabilize`: ``gait`` is the stabilized gait when ``ok`` (else None; the
    candidate is ``report.gait``); ``output`` the file written (None: nothing was)."""

    status: str  # already_stable, stabilized, failed, not_converged, worse_in_physics, not_physical
    ok: bool
    gait: Gait | None
    law: str
    epsilon: float | None  # io: the gain chosen
    target: float
    rho_before: float  # the input's own (io: at its own gain, nominal outputs)
    rho_after: float  # the result's
    iterations: int  # BMI iterations
    eigenvalues: np.ndarray | None = field(default=None, compare=False)  # the result's
    checks: tuple[dict, ...] = ()  # one dict per check run (push, converged, errors, ...)
    region: float | None = None  # the region estimate: largest push converging in every direction
    physics: dict | None = None  # the MuJoCo check (options.validate)
    output: Path | None = None
    saved_failed: Path | None = None
    plots: tuple[Path, ...] = ()  # the pictures of the check runs written (options.plot_dir)
    robust: dict | None = None  # options.robust: the l2 gain bound before and after
    report: StabilizeReport | None = field(default=None, compare=False)  # quadhzd.stability's
    robot: Robot | None = field(default=None, compare=False)

    def _title(self) -> str:
        return f"StabilizeResult: {self.status} ({'ok' if self.ok else 'NOT stable'})"

    def _rows(self) -> list[tuple[str, str]]:
        rows = [("gait", "-" if self.gait is None else _gait_line(self.gait)),
                ("law", self.law + ("" if self.epsilon is None else f", epsilon {self.epsilon:g}")),
                ("spectral radius", f"{_num(self.rho_before, '.4f')} -> {_num(self.rho_after, '.4f')}"
                                    f" (target {self.target:g}), {self.iterations} BMI iteration(s)")]
        if self.eigenvalues is not None:
            rows.append(("eigenvalues", _spectrum(self.eigenvalues)))
        for c in self.checks[:6]:
            e = c.get("errors") or [float("nan")]
            rows.append((f"check {100 * c['push']:g} %",
                         f"{'converged' if c['converged'] else 'NOT converged'}, error "
                         f"{_num(e[0], '.2e')} -> {_num(e[-1], '.2e')} in {c['half_cycles']} half cycles"))
        if self.region is not None:
            rows.append(("region", f"pushes up to {100 * self.region:g} % converge"))
        if self.robust:
            r = self.robust
            rows.append(("l2 gain bound", f"{_num(r.get('gain_before'), '.4g')} -> "
                         f"{_num(r.get('gain_after'), '.4g')} at rate {r['rate']:g} from "
                         f"{', '.join(r['inputs'])}"))
        if self.physics is not None:
            rows.append(("physics", "worse than its input" if self.physics.get("worse")
                         else "not worse than its input in MuJoCo"))
        written = [str(p) for p in (self.output, self.saved_failed) if p is not None]
        if self.plots:
            written.append(f"{len(self.plots)} picture(s) in {Path(self.plots[0]).parent}")
        rows.append(("written", ", ".join(written) or "nothing"))
        return rows

    def save(self, path: str | os.PathLike) -> Path:
        """Write the stabilized gait (atomically); returns the path."""
        if self.gait is None:
            raise QuadhzdError(f"save: no stabilized gait to write (status {self.status}); the "
                               "candidate is report.gait")
        return self.gait.save(path)

    def plot(self, kind: str = "convergence", path: str | os.PathLike | None = None) -> Figure:
        """``"convergence"``: the section error of each check run per half cycle;
        ``"spectrum"``: the eigenvalues before and after against the unit circle."""
        from ..viz import plots  # matplotlib: only when a picture is drawn

        rep = self.report
        if kind == "convergence":
            g = rep.gait if rep is not None and rep.gait is not None else self.gait
            steps = max((c["half_cycles"] for c in self.checks), default=0)
            return _save(plots.convergence(g, rep.checks if rep is not None else [], steps), path)
        if kind == "spectrum":
            eigs = {}
            if rep is not None and rep.analysis is not None:
                eigs["before"] = rep.analysis.eig
            if self.eigenvalues is not None:
                eigs["after"] = self.eigenvalues
            return _save(plots.spectrum(eigs, target=self.target, title="stabilize: spectrum"), path)
        raise QuadhzdError(f"kind: expected 'convergence' or 'spectrum', got {kind!r}")


@dataclass(frozen=True, repr=False)
class SimulateResult(_Shown):
    """:func:`quadhzd.simulate`: a closed-loop run in the hybrid simulator."""

    controller: str  # the law run: io, vc, vc+ff or pd
    outputs: str  # io: "stabilized" (the gait's H0(xi) outputs) or "nominal"; else the law
    epsilon: float | None
    ok: bool  # the run completed its half cycles
    status: str
    reason: str
    half_cycles: int
    steps: int
    start: str  # "fixed_point" or "first_state"
    perturb: float
    seed: int
    errors: np.ndarray = field(compare=False)  # distance to the fixed point at each section
    duration: float = 0.0  # simulated time [s]
    notes: tuple[str, ...] = ()
    trajectory: Trajectory | None = field(default=None, compare=False)  # quadhzd.sim's trajectory
    run: Run | None = field(default=None, compare=False)  # the lower layer's run (its as_dict: the
    # object `quadhzd simulate --json` prints)
    gait: Gait | None = field(default=None, compare=False)
    robot: Robot | None = field(default=None, compare=False)

    def _title(self) -> str:
        return f"SimulateResult: {self.status}" + (f" ({self.reason})" if self.reason else "")

    def _rows(self) -> list[tuple[str, str]]:
        e = self.errors
        rows = [("gait", "-" if self.gait is None else _gait_line(self.gait)),
                ("controller", self.controller
                 + ("" if self.outputs == self.controller else f", {self.outputs} outputs")
                 + ("" if self.epsilon is None else f", epsilon {self.epsilon:g}")),
                ("start", ("fixed point" if self.start == "fixed_point" else "first state")
                 + (f", pushed by {self.perturb:g} (seed {self.seed})" if self.perturb else "")),
                ("run", f"{self.half_cycles} of {self.steps} half cycles, {self.duration:.3f} s"),
                ("error", "-" if not e.size else
                 f"{_num(e[0], '.3e')} -> {_num(e[-1], '.3e')} after {e.size - 1} half cycles")]
        rows += [("note", n) for n in self.notes[:3]]
        return rows

    def plot(self, path: str | os.PathLike | None = None) -> Figure:
        """The run's phase portraits (cyan) against the designed orbit (red)."""
        from ..viz.plots import compare_phase_portraits  # matplotlib: only when drawn

        if self.trajectory is None or self.gait is None:
            raise QuadhzdError("plot: this result holds no run (trajectory and gait)")
        phys = self.trajectory.physical()
        nq = self.gait.q.shape[1]
        fig = compare_phase_portraits(self.gait, [(phys.x[:, :nq], phys.x[:, nq:2 * nq])])
        return _save(fig, path)


@dataclass(frozen=True, repr=False)
class PlaybackResult(_Shown):
    """:func:`quadhzd.playback`: a run in MuJoCo (``run`` is the engine's
    :class:`quadhzd.playback.PlaybackResult`, with the logged arrays)."""

    survived: bool
    controller: str
    switching: str
    seconds: float
    t_end: float  # the fall time, or the whole run
    fall_reason: str
    mean_speed: float
    designed_speed: float
    lateral_drift_per_m: float
    yaw_drift_per_m: float  # rad/m
    max_abs_torque: float  # N m, over all joints
    tracking_rms: float  # rad
    files: tuple[Path, ...] = ()
    run: Engine | None = field(default=None, compare=False)
    gait: Gait | None = field(default=None, compare=False)
    robot: Robot | None = field(default=None, compare=False)

    def _title(self) -> str:
        return ("PlaybackResult: " + (f"survived {self.t_end:.2f} s" if self.survived else
                                      f"FELL at {self.t_end:.3f} s ({self.fall_reason})"))

    def _rows(self) -> list[tuple[str, str]]:
        return [("gait", "-" if self.gait is None else _gait_line(self.gait)),
                ("controller", f"{self.controller}, {self.switching} switching, "
                               f"{self.seconds:g} s in MuJoCo"),
                ("speed", f"{self.mean_speed:+.3f} m/s (designed {self.designed_speed:.3f})"),
                ("drift", f"lateral {_num(self.lateral_drift_per_m, '+.3g')} m/m, yaw "
                          f"{_num(np.rad2deg(self.yaw_drift_per_m), '+.3g')} deg/m"),
                ("torque", f"max |u| {self.max_abs_torque:.2f} N m; tracking RMS "
                           f"{self.tracking_rms:.3g} rad"),
                ("written", ", ".join(map(str, self.files)) or "nothing")]

    def summary(self) -> str:
        """The engine's full table (what ``quadhzd playback`` prints)."""
        return self._run().summary()

    def plot(self, path: str | os.PathLike | None = None) -> Figure:
        """Body position, angles and torques over the run."""
        return _save(self._run().figure(), path)

    def _run(self) -> Engine:
        if self.run is None:
            raise QuadhzdError("this result holds no run (run)")
        return self.run


@dataclass(frozen=True, repr=False)
class RobustnessResult(_Shown):
    """:func:`quadhzd.robustness`: the suite's runs (``kind`` "suite") or the margins of each
    family (``kind`` "margins"); ``result`` is the lower layer's result."""

    kind: str
    seconds: float
    controllers: tuple[str, ...]
    rows: tuple[SuiteRow, ...] = ()  # one per run
    margins: tuple[Margin, ...] = ()  # one per (controller, family)
    files: tuple[Path, ...] = ()
    result: Suite | MarginsResult | None = field(default=None, compare=False)
    gait: Gait | None = field(default=None, compare=False)
    robot: Robot | None = field(default=None, compare=False)

    def _title(self) -> str:
        name = "" if self.gait is None else f" of {self.gait.robot} {self.gait.gait}"
        return f"RobustnessResult ({self.kind}){name}: {self.seconds:g} s per run in MuJoCo"

    def _rows(self) -> list[tuple[str, str]]:
        if self.kind == "margins":
            fams = list(dict.fromkeys(m.family for m in self.margins))
            rows = []
            for f in fams:
                cells = [f"{m.controller} {m.text()}" for m in self.margins if m.family == f]
                rows.append((f, ", ".join(cells)))
        else:
            rows = []
            for c in self.controllers:
                mine = [r for r in self.rows if r.controller == c]
                fell = [r for r in mine if not r.survived]
                rows.append((c, f"survived {len(mine) - len(fell)} of {len(mine)}"
                                + ("" if not fell else "; fell: " + ", ".join(
                                    f"{r.scenario} at {r.time:.2f} s" for r in fell))))
        rows.append(("written", ", ".join(map(str, self.files)) or "nothing"))
        return rows

    def table(self) -> str:
        """The full text table (what ``quadhzd robustness`` prints)."""
        if self.result is None:
            raise QuadhzdError("table: this result holds no runs (result)")
        return self.result.table()

    def plot(self, path: str | os.PathLike | None = None) -> Figure:
        """The suite's scenario x controller grid, or the margins' bars."""
        from ..playback.margins import MarginsResult  # CasADi, Pinocchio, SciPy: only when drawn

        if isinstance(self.result, MarginsResult):
            from ..playback.margins import margins_figure  # matplotlib: only when drawn

            return _save(margins_figure([self.result]), path)
        if self.result is None:
            raise QuadhzdError("plot: this result holds no runs (result)")
        return _save(self.result.figure(), path)


@dataclass(frozen=True, repr=False)
class PlotResult(_Shown, Mapping):
    """:func:`quadhzd.plot`: the figures by name (a read-only mapping of
    :class:`matplotlib.figure.Figure`), and the files written (none unless asked)."""

    figures: Mapping[str, Figure] = field(default_factory=dict, compare=False)
    paths: tuple[Path, ...] = ()

    def __getitem__(self, name: str) -> Figure:
        return self.figures[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self.figures)

    def __len__(self) -> int:
        return len(self.figures)

    def _title(self) -> str:
        return f"PlotResult: {len(self.figures)} figure(s)"

    def _rows(self) -> list[tuple[str, str]]:
        names = list(self.figures)
        rows: list[tuple[str, str]] = []
        line: list[str] = []
        for n in names:  # the names, a few to a line
            if sum(len(x) + 2 for x in line) + len(n) > 80:
                rows.append(("figures" if not rows else "", ", ".join(line) + ","))
                line = []
            line.append(n)
        if line:
            rows.append(("figures" if not rows else "", ", ".join(line)))
        rows.append(("written", f"{len(self.paths)} file(s)" + (f" in {Path(self.paths[0]).parent}"
                                                                 if self.paths else "")))
        return rows


__all__ = ["OptimizeResult", "AnalyzeResult", "StabilizeResult", "SimulateResult",
           "PlaybackResult", "RobustnessResult", "PlotResult"]

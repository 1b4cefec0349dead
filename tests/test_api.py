"""The public API of ``import quadhzd`` (issue 28, item 1): the exported names, one argument
convention, validated options whose errors name their field, results with a one-screen repr,
an HTML table and a picture, progress through callbacks, and nothing printed or written
unless asked.

The notebook flow runs once, from the top-level names alone, on a small walk (4 nodes per
domain, stable at its own gain: no BMI), in an empty current folder with the output captured.
"""

import contextlib
import dataclasses
import inspect
import io
import os
import subprocess
import sys
import tempfile
from dataclasses import FrozenInstanceError, replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import quadhzd as q
from quadhzd.errors import OptionsError, QuadhzdError

ROOT = Path(__file__).resolve().parents[1]
WALK = ROOT / "gaits" / "vision60_walk.npz"
TROT5 = Path(__file__).parent / "data" / "vision60_trot_n5.npz"  # unstable at its gain (3.6)
CHEAP = dict(epsilon=10.0, region=False, check_steps=3, check_pushes=(0.001,), workers=1,
             max_iter=0)  # one gain, one short check run, no BMI

FUNCTIONS = ("load_robot", "optimize", "analyze", "stabilize", "simulate", "playback",
             "robustness", "plot")
TYPES = ("Gait", "GaitCycle", "ProblemOptions", "SolverOptions", "AnalyzeOptions",
         "StabilizeOptions", "SimulateOptions", "PlaybackOptions", "RobustnessOptions",
         "PlotOptions", "OptimizeResult", "AnalyzeResult", "StabilizeResult", "SimulateResult",
         "PlaybackResult", "RobustnessResult", "PlotResult", "Progress", "ProgressBar",
         "TextProgress", "QuadhzdError", "OptionsError", "optimize_stable")


@contextlib.contextmanager
def captured():
    """What the block writes to stdout and stderr, Python's and the file descriptors' (C code),
    as ``box.out`` once the block ends."""
    box = SimpleNamespace(out="")
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        sys.stdout.flush(), sys.stderr.flush()
        saved = os.dup(1), os.dup(2)
        os.dup2(tmp.fileno(), 1), os.dup2(tmp.fileno(), 2)
        text = io.StringIO()
        try:
            with contextlib.redirect_stdout(text), contextlib.redirect_stderr(text):
                yield box
        finally:
            sys.stdout.flush(), sys.stderr.flush()
            os.dup2(saved[0], 1), os.dup2(saved[1], 2)
            os.close(saved[0]), os.close(saved[1])
            tmp.seek(0)
            box.out = text.getvalue() + tmp.read().decode(errors="replace")


def files(folder):
    return sorted(p.relative_to(folder) for p in Path(folder).rglob("*"))


@pytest.fixture(scope="module")
def flow(tmp_path_factory):
    """optimize -> analyze -> stabilize -> simulate -> plot from the top-level names, in an
    empty current folder, everything it prints captured."""
    cwd = tmp_path_factory.mktemp("cwd")
    gaits = files(ROOT / "gaits")
    events = []
    with pytest.MonkeyPatch.context() as mp, captured() as box:
        mp.chdir(cwd)
        design = q.optimize("walk", options={"nodes": 4})
        analysis = q.analyze(design)
        stable = q.stabilize(design, options=q.StabilizeOptions(**CHEAP), callbacks=events.append)
        run = q.simulate(stable, options=q.SimulateOptions(steps=3, perturb=0.01))
        figures = q.plot(stable, options=q.PlotOptions(kind="footfall"))
    return SimpleNamespace(design=design, analysis=analysis, stable=stable, run=run,
                           figures=figures, events=events, printed=box.out, cwd=cwd,
                           written=files(cwd), gaits_changed=files(ROOT / "gaits") != gaits)


# ------------------------------------------------------------------------------ the names
def test_every_public_name_is_exported():
    for name in FUNCTIONS + TYPES:
        assert name in q.__all__, name
        assert getattr(q, name) is not None, name
    for name in FUNCTIONS:
        assert callable(getattr(q, name)), name
    assert q.load_robot().name == "vision60"  # no argument: the Vision 60
    assert issubclass(q.OptionsError, q.QuadhzdError)


def test_import_quadhzd_stays_cheap():
    code = ("import sys, quadhzd; before = set(sys.modules); quadhzd.StabilizeOptions(); "
            "print(sorted(m for m in ('casadi', 'pinocchio', 'matplotlib', 'cvxpy', 'mujoco') "
            "if m in sys.modules)); print('quadhzd.api' in before)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.split("\n")[:2] == ["[]", "False"], res.stdout


def test_playback_is_the_package_and_called_the_function():
    from quadhzd import playback as pb  # the package, as before

    assert pb.PlaybackResult.__module__ == "quadhzd.playback.run"
    assert callable(q.playback) and q.playback is pb
    assert list(inspect.signature(q.playback).parameters) == ["gait", "robot", "options", "callbacks"]


def test_the_robot_free_bmi_has_its_own_name():
    import quadhzd.stability as st
    from quadhzd.stability.core import bmi

    assert st.bmi_stabilize is bmi.stabilize and st.stabilize is st.bmi_stabilize
    assert q.stabilize is not st.bmi_stabilize  # the gait-level one is the top-level name


@pytest.mark.parametrize("name", ["analyze", "stabilize", "simulate", "playback", "robustness", "plot"])
def test_one_argument_convention(name):
    params = inspect.signature(getattr(q.api, name)).parameters
    assert list(params) == ["gait", "robot", "options", "callbacks"]
    assert params["robot"].default is None
    assert params["options"].kind is params["callbacks"].kind is inspect.Parameter.KEYWORD_ONLY


def test_optimize_takes_the_gait_first():
    params = inspect.signature(q.optimize).parameters
    assert list(params)[:2] == ["gait", "robot"] and params["gait"].default == "trot"
    assert all(params[k].kind is inspect.Parameter.KEYWORD_ONLY
               for k in ("options", "solver", "warm", "callbacks"))


# ------------------------------------------------------------------------------ options
@pytest.mark.parametrize("kind, fields, message", [
    (q.StabilizeOptions, {"target": 2}, "StabilizeOptions.target: expected a number in (0, 1], got 2"),
    (q.StabilizeOptions, {"max_iter": -1}, "StabilizeOptions.max_iter: expected an integer in [0, 1000], got -1"),
    (q.StabilizeOptions, {"check_pushes": ()}, "StabilizeOptions.check_pushes: expected a non-empty"),
    (q.StabilizeOptions, {"law": "vc", "epsilon": 20.0}, "StabilizeOptions.epsilon: belongs to the io law"),
    (q.StabilizeOptions, {"region": "yes"}, "StabilizeOptions.region: expected True or False, got 'yes'"),
    (q.StabilizeOptions, {"output": 3}, "StabilizeOptions.output: expected a path"),
    (q.AnalyzeOptions, {"law": "lqr"}, "AnalyzeOptions.law: expected one of 'io', 'vc', 'vc+ff', 'pd' or None"),
    (q.AnalyzeOptions, {"law": "vc", "liftoff": "time"}, "AnalyzeOptions.liftoff: an option of the io law"),
    (q.AnalyzeOptions, {"measure": "bullet"}, "AnalyzeOptions.measure: expected one of 'mujoco' or None"),
    (q.AnalyzeOptions, {"measure": "mujoco", "nominal": True}, "AnalyzeOptions.measure: measures the gait's"),
    (q.AnalyzeOptions, {"measure_push": 0}, "AnalyzeOptions.measure_push: expected a number in (0, 100]"),
    (q.StabilizeOptions, {"workers": 10001}, "StabilizeOptions.workers: expected an integer in [1, 10000]"),
    (q.StabilizeOptions, {"plot_dir": 3}, "StabilizeOptions.plot_dir: expected a path"),
    (q.SimulateOptions, {"steps": 0}, "SimulateOptions.steps: expected an integer in [1, 10000], got 0"),
    (q.SimulateOptions, {"perturb": float("nan")}, "SimulateOptions.perturb: expected a number in [0, 10]"),
    (q.SimulateOptions, {"controller": "pd", "nominal": True}, "SimulateOptions.nominal: only with"),
    (q.PlaybackOptions, {"seconds": 0}, "PlaybackOptions.seconds: expected a number in (0, 3600], got 0"),
    (q.PlaybackOptions, {"controller": "pd", "switching": "contact"}, "PlaybackOptions.switching: the pd"),
    (q.PlaybackOptions, {"engine": "bullet"}, "PlaybackOptions.engine: expected one of 'mujoco', got"),
    (q.RobustnessOptions, {"controllers": ("pd", "lqr")}, "RobustnessOptions.controllers: expected names"),
    (q.RobustnessOptions, {"workers": True}, "RobustnessOptions.workers: expected an integer in [1, 256]"),
    (q.PlotOptions, {"kind": "orbit"}, "PlotOptions.kind: expected one of 'all', 'phase'"),
])
def test_options_errors_name_the_field(kind, fields, message):
    with pytest.raises(OptionsError) as info:
        kind(**fields)
    text = str(info.value)
    assert text.startswith(message), text
    assert "\n" not in text and "--" not in text  # one line, no CLI flag
    field = text.split(":", 1)[0].split(".", 1)[1]
    assert info.value.field == field


def test_options_are_frozen_and_validated_again_on_replace():
    opts = q.StabilizeOptions()
    with pytest.raises(FrozenInstanceError):
        opts.target = 0.5
    assert replace(opts, target=0.5).target == 0.5
    with pytest.raises(OptionsError, match=r"^StabilizeOptions\.target:"):
        replace(opts, target=0.0)
    assert q.RobustnessOptions(controllers="pd").controllers == ("pd",)  # one name: a tuple
    assert q.StabilizeOptions(output="x.npz").output == Path("x.npz")


def test_options_as_a_mapping():
    with pytest.raises(OptionsError, match=r"^AnalyzeOptions: unknown field 'lwa'"):
        q.analyze(WALK, options={"lwa": "io"})
    with pytest.raises(OptionsError, match=r"^options: expected a AnalyzeOptions"):
        q.analyze(WALK, options=q.StabilizeOptions())
    with pytest.raises(OptionsError, match=r"^nodes: expected an integer >= 2"):
        q.optimize("walk", options={"nodes": 1})  # ProblemOptions' own message: the field


def test_lower_layer_errors_are_named_by_the_options_field():
    from quadhzd.api.functions import _named

    with pytest.raises(OptionsError) as info, _named(q.StabilizeOptions):
        raise OptionsError("workers", "workers: expected an integer >= 1, got 0")
    assert str(info.value) == "StabilizeOptions.workers: expected an integer >= 1, got 0"
    with pytest.raises(OptionsError, match="^bmi: x"), _named(q.StabilizeOptions):
        raise OptionsError("bmi", "bmi: x")  # not a field of the class: left as it is


def test_outputs_are_checked_before_any_work(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(OptionsError, match=r"^StabilizeOptions\.output: folder .* does not exist"):
        q.stabilize(WALK, options={"output": tmp_path / "none" / "x.npz"})
    with pytest.raises(OptionsError, match=r"^StabilizeOptions\.output: .* is the input file"):
        q.stabilize(WALK, options={"output": WALK})
    with pytest.raises(OptionsError, match=r"^StabilizeOptions\.plot_dir: folder .* does not exist") as info:
        q.stabilize(WALK, options={"plot_dir": tmp_path / "none"})  # pictures: into a folder there is
    assert info.value.field == "plot_dir"
    assert files(tmp_path) == []


# ------------------------------------------------------------------------------ arguments
def test_gait_and_robot_arguments(flow):
    with pytest.raises(QuadhzdError, match=r"^gait: expected a Gait, the path of a .npz"):
        q.analyze(42)
    with pytest.raises(QuadhzdError, match=r"^robot: the gait 'walk' was designed for 'vision60'"):
        q.simulate(WALK, "go2")
    with pytest.raises(QuadhzdError, match=r"^gait: 'trto' is not a built-in gait"):
        q.optimize("trto")
    with pytest.raises(QuadhzdError, match=r"^warm: a walk gait"):
        q.optimize("trot", warm=flow.design)
    failed = replace(flow.stable, gait=None, status="failed", ok=False)
    with pytest.raises(QuadhzdError, match=r"^gait: this StabilizeResult holds no gait \(status failed\)"):
        q.simulate(failed)


def test_a_result_passes_its_robot_on(flow):
    assert flow.analysis.robot is flow.design.robot is flow.stable.robot is flow.run.robot


# ------------------------------------------------------------------------------ the flow
def test_the_flow_prints_nothing_and_writes_nothing(flow):
    assert flow.printed == ""
    assert flow.written == [] and not flow.gaits_changed


def test_the_flow_returns_typed_results_with_real_values(flow):
    d, a, s, r = flow.design, flow.analysis, flow.stable, flow.run
    assert isinstance(d, q.OptimizeResult) and d.success and d.iterations > 0
    assert isinstance(d.gait, q.Gait) and d.gait.gait == "walk" and d.gait.robot == "vision60"
    assert isinstance(a, q.AnalyzeResult) and a.law == "io" and a.controller == "nominal"
    assert a.eigenvalues.shape == (33,) and abs(a.eigenvalues[0]) == pytest.approx(a.rho)
    assert np.all(np.diff(np.abs(a.eigenvalues)) <= 1e-12) and 0.5 < a.rho < 0.9 and a.stable
    assert isinstance(s, q.StabilizeResult) and s.status == "already_stable" and s.ok
    assert s.rho_after == pytest.approx(a.rho, rel=1e-6) and s.epsilon == 10 and s.output is None
    assert s.checks[0]["converged"] and s.gait.meta["stability"]["stable"] is True
    assert isinstance(s.gait, q.Gait) and s.gait is not d.gait and "H0" in s.gait.extras
    assert isinstance(r, q.SimulateResult) and r.ok and r.half_cycles == 3
    assert r.controller == "io" and r.outputs == "stabilized" and r.start == "fixed_point"
    assert r.errors.size == 4 and r.errors[-1] < 0.2 * r.errors[0]  # converging to x*
    assert isinstance(flow.figures, q.PlotResult) and list(flow.figures) == ["footfall"]


def test_stabilize_writes_only_the_file_it_is_given(tmp_path, monkeypatch, capfd):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "walk_stable.npz"
    res = q.stabilize(WALK, options=q.StabilizeOptions(output=out, **CHEAP))
    assert res.ok and res.output == out and files(tmp_path) == [Path(out.name)]
    back = q.Gait.load(out)
    np.testing.assert_array_equal(back.extras["xi"], res.gait.extras["xi"])
    assert back.meta["stability"]["status"] == "already_stable"
    assert capfd.readouterr() == ("", "")


def test_a_failed_stabilization_writes_nothing(tmp_path, monkeypatch, capfd):
    monkeypatch.chdir(tmp_path)
    res = q.stabilize(TROT5, options=q.StabilizeOptions(output=tmp_path / "t.npz", **CHEAP))
    assert res.status == "failed" and not res.ok and res.gait is None and res.output is None
    assert res.rho_after > 1  # this trot is unstable at its own gain, and no BMI ran
    assert files(tmp_path) == [] and capfd.readouterr() == ("", "")
    with pytest.raises(QuadhzdError, match="^save: no stabilized gait"):
        res.save(tmp_path / "x.npz")
    assert "FAILED" not in repr(res) and "NOT stable" in repr(res)


def test_optimize_takes_a_gait_cycle():
    from quadhzd.hybrid import builtin_cycle

    res = q.optimize(builtin_cycle("walk"), options={"nodes": 4}, solver={"max_iter": 2})
    assert isinstance(res, q.OptimizeResult) and not res.success
    assert res.status == "Maximum_Iterations_Exceeded" and res.iterations == 2
    assert res.gait.gait == "walk" and res.worst  # the failed iterate, with its violations
    assert "violation 1" in repr(res) and repr(res).startswith("OptimizeResult: FAILED")


# ------------------------------------------------------------------------------ progress
def test_callbacks_receive_the_progress(flow):
    ev = flow.events
    assert all(isinstance(e, q.Progress) and e.stage == "stabilize" for e in ev)
    assert ev[0].kind == "start" and ev[0].fraction == 0.0
    assert ev[-1].kind == "done" and ev[-1].fraction == 1.0 and "already_stable" in ev[-1].message
    lines = [e.message for e in ev if e.kind == "message"]
    assert any(line.startswith("[check] push 0.1 %") for line in lines), lines
    assert any("spectral radius" in line for line in lines)


def test_optimize_sends_its_iterations():
    events = []
    q.optimize("walk", options={"nodes": 4}, solver={"max_iter": 3}, callbacks=events.append)
    its = [e for e in events if e.kind == "iteration"]
    assert [e.event.iteration for e in its] == [0, 1, 2, 3]
    assert "objective" in its[0].message and events[-1].kind == "done"


def test_text_progress_prints_the_lines():
    lines = []
    show = q.TextProgress(printer=lines.append)
    for p in (q.Progress("analyze", "go", 0.0, "start"), q.Progress("analyze", "[analyze] a"),
              q.Progress("analyze", "odd", kind="warning"), q.Progress("analyze", "end", 1.0, "done")):
        show(p)
    assert lines == ["[analyze] a", "warning: odd"]
    edges = []
    q.TextProgress(printer=edges.append, edges=True)(q.Progress("analyze", "go", 0.0, "start"))
    assert edges == ["go"]
    lines, warned = [], []  # warnings apart, bare (the command line puts them on stderr)
    show = q.TextProgress(printer=lines.append, warn=warned.append)
    show(q.Progress("analyze", "odd", kind="warning")), show(q.Progress("analyze", "[analyze] a"))
    assert lines == ["[analyze] a"] and warned == ["odd"]
    with pytest.raises(TypeError, match="warn must be callable"):
        q.TextProgress(warn="stderr")


def test_a_run_says_what_it_did_instead_and_a_urdf_mismatch_names_the_file(tmp_path):
    """simulate's notes (no fixed point of the vc law stored: the run starts from the first
    state) are lines of the run, in ``result.notes`` too; a gait of another version of its
    robot's URDF is a warning that names the file."""
    g = dataclasses.replace(q.Gait.load(WALK), urdf_sha256="f" * 64)
    path = g.save(tmp_path / "other_urdf.npz")
    events = []
    res = q.simulate(path, options={"controller": "vc", "steps": 1}, callbacks=events.append)
    warnings = [e.message for e in events if e.kind == "warning"]
    notes = [e.message for e in events if e.kind == "message"]
    assert warnings == [f"{path} was designed on another version of the vision60 URDF"]
    assert len(notes) == 1 and "stores no fixed point of the vc law" in notes[0]
    assert res.notes == tuple(notes) and res.start == "first_state"
    assert res.run.as_dict()["controller"] == "vc"  # the lower layer's run, kept


def test_progress_bar_without_tqdm_or_widgets_draws_text(monkeypatch):
    monkeypatch.setitem(sys.modules, "tqdm", None)  # as if not installed
    monkeypatch.setitem(sys.modules, "tqdm.auto", None)
    monkeypatch.setitem(sys.modules, "ipywidgets", None)
    stream = io.StringIO()
    bar = q.ProgressBar(stream=stream)
    bar(q.Progress("robustness", "start", 0.0, "start"))
    assert bar._kind == "text"
    bar(q.Progress("robustness", "run 1 of 2", 0.5))
    bar(q.Progress("robustness", "done", 1.0, "done"))
    text = stream.getvalue()
    assert " 50 %" in text and "100 %" in text and text.endswith("\n")
    assert max(len(line) for line in text.replace("\r", "\n").splitlines()) <= 100


def test_a_callback_must_be_callable():
    with pytest.raises(OptionsError, match="^callbacks: expected callables"):
        q.analyze(WALK, callbacks=[1])


# ------------------------------------------------------------------------------ results
def _results(flow):
    return [flow.design, flow.analysis, flow.stable, flow.run, flow.figures]


def test_results_fit_one_screen_and_show_as_html(flow):
    for res in _results(flow):
        text = repr(res)
        lines = text.splitlines()
        assert 3 <= len(lines) <= 25 and max(map(len, lines)) <= 100, text
        assert lines[0].startswith(type(res).__name__)
        page = res._repr_html_()
        assert page.startswith("<table>") and page.endswith("</table>") and page.count("<tr>") >= 2
    assert f"{flow.analysis.rho:.5f}" in repr(flow.analysis)
    assert "already_stable" in repr(flow.stable) and "written          nothing" in repr(flow.stable)


def test_results_are_frozen(flow):
    for res in _results(flow):
        with pytest.raises(FrozenInstanceError):
            res.gait = None if not isinstance(res, q.PlotResult) else res.paths


def test_results_draw_figures_and_save_only_when_asked(flow, tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    monkeypatch.chdir(tmp_path)
    for fig in (flow.design.plot(), flow.analysis.plot(), flow.stable.plot(),
                flow.stable.plot("spectrum"), flow.run.plot(), flow.figures["footfall"]):
        assert isinstance(fig, Figure) and fig.axes
    assert files(tmp_path) == []
    # the spectrum: the eigenvalues drawn are the result's
    pts, = [ln for ln in flow.analysis.plot().axes[0].lines if ln.get_label().startswith("io law")]
    np.testing.assert_allclose(sorted(pts.get_xdata()), sorted(flow.analysis.eigenvalues.real))
    flow.run.plot(path=tmp_path / "run.png")
    assert files(tmp_path) == [Path("run.png")] and (tmp_path / "run.png").stat().st_size > 1000


def test_plot_saves_into_the_folder_it_is_given(tmp_path):
    res = q.plot(WALK, options=q.PlotOptions(kind="body", output=tmp_path / "pics", dpi=20))
    assert [p.name for p in res.paths] == ["body.png"] and res.paths[0].is_file()
    every = q.plot(WALK)
    assert len(every) == 12 + 5 and "joints" in every and "phase_FL_knee" in every


# ------------------------------------------------------------------------------ MuJoCo
def test_playback_and_robustness(tmp_path, monkeypatch, capfd):
    pytest.importorskip("mujoco")
    monkeypatch.chdir(tmp_path)
    run = q.playback(WALK, options=q.PlaybackOptions(seconds=0.5))
    assert isinstance(run, q.PlaybackResult) and run.survived and run.controller == "pd"
    assert run.t_end == pytest.approx(0.5) and run.mean_speed > 0 and files(tmp_path) == []
    events = []
    opts = q.RobustnessOptions(seconds=0.5, controllers=("pd",), scenarios=("nominal", "push_lat_5Ns"),
                               output=tmp_path / "rob")
    rob = q.robustness(WALK, options=opts, callbacks=events.append)
    assert [r.scenario for r in rob.rows] == ["nominal", "push_lat_5Ns"] and rob.kind == "suite"
    assert [p.name for p in rob.files] == ["vision60_walk_robustness.csv", "vision60_walk_robustness.png"]
    assert all(p.is_file() for p in rob.files)
    assert [e.fraction for e in events if e.kind == "message"] == [0.5, 1.0]
    for res in (run, rob):
        lines = repr(res).splitlines()
        assert len(lines) <= 25 and max(map(len, lines)) <= 100 and res._repr_html_().startswith("<table>")
    assert run.plot().axes and rob.plot().axes
    margins = q.robustness(WALK, options={"margins": True, "scenarios": "friction", "controllers": "pd",
                                          "seconds": 0.5})
    (m,) = margins.margins
    assert margins.kind == "margins" and m.family == "friction" and m.value is not None
    assert 0 < m.value < 0.6 and "friction" in repr(margins) and margins.plot().axes
    assert files(tmp_path) == [Path("rob"), *(Path("rob") / p.name for p in rob.files)]
    assert capfd.readouterr() == ("", "")

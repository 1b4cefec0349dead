"""optimize_stable (NLP -> stabilize -> NLP with stronger margins) and ``optimize --stable``.

One real end-to-end design (the Vision 60 walk at 4 nodes, stable with its nominal outputs at
epsilon 10), one real warm-started re-solve with stubbed stabilization, and the bookkeeping of
failed rounds and of the command line with stubs (fast).
"""

import copy
import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace

import pytest

import quadhzd
import quadhzd.opt
from quadhzd.cli.app import main
from quadhzd.errors import QuadhzdError
from quadhzd.io.gaitfile import Gait
from quadhzd.io.parts import StabilizedController
from quadhzd.model.robot import load_robot
from quadhzd.opt import ProblemOptions, Verbose
from quadhzd.stability import design
from quadhzd.stability.design import MARGIN_SCHEDULE, MARGINS, optimize_stable

DATA = Path(__file__).parent / "data"
# the epsilon scan (20, 40, 70, 100) is skipped to keep the test short: at 10 the walk is stable
# (spectral radius 0.73; at 20 and above it is not)
FAST = dict(region=False, check_steps=10, epsilons=(10.0,))


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


@pytest.fixture(scope="module")
def trot():
    return Gait.load(DATA / "vision60_trot_n5.npz")


def test_library_route():
    assert quadhzd.optimize_stable is optimize_stable


def test_walk_is_stable_in_round_0(robot):
    d = optimize_stable(robot, "walk", ProblemOptions(nodes=4), stabilize_options=FAST)
    assert d.success and d.result.success and d.report.status == "already_stable"
    st = d.stable.controller.certificate
    assert st["stable"] is True and st["design_round"] == 0
    assert len(st["design_rounds"]) == 1 and d.rounds == st["design_rounds"]
    r = d.rounds[0]
    assert r["round"] == 0 and r["nlp"] == "Solve_Succeeded" and r["stabilize"] == "already_stable"
    assert r["margins"] == {n: getattr(ProblemOptions(), n) for n in MARGINS}
    assert r["rho_after"] < 0.9 and r["epsilon"] == 10.0 and not r["warm_start"]
    assert all(c["converged"] for c in r["checks"])
    json.dumps(d.rounds, allow_nan=False)
    assert d.gait.controller is None  # the nominal gait claims nothing


def _fake_report(gait, ok):
    out = dataclasses.replace(gait, controller=StabilizedController(certificate={"stable": ok}))
    return SimpleNamespace(status="stabilized" if ok else "not_converged", ok=ok,
                           rho_before=1.3, rho_after=0.6 if ok else 0.8, epsilon=20.0,
                           checks=[], region={}, gait=out)


def test_failed_round_0_resolves_with_stronger_margins_warm_started(robot, monkeypatch):
    solves, stabilized = [], []
    real = quadhzd.opt.optimize

    def spy(robot_, gait, options, solver=None, *, callbacks=None, warm=None, cycle=None):
        res = real(robot_, gait, options, solver, warm=warm, cycle=cycle)
        solves.append(SimpleNamespace(options=options, warm=warm, result=res))
        return res

    def fake_stabilize(gait, **kw):
        stabilized.append((gait, kw))
        return _fake_report(gait, ok=len(stabilized) == 2)

    monkeypatch.setattr(quadhzd.opt, "optimize", spy)
    monkeypatch.setattr(design, "stabilize", fake_stabilize)
    lines = []
    d = optimize_stable(robot, "walk", ProblemOptions(nodes=4), target=0.8, rounds=1,
                        stabilize_options=dict(max_iter=3), callbacks=[Verbose(lines.append)])
    assert d.success and len(solves) == 2 and len(stabilized) == 2
    r0, r1 = solves
    assert r0.warm is None and r1.warm is r0.result.gait  # warm-started from round 0's gait
    assert r1.result.success
    for n in MARGINS:
        assert getattr(r1.options, n) == MARGIN_SCHEDULE[0][n]
        assert getattr(r0.options, n) == getattr(ProblemOptions(), n)
    assert r1.options.nodes == 4  # everything else as given
    assert stabilized[0][0] is r0.result.gait and stabilized[1][0] is r1.result.gait
    kw = stabilized[0][1]
    assert kw["target"] == 0.8 and kw["max_iter"] == 3 and kw["robot"] is robot and not kw["save"]
    assert [r["stabilize"] for r in d.rounds] == ["not_converged", "stabilized"]
    assert [r["warm_start"] for r in d.rounds] == [False, True]
    assert d.rounds[1]["margins"] == MARGIN_SCHEDULE[0]
    assert d.gait is r1.result.gait and d.stable.controller.certificate["design_round"] == 1
    assert len(d.stable.controller.certificate["design_rounds"]) == 2
    assert any("round 1: re-solving with stronger margins" in m for m in lines)


def _fake_optimize(trot, success, calls):
    def fake(robot_, gait, options, solver=None, *, callbacks=None, warm=None, cycle=None):
        g = copy.deepcopy(trot)
        calls.append(SimpleNamespace(options=options, warm=warm, gait=g))
        return SimpleNamespace(success=success, gait=g, worst=[],
                               status="Solve_Succeeded" if success else "Maximum_Iterations_Exceeded",
                               stats=[SimpleNamespace(cost=1.0, iterations=3)])
    return fake


def test_every_nlp_fails(robot, trot, monkeypatch):
    calls = []
    monkeypatch.setattr(quadhzd.opt, "optimize", _fake_optimize(trot, False, calls))
    monkeypatch.setattr(design, "stabilize", lambda *a, **k: pytest.fail("stabilized a failed NLP"))
    d = optimize_stable(robot, "trot")
    assert not d.success and d.stable is None and d.report is None
    assert d.result is not None and not d.result.success and d.gait is calls[-1].gait
    assert len(d.rounds) == len(MARGIN_SCHEDULE) + 1
    assert all(r["stabilize"] == "skipped (NLP failed)" for r in d.rounds)
    assert all(c.warm is None for c in calls)  # nothing solved to warm-start from


def test_every_stabilization_fails(robot, trot, monkeypatch):
    calls = []
    monkeypatch.setattr(quadhzd.opt, "optimize", _fake_optimize(trot, True, calls))
    monkeypatch.setattr(design, "stabilize", lambda g, **k: _fake_report(g, ok=False))
    # margins never weaker than the options given
    d = optimize_stable(robot, "trot", ProblemOptions(min_normal_force=0.1))
    assert not d.success and d.stable is None
    assert d.report.status == "not_converged" and d.gait is calls[-1].gait
    assert [c.options.min_normal_force for c in calls] == [0.1, 0.1, 0.15]
    assert [c.options.strike_speed for c in calls] == [0.1, 0.15, 0.25]
    assert calls[1].warm is calls[0].gait and calls[2].warm is calls[1].gait
    json.dumps(d.as_dict(), allow_nan=False)


def test_stabilize_error_is_logged_and_the_gait_kept(robot, trot, monkeypatch):
    calls = []
    monkeypatch.setattr(quadhzd.opt, "optimize", _fake_optimize(trot, True, calls))

    def boom(g, **k):
        raise QuadhzdError("the closed loop does not complete a half cycle")

    monkeypatch.setattr(design, "stabilize", boom)
    d = optimize_stable(robot, "trot", rounds=0)
    assert not d.success and d.stable is None and d.report is None and d.gait is calls[0].gait
    assert len(d.rounds) == 1 and d.rounds[0]["stabilize"].startswith("error: the closed loop")


@pytest.mark.parametrize("kw, message", [
    (dict(target=0), "target"), (dict(target=float("nan")), "target"),
    (dict(rounds=3), "rounds"), (dict(rounds=-1), "rounds"),
    (dict(stabilize_options=dict(nosuch=1)), "nosuch"),
])
def test_bad_arguments_raise_before_solving(robot, monkeypatch, kw, message):
    monkeypatch.setattr(quadhzd.opt, "optimize", lambda *a, **k: pytest.fail("solved"))
    with pytest.raises(QuadhzdError, match=message):
        optimize_stable(robot, "walk", **kw)


# ----------------------------------------------------------------------------- the CLI
@pytest.fixture
def no_solve(monkeypatch):
    fail = lambda *a, **k: pytest.fail("solved before checking the output paths")  # noqa: E731
    monkeypatch.setattr(quadhzd.opt, "optimize", fail)
    monkeypatch.setattr(design, "optimize_stable", fail)


@pytest.mark.parametrize("case, message", [
    ("directory", "is a directory"),
    ("missing", "does not exist"),
    ("stable_is_directory", "is a directory"),
    ("save_failed_is_output", "--save-failed"),
    ("save_failed_is_stable", "--save-failed"),
])
def test_cli_bad_output_paths_exit_2_before_solving(tmp_path, capsys, no_solve, case, message):
    out = tmp_path / "walk.npz"
    args = {"directory": ["-o", str(tmp_path)],
            "missing": ["-o", str(tmp_path / "nope" / "walk.npz")],
            "stable_is_directory": ["-o", str(out)],
            "save_failed_is_output": ["-o", str(out), "--save-failed", str(out)],
            "save_failed_is_stable": ["-o", str(out), "--save-failed",
                                      str(tmp_path / "walk_stable.npz")]}[case]
    if case == "stable_is_directory":
        (tmp_path / "walk_stable.npz").mkdir()
    assert main(["optimize", "--gait", "walk", "--stable", "-q", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and err[0].startswith("quadhzd: error:")
    assert not out.is_file()


def test_cli_stable_options_need_stable(capsys, no_solve):
    assert main(["optimize", "--target", "0.8"]) == 2
    assert "--target: only with --stable" in capsys.readouterr().err


def _fake_design(trot, success):
    def fake(robot_, gait, options, solver, *, target, rounds, callbacks, cycle=None, warm=None):
        assert warm is None  # no --warm-start given
        assert gait == "walk" and options.nodes == 4 and target == 0.8 and rounds == 1
        res = SimpleNamespace(gait=copy.deepcopy(trot), success=True, status="Solve_Succeeded",
                              worst=[])
        rounds_log = [{"round": 0, "margins": {n: getattr(options, n) for n in MARGINS},
                       "nlp": "Solve_Succeeded", "stabilize": "not_converged", "rho_before": 1.2,
                       "rho_after": 0.7, "epsilon": 20.0},
                      {"round": 1, "margins": dict(MARGIN_SCHEDULE[0]), "nlp": "Solve_Succeeded",
                       "stabilize": "stabilized" if success else "failed", "rho_before": 1.1,
                       "rho_after": 0.6, "epsilon": 40.0}]
        rep = _fake_report(res.gait, success)
        return design.StableDesign(success, res.gait, rep.gait if success else None, rep, res,
                                   rounds_log)
    return fake


@pytest.mark.parametrize("success", [True, False])
def test_cli_stable_writes_both_files_only_on_success(tmp_path, capsys, monkeypatch, trot, success):
    monkeypatch.setattr(design, "optimize_stable", _fake_design(trot, success))
    out = tmp_path / "walk.npz"
    code = main(["optimize", "--gait", "walk", "--nodes", "4", "--stable", "--target", "0.8",
                 "--stable-rounds", "1", "-q", "-o", str(out)])
    cap = capsys.readouterr()
    rounds = [line for line in cap.out.splitlines() if line.startswith("round ")]
    assert len(rounds) == 2
    assert "NLP Solve_Succeeded" in rounds[1] and "rho 1.1000 -> 0.6000; epsilon 40" in rounds[1]
    assert "min_normal_force 0.08" in rounds[1]
    stable = tmp_path / "walk_stable.npz"
    if success:
        assert code == 0 and out.is_file() and stable.is_file()
        assert Gait.load(stable).controller.certificate["stable"] is True
    else:
        assert code == 1 and not out.exists() and not stable.exists()
        assert "no gait file written" in cap.err


def test_cli_stable_json_prints_one_object(tmp_path, capsys, monkeypatch, trot):
    monkeypatch.setattr(design, "optimize_stable", _fake_design(trot, True))
    out = tmp_path / "walk.npz"
    assert main(["optimize", "--gait", "walk", "--nodes", "4", "--stable", "--target", "0.8",
                 "--stable-rounds", "1", "--json", "-o", str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["success"] and len(doc["rounds"]) == 2
    assert doc["output"] == str(out) and doc["stable_output"] == str(tmp_path / "walk_stable.npz")

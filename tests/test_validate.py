"""stabilize's physics check (quadhzd.playback.validate): the input and the result played side
by side in MuJoCo, stored in the file, and a result measured worse is not written as stabilized."""

import copy

import pytest

from quadhzd.errors import OptionsError
from quadhzd.io.gaitfile import Gait
from quadhzd.model.robot import load_robot
from quadhzd.playback import validate as va
from quadhzd.stability import synthesis, verification

from clicontract import GAITS

pytest.importorskip("mujoco")


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


@pytest.fixture(scope="module")
def walks():
    return Gait.load(GAITS / "vision60_walk.npz"), Gait.load(GAITS / "vision60_walk_stable.npz")


def test_quick_check_plays_both_files_on_the_fixed_set(robot, walks):
    chk = va.physics_check(*walks, robot, mode="quick", law="vc", seconds=1.5)
    names = ["nominal", "push_forward=10@0", "push_lateral=10@0", "step_up=0.02",
             "step_down=0.02", "friction=0.4", "noise=0.005"]
    assert list(chk.before) == names and list(chk.after) == names
    assert chk.worse == (sum(chk.after.values()) < sum(chk.before.values()))
    assert [r["controller"] for r in chk.detail["input"]] == ["vc"] * 7
    d = chk.as_dict()
    assert d["mode"] == "quick" and d["law"] == "vc" and d["seconds"] == 1.5
    assert any("input survives" in line for line in chk.lines())


def test_physics_for():
    assert va.physics_for("none") is None
    f = va.physics_for("margins", 3.0)
    assert f.func is va.physics_check and f.keywords == {"mode": "margins", "seconds": 3.0}


def test_none_claims_nothing(robot, walks):
    chk = va.physics_check(*walks, robot, mode="none")
    assert chk.before == {} and not chk.worse and "no robustness is claimed" in chk.lines()[0]
    with pytest.raises(OptionsError, match="validate: expected one of quick, margins, none"):
        va.check_mode("fast")


def _fake(worse):
    def check(before, after, robot, **kw):  # the signature stabilize calls
        c = va.PhysicsCheck("quick", kw["law"], 10.0, {"nominal": True, "step_up=0.02": True},
                            {"nominal": True, "step_up=0.02": not worse}, worse=worse)
        return c
    return check


@pytest.mark.parametrize("worse, allow, status", [(True, False, "worse_in_physics"),
                                                  (True, True, "stabilized"),
                                                  (False, False, "stabilized")])
def test_a_result_measured_worse_is_not_stabilized(robot, walks, monkeypatch, worse, allow, status):
    rep = synthesis.StabilizeReport(status="stabilized", analysis=None)
    lines, before = [], copy.deepcopy(walks[1].controller.certificate)
    out = verification._validate(walks[0], walks[1], rep, robot, _fake(worse), allow, lines.append)
    cert = out.controller.certificate
    assert rep.status == status and rep.ok == (status == "stabilized")
    assert cert["physics"]["worse"] is worse
    assert rep.as_dict()["physics"]["after"]["step_up=0.02"] is (not worse)
    assert walks[1].controller.certificate == before  # a new gait: the input is not changed
    if status == "worse_in_physics":
        assert cert["status"] == "worse_in_physics"
        assert cert["stable"] is False and out.law is None  # certifies nothing
        assert any("measures WORSE" in x for x in lines) and rep.exit_code == 1


def test_the_input_is_played_once_for_several_results(robot, walks, monkeypatch):
    """``reuse``: a second result against the same input takes the first check's input
    measurement (its rows and verdicts) instead of playing the input again; a check of another
    law or run length is refused."""
    calls = []
    real = va.run_suite

    def counting(gait, *a, **kw):
        calls.append(gait)
        return real(gait, *a, **kw)

    monkeypatch.setattr(va, "run_suite", counting)
    first = va.physics_check(*walks, robot, mode="quick", law="vc", seconds=1.5)
    assert calls == [walks[0], walks[1]]
    second = va.physics_check(walks[0], walks[0], robot, mode="quick", law="vc", seconds=1.5,
                              reuse=first)
    assert calls == [walks[0], walks[1], walks[0]]  # the result only
    assert second.before == first.before and second.detail["input"] == first.detail["input"]
    with pytest.raises(ValueError, match="reuse"):
        va.physics_check(*walks, robot, mode="quick", law="vc", seconds=2.0, reuse=first)


def test_the_certified_candidate_that_survives_most_is_chosen(walks):
    """choose_by_physics: the most scenarios survived wins, ties to the smallest feedback; the
    input is measured once (every later check reuses the first); the report records each."""
    seen = []

    def physics(before, after, robot, *, law, law_before, workers, log, reuse):
        seen.append(reuse)
        got = {"a": True, "b": after["score"] > 1, "c": after["score"] > 2}
        return va.PhysicsCheck("quick", law, 10.0, {"a": True, "b": True, "c": False}, got)

    cands = [dict(norm=1.4, rate=0.83, gait={"score": 2}), dict(norm=0.9, rate=0.86, gait={"score": 3}),
             dict(norm=0.8, rate=0.87, gait={"score": 3}), dict(norm=0.7, rate=0.88, gait={"score": 1})]
    rep = synthesis.StabilizeReport(status="failed", analysis=None)
    k = synthesis.choose_by_physics(walks[0], cands, None, physics, rep, lambda _m: None)
    assert k == 2  # 3 scenarios, the smaller of the two that have them
    assert seen[0] is None and all(r is not None for r in seen[1:])
    assert [c["score"] for c in rep.choice["candidates"]] == [2, 3, 3, 1]
    assert rep.choice["chosen"] == 2 and rep.as_dict()["choice"]["chosen"] == 2

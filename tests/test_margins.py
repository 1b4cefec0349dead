"""Robustness margins (quadhzd.playback.margins): the bisection finds a known threshold to its
resolution, the answer does not depend on the worker count, a margin push delivers its impulse
in MuJoCo, and the CLI reports margins as JSON, CSV and a picture."""

import csv
import functools
import json
import math

import numpy as np
import pytest

from quadhzd import playback as pb
from quadhzd.errors import QuadhzdError
from quadhzd.io.gaitfile import Gait
from quadhzd.model.robot import load_robot
from quadhzd.playback import margins as mg
from quadhzd.playback.robustness import SuiteRow

from clicontract import GAITS, run

mujoco = pytest.importorskip("mujoco")

TROT = GAITS / "vision60_trot.npz"
# a synthetic robot: a magnitude m survives when m < threshold (friction: mu >= threshold);
# pushes have one threshold per phase, the margin is the smallest
THRESHOLDS = {"push_forward": (13.3, 9.1, 30.0, 11.0), "push_backward": (7.0,) * 4,
              "push_lateral": (200.0,) * 4, "step_up": 0.021, "step_down": 0.0001,
              "friction": 0.33, "payload": 0.52, "noise": 0.011, "mass_mismatch": 0.3}
EXPECTED = {"push_forward": (8.0, "exact"), "push_backward": (6.0, "exact"),
            "push_lateral": (128.0, "range"), "step_up": (0.02, "exact"), "step_down": (0.0, "exact"),
            "friction": (0.35, "exact"), "payload": (0.5, "exact"), "noise": (0.008, "exact"),
            "mass_mismatch": (0.25, "exact")}


def synthetic(thresholds, controller, scenario):
    """A survival function with known thresholds (picklable for the worker processes)."""
    if scenario.name == "nominal":
        ok = controller != "io"  # "io" falls undisturbed: no margin
    else:
        family, _, rest = scenario.name.partition("=")
        value, _, phase = rest.partition("@")
        m, th = float(value), thresholds[family]
        if isinstance(th, tuple):
            th = th[mg.PUSH_PHASES.index(float(phase))]
        ok = m >= th if family == "friction" else m < th
    return SuiteRow(scenario.name, controller, ok, 1.0, 1.0, 0.0, 0.0), 0.01


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


@pytest.fixture(scope="module")
def trot():
    return Gait.load(TROT)


def test_bisection_returns_known_thresholds_to_the_resolution(robot, trot):
    ev = functools.partial(synthetic, THRESHOLDS)
    res = mg.find_margins(trot, robot, controllers=("vc", "io"), seconds=20.0, evaluate=ev)
    for fam, (value, bound) in EXPECTED.items():
        m = res.margin("vc", fam)
        assert m.bound == bound and m.value == pytest.approx(value), fam
        assert m.resolution == mg.FAMILIES[fam].resolution
        if bound == "exact":  # the threshold lies within one resolution of the margin
            th = min(np.atleast_1d(THRESHOLDS[fam]))
            gap = (m.value - th) if fam == "friction" else (th - m.value)
            assert 0 <= gap <= m.resolution + 1e-12, fam
        none = res.margin("io", fam)
        assert none.value is None and none.bound == "none" and none.text() == "fails undisturbed"
    assert res.margin("vc", "push_forward").weakest.endswith("@0.25")  # phase 0.25 set it
    assert "push_lateral" in res.table() and ">= 128 N s" in res.table()


def test_a_run_that_stops_walking_has_not_survived():
    row = SuiteRow("step_up=0.1", "vc", True, 20.0, 0.3, 0.0, 0.0)  # stood in front of the step
    assert not mg.kept_walking(row)
    assert mg.kept_walking(SuiteRow("x", "vc", True, 20.0, 0.5, 0.0, 0.0))
    assert mg.kept_walking(SuiteRow("x", "vc", True, 20.0, float("nan"), 0.0, 0.0))  # standing gait
    assert not mg.kept_walking(SuiteRow("x", "vc", False, 3.0, 1.0, 0.0, 0.0))


def test_same_margins_on_one_and_two_workers(robot, trot):
    ev = functools.partial(synthetic, THRESHOLDS)
    kw = dict(controllers=("pd", "vc"), families=("push_forward", "friction", "noise"), evaluate=ev)
    one = mg.find_margins(trot, robot, workers=1, **kw)
    two = mg.find_margins(trot, robot, workers=2, **kw)
    assert [m.as_dict() | {"wall": 0} for m in one.margins] == \
        [m.as_dict() | {"wall": 0} for m in two.margins]
    assert [r.scenario for r in one.rows] == [r.scenario for r in two.rows]


def test_push_phases_span_the_full_cycle(trot):
    t = mg.push_times(trot, 20.0)
    assert t[0] == 5.0 and np.allclose(np.diff(t), 2 * trot.step_period / 4)
    assert mg.push_times(trot, 8.0)[0] == 2.0  # a quarter of a short run
    with pytest.raises(QuadhzdError, match="too short for a push"):  # would act after the run
        mg.push_times(trot, 1.2)
    with pytest.raises(QuadhzdError, match="--scenarios: runs of 0.5 s are too short"):
        mg.parse_scenarios(["push_forward=500@0.75"], trot, 0.5, option="--scenarios")


def test_margin_push_delivers_its_impulse_in_mujoco(robot):
    """In the air (no contacts): a margin push of 12 N s over 0.1 s changes the linear momentum
    by 12 N s (beyond the unpushed run's gravity) within 5 %, and stops after the window."""
    s = mg.family_scenario("push_forward", 12.0, push_time=0.01)
    assert s.push_window == pytest.approx(0.1)
    model = pb.build_mjcf(robot, pd_gains=pb.default_gains(robot), scenario=s)
    lay = pb.MjcfLayout.of(model, robot)
    q = robot.q_nominal.copy()
    q[2] = 3.0
    gains = []
    for scen in (s, None):
        data = mujoco.MjData(model)
        data.qpos[:], data.qvel[:] = lay.to_mujoco(q, np.zeros(robot.nq))
        data.ctrl[:] = pb.default_gains(robot)[0] * q[6:]
        run_ = s.bind(model, robot, lay, 0.0) if scen else None
        mujoco.mj_forward(model, data)
        mujoco.mj_subtreeVel(model, data)
        p0 = data.subtree_linvel[1] * model.body_subtreemass[1]
        for i in range(int(0.15 / model.opt.timestep)):
            if run_:
                run_.apply(data, i * model.opt.timestep)
            mujoco.mj_step(model, data)
        mujoco.mj_forward(model, data)
        mujoco.mj_subtreeVel(model, data)
        gains.append(data.subtree_linvel[1] * model.body_subtreemass[1] - p0)
        assert not np.any(data.xfrc_applied)
    dp = gains[0] - gains[1]
    assert dp[0] == pytest.approx(12.0, rel=0.05) and abs(dp[1]) < 0.05 * 12


def test_parse_scenarios_family_magnitudes(trot):
    got = mg.parse_scenarios(["push_forward=20", "step_up=0.03", "friction=0.35", "payload=0.3",
                              "push_lateral=8@0.5", "nominal"], trot, 20.0)
    by = {s.name: s for s in got}
    assert by["push_forward=20@0"].push == (20.0, 0.0) and by["push_forward=20@0"].push_time == 5.0
    assert by["push_lateral=8@0.5"].push_time == pytest.approx(5.0 + trot.step_period)
    assert by["step_up=0.03"].step == 0.03 and by["friction=0.35"].mu == 0.35
    assert by["payload=0.3"].payload == 0.3 and "nominal" in by
    for bad, word in (("push_up=3", "unknown family"), ("friction=0", "friction"),
                      ("step_up=nan", "step_up"), ("payload=1@0.5", "@phase"),
                      ("push_forward=3@1.5", "phase"), ("wobble", "unknown scenario")):
        with pytest.raises(QuadhzdError, match=word):
            mg.parse_scenarios([bad], trot, 20.0, option="--scenarios")
    with pytest.raises(QuadhzdError, match="unknown family"):
        mg.check_families(["push_up"])


def test_real_margin_search_is_reproducible(robot, trot):
    """One family bisected in MuJoCo (short runs): a margin with its resolution, the same twice."""
    kw = dict(controllers=("vc",), families=("step_up",), seconds=1.5)
    a = mg.find_margins(TROT, robot, **kw)
    b = mg.find_margins(trot, robot, workers=2, **kw)
    ma, mb = a.margin("vc", "step_up"), b.margin("vc", "step_up")
    assert ma.value == mb.value and ma.bound == mb.bound and ma.runs == mb.runs
    assert ma.value is not None and ma.runs >= 2


def test_cli_margins_json_csv_png(tmp_path):
    second = tmp_path / "copy.npz"
    second.write_bytes(TROT.read_bytes())
    code, out, err = run(["robustness", TROT, second, "--margins", "--controller", "vc",
                          "--scenarios", "friction", "--seconds", "0.6", "--json", "-o", "m"],
                         tmp_path)
    assert code == 0, err
    doc = json.loads(out)
    assert [(m["controller"], m["family"], m["file"]) for m in doc["margins"]] == \
        [("vc", "friction", str(TROT)), ("vc", "friction", str(second))]
    for r in doc["results"]:  # the conditions of the runs
        assert (r["physics_timestep"], r["control_rate"]) == (1.25e-4, 1000.0)
    for m in doc["margins"]:
        assert set(m) >= {"controller", "family", "unit", "value", "resolution"}
        assert math.isfinite(m["value"]) and m["resolution"] == 0.025
    rows = list(csv.DictReader(open(tmp_path / "m" / "vision60_trot_margins.csv")))
    assert [r["family"] for r in rows] == ["friction", "friction"]
    assert float(rows[0]["value"]) == doc["margins"][0]["value"]
    assert (tmp_path / "m" / "vision60_trot_margins.png").stat().st_size > 1000


def test_cli_runs_exactly_the_given_magnitudes(tmp_path):
    code, out, err = run(["robustness", TROT, "--controller", "vc", "--scenarios",
                          "step_up=0.01,payload=0.2", "--seconds", "0.3", "--json"], tmp_path)
    assert code == 0, err
    assert [r["scenario"] for r in json.loads(out)["rows"]] == ["step_up=0.01", "payload=0.2"]


@pytest.mark.parametrize("argv, word", [
    (["--margins", "--scenarios", "push_up"], "--scenarios: unknown family"),
    (["--scenarios", "friction=-1"], "--scenarios: friction="),
])
def test_cli_bad_families_are_one_line(tmp_path, argv, word):
    code, out, err = run(["robustness", TROT, *argv, "--json"], tmp_path)
    assert code == 2 and word in err and len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err and out == ""

"""The measured per-half-cycle contraction in MuJoCo (quadhzd.playback.measure) and the section
times playback records for it."""

import math

import numpy as np
import pytest

from quadhzd.io.gaitfile import Gait
from quadhzd.model.robot import load_robot
from quadhzd.playback import playback
from quadhzd.playback.measure import measure_contraction

from clicontract import GAITS

pytest.importorskip("mujoco")


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


@pytest.fixture(scope="module")
def walk():
    return Gait.load(GAITS / "vision60_walk.npz")


@pytest.mark.parametrize("law", ["pd", "vc"])
def test_section_times_are_the_half_cycle_ends(robot, walk, law):
    res = playback(walk, robot, seconds=1.2, controller=law)
    t = np.asarray(res.section_times)
    half = walk.step_period
    assert t.size == int(1.2 / half + 1e-9)  # one per half cycle
    if law == "pd":  # time switching: exactly every half period
        np.testing.assert_allclose(t, half * np.arange(1, t.size + 1), atol=1e-9)
    else:  # on the feet's contacts: near the designed ends
        np.testing.assert_allclose(np.diff(t), half, atol=0.25 * half)


def test_a_shove_decays_in_the_walk_under_pd(robot, walk):
    c = measure_contraction(walk, robot, "pd", push_time=1.0, half_cycles=4)
    assert c.fell == "" and len(c.errors) == 4 and all(e > 0 for e in c.errors)
    assert math.isfinite(c.contraction) and 0 < c.contraction < 1
    d = c.as_dict()
    assert d["law"] == "pd" and d["push"] == 2.0 and len(d["ratios"]) == 3
    assert all(t > 1.1 for t in d["section_times"])  # after the shove's window


def test_cli_analyze_reports_the_measured_contraction_beside_rho(monkeypatch, tmp_path):
    """``analyze --measure mujoco --json``: "measured" beside "rho", from the analysis's law."""
    import json

    from quadhzd.playback import measure

    from clicontract import run

    seen = []

    def fake(gait, robot, law, push):
        seen.append((law, push))
        return measure.Contraction(law, push, 3.0, errors=[0.1, 0.05, 0.025],
                                   contraction=0.5)

    monkeypatch.setattr(measure, "measure_contraction", fake)
    code, out, err = run(["analyze", GAITS / "vision60_walk_stable.npz", "--measure", "mujoco",
                          "--measure-push", "3", "--json"], tmp_path)
    assert code == 0, err
    doc = json.loads(out)
    assert seen == [("io", 3.0)] and doc["law"] == "io"
    assert doc["measured"]["contraction"] == 0.5 and doc["measured"]["ratios"] == [0.5, 0.5]
    code, out, err = run(["analyze", GAITS / "vision60_walk_stable.npz", "--measure", "mujoco"],
                         tmp_path)
    assert code == 0 and "shrinks by 0.500 per half cycle" in out and "predicted" in out

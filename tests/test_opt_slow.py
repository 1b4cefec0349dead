"""Slow (pytest -m slow; the timing lives in benchmarks/bench_gaits.py): the Vision 60 gaits
(the paper's walk, amble and trot, and the pace, bound, gallop and pronk it left to future work)
converge from the built-in seeds at the default settings and pass the Pinocchio re-check."""

import pytest

from quadhzd.model.robot import load_robot
from quadhzd.opt import optimize
from quadhzd.opt.verify import check_gait


@pytest.mark.slow
@pytest.mark.parametrize("gait", ["walk", "amble", "trot", "pace", "bound", "gallop", "pronk"])
def test_vision60_gait_converges_at_default_settings(gait):
    robot = load_robot("vision60")
    res = optimize(robot, gait)
    assert res.success, (res.status, res.worst)
    chk = check_gait(robot, res.gait)
    assert chk["dynamics"] < 1e-4 and chk["friction"] < 1e-5 and chk["torque"] < 1e-6
    assert chk["impact"] < 1e-6 and chk["periodic"] < 1e-6
    assert abs(res.gait.meta["mean_speed"] - res.gait.meta["speed"]) < 1e-6

"""Issue 30, known bug: ``stabilize`` on a gait whose closed loop completes no half cycle at any
gain (a Go2 trot) is a computation that did not succeed, not bad input: exit 1 with one line,
whose hint never suggests a gain that was already tried.  The flow is made to fail at every
gain (hybrid_flow.fixed_point raises as it does on the Go2 trot), so no Go2 solve is needed;
the real analysis and gain scan run around it, in-process."""

import re

import pytest

from quadhzd.errors import ComputationFailed, QuadhzdError
from quadhzd.stability import gait_stability as gs
from quadhzd.stability.analysis import EPSILONS
from quadhzd.stability.core import hybrid_flow as hf

from clicontract import WALK, run, snapshot


@pytest.fixture
def no_half_cycle(monkeypatch):
    gains = []

    def fail(phases, x0, **kw):
        gains.append(phases)
        raise hf.HybridFlowError("flight: no foot on the ground at t = 0.01 s")

    monkeypatch.setattr(hf, "fixed_point", fail)
    return gains


CASES = [  # (extra argv, gains the command tries)
    ([], set(EPSILONS) | {10.0}),  # the scan: EPSILONS and the file's own gain
    (["--epsilon", "100"], {100.0}),
    (["--epsilon", "250"], {250.0}),
    (["--epsilon", "10"], {10.0}),
]


@pytest.mark.parametrize("extra, tried", CASES, ids=[" ".join(c[0]) or "scan" for c in CASES])
def test_no_half_cycle_at_any_gain_exits_1_with_a_hint_that_was_not_tried(tmp_path, no_half_cycle,
                                                                          extra, tried):
    before = snapshot(tmp_path)
    code, out, err = run(["stabilize", WALK, "--validate", "none", "-o", "s.npz", *extra], tmp_path)
    lines = err.strip().splitlines()
    assert code == 1, (code, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("quadhzd: ") and "error" not in lines[0], lines[0]
    assert "complete" in lines[0] and "half cycle" in lines[0], lines[0]
    suggested = {float(v) for v in re.findall(r"--epsilon (\d+(?:\.\d*)?)", out + err)}
    assert not suggested & tried, (suggested, lines[0])
    assert "e.g. 100" not in out + err
    assert len(no_half_cycle) == len(tried)  # every gain was tried, and failed
    assert snapshot(tmp_path) == before


def test_the_error_is_a_quadhzd_error_for_library_callers(no_half_cycle):
    with pytest.raises(ComputationFailed, match="no IO gain of 100, 70, 40, 20, 10") as info:
        gs.stabilize(WALK, physics=None)
    assert isinstance(info.value, QuadhzdError) and "solve the gait again" in info.value.hint

"""The check runs and the region estimate of ``stabilize`` go to any
:class:`concurrent.futures.Executor` (:mod:`quadhzd.stability.verification`, issue 28 item 3):
a caller's thread pool, or an executor that runs each task at once in the caller's thread, gives
the runs of the default (a process pool, the caller's robot in its forked workers) bit for bit.

The gait is the shipped stabilized walk, whose stored fixed point needs no search: runs of 4
half cycles, in which a 1 % push converges (its error falls tenfold) and a 50 % push does not
(as in tests/test_simulate_stored.py).
"""

from concurrent.futures import Executor, Future, ThreadPoolExecutor
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from quadhzd.errors import OptionsError
from quadhzd.io.gaitfile import Gait
from quadhzd.stability import verification

WALK = Path(__file__).resolve().parents[1] / "gaits" / "vision60_walk_stable.npz"
STEPS = 4


class InPlace(Executor):
    """The trivial executor: each task runs when it is submitted, in the caller's thread."""

    def __init__(self):
        self.submitted = 0

    def submit(self, fn, /, *args, **kwargs):
        self.submitted += 1
        fut = Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except Exception as exc:
            fut.set_exception(exc)
        return fut


@pytest.fixture(scope="module")
def walk():
    g = Gait.load(WALK)
    return g, np.asarray(g.controller.x_star, float)


def _verify(g, x_star, **kw):
    """The check runs (pushes 1 % and 50 %: the second does not converge, so no region) and the
    region estimate (2 directions, sizes 1 % and 50 %) of ``g`` with ``kw`` (workers, executor);
    what they record, and their log."""
    lines = []
    rep = SimpleNamespace(checks=[], times={}, region={})
    workers = verification.check_runs(g, x_star, None, rep, check_pushes=(0.01, 0.5),
                                      check_steps=STEPS, region=True, region_directions=2,
                                      record=False, rho=0.5, say=lines.append, **kw)
    region = verification.region_estimate(g, x_star, directions=2, sizes=(0.01, 0.5), steps=STEPS,
                                          log=lines.append, **kw)
    return ([r.as_dict() for r in rep.checks], rep.region, region, sorted(lines)), workers


def test_a_callers_executor_gives_the_runs_of_the_default(walk):
    g, xs = walk
    default, workers = _verify(g, xs, workers=2)  # the process pool of today
    assert workers == 2
    checks, region_after_checks, region, _ = default
    assert [c["converged"] for c in checks] == [True, False] and region_after_checks == {}
    assert region["per_direction"] == [0.01, 0.01] and region["estimate"] == 0.01
    here, _ = _verify(g, xs, workers=1)
    assert here == default
    with ThreadPoolExecutor(2) as pool:
        threads, _ = _verify(g, xs, workers=2, executor=pool)
    assert threads == default
    in_place = InPlace()
    once, _ = _verify(g, xs, workers=1, executor=in_place)
    assert once == default and in_place.submitted == 2 + 4  # 2 checks; 2 directions x 2 sizes


def test_the_executor_stays_the_callers(walk):
    """A caller's executor is neither shut down by the runs nor required to be a subclass (its
    ``submit`` is what is used); something without one is refused."""
    g, xs = walk
    with ThreadPoolExecutor(1) as pool:
        with verification.ClosedLoopRuns(g, xs, executor=pool) as runs:
            first = runs.submit(0.01, seed=100, steps=1).result()
            # a thread of the pool runs with a robot of its own (the caller's Pinocchio data is
            # not shared between threads), the caller's thread with the caller's
            theirs = pool.submit(verification._worker_robot, runs._key, runs._spec).result()
            assert theirs is not runs.robot and theirs.urdf_sha256 == runs.robot.urdf_sha256
            assert verification._worker_robot(runs._key, runs._spec) is runs.robot
        again = pool.submit(lambda: 1).result()  # still open
    assert again == 1 and first.errors == verification.run_stored(g, xs, 0.01, seed=100, steps=1).errors
    with pytest.raises(OptionsError, match="executor"):
        verification.ClosedLoopRuns(g, xs, executor=object())

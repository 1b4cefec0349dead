"""The speed-ups of ``stabilize`` (issue 31 item 5) leave its results as they were.

- The region estimate bisects the push sizes of each direction
  (:func:`quadhzd.stability.verification.region_estimate`, ``search="bisect"``): on the shipped
  stabilized walk it finds, per direction, the push the sweep of every size finds, with fewer
  runs; on made-up directions of every threshold it agrees with the sweep too.
- The gain scan linearizes each gain along the last flow of its Newton solve
  (:func:`quadhzd.stability.synthesis.scan_gains`): its spectral radius at each gain is the one
  :func:`~quadhzd.stability.analysis.analyze` finds at that gain (a fresh flow at 1e-10), to
  1e-8, and the gain chosen is the same.
"""

from concurrent.futures import Future
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from quadhzd.errors import OptionsError
from quadhzd.io.gaitfile import Gait
from quadhzd.stability import verification
from quadhzd.stability.analysis import analyze
from quadhzd.stability.blas import single_threaded
from quadhzd.stability.synthesis import scan_gains

ROOT = Path(__file__).resolve().parents[1]
WALK = ROOT / "gaits" / "vision60_walk_stable.npz"
TROT5 = ROOT / "tests" / "data" / "vision60_trot_n5.npz"  # its radius is not monotone in epsilon


class ThresholdRuns:
    """Stands in for :class:`~quadhzd.stability.verification.ClosedLoopRuns`: a push converges
    when it is at most its direction's threshold (direction = seed - 100)."""

    def __init__(self, thresholds):
        self.thresholds, self.submitted = thresholds, []

    def submit(self, push, seed=0, steps=20, early_stop=None, record=False):
        self.submitted.append((seed, push))
        fut = Future()
        ok = push <= self.thresholds[seed - 100]
        fut.set_result(SimpleNamespace(converged=ok, errors=[1.0, 0.0], status="completed",
                                       reason=""))
        return fut


SIZES = (0.01, 0.02, 0.04, 0.08, 0.16, 0.32)


@pytest.mark.parametrize("threshold", [0.0, *SIZES])
def test_bisection_finds_what_the_sweep_finds_for_every_threshold(threshold):
    thresholds = [threshold, SIZES[0], SIZES[-1]]
    out = {}
    for search in ("sweep", "bisect"):
        runs = ThresholdRuns(thresholds)
        out[search] = verification.region_estimate(None, None, directions=3, sizes=SIZES,
                                                   runs=runs, search=search)
        out[search]["n"] = len(runs.submitted)
    assert out["bisect"]["per_direction"] == out["sweep"]["per_direction"] == \
        [threshold, SIZES[0], SIZES[-1]]
    assert out["bisect"]["estimate"] == out["sweep"]["estimate"]
    assert out["bisect"]["n"] <= 3 * 3 and out["bisect"]["n"] <= out["sweep"]["n"]
    # the sweep runs every size up to the first that fails, in order
    for runs in out["sweep"]["runs"]:
        assert [s for s, _ in runs] == list(SIZES[:len(runs)])
        assert all(ok for _, ok in runs[:-1])


def test_region_search_is_checked():
    with pytest.raises(OptionsError, match="region_search"):
        verification.region_estimate(None, None, runs=ThresholdRuns([1.0]), search="all")
    with pytest.raises(OptionsError, match="sizes"):
        verification.region_estimate(None, None, sizes=(0.1, 0.01), runs=ThresholdRuns([1.0]))


def test_bisection_agrees_with_the_sweep_on_the_shipped_walk():
    """Runs of 4 half cycles of the shipped stabilized walk (no early stop within 10): the
    pushes that converge end at 30 % in two directions and 20 % in the third."""
    g = Gait.load(WALK)
    xs = np.asarray(g.controller.x_star, float)
    kw = dict(directions=3, sizes=(0.01, 0.03, 0.1, 0.2, 0.3, 0.5), steps=4, workers=1)
    sweep = verification.region_estimate(g, xs, search="sweep", **kw)
    bisect = verification.region_estimate(g, xs, **kw)
    assert bisect["search"] == "bisect"
    assert bisect["per_direction"] == sweep["per_direction"] == [0.3, 0.3, 0.2]
    assert bisect["estimate"] == sweep["estimate"] == 0.2
    n_sweep, n_bisect = (sum(map(len, r["runs"])) for r in (sweep, bisect))
    assert (n_sweep, n_bisect) == (17, 9)
    # the runs both made have the same verdicts
    for a, b in zip(sweep["runs"], bisect["runs"]):
        a, b = dict(map(tuple, a)), dict(map(tuple, b))
        assert {s: a[s] for s in a.keys() & b.keys()} == {s: b[s] for s in a.keys() & b.keys()}


def test_the_scan_radius_at_each_gain_is_analyze_s():
    """The reduced trot: gain 20 first (by analyze), then 10 along its Newton flow."""
    g = Gait.load(TROT5)
    lines = []
    gain = single_threaded(scan_gains)(g, target=0.9, epsilons=(20.0,), liftoff="force",
                                       structure="body+leg", robot=None, say=lines.append)
    scan = dict(gain.scan)
    assert sorted(scan) == [10.0, 20.0] and gain.analysis.model.eps == 20.0
    an = analyze(g, epsilon=10.0, nominal=True)
    assert scan[10.0] == pytest.approx(an.rho, rel=1e-8)
    assert gain.rho_file == scan[10.0]  # the file's own gain
    assert scan[20.0] == gain.analysis.rho < an.rho  # the gain kept: the smaller radius

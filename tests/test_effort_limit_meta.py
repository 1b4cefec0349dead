"""Issue 30: a gait file's meta ``effort_limit`` of the wrong type or length is refused when the
file is loaded (exit 2, one line naming the field and what was expected), so ``plot`` (and
playback, whose limits it sets) never get it; a number or 12 numbers are accepted."""

import json

import numpy as np
import pytest

from clicontract import WALK, assert_one_line_error, raw, run, snapshot, write_raw

BAD = [([87.5, 87.5], "is a list of 2"), ([87.5] * 13, "is a list of 13"),
       ([[87.5] * 12], "is a list of 1"), ("87.5", "got the string '87.5'"),
       ([87.5] * 11 + ["87.5"], "'effort_limit'[11]"), ([87.5] * 11 + [None], "'effort_limit'[11]"),
       ({"FL": 1}, "got a dict"), (True, "got True"), (-1, "got -1"), ([0.0] * 12, "'effort_limit'[0]")]


def _with_limit(path, lim):
    fields = raw(WALK)
    meta = json.loads(str(fields["meta_json"]))
    meta["effort_limit"] = lim
    fields["meta_json"] = np.array(json.dumps(meta))
    return write_raw(path, fields)


@pytest.mark.parametrize("lim, needle", BAD, ids=[repr(v)[:24] for v, _ in BAD])
def test_plot_refuses_a_bad_effort_limit_in_one_line(tmp_path, lim, needle):
    _with_limit(tmp_path / "g.npz", lim)
    before = snapshot(tmp_path)
    code, out, err = run(["plot", "g.npz", "-o", "pl"], tmp_path)
    assert_one_line_error(code, err, "g.npz", "meta 'effort_limit", "12 numbers", needle)
    assert snapshot(tmp_path) == before and not (tmp_path / "pl").exists()


@pytest.mark.parametrize("lim", [87.5, [87.5] * 12])
def test_a_number_or_twelve_numbers_are_accepted(tmp_path, lim):
    from quadhzd.io.gaitfile import Gait
    from quadhzd.viz.plots import effort_limits

    g = Gait.load(_with_limit(tmp_path / "g.npz", lim))
    assert np.allclose(effort_limits(g), 87.5)

"""``quadhzd analyze`` and ``quadhzd stabilize`` in-process: --json output, refused options, and
the failed stabilization writing no stable file.

The 5-node trot is unstable with its nominal outputs (spectral radius 3.6 at epsilon 10).  Its
analysis (about 10-25 s) is computed once, by the analyze command, and handed to the
stabilize command's run, which then costs the orbit and the BMI's first evaluation only.
"""

import contextlib
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from quadhzd.cli.app import main
from quadhzd.stability import gait_stability

DATA = Path(__file__).parent / "data" / "vision60_trot_n5.npz"


def run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = exc.code
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def trot(tmp_path_factory):
    path = tmp_path_factory.mktemp("trot") / DATA.name
    shutil.copy(DATA, path)
    return path


@pytest.fixture(scope="module")
def analyzed(trot):
    """``(exit code, stdout, stderr, Analysis)`` of ``quadhzd analyze TROT --json``."""
    seen = []
    real = gait_stability.analyze

    def spy(*a, **k):
        seen.append(real(*a, **k))
        return seen[-1]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(gait_stability, "analyze", spy)
        code, out, err = run(["analyze", str(trot), "--json"])
    assert len(seen) == 1
    return code, out, err, seen[0]


def test_analyze_json_prints_one_object(analyzed):
    code, out, err, _ = analyzed
    assert code == 0, err
    assert len(out.strip().splitlines()) == 1
    doc = json.loads(out)
    assert {"rho", "eigenvalues", "controller", "liftoff"} <= set(doc)
    assert doc["controller"] == "nominal" and doc["liftoff"] == "force"
    eig = np.array(doc["eigenvalues"])
    assert eig.ndim == 2 and eig.shape[1] == 2 and len(eig) == 33
    mod = np.hypot(eig[:, 0], eig[:, 1])
    assert np.all(np.diff(mod) <= 1e-12)  # largest first
    assert mod[0] == pytest.approx(doc["rho"], rel=1e-12)
    assert doc["rho"] > 1  # this trot is unstable with its nominal outputs


def test_analyze_refuses_the_min_liftoff_rule(trot):
    code, out, err = run(["analyze", str(trot), "--liftoff", "min"])
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "invalid choice: 'min'" in err


def test_stabilize_json_failed_writes_no_stable_file(trot, analyzed, monkeypatch):
    an = analyzed[3]

    real = gait_stability.analyze

    def cached(gait, **k):  # the analysis of the analyze run when it is the same question
        same = (k.get("nominal") and k.get("liftoff") == "force" and k.get("fd") in (None, False)
                and k.get("epsilon") in (None, an.model.eps)
                and k.get("structure", "body+leg") == an.model.xi_structure.kind)
        return an if same else real(gait, **k)

    monkeypatch.setattr(gait_stability, "analyze", cached)
    before = sorted(trot.parent.iterdir())
    # --epsilon: the gait's own, so that no other gain is scanned (each needs its own fixed point)
    code, out, err = run(["stabilize", str(trot), "--json", "--max-iter", "0", "--no-region",
                          "--check-steps", "2", "--epsilon", "10"])
    assert code == 1, err
    assert len(out.strip().splitlines()) == 1
    doc = json.loads(out)
    assert doc["status"] == "failed" and doc["output"] is None and doc["iterations"] == 0
    assert doc["rho_after"] >= 0.9 and doc["epsilon"] == 10
    assert sorted(trot.parent.iterdir()) == before
    assert not trot.with_name(trot.stem + "_stable.npz").exists()
    assert not DATA.with_name(DATA.stem + "_stable.npz").exists()
    assert "stabilization failed" in err

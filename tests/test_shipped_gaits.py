"""The shipped gaits are what today's code makes: a fresh solve with the defaults (the command of
benchmarks/remake_shipped_gaits.py) reproduces each shipped nominal gait, and the package ships
the files of gaits/ (its data folder links there).  The solves are slow (-m slow)."""

from pathlib import Path

import numpy as np
import pytest

from quadhzd.io.gaitfile import Gait
from quadhzd.model.robot import load_robot
from quadhzd.opt import optimize

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "gaits"
PACKAGE = ROOT / "src" / "quadhzd" / "data" / "gaits"


def test_the_package_ships_the_files_of_gaits():
    names = sorted(p.name for p in SHIPPED.glob("*.npz"))
    assert names == sorted(p.name for p in PACKAGE.glob("*.npz")) and names
    for n in names:
        assert (SHIPPED / n).read_bytes() == (PACKAGE / n).read_bytes(), n


@pytest.mark.slow
@pytest.mark.parametrize("gait", ["walk", "amble", "trot"])
def test_a_fresh_solve_reproduces_the_shipped_gait(gait):
    shipped = Gait.load(SHIPPED / f"vision60_{gait}.npz")
    res = optimize(load_robot("vision60"), gait)
    fresh = res.gait
    assert fresh.meta["solver"]["success"]
    assert fresh.meta["options"] == shipped.meta["options"]
    assert fresh.meta["solver"]["cost"] == pytest.approx(shipped.meta["solver"]["cost"], rel=1e-6)
    assert fresh.q.shape == shipped.q.shape
    np.testing.assert_allclose(fresh.q, shipped.q, atol=1e-4)
    np.testing.assert_allclose(fresh.alpha, shipped.alpha, atol=1e-3)

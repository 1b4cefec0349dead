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


def test_the_certified_vc_ff_trot_is_what_its_certificate_says():
    """gaits/vision60_trot_vcff_stable.npz (``quadhzd stabilize gaits/vision60_trot.npz --law
    vc+ff --no-region``): the least certified feedback, rate below 0.9 over the four pieces, its
    check runs converged, and chosen because it survived more quick MuJoCo scenarios than the
    nominal file; under vc+ff it walks 2 s in MuJoCo near the designed speed (its margins:
    docs/results.md)."""
    pytest.importorskip("mujoco")
    from quadhzd.playback import playback

    g = Gait.load(SHIPPED / "vision60_trot_vcff_stable.npz")
    c = g.controller.certificate
    assert g.law == "vc+ff" and c["status"] == "stabilized" and c["stable"] is True
    assert c["rho_after"] < 0.9 < c["rho_before"]
    assert all(chk["converged"] for chk in c["checks"])
    assert np.linalg.norm(g.controller.law_xi) == pytest.approx(0.8093, abs=1e-3)
    phys = c["physics"]
    assert sum(phys["after"].values()) > sum(phys["before"].values()) and not phys["worse"]
    assert phys["physics_timestep"] == 1.25e-4  # the converged step
    res = playback(g, load_robot("vision60"), seconds=2.0, controller="vc+ff")
    assert res.survived and abs(res.mean_speed / res.designed_speed - 1.0) < 0.2, res.summary()

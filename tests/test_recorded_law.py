"""What was certified is what is run: playback and robustness default to the law a gait file
records (``Gait.law``); a file that certifies nothing keeps the old defaults."""

import dataclasses
import json
from pathlib import Path

import pytest

from quadhzd.io.gaitfile import Gait

from clicontract import GAITS, run

pytest.importorskip("mujoco")


def _with_law(tmp_path, law):
    g = Gait.load(GAITS / "vision60_walk_stable.npz")
    g = dataclasses.replace(g, controller=dataclasses.replace(g.controller, law=law))
    return g.save(tmp_path / f"walk_{law}.npz")


def test_gait_law():
    assert Gait.load(GAITS / "vision60_walk.npz").law is None
    assert Gait.load(GAITS / "vision60_walk_stable.npz").law == "io"  # stabilized before the field


@pytest.mark.parametrize("law", ["vc", "pd"])
def test_playback_and_robustness_run_the_recorded_law(tmp_path, law):
    path = _with_law(tmp_path, law)
    code, out, err = run(["playback", path, "--seconds", "0.2", "--json"], tmp_path)
    assert code == 0, err
    assert json.loads(out)["controller"] == law
    code, out, err = run(["robustness", path, "--scenarios", "nominal", "--seconds", "0.2",
                          "--json"], tmp_path)
    assert code == 0, err
    assert [r["controller"] for r in json.loads(out)["rows"]] == [law]


def test_a_file_without_a_law_keeps_the_defaults(tmp_path):
    code, out, err = run(["robustness", GAITS / "vision60_walk.npz", "--scenarios", "nominal",
                          "--seconds", "0.2", "--json"], tmp_path)
    assert code == 0, err
    assert [r["controller"] for r in json.loads(out)["rows"]] == ["pd", "vc", "io"]
    code, out, err = run(["playback", GAITS / "vision60_walk.npz", "--seconds", "0.2", "--json"],
                         tmp_path)
    assert json.loads(out)["controller"] == "pd"


def test_simulate_runs_the_recorded_vc_law(tmp_path):
    path = _with_law(tmp_path, "vc")
    code, out, err = run(["simulate", path, "--steps", "1", "--json"], tmp_path)
    doc = json.loads(out)
    assert doc["controller"] == "vc", err
    assert "stores no fixed point of the vc law" in err  # this file was not certified for vc


def test_certify_vc_refuses_a_radius_above_the_target(tmp_path, monkeypatch):
    """stabilize --law vc: no BMI for the PD laws, so a radius at or above the target fails
    (exit 1) and writes nothing."""
    from types import SimpleNamespace

    import numpy as np

    from quadhzd.stability import synthesis

    def fake(gait, **kw):
        assert kw["law"] == "vc"
        return SimpleNamespace(rho=1.3, eig=np.array([1.3, 0.2]), x_star=None, law="vc",
                               contraction=1.3, pieces=[], rate=None)

    monkeypatch.setattr(synthesis, "analyze", fake)
    code, out, err = run(["stabilize", GAITS / "vision60_walk.npz", "--law", "vc", "--json",
                          "--validate", "none"], tmp_path)
    assert code == 1, err
    doc = json.loads(out)
    assert doc["status"] == "failed" and doc["rho_after"] == 1.3 and doc["output"] is None
    assert "BMI over the vc law's parameters is not built" in err
    assert list(tmp_path.iterdir()) == []


def test_certify_vc_refuses_an_orbit_that_pulls_on_the_ground(tmp_path, monkeypatch):
    """The vc law on the shipped walk (PD without feedforward) has a fixed point in the rigid
    model (rho 0.871; tests/data holds it, from ``analyze(walk, law="vc")``) whose stance foot
    FR pulls with about -98 N at the start of D1: stabilize --law vc refuses it (exit 1).  The
    analysis is replaced by its stored result; the orbit's forces are the real ones (one flow
    of the law's map from the fixed point)."""
    from types import SimpleNamespace

    import numpy as np

    from quadhzd.io.gaitfile import Gait
    from quadhzd.model.robot import load_robot
    from quadhzd.stability import synthesis
    from quadhzd.stability.poincare import LawPoincare

    x_star = np.load(Path(__file__).parent / "data" / "vision60_walk_vc_fixed_point.npy")
    robot = load_robot("vision60")
    model = LawPoincare.from_gait(Gait.load(GAITS / "vision60_walk.npz"), "vc", robot=robot)

    def fake(gait, **kw):
        return SimpleNamespace(rho=0.8714, eig=np.array([0.8714]), x_star=x_star, law="vc",
                               model=model, contraction=0.8714, pieces=[], rate=None)

    monkeypatch.setattr(synthesis, "analyze", fake)
    code, out, err = run(["stabilize", GAITS / "vision60_walk.npz", "--law", "vc", "--json",
                          "--validate", "none"], tmp_path)
    assert code == 1, err
    assert json.loads(out)["status"] == "not_physical"
    assert "its stance feet pull on the ground (-9" in err and "N at FR in D1 at 0.000 s" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_certify_vc_on_the_shipped_walk(tmp_path):
    """The real analysis behind the test above: the vc fixed point of the shipped walk is found
    (rho < 1) and refused as not physical."""
    code, o, err = run(["stabilize", GAITS / "vision60_walk.npz", "--law", "vc", "--json",
                        "--validate", "none"], tmp_path)
    doc = json.loads(o)
    assert code == 1 and doc["status"] == "not_physical" and doc["rho_after"] < 1, err

"""What was certified is what is run: playback and robustness default to the law a gait file
records (``Gait.law``); a file that certifies nothing keeps the old defaults."""

import json

import pytest

from quadhzd.io.gaitfile import Gait

from clicontract import GAITS, run

pytest.importorskip("mujoco")


def _with_law(tmp_path, law):
    g = Gait.load(GAITS / "vision60_walk_stable.npz")
    g.meta["law"] = law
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

"""``quadhzd export`` and its source file (issue 30): a gait designed on another robot model
(its ``urdf_sha256`` is not the loaded robot's) is refused in one line, and the export records
the sha256 of the bytes it parsed, even when the file is replaced while the export runs.
"""

import dataclasses
import hashlib
import json

import pytest

from quadhzd.io import export as export_mod
from quadhzd.io.gaitfile import Gait

from clicontract import WALK, assert_one_line_error, run, snapshot


def _gait_with(folder, name="g.npz", **attrs):
    gait = dataclasses.replace(Gait.load(WALK), **attrs)
    return gait.save(folder / name)


@pytest.mark.parametrize("fmt", ["json", "csv", "c-header"])
@pytest.mark.parametrize("attrs", [
    {"urdf_sha256": "f" * 64},                                   # another version of the URDF
    {"urdf_sha256": "a\nb"},                                     # a hostile hash text: still one line
    {"robot": "go2"},                                            # another built-in robot's name
], ids=["other_urdf", "line_break", "other_robot"])
def test_export_of_a_gait_of_another_robot_model_is_refused(tmp_path, attrs, fmt):
    from quadhzd.model.robot import load_robot

    _gait_with(tmp_path, **attrs)
    before = snapshot(tmp_path)
    code, out, err = run(["export", "g.npz", "--format", fmt, "-o", "out.x"], tmp_path)
    gait = Gait.load(tmp_path / "g.npz")
    robot = load_robot(gait.robot)
    line = assert_one_line_error(code, err, "g.npz", repr(gait.robot), repr(gait.urdf_sha256),
                                 robot.urdf_sha256)
    assert "refusing" in line
    assert snapshot(tmp_path) == before  # nothing written


def test_export_of_a_gait_of_the_loaded_robot_model_goes_on(tmp_path):
    _gait_with(tmp_path)
    code, out, err = run(["export", "g.npz", "-o", "out.json"], tmp_path)
    assert code == 0, err
    doc = json.loads((tmp_path / "out.json").read_text())
    assert doc["source"]["urdf_sha256"] == doc["robot"]["urdf_sha256"]


def test_export_records_the_sha256_of_the_bytes_it_parsed(tmp_path, monkeypatch):
    """The file is replaced (by another gait) between its load and the document: the export
    states the sha256 of the file its numbers come from."""
    path = _gait_with(tmp_path)
    first = hashlib.sha256(path.read_bytes()).hexdigest()
    other = _gait_with(tmp_path, "other.npz", epsilon=23.0)
    real = export_mod.controller_doc

    def replaced_meanwhile(gait, *args, **kwargs):
        other.replace(path)  # the source is now another file
        return real(gait, *args, **kwargs)

    monkeypatch.setattr(export_mod, "controller_doc", replaced_meanwhile)
    code, out, err = run(["export", "g.npz", "-o", "out.json"], tmp_path)
    assert code == 0, err
    doc = json.loads((tmp_path / "out.json").read_text())
    assert hashlib.sha256(path.read_bytes()).hexdigest() != first
    assert doc["source"]["sha256"] == first
    assert doc["epsilon"] != 23.0  # the numbers are the first file's too

"""CLI skeleton: version, robot list, robot info, and one-line errors with exit code 2."""

import subprocess
import sys

import pytest

from quadhzd import __version__
from quadhzd.cli.app import main


def run(*args):
    return subprocess.run([sys.executable, "-m", "quadhzd.cli", *args], capture_output=True, text=True)


def test_version():
    res = run("--version")
    assert res.returncode == 0 and res.stdout.strip() == f"quadhzd {__version__}"


def test_robots_lists_builtins(capsys):
    assert main(["robots"]) == 0
    out = capsys.readouterr().out.splitlines()
    names = [line.split()[0] for line in out]
    assert names[:1] == ["vision60"] and {"go1", "go2", "a1", "solo12", "anymal_c"} <= set(names)


def test_robot_info_vision60(capsys):
    assert main(["robot", "info", "vision60"]) == 0
    out = capsys.readouterr().out
    assert "n = 18" in out and "26.300 kg" in out and "0.400 m" in out
    assert "FL_hip_roll" in out and "FL=FL_foot" in out and "50.00" in out


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


BAD_URDF_NO_FEET = """<robot name="r"><link name="base"/><link name="a"/>
<joint name="j" type="revolute"><parent link="base"/><child link="a"/><axis xyz="1 0 0"/>
<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"""


@pytest.mark.parametrize("args, message", [
    (["robot", "info", "nosuchrobot"], "unknown robot 'nosuchrobot'"),
    (["robot", "info", "/nonexistent/r.urdf"], "no such URDF file"),
    (["robot", "info", "MALFORMED"], "malformed URDF"),
    (["robot", "info", "NOFEET"], "no frame or link named 'FL_foot'"),
    (["robot", "info", "NOFEET", "--feet", "FL"], "--feet: expected LEG=FRAME"),
    (["robot", "info", "FLOATING"], "unsupported joint type 'floating'"),
    (["nosuchcommand"], "invalid choice"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, args, message):
    paths = {
        "MALFORMED": write(tmp_path, "bad.urdf", "<robot><link name='a'></robot"),
        "NOFEET": write(tmp_path, "nofeet.urdf", BAD_URDF_NO_FEET),
        "FLOATING": write(tmp_path, "float.urdf", BAD_URDF_NO_FEET.replace('"revolute"', '"floating"')),
    }
    args = [paths.get(a, a) for a in args]
    res = run(*args)
    assert res.returncode == 2, res.stderr
    assert message in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "Traceback" not in res.stderr

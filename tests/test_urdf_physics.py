"""URDF physics checked at load (model/robot.py ``load_robot``, issue 30): every moving link has a
positive finite mass and a positive-definite finite inertia, every <inertial> of the file a
finite mass >= 0, and no xacro is left in it.  Each bad URDF is one variant of the shipped
Vision 60's, refused by ``robot info`` and by ``optimize`` (before any work) in one line naming
the file and the link."""

import re

import pytest

from quadhzd.errors import RobotModelError
from quadhzd.model.robot import load_robot, robot_names

from clicontract import assert_one_line_error, run, snapshot, stub_work

VISION60 = (load_robot("vision60").urdf_path).read_text()


def _link(text, name, old, new):
    """Replace ``old`` by ``new`` once inside <link name="NAME">...</link>."""
    m = re.search(rf'<link name="{name}">.*?</link>', text, re.S)
    assert m and old in m.group(0), (name, old)
    return text[:m.start()] + m.group(0).replace(old, new, 1) + text[m.end():]


def _no_inertial(text, name):
    m = re.search(rf'(<link name="{name}">.*?)<inertial>.*?</inertial>', text, re.S)
    assert m, name
    return text[:m.start()] + m.group(1) + text[m.end():]


FOOT_INERTIAL = '<link name="FL_foot">\n    <inertial><mass value="{m}"/><inertia ixx="0" ixy="0" ixz="0" ' \
                'iyy="0" iyz="0" izz="0"/></inertial>'

BAD = [  # (id, URDF text, needles of the one-line error)
    ("massless lower leg", _no_inertial(VISION60, "FL_lower"),
     ["link 'FL_lower'", "joint 'FL_knee'", "expected a positive finite mass, got 0 kg"]),
    ("no inertial at all", re.sub(r"<inertial>.*?</inertial>", "", VISION60, flags=re.S),
     ["link 'body'", "floating base", "expected a positive finite mass"]),
    ("xacro mass", _link(VISION60, "body", '<mass value="12"/>', '<mass value="${body_mass}"/>'),
     ["link 'body'", "'${body_mass}'", "run xacro"]),
    ("xacro origin", _link(VISION60, "FL_hip", 'rpy="0 0 0"', 'rpy="$(arg roll) 0 0"'),
     ["link 'FL_hip'", "'$(arg roll)'", "expected a URDF of numbers"]),
    ("xacro property", VISION60.replace('<robot ', '<robot xmlns:xacro="http://www.ros.org/wiki/xacro" ', 1)
     .replace("<link name=\"body\">", '<xacro:property name="body_mass" value="12"/>\n<link name="body">', 1),
     ["<xacro:property>", "run xacro"]),
    ("negative mass", _link(VISION60, "FL_upper", '<mass value="0.625"/>', '<mass value="-0.625"/>'),
     ["link 'FL_upper'", "<mass value> expected a finite mass >= 0 kg, got '-0.625'"]),
    ("infinite mass", _link(VISION60, "FL_upper", '<mass value="0.625"/>', '<mass value="inf"/>'),
     ["link 'FL_upper'", "got 'inf'"]),
    ("overflowing mass", _link(VISION60, "body", '<mass value="12"/>', '<mass value="1e400"/>'),
     ["link 'body'", "got '1e400'"]),
    ("nan mass", _link(VISION60, "body", '<mass value="12"/>', '<mass value="nan"/>'), ["link 'body'", "'nan'"]),
    ("text mass", _link(VISION60, "body", '<mass value="12"/>', '<mass value="twelve"/>'),
     ["link 'body'", "'twelve'"]),
    ("no mass value", _link(VISION60, "body", '<mass value="12"/>', ''), ["link 'body'", "no <mass value>"]),
    ("infinite inertia", _link(VISION60, "body", 'ixx="0.0986"', 'ixx="inf"'),
     ["link 'body'", "<inertia ixx> expected a finite number", "'inf'"]),
    ("zero inertia", _link(VISION60, "FL_hip", 'ixx="0.00891458333" ixy="0" ixz="0" iyy="0.0110057292" iyz="0" '
                           'izz="0.0153369792"', 'ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"'),
     ["link 'FL_hip'", "joint 'FL_hip_roll'", "expected a positive-definite rotational inertia"]),
    ("indefinite inertia", _link(VISION60, "FL_hip", 'ixx="0.00891458333"', 'ixx="-0.00891458333"'),
     ["link 'FL_hip'", "positive-definite"]),
    ("negative foot mass", VISION60.replace('<link name="FL_foot">', FOOT_INERTIAL.format(m="-0.1"), 1),
     ["link 'FL_foot'", "finite mass >= 0 kg, got '-0.1'"]),
]


@pytest.mark.parametrize("text, needles", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
@pytest.mark.parametrize("command", ["robot info", "optimize"])
def test_a_urdf_without_physics_is_refused_in_one_line(tmp_path, monkeypatch, text, needles, command):
    urdf = tmp_path / "v.urdf"
    urdf.write_text(text)
    stub_work(monkeypatch, tmp_path)
    before = snapshot(tmp_path)
    argv = (["robot", "info", "v.urdf"] if command == "robot info" else
            ["optimize", "--robot", "v.urdf", "--gait", "walk", "--nodes", "3", "-q", "-o", "out.npz"])
    code, out, err = run(argv, tmp_path)
    assert_one_line_error(code, err, "v.urdf", *needles)
    assert snapshot(tmp_path) == before
    with pytest.raises(RobotModelError):
        load_robot(urdf)


def test_massless_leaves_and_every_builtin_still_load(tmp_path):
    for name in robot_names():
        assert load_robot(name).mass > 0
    urdf = tmp_path / "v.urdf"  # a foot with an explicit zero mass and inertia: a massless leaf
    urdf.write_text(VISION60.replace('<link name="FL_foot">', FOOT_INERTIAL.format(m="0"), 1))
    assert load_robot(urdf).mass == pytest.approx(load_robot("vision60").mass)
    comment = VISION60.replace("<link name=\"body\">", "<!-- mass ${body_mass} -->\n<link name=\"body\">", 1)
    urdf.write_text(comment)  # xacro in a comment is a comment (go1's URDF has five)
    assert load_robot(urdf).mass == pytest.approx(26.3)

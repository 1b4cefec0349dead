"""Checks of models/vision60.urdf, the 13-link / 18-DOF point-foot Vision 60 model.

Everything here reads the URDF through pinocchio (the model the optimizer uses) and, for
the structural facts that pinocchio hides (which links carry <inertial>, collision
elements), through the XML itself.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

URDF = Path(__file__).parents[1] / "models" / "vision60.urdf"

LEGS = ("FL", "FR", "RL", "RR")
LEFT_RIGHT = (("FL", "FR"), ("RL", "RR"))
JOINT_KINDS = ("hip_roll", "hip_pitch", "knee")
ACTUATED = [f"{leg}_{kind}" for leg in LEGS for kind in JOINT_KINDS]
LINK_OF_JOINT = {"hip_roll": "hip", "hip_pitch": "upper", "knee": "lower"}

TOTAL_MASS = 26.3
BODY_HEIGHT = 0.40
FOOT_IN_LOWER = np.array([0.28, 0.0, -0.0461])
MIRROR = np.diag([1.0, -1.0, 1.0])  # reflection y -> -y


def box_inertia(m, a, b, c):
    return np.diag([m * (b * b + c * c), m * (a * a + c * c), m * (a * a + b * b)]) / 12.0


def cylinder_x_inertia(m, r, length):
    side = m * (3 * r * r + length * length) / 12.0
    return np.diag([m * r * r / 2.0, side, side])


@pytest.fixture(scope="module")
def model():
    return pin.buildModelFromUrdf(str(URDF), pin.JointModelFreeFlyer())


@pytest.fixture(scope="module")
def xml_root():
    return ET.parse(URDF).getroot()


def standing_angles_from_header():
    """The (hip_pitch, knee) standing angles stated in the URDF header comment."""
    text = URDF.read_text()
    match = re.search(r"hip_pitch = ([0-9.]+) rad,\s*knee = ([0-9.]+) rad", text)
    assert match, "URDF header must state the standing hip_pitch / knee angles"
    return float(match.group(1)), float(match.group(2))


def standing_configuration(model, hip_pitch, knee, height=BODY_HEIGHT):
    q = pin.neutral(model)  # identity base orientation: level body
    q[2] = height
    for leg in LEGS:
        for kind, value in zip(JOINT_KINDS, (0.0, hip_pitch, knee)):
            q[model.joints[model.getJointId(f"{leg}_{kind}")].idx_q] = value
    return q


def body_frame_of_joint(model, joint_id):
    """The link (BODY frame) carried directly by a joint."""
    names = [
        f.name
        for f in model.frames
        if f.type == pin.FrameType.BODY
        and f.parentJoint == joint_id
        and not f.name.endswith("_foot")
    ]
    assert len(names) == 1, names
    return names[0]


def joint_axis_local(model, joint_id):
    """Rotation axis of a 1-DOF joint, in its own frame (from the joint Jacobian)."""
    data = model.createData()
    q = pin.neutral(model)
    pin.computeJointJacobians(model, data, q)
    jac = pin.getJointJacobian(model, data, joint_id, pin.LOCAL)
    column = jac[:, model.joints[joint_id].idx_v]
    assert np.allclose(column[:3], 0.0), "revolute joint should have no linear part"
    return column[3:]


# --------------------------------------------------------------------------- structure


def test_model_has_13_mass_links_and_12_revolute_joints_in_leg_order(model, xml_root):
    assert model.njoints == 14  # universe + free-flyer root + 12 leg joints
    assert model.nq == 19 and model.nv == 18
    assert list(model.names) == ["universe", "root_joint", *ACTUATED]

    masses = np.array([inertia.mass for inertia in model.inertias])
    assert masses[0] == 0.0  # universe
    assert np.count_nonzero(masses[1:] > 0.0) == 13

    assert body_frame_of_joint(model, model.getJointId("root_joint")) == "body"
    for name in ACTUATED:
        leg, kind = name.split("_", 1)
        joint_id = model.getJointId(name)
        assert model.joints[joint_id].nq == 1 and model.joints[joint_id].nv == 1
        assert body_frame_of_joint(model, joint_id) == f"{leg}_{LINK_OF_JOINT[kind]}"

    assert xml_root.get("name") == "vision60"
    joints = {j.get("name"): j for j in xml_root.findall("joint")}
    xml_order = [j.get("name") for j in xml_root.findall("joint") if j.get("type") != "fixed"]
    assert xml_order == ACTUATED
    assert all(joints[name].get("type") == "revolute" for name in ACTUATED)


def test_joint_axes(model):
    expected = {"hip_roll": [1, 0, 0], "hip_pitch": [0, -1, 0], "knee": [0, 1, 0]}
    for name in ACTUATED:
        kind = name.split("_", 1)[1]
        axis = joint_axis_local(model, model.getJointId(name))
        np.testing.assert_allclose(axis, expected[kind], atol=1e-12, err_msg=name)


def test_joint_placements(model):
    for leg in LEGS:
        sx = 1.0 if leg[0] == "F" else -1.0
        sy = 1.0 if leg[1] == "L" else -1.0
        expected = {
            "hip_roll": [sx * 0.325, sy * 0.1575, 0.0],
            "hip_pitch": [0.0, sy * 0.068, 0.0],
            "knee": [-0.25, 0.0, 0.0],
        }
        for kind, xyz in expected.items():
            placement = model.jointPlacements[model.getJointId(f"{leg}_{kind}")]
            np.testing.assert_allclose(placement.translation, xyz, atol=1e-12)
            np.testing.assert_allclose(placement.rotation, np.eye(3), atol=1e-12)


def test_feet_are_massless_fixed_frames_on_the_lower_legs(model, xml_root):
    links = {link.get("name"): link for link in xml_root.findall("link")}
    joints = {j.get("name"): j for j in xml_root.findall("joint")}
    for leg in LEGS:
        foot = links[f"{leg}_foot"]
        assert foot.find("inertial") is None
        foot_joint = joints[f"{leg}_foot_joint"]
        assert foot_joint.get("type") == "fixed"
        assert foot_joint.find("parent").get("link") == f"{leg}_lower"

        frame = model.frames[model.getFrameId(f"{leg}_foot")]
        assert frame.parentJoint == model.getJointId(f"{leg}_knee")
        np.testing.assert_allclose(frame.placement.translation, FOOT_IN_LOWER, atol=1e-12)
        np.testing.assert_allclose(frame.placement.rotation, np.eye(3), atol=1e-12)

    # Only the four foot spheres collide.
    colliding = [link.get("name") for link in links.values() if link.find("collision") is not None]
    assert sorted(colliding) == sorted(f"{leg}_foot" for leg in LEGS)
    for leg in LEGS:
        sphere = links[f"{leg}_foot"].find("collision/geometry/sphere")
        assert sphere is not None and float(sphere.get("radius")) == pytest.approx(0.02)


# ------------------------------------------------------------------- mass and limits


def test_total_and_link_masses(model):
    assert pin.computeTotalMass(model) == pytest.approx(TOTAL_MASS, abs=0.1)
    expected = {"hip_roll": 2.75, "hip_pitch": 0.625, "knee": 0.2}
    assert model.inertias[model.getJointId("root_joint")].mass == pytest.approx(12.0)
    for name in ACTUATED:
        kind = name.split("_", 1)[1]
        assert model.inertias[model.getJointId(name)].mass == pytest.approx(expected[kind])


def test_joint_limits(model):
    tail = slice(6, None)  # skip the free-flyer
    np.testing.assert_array_equal(model.effortLimit[tail], np.full(12, 50.0))
    np.testing.assert_allclose(model.velocityLimit[tail], np.tile([8.6, 30.0, 30.0], 4))
    np.testing.assert_allclose(
        model.lowerPositionLimit[7:], np.tile([-0.43, -np.pi, 0.0], 4), atol=1e-9
    )
    np.testing.assert_allclose(
        model.upperPositionLimit[7:], np.tile([0.43, np.pi, np.pi], 4), atol=1e-9
    )


# -------------------------------------------------------------------- standing pose


def test_standing_pose_puts_all_feet_on_the_ground_below_the_hips(model):
    hip_pitch, knee = standing_angles_from_header()
    # The reference IK (VISION60_SOURCES.md) gives about 0.787 / 1.527 rad at h = 0.40 m.
    assert hip_pitch == pytest.approx(0.787, abs=0.01)
    assert knee == pytest.approx(1.527, abs=0.01)

    q = standing_configuration(model, hip_pitch, knee)
    assert np.all(q >= model.lowerPositionLimit) and np.all(q <= model.upperPositionLimit)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)

    body = data.oMf[model.getFrameId("body")]
    assert body.translation[2] == pytest.approx(BODY_HEIGHT, abs=1e-12)
    np.testing.assert_allclose(body.rotation, np.eye(3), atol=1e-12)

    for leg in LEGS:
        foot = data.oMf[model.getFrameId(f"{leg}_foot")].translation
        hip = data.oMi[model.getJointId(f"{leg}_hip_pitch")].translation
        assert abs(foot[2]) < 1e-3, (leg, foot)  # on the ground
        assert abs(foot[2] - body.translation[2] + BODY_HEIGHT) < 1e-3
        np.testing.assert_allclose(foot[:2], hip[:2], atol=1e-3, err_msg=leg)  # below the hip
    # The COM is close to the body centre (left/right symmetric, front/rear nearly so).
    com = pin.centerOfMass(model, data, q)
    assert abs(com[0]) < 0.02 and abs(com[1]) < 1e-9


def test_stated_standing_angles_are_the_exact_ik_solution_to_4_decimals(model):
    """Newton solve for foot z = 0 and foot x = hip-pitch x; compare with the header."""
    data = model.createData()
    hip_id = model.getJointId("FL_hip_pitch")
    foot_id = model.getFrameId("FL_foot")
    cols = [model.joints[model.getJointId(n)].idx_v for n in ("FL_hip_pitch", "FL_knee")]
    x = np.array([0.787, 1.527])
    for _ in range(50):
        q = standing_configuration(model, *x)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        foot = data.oMf[foot_id].translation
        residual = np.array([foot[0] - data.oMi[hip_id].translation[0], foot[2]])
        if np.linalg.norm(residual) < 1e-13:
            break
        jac = pin.getFrameJacobian(model, data, foot_id, pin.LOCAL_WORLD_ALIGNED)
        x = x - np.linalg.solve(jac[[0, 2]][:, cols], residual)
    assert np.linalg.norm(residual) < 1e-12
    np.testing.assert_allclose(standing_angles_from_header(), np.round(x, 4), atol=1e-9)


def test_standing_check_rejects_nearby_wrong_angles(model):
    """The stance check really discriminates: nearby wrong angles leave the feet off z = 0."""
    hip_pitch, knee = standing_angles_from_header()
    data = model.createData()
    for dh, dk in ((0.05, 0.0), (0.0, 0.05), (-0.05, -0.05)):
        q = standing_configuration(model, hip_pitch + dh, knee + dk)
        pin.framesForwardKinematics(model, data, q)
        foot = data.oMf[model.getFrameId("FL_foot")].translation
        hip = data.oMi[model.getJointId("FL_hip_pitch")].translation
        assert abs(foot[2]) > 1e-3 or np.linalg.norm(foot[:2] - hip[:2]) > 1e-3


# ----------------------------------------------------------------- mirror symmetry


def test_right_legs_mirror_left_legs(model):
    for left, right in LEFT_RIGHT:
        for kind in JOINT_KINDS:
            jl = model.getJointId(f"{left}_{kind}")
            jr = model.getJointId(f"{right}_{kind}")

            pl, pr = model.jointPlacements[jl], model.jointPlacements[jr]
            np.testing.assert_allclose(pr.translation, MIRROR @ pl.translation, atol=1e-12)
            np.testing.assert_allclose(pr.rotation, MIRROR @ pl.rotation @ MIRROR, atol=1e-12)

            il, ir = model.inertias[jl], model.inertias[jr]
            assert ir.mass == pytest.approx(il.mass, rel=1e-12)
            np.testing.assert_allclose(ir.lever, MIRROR @ il.lever, atol=1e-12)
            np.testing.assert_allclose(ir.inertia, MIRROR @ il.inertia @ MIRROR, atol=1e-12)

        fl = model.frames[model.getFrameId(f"{left}_foot")].placement
        fr = model.frames[model.getFrameId(f"{right}_foot")].placement
        np.testing.assert_allclose(fr.translation, MIRROR @ fl.translation, atol=1e-12)

    body = model.inertias[model.getJointId("root_joint")]
    np.testing.assert_allclose(body.lever, MIRROR @ body.lever, atol=1e-12)
    np.testing.assert_allclose(body.inertia, MIRROR @ body.inertia @ MIRROR, atol=1e-12)


def test_front_and_rear_legs_carry_identical_links(model):
    for kind in JOINT_KINDS:
        for front, rear in (("FL", "RL"), ("FR", "RR")):
            a = model.inertias[model.getJointId(f"{front}_{kind}")]
            b = model.inertias[model.getJointId(f"{rear}_{kind}")]
            assert a.isApprox(b, 1e-12)


# ------------------------------------------------------- COMs and inertias (fixed flaws)


def test_coms_are_at_segment_centres_and_off_the_joint_axes(model):
    for leg in LEGS:
        sy = 1.0 if leg[1] == "L" else -1.0
        expected = {
            "hip_roll": [0.0, -sy * 0.039, 0.0],
            "hip_pitch": [-0.125, 0.0, 0.0],
            "knee": [0.14, 0.0, -0.0355],
        }
        for kind, com in expected.items():
            joint_id = model.getJointId(f"{leg}_{kind}")
            lever = model.inertias[joint_id].lever
            np.testing.assert_allclose(lever, com, atol=1e-12, err_msg=f"{leg}_{kind}")
            axis = joint_axis_local(model, joint_id)
            off_axis = np.linalg.norm(lever - axis * (axis @ lever))
            assert off_axis > 0.03, f"{leg}_{kind} COM lies on its joint axis"


def test_inertias_match_segment_geometry(model):
    body = model.inertias[model.getJointId("root_joint")]
    np.testing.assert_allclose(body.inertia, box_inertia(12.0, 0.88, 0.25, 0.19), atol=1e-12)
    np.testing.assert_allclose(body.inertia, np.diag([0.0986, 0.8105, 0.8369]), atol=1e-9)
    expected = {
        "hip_roll": box_inertia(2.75, 0.195, 0.17, 0.1),
        "hip_pitch": box_inertia(0.625, 0.25, 0.044, 0.06),
        "knee": cylinder_x_inertia(0.2, 0.011, 0.28),
    }
    for leg in LEGS:
        for kind, inertia in expected.items():
            got = model.inertias[model.getJointId(f"{leg}_{kind}")].inertia
            np.testing.assert_allclose(got, inertia, rtol=1e-8, atol=1e-12, err_msg=leg + kind)
    # The public file's hip-pod Iyy (0.0100573) does not match its own box.
    hip_iyy = model.inertias[model.getJointId("FL_hip_roll")].inertia[1, 1]
    assert hip_iyy == pytest.approx(0.0110057, abs=1e-7)


def test_lower_leg_small_moment_is_about_its_x_axis(model):
    for leg in LEGS:
        inertia = model.inertias[model.getJointId(f"{leg}_knee")].inertia
        ixx, iyy, izz = np.diag(inertia)
        assert ixx == pytest.approx(1.21e-5, rel=1e-6)
        assert iyy == pytest.approx(1.3127e-3, abs=1e-7)
        assert izz == pytest.approx(1.3127e-3, abs=1e-7)
        assert ixx < iyy / 50.0
        np.testing.assert_allclose(inertia - np.diag(np.diag(inertia)), 0.0, atol=1e-15)


# -------------------------------------------------------------------------- MuJoCo


def test_mujoco_loads_the_urdf_with_foot_contacts():
    mujoco = pytest.importorskip("mujoco")
    mj = mujoco.MjModel.from_xml_path(str(URDF))
    assert mj.body_mass.sum() == pytest.approx(TOTAL_MASS, abs=1e-9)
    joint_names = [mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(mj.njnt)]
    assert joint_names == ACTUATED
    body_names = {mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(mj.nbody)}
    assert {f"{leg}_foot" for leg in LEGS} <= body_names  # not fused into the lower legs
    geoms = {mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_GEOM, i): i for i in range(mj.ngeom)}
    assert set(geoms) == {f"{leg}_foot" for leg in LEGS}
    for leg in LEGS:
        g = geoms[f"{leg}_foot"]
        assert mj.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
        assert mj.geom_size[g][0] == pytest.approx(0.02)
        assert mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_BODY, mj.geom_bodyid[g]) == f"{leg}_foot"

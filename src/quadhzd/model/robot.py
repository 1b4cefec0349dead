"""Robot models: a URDF loaded with Pinocchio on an R^3 x SO(3) floating base.

The floating base is six scalar coordinates, as in the paper (n = 18, state of 36 variables)::

    q = (x, y, z, yaw, pitch, roll, joints...)     R_body = Rz(yaw) Ry(pitch) Rx(roll)

built as a Pinocchio composite joint PX-PY-PZ-RZ-RY-RX, so dq is the time derivative of q
(yaw, pitch, roll rates, not the body angular velocity).  The Euler sequence is the intrinsic
Z-Y-X one (singular only at pitch = +/-90 deg, far from any gait).

Legs are named ``FL, FR, RL, RR`` everywhere; each has its actuated joints in q (the first is
the hip roll, the last the knee for the built-in robots) and one point foot (a Pinocchio frame).
Only this module (and :mod:`quadhzd.model.symbolic`) imports Pinocchio.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import math
import os
import re
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import RobotModelError

LEGS = ("FL", "FR", "RL", "RR")
FOOT_ROWS = 3 * len(LEGS)  # rows of the stacked foot quantities (positions, forces): x, y, z per foot
BASE_NAMES = ("base_x", "base_y", "base_z", "base_yaw", "base_pitch", "base_roll")
GRAVITY = np.array([0.0, 0.0, -9.81])
MIRROR_LEG = {"FL": "FR", "FR": "FL", "RL": "RR", "RR": "RL"}


@dataclass(frozen=True)
class RobotSpec:
    """How to find a built-in robot: its URDF, foot frames and a nominal standing pose."""

    name: str
    description: str
    urdf: str  # "quadhzd:<file>" (shipped with quadhzd) or "erd:<path under robots/>"
    feet: dict
    leg_guess: tuple  # initial (hip roll, hip pitch, knee) for the standing-pose IK
    height: float  # nominal body height [m] (base frame above the ground)
    effort_limit: float | None = None  # override of the URDF effort limit [N m]


BUILTINS = {
    s.name: s
    for s in [
        RobotSpec("vision60", "Ghost Robotics Vision 60 (2018 public model, point feet, 26.3 kg)",
                  "quadhzd:vision60.urdf", {leg: f"{leg}_foot" for leg in LEGS},
                  (0.0, 0.7893, 1.5275), 0.40),
        RobotSpec("go1", "Unitree Go1 (example-robot-data)", "erd:go1_description/urdf/go1.urdf",
                  {leg: f"{leg}_foot" for leg in LEGS}, (0.0, 0.8, -1.6), 0.27),
        RobotSpec("go2", "Unitree Go2 (example-robot-data)", "erd:go2_description/urdf/go2.urdf",
                  {leg: f"{leg}_foot" for leg in LEGS}, (0.0, 0.8, -1.6), 0.28),
        RobotSpec("a1", "Unitree A1 (example-robot-data)", "erd:a1_description/urdf/a1.urdf",
                  {leg: f"{leg}_foot" for leg in LEGS}, (0.0, 0.8, -1.6), 0.27),
        RobotSpec("solo12", "ODRI Solo-12 (example-robot-data)",
                  "erd:solo_description/robots/solo12.urdf",
                  {"FL": "FL_FOOT", "FR": "FR_FOOT", "RL": "HL_FOOT", "RR": "HR_FOOT"},
                  (0.0, 0.8, -1.6), 0.22),
        RobotSpec("anymal_c", "ANYbotics ANYmal C (example-robot-data)",
                  "erd:anymal_c_simple_description/urdf/anymal.urdf",
                  {"FL": "LF_FOOT", "FR": "RF_FOOT", "RL": "LH_FOOT", "RR": "RH_FOOT"},
                  (0.0, 0.6, -1.2), 0.50),
    ]
}


def _package_data(name: str) -> Path:
    package = Path(__file__).resolve().parents[1]  # quadhzd/ (this file is quadhzd/model/robot.py)
    for candidate in (package / "data" / name, package.parents[1] / "models" / name):
        if candidate.exists():
            return candidate
    raise RobotModelError(f"built-in model file '{name}' is missing from the quadhzd installation")


def example_robot_data_dir() -> Path:
    """The ``robots/`` folder of the installed example-robot-data package (data only, no module)."""
    try:
        files = importlib.metadata.files("example-robot-data") or []
    except importlib.metadata.PackageNotFoundError:
        raise RobotModelError("package 'example-robot-data' is not installed "
                              "(pip install example-robot-data)") from None
    for f in files:
        parts = Path(str(f)).parts
        if "example-robot-data" in parts and "robots" in parts:
            full = Path(f.locate())
            idx = full.parts.index("robots")
            return Path(*full.parts[: idx + 1])
    raise RobotModelError("example-robot-data is installed but its robots/ folder was not found")


def _resolve_urdf(spec: RobotSpec) -> Path:
    kind, rel = spec.urdf.split(":", 1)
    return _package_data(rel) if kind == "quadhzd" else example_robot_data_dir() / rel


def floating_base_joint():
    """The R^3 x SO(3) root joint: PX, PY, PZ, RZ (yaw), RY (pitch), RX (roll)."""
    joint = pin.JointModelComposite()
    for j in (pin.JointModelPX(), pin.JointModelPY(), pin.JointModelPZ(),
              pin.JointModelRZ(), pin.JointModelRY(), pin.JointModelRX()):
        joint.addJoint(j)
    return joint


INERTIA = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def _owner(root, element):
    """'link 'NAME'' / 'joint 'NAME'' of the top-level element that holds ``element``."""
    for child in root:
        if child is element or any(e is element for e in child.iter()):
            return f"{child.tag} '{child.get('name')}'"
    return f"<{root.tag}>"


XACRO = re.compile(r"\$[{(][^})]*[})]?")


def _check_unexpanded(path: Path, root):
    """No xacro left: no ``${...}`` or ``$(...)`` in an attribute or element text (urdfdom reads
    ``${body_mass}`` as 0), no ``<xacro:...>`` element.  Comments may hold anything."""
    for element in root.iter():
        tag = element.tag if isinstance(element.tag, str) else ""
        if tag.startswith("{") and "xacro" in tag.split("}")[0]:
            raise RobotModelError(f"{path}: {_owner(root, element)}: a <xacro:{tag.split('}')[1]}> element "
                                  "(expected a URDF: run xacro on the file first)")
        places = [(f"<{tag} {attr}=\"{value[:60]}\">", value) for attr, value in element.attrib.items()]
        places += [(f"the text of <{tag}>", t) for t in (element.text, element.tail) if t]
        for where, value in places:
            m = XACRO.search(value)
            if m:
                raise RobotModelError(
                    f"{path}: {_owner(root, element)}: {where} holds the unexpanded xacro expression "
                    f"'{m.group(0)[:60]}' (expected a URDF of numbers: run xacro on the file first)")


def _check_inertials(path: Path, root):
    """Every <inertial> of the file holds a finite mass >= 0 and a finite inertia: urdfdom
    turns text into 0 and takes inf and negative masses."""
    for link in root.iter("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        name = link.get("name")
        mass = inertial.find("mass")
        value = None if mass is None else mass.get("value")
        try:
            m = float(value)
        except (TypeError, ValueError):
            m = None
        if value is None:
            raise RobotModelError(f"{path}: link '{name}': <inertial> has no <mass value> (expected a mass in kg)")
        if m is None or not np.isfinite(m) or m < 0:
            raise RobotModelError(f"{path}: link '{name}': <mass value> expected a finite mass >= 0 kg, "
                                  f"got {value[:40]!r}")
        inertia = inertial.find("inertia")
        for key in INERTIA if inertia is not None else ():
            raw = inertia.get(key, "0")
            try:
                ok = np.isfinite(float(raw))
            except ValueError:
                ok = False
            if not ok:
                raise RobotModelError(f"{path}: link '{name}': <inertia {key}> expected a finite number "
                                      f"(kg m^2), got {raw[:40]!r}")


def _body_link(model, joint):
    """The name of the link that the joint ``joint`` of ``model`` moves."""
    for f in model.frames:
        if f.type == pin.FrameType.BODY and f.parentJoint == joint:
            return f.name
    return model.names[joint]


def _check_bodies(model, path):
    """Every moving body (a link moved by a joint, with the links fixed to it: massless leaf
    frames such as feet are fine) has a positive finite mass and a positive-definite finite
    rotational inertia: the mass matrix is singular otherwise."""
    for j in range(1, model.njoints):
        inertia = model.inertias[j]
        mass, rot = float(inertia.mass), np.array(inertia.inertia, dtype=float)
        what = (f"{path}: link '{_body_link(model, j)}' (moved by joint "
                f"'{'floating base' if j == 1 else model.names[j]}', with the links fixed to it)")
        if not (np.isfinite(mass) and mass > 0):
            raise RobotModelError(f"{what}: expected a positive finite mass, got {mass:g} kg (a missing "
                                  "<inertial>, or a mass that is not a number)")
        eig = np.linalg.eigvalsh(rot) if np.isfinite(rot).all() else None
        if eig is None or eig.min() <= 1e-12 * max(1.0, eig.max()):
            shown = "non-finite" if eig is None else "eigenvalues " + ", ".join(f"{e:.3g}" for e in eig)
            raise RobotModelError(f"{what}: expected a positive-definite rotational inertia, got {shown} "
                                  "kg m^2")


def _prepare_urdf(path: Path) -> str:
    """Read a URDF, check it, and turn continuous joints into unbounded one-DOF revolutes."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise RobotModelError(f"{path}: cannot read URDF ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise RobotModelError(f"{path}: not a URDF (not UTF-8 text: {exc.reason} at byte {exc.start})") from None
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise RobotModelError(f"{path}: malformed URDF (XML error: {exc})") from None
    if root.tag != "robot":
        raise RobotModelError(f"{path}: not a URDF (root element is <{root.tag}>, expected <robot>)")
    _check_unexpanded(path, root)
    _check_inertials(path, root)
    changed = False
    for joint in root.iter("joint"):
        jtype = joint.get("type")
        if jtype in ("floating", "planar"):
            raise RobotModelError(
                f"{path}: joint '{joint.get('name')}': unsupported joint type '{jtype}' "
                "(quadhzd adds its own floating base; use revolute, prismatic, continuous or fixed)")
        if jtype == "continuous":
            joint.set("type", "revolute")
            limit = joint.find("limit")
            if limit is None:
                limit = ET.SubElement(joint, "limit", {"effort": "1e6", "velocity": "1e6"})
            limit.set("lower", "-1e10")
            limit.set("upper", "1e10")
            changed = True
    if not root.findall("link"):
        raise RobotModelError(f"{path}: URDF has no <link> elements")
    return ET.tostring(root, encoding="unicode") if changed else text


def _find_frame(model, name, path):
    matches = [i for i, f in enumerate(model.frames) if f.name == name]
    if not matches:
        raise RobotModelError(f"{path}: no frame or link named '{name}' for a foot")
    order = {pin.FrameType.BODY: 0, pin.FrameType.OP_FRAME: 1, pin.FrameType.FIXED_JOINT: 2}
    return min(matches, key=lambda i: order.get(model.frames[i].type, 3))


@dataclass(frozen=True)
class Robot:
    """A quadruped: Pinocchio model, legs and feet, limits, nominal pose, CasADi Functions.

    Do not build directly; use :func:`load_robot`.
    """

    name: str
    urdf_path: Path
    urdf_sha256: str
    model: object = field(repr=False)
    foot_frames: dict = field(repr=False)  # leg -> frame index
    leg_joints: dict = field(repr=False)  # leg -> indices into q of that leg's joints
    q_nominal: np.ndarray = field(repr=False)
    effort_limit: np.ndarray = field(repr=False)

    # ----------------------------------------------------------------- sizes and names
    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nx(self) -> int:
        return 2 * self.model.nq

    @property
    def nu(self) -> int:
        """Number of motors (one per actuated joint)."""
        return len(self.actuated)

    @property
    def legs(self):
        return LEGS

    @property
    def foot_frame_names(self) -> dict:
        """Leg -> name of its foot frame in the model (what a gait file's ``foot_frames`` holds)."""
        return {leg: self.model.frames[self.foot_frames[leg]].name for leg in LEGS}

    @cached_property
    def q_names(self) -> list:
        return list(BASE_NAMES) + [self.model.names[j] for j in range(2, self.model.njoints)]

    @cached_property
    def actuated(self) -> np.ndarray:
        """Indices into q of the actuated joints (all non-base coordinates), in q order."""
        return np.arange(6, self.nq)

    @property
    def actuated_names(self) -> list:
        return [self.q_names[i] for i in self.actuated]

    @cached_property
    def B(self) -> np.ndarray:
        """Actuation matrix (nq, nu): torques act on the joint coordinates."""
        b = np.zeros((self.nq, len(self.actuated)))
        b[self.actuated, np.arange(len(self.actuated))] = 1.0
        return b

    @cached_property
    def joint_groups(self) -> dict:
        """Actuated indices grouped by position in the leg: hip_roll, hip_pitch, knee."""
        groups = {"hip_roll": [], "hip_pitch": [], "knee": []}
        for leg in LEGS:
            for name, iq in zip(groups, self.leg_joints[leg]):
                groups[name].append(int(iq) - 6)
        return groups

    @cached_property
    def mass(self) -> float:
        return float(sum(self.model.inertias[j].mass for j in range(1, self.model.njoints)))

    @cached_property
    def q_lower(self) -> np.ndarray:
        lo = np.array(self.model.lowerPositionLimit, dtype=float)
        lo[:6] = [-np.inf, -np.inf, 0.0, -np.inf, -np.pi / 2, -np.pi / 2]
        return lo

    @cached_property
    def q_upper(self) -> np.ndarray:
        hi = np.array(self.model.upperPositionLimit, dtype=float)
        hi[:6] = [np.inf, np.inf, np.inf, np.inf, np.pi / 2, np.pi / 2]
        return hi

    @cached_property
    def velocity_limit(self) -> np.ndarray:
        v = np.array(self.model.velocityLimit, dtype=float)
        v[:6] = np.inf
        return v

    @property
    def standing_height(self) -> float:
        return float(self.q_nominal[2])

    @cached_property
    def _data(self):
        return self.model.createData()

    # ----------------------------------------------------------------- numeric (Pinocchio)
    @cached_property
    def _lower(self):
        return np.tril_indices(self.nq, -1)

    def mass_matrix(self, q) -> np.ndarray:
        d = pin.crba(self.model, self._data, np.asarray(q, float)).copy()
        d[self._lower] = d.T[self._lower]  # crba fills the upper triangle
        return d

    def bias(self, q, dq) -> np.ndarray:
        return pin.nonLinearEffects(self.model, self._data, np.asarray(q, float), np.asarray(dq, float)).copy()

    def foot_positions(self, q) -> np.ndarray:
        """(4, 3) world positions of the feet in leg order FL, FR, RL, RR."""
        pin.framesForwardKinematics(self.model, self._data, np.asarray(q, float))
        return np.array([self._data.oMf[self.foot_frames[leg]].translation for leg in LEGS])

    def foot_jacobians(self, q, legs=LEGS) -> np.ndarray:
        """(3 len(legs), nq) stacked dp/dq of the given feet."""
        q = np.asarray(q, float)
        pin.computeJointJacobians(self.model, self._data, q)
        pin.framesForwardKinematics(self.model, self._data, q)
        rows = [pin.getFrameJacobian(self.model, self._data, self.foot_frames[leg],
                                     pin.LOCAL_WORLD_ALIGNED)[:3] for leg in legs]
        return np.vstack(rows) if rows else np.zeros((0, self.nq))

    def base_com_jacobian(self, q) -> np.ndarray:
        """(3, nq) d/dq of the world position of the base link's centre of mass (where an
        engine applies a push on the base, MuJoCo's ``xfrc_applied``)."""
        q = np.asarray(q, float)
        pin.computeJointJacobians(self.model, self._data, q)
        jid = 1  # the floating base's joint; its body is the base link
        J = pin.getJointJacobian(self.model, self._data, jid, pin.LOCAL_WORLD_ALIGNED)
        c = self._data.oMi[jid].rotation @ self.model.inertias[jid].lever
        skew = np.array([[0.0, -c[2], c[1]], [c[2], 0.0, -c[0]], [-c[1], c[0], 0.0]])
        return J[:3] - skew @ J[3:]

    def foot_drift(self, q, dq, legs=LEGS) -> np.ndarray:
        """(3 len(legs),) Jdot(q, dq) dq: foot accelerations at zero joint acceleration."""
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        pin.forwardKinematics(self.model, self._data, q, dq, np.zeros(self.nq))
        out = [pin.getFrameClassicalAcceleration(self.model, self._data, self.foot_frames[leg],
                                                 pin.LOCAL_WORLD_ALIGNED).linear for leg in legs]
        return np.concatenate(out) if out else np.zeros(0)

    def impact(self, q, dq_minus, legs):
        """Plastic impact (paper eq. 6) with the feet ``legs`` on the ground after the impact.

        ``legs`` are the striking feet plus those that stay on the ground.  Solves
        [[D, -J^T], [J, 0]] [dq+; Lambda] = [D dq-; 0] and returns (dq+, Lambda) with the impulse
        Lambda (3 per foot, world frame, in the order of ``legs``);
        :meth:`quadhzd.model.contact.ContactModel.impulse`.
        """
        legs = list(legs)
        for leg in legs:
            if leg not in LEGS:
                raise ValueError(f"legs: unknown foot '{leg}' (expected one of {', '.join(LEGS)})")
        from .contact import ContactModel  # contact imports robot: a local import, no cycle

        model = ContactModel(self, legs)
        return model.impulse(model.calc(model.create_data(), q), dq_minus)

    def leg_ik(self, q, leg, target, iters=50, tol=1e-10) -> np.ndarray:
        """q with the joints of ``leg`` moved so that its foot reaches ``target`` (world frame).

        Damped Newton iterations on that leg's joints from ``q``; the base is held fixed.  Returns
        the new configuration (the best reached if the target is out of reach).
        """
        q = np.array(q, dtype=float)
        idx = self.leg_joints[leg]
        fid = self.foot_frames[leg]
        for _ in range(iters):
            pin.framesForwardKinematics(self.model, self._data, q)
            err = np.asarray(target, float) - self._data.oMf[fid].translation
            if np.abs(err).max() < tol:
                break
            pin.computeJointJacobians(self.model, self._data, q)
            jac = pin.getFrameJacobian(self.model, self._data, fid, pin.LOCAL_WORLD_ALIGNED)[:3, idx]
            step = jac.T @ np.linalg.solve(jac @ jac.T + 1e-8 * np.eye(3), err)
            q[idx] += np.clip(step, -0.3, 0.3)
        return q

    def segments(self, q) -> np.ndarray:
        """(S, 2, 3) line segments for drawing: body outline, then each leg down to its foot."""
        q = np.asarray(q, float)
        pin.framesForwardKinematics(self.model, self._data, q)
        omi = self._data.oMi
        segs = []
        hip_pos = [omi[self._leg_chain[leg][0]].translation for leg in LEGS]
        for a, b in ((0, 1), (1, 3), (3, 2), (2, 0)):  # FL-FR-RR-RL outline
            segs.append((hip_pos[a], hip_pos[b]))
        for leg in LEGS:
            pts = [omi[j].translation for j in self._leg_chain[leg]]
            pts.append(self._data.oMf[self.foot_frames[leg]].translation)
            segs.extend(zip(pts[:-1], pts[1:]))
        return np.array(segs)

    @cached_property
    def _leg_chain(self) -> dict:
        chains = {}
        for leg in LEGS:
            j = self.model.frames[self.foot_frames[leg]].parentJoint
            chain = []
            while j > 1:
                chain.append(j)
                j = self.model.parents[j]
            chains[leg] = chain[::-1]
        return chains

    # ----------------------------------------------------------------- symbolic (CasADi)
    @cached_property
    def functions(self) -> dict:
        """Named ``casadi.Function`` objects, built once per robot.

        ``mass_matrix(q)->D``, ``bias(q,dq)->H``, ``inverse_dynamics(q,dq,ddq)->tau``,
        ``foot_positions(q)->p_feet`` (12: FL, FR, RL, RR, xyz each), ``foot_jacobian(q)->J``
        (12 x nq), ``foot_drift(q,dq)->Jdot_dq``, ``body_pose(q)->(p_body, R_body)``,
        ``com(q)->p_com``, ``energy(q,dq)->(kinetic, potential)``.
        """
        from .symbolic import build_functions  # CasADi: only once the symbolic model is asked for

        feet = [self.foot_frames[leg] for leg in LEGS]
        return build_functions(self.model, feet, 1, GRAVITY)

    # ----------------------------------------------------------------- relabeling
    @cached_property
    def mirror(self):
        """Left/right mirror of coordinates: ``q_m = q_sign * q[q_perm]`` (an involution).

        Derived from the model: a joint maps to the joint at the same place in the mirrored leg;
        its sign is +1 when its world axis at q = 0 is the mirror image of the other's with a
        sign flip (revolute axes are pseudo-vectors), -1 otherwise.  The base maps
        (x, y, z, yaw, pitch, roll) -> (x, -y, z, -yaw, pitch, -roll).
        """
        from .mirror import derive_mirror  # CasADi: only once the mirror is asked for

        return derive_mirror(self)

    def info(self) -> str:
        """A readable multi-line description (for ``quadhzd robot info``)."""
        lines = [
            f"robot        {self.name}",
            f"urdf         {self.urdf_path}",
            f"DOF          n = {self.nq} (6 floating base + {len(self.actuated)} joints), "
            f"state 2n = {self.nx}",
            f"mass         {self.mass:.3f} kg",
            f"standing     body height {self.standing_height:.3f} m (nominal pose)",
            "base coords  x, y, z, yaw, pitch, roll (R = Rz(yaw) Ry(pitch) Rx(roll))",
            "feet         " + ", ".join(f"{leg}={self.model.frames[self.foot_frames[leg]].name}"
                                        for leg in LEGS),
            "joints       name                    lower [rad]  upper [rad]  vel [rad/s]  effort [N m]",
        ]
        for k, iq in enumerate(self.actuated):
            lo, hi = self.model.lowerPositionLimit[iq], self.model.upperPositionLimit[iq]
            lo_s = f"{lo:11.3f}" if abs(lo) < 1e9 else "       -inf"
            hi_s = f"{hi:11.3f}" if abs(hi) < 1e9 else "        inf"
            lines.append(f"             {self.q_names[iq]:<22} {lo_s}  {hi_s}  "
                         f"{self.model.velocityLimit[iq]:11.2f}  {self.effort_limit[k]:12.2f}")
        return "\n".join(lines)


def _leg_joints(model, foot_frames, path):
    legs = {}
    for leg in LEGS:
        j = model.frames[foot_frames[leg]].parentJoint
        chain = []
        while j > 1:
            chain.append(model.joints[j].idx_q)
            j = model.parents[j]
        if j != 1:
            raise RobotModelError(f"{path}: foot '{leg}' is not attached below the floating base")
        if not chain:
            raise RobotModelError(f"{path}: foot '{leg}' has no joints between it and the body")
        legs[leg] = sorted(chain)
    used = sorted(i for c in legs.values() for i in c)
    if used != list(range(6, model.nq)):
        raise RobotModelError(
            f"{path}: the robot has joints outside the four legs (each joint must belong to "
            "exactly one leg from the body to a foot)")
    return legs


def _standing_pose(model, data, foot_frames, leg_joints, guess, height):
    """Body level at ``height``; each foot below its first leg joint, on the ground (z = 0)."""
    q = pin.neutral(model)
    q[2] = height
    for leg in LEGS:
        idx = leg_joints[leg]
        q[idx] = np.resize(np.asarray(guess, float), len(idx))
    pin.framesForwardKinematics(model, data, q)
    targets = {}
    for leg in LEGS:
        hip_joint = model.frames[foot_frames[leg]].parentJoint
        while model.parents[hip_joint] > 1:
            hip_joint = model.parents[hip_joint]
        hip = data.oMi[hip_joint].translation
        foot = data.oMf[foot_frames[leg]].translation
        targets[leg] = np.array([hip[0], foot[1], 0.0])
    for _ in range(100):
        pin.computeJointJacobians(model, data, q)
        pin.framesForwardKinematics(model, data, q)
        err = 0.0
        for leg in LEGS:
            idx = leg_joints[leg]
            e = targets[leg] - data.oMf[foot_frames[leg]].translation
            err = max(err, np.abs(e).max())
            jac = pin.getFrameJacobian(model, data, foot_frames[leg], pin.LOCAL_WORLD_ALIGNED)[:3, idx]
            q[idx] += np.linalg.lstsq(jac, e, rcond=None)[0]
        if err < 1e-12:
            break
    lo, hi = model.lowerPositionLimit[6:], model.upperPositionLimit[6:]
    q[6:] = np.where(q[6:] < lo, q[6:] + 2 * np.pi, q[6:])
    q[6:] = np.where(q[6:] > hi, q[6:] - 2 * np.pi, q[6:])
    return q


@contextlib.contextmanager
def _captured_fd2():
    """Collect what C++ code (urdfdom inside Pinocchio) prints on file descriptor 2 within the
    block, instead of letting it reach the terminal; yields the list its lines are added to."""
    lines = []
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no usable fd 2: nothing to capture
        yield lines
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            lines.extend(x.strip() for x in tmp.read().decode(errors="replace").splitlines()
                         if x.strip() and not x.strip().startswith("at line "))


def _check_height(height):
    if isinstance(height, bool) or not isinstance(height, (int, float, np.integer, np.floating)) or not (
            math.isfinite(height) and 0 < height <= 10):
        raise RobotModelError(f"height: expected a standing body height > 0 and <= 10 m, got {height!r}")
    return float(height)


def _check_leg_guess(leg_guess):
    try:
        guess = tuple(float(v) for v in leg_guess)
    except (TypeError, ValueError):
        guess = ()
    if len(guess) != 3 or not all(math.isfinite(v) for v in guess):
        raise RobotModelError(f"leg_guess: expected three finite angles (hip roll, hip pitch, knee) "
                              f"[rad], got {leg_guess!r}")
    return guess


def robot_names() -> list:
    return list(BUILTINS)


def robot_ref(robot) -> str:
    """What :func:`load_robot` needs to load ``robot`` again in another process: its built-in
    name when it is that built-in's URDF, else its URDF path (a robot loaded with non-default
    ``feet``/``height`` options is loaded again with the defaults; compare ``urdf_sha256`` and
    the feet to be sure)."""
    spec = BUILTINS.get(robot.name)
    if spec is not None and Path(robot.urdf_path).resolve() == Path(_resolve_urdf(spec)).resolve():
        return robot.name
    return str(robot.urdf_path)


def load_robot(name_or_path: str | os.PathLike = "vision60", feet: dict[str, str] | None = None,
               height: float | None = None, leg_guess: Sequence[float] | None = None) -> Robot:
    """Load a built-in robot by name, or any quadruped URDF by path.

    ``feet`` maps the legs FL, FR, RL, RR to frame (link) names; required for a path unless its
    feet are named like ``FL_foot``.  ``height`` is the nominal standing body height [m] and
    ``leg_guess`` the initial (hip roll, hip pitch, knee) of the standing-pose IK.
    """
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise RobotModelError(f"robot: expected a built-in name or a URDF path, got {name_or_path!r}")
    name_or_path = os.fspath(name_or_path)
    if height is not None:
        height = _check_height(height)
    if leg_guess is not None:
        leg_guess = _check_leg_guess(leg_guess)
    if feet is not None and (not isinstance(feet, dict) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in feet.items())):
        raise RobotModelError(f"feet: expected a mapping of legs to frame names, got {feet!r}")
    if name_or_path in BUILTINS:
        spec = BUILTINS[name_or_path]
        path = _resolve_urdf(spec)
        name = spec.name
        feet = dict(feet or spec.feet)
        height = spec.height if height is None else height
        leg_guess = spec.leg_guess if leg_guess is None else leg_guess
        effort_override = spec.effort_limit
    elif name_or_path.endswith(".urdf") or "/" in name_or_path:
        path = Path(name_or_path)
        if not path.exists():
            raise RobotModelError(f"{path}: no such URDF file")
        if not path.is_file():
            raise RobotModelError(f"{path}: is a directory or special file, not a URDF file")
        name = path.stem
        feet = dict(feet or {leg: f"{leg}_foot" for leg in LEGS})
        leg_guess = leg_guess or (0.0, 0.8, -1.6)
        effort_override = None
    else:
        raise RobotModelError(f"unknown robot '{name_or_path}' (built-ins: {', '.join(BUILTINS)}; "
                              "or give a path to a .urdf file)")
    missing = [leg for leg in LEGS if leg not in feet]
    if missing:
        raise RobotModelError(f"feet: no frame given for leg(s) {', '.join(missing)}")
    text = _prepare_urdf(path)
    try:  # urdfdom prints its reasons on fd 2: they go into the one-line message instead
        with _captured_fd2() as printed:
            model = pin.buildModelFromXML(text, floating_base_joint())
    except Exception as exc:  # Pinocchio raises bare RuntimeErrors / ValueErrors
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        msg = msg.rstrip(".")
        why = "; ".join(x.removeprefix("Error:").strip() for x in printed[:2])
        raise RobotModelError(f"{path}: Pinocchio cannot build a model from this URDF ({msg}"
                              + (f": {why})" if why else ")")) from None
    if model.nq != model.nv:
        raise RobotModelError(f"{path}: unsupported joints (nq={model.nq} != nv={model.nv})")
    frames = {leg: _find_frame(model, feet[leg], path) for leg in LEGS}
    leg_joints = _leg_joints(model, frames, path)
    _check_bodies(model, path)
    data = model.createData()
    if height is None:
        q0 = pin.neutral(model)
        pin.framesForwardKinematics(model, data, q0)
        reach = -min(data.oMf[f].translation[2] for f in frames.values())
        height = 0.75 * reach if reach > 0 else 0.3
    q_nom = _standing_pose(model, data, frames, leg_joints, leg_guess, float(height))
    effort = np.array(model.effortLimit[6:], dtype=float)
    if effort_override is not None:
        effort[:] = effort_override
    from .symbolic import elementary_chain  # CasADi: when a robot loads, not with this module

    elementary_chain(model)  # fail early with a clear message on unsupported joints
    return Robot(name=name, urdf_path=Path(path), urdf_sha256=hashlib.sha256(path.read_bytes()).hexdigest(),
                 model=model, foot_frames=frames, leg_joints=leg_joints, q_nominal=q_nom,
                 effort_limit=effort)

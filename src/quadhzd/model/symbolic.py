"""CasADi (SX) kinematics and dynamics built by walking a Pinocchio model tree.

PyPI's ``pin`` has no ``pinocchio.casadi``, so this module re-expresses the recursive Newton-Euler
algorithm over the model's joints with CasADi SX symbols.  Every quantity is checked against
Pinocchio's numeric algorithms in ``tests/test_symbolic.py``.

Conventions follow Pinocchio: a spatial motion is (linear, angular) expressed in a body frame at
its origin; ``parent_M_child = (R, p)`` maps child coordinates to parent ones,
``x_parent = R x_child + p``.  The configuration q and velocity dq have the same size (the
floating base is a composite of three prismatic and three revolute joints), so dq is the time
derivative of q and the foot Jacobian is J = dp/dq exactly (paper eq. 2).

Supported joints: revolute about any axis (RX/RY/RZ/RevoluteUnaligned), prismatic about any axis
(PX/PY/PZ/PrismaticUnaligned), and composites of those (the floating base).  Fixed joints are
merged by Pinocchio's URDF parser into frames.  Anything else raises ``RobotModelError``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import RobotModelError

_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}


@dataclass(frozen=True)
class ElementaryJoint:
    """One degree of freedom of the kinematic tree (composite joints are split into these)."""

    parent: int  # index of the parent elementary joint, -1 for the world
    rotation: np.ndarray  # placement in the parent joint frame (R, p) at q = 0
    translation: np.ndarray
    kind: str  # "R" revolute or "P" prismatic
    axis: np.ndarray  # unit axis in the joint frame
    iq: int  # index of its coordinate in q
    body: int  # Pinocchio joint index whose inertia sits on this frame (-1: massless)


def _classify(jmodel, name):
    short = jmodel.shortname()
    for prefix, kind in (("JointModelR", "R"), ("JointModelP", "P")):
        if short in (prefix + "X", prefix + "Y", prefix + "Z"):
            return kind, _AXES[short[-1]]
    if short == "JointModelRevoluteUnaligned":
        return "R", np.asarray(jmodel.extract().axis, dtype=float).copy()
    if short == "JointModelPrismaticUnaligned":
        return "P", np.asarray(jmodel.extract().axis, dtype=float).copy()
    raise RobotModelError(
        f"joint '{name}': unsupported joint type {short} (quadhzd supports revolute, prismatic, "
        "fixed and continuous joints, and its own floating base)"
    )


def elementary_chain(model) -> list[ElementaryJoint]:
    """Split the Pinocchio model into one-DOF joints, each with its placement and axis."""
    chain: list[ElementaryJoint] = []
    last_of = {0: -1}  # pinocchio joint index -> index of its last elementary joint
    for i in range(1, model.njoints):
        jmodel = model.joints[i]
        placement = model.jointPlacements[i]
        parent = last_of[model.parents[i]]
        if jmodel.shortname() == "JointModelComposite":
            comp = jmodel.extract()
            subs = list(comp.joints)
            places = list(comp.jointPlacements)
            for k, (sub, sub_place) in enumerate(zip(subs, places)):
                kind, axis = _classify(sub, model.names[i])
                pl = placement * sub_place if k == 0 else sub_place
                chain.append(
                    ElementaryJoint(parent, pl.rotation.copy(), pl.translation.copy(), kind,
                                    axis, jmodel.idx_q + k, i if k == len(subs) - 1 else -1)
                )
                parent = len(chain) - 1
        else:
            if jmodel.nq != 1 or jmodel.nv != 1:
                raise RobotModelError(
                    f"joint '{model.names[i]}': unsupported joint type {jmodel.shortname()} "
                    f"(nq={jmodel.nq}, nv={jmodel.nv}); only one-DOF joints are supported"
                )
            kind, axis = _classify(jmodel, model.names[i])
            chain.append(ElementaryJoint(parent, placement.rotation.copy(),
                                         placement.translation.copy(), kind, axis, jmodel.idx_q, i))
        last_of[i] = len(chain) - 1
    return chain


def _skew(a):
    return ca.vertcat(
        ca.horzcat(0, -a[2], a[1]), ca.horzcat(a[2], 0, -a[0]), ca.horzcat(-a[1], a[0], 0)
    )


def _axis_rotation(axis, angle):
    """Rodrigues' formula for a numeric unit axis and a symbolic angle."""
    k = _skew(ca.DM(axis))
    return ca.DM.eye(3) + ca.sin(angle) * k + (1 - ca.cos(angle)) * ca.mtimes(k, k)


class TreeKinematics:
    """Forward kinematics and RNEA over the elementary chain, for given SX q, dq, ddq."""

    def __init__(self, model):
        self.model = model
        self.chain = elementary_chain(model)
        self.last_of_joint = {}
        for idx, ej in enumerate(self.chain):
            if ej.body >= 0:
                self.last_of_joint[ej.body] = idx

    def placements(self, q):
        """World poses (R, p) of every elementary joint frame, and parent_M_child per joint."""
        local, world = [], []
        for ej in self.chain:
            r0, p0 = ca.DM(ej.rotation), ca.DM(ej.translation)
            if ej.kind == "R":
                rot = ca.mtimes(r0, _axis_rotation(ej.axis, q[ej.iq]))
                pos = p0
            else:
                rot = r0
                pos = p0 + ca.mtimes(r0, ca.DM(ej.axis)) * q[ej.iq]
            local.append((rot, pos))
            if ej.parent < 0:
                world.append((rot, pos))
            else:
                rp, pp = world[ej.parent]
                world.append((ca.mtimes(rp, rot), pp + ca.mtimes(rp, pos)))
        return local, world

    def joint_pose(self, world, joint_index):
        """World pose of a Pinocchio joint frame (index in model.joints)."""
        if joint_index == 0:
            return ca.DM.eye(3), ca.DM.zeros(3)
        return world[self.last_of_joint[joint_index]]

    def frame_position(self, world, frame):
        rot, pos = self.joint_pose(world, frame.parentJoint)
        return pos + ca.mtimes(rot, ca.DM(frame.placement.translation))

    def rnea(self, q, dq, ddq, gravity, point_forces=None):
        """Joint torques tau = D(q) ddq + H(q, dq) - J^T f (Pinocchio's RNEA, any gravity vector).

        ``point_forces`` optionally maps Pinocchio frames to world-frame forces f applied at the
        frame origins; then also returns the classical (world) accelerations of those points,
        J ddq + Jdot dq, from the same forward pass: ``(tau, [acc per frame])``.
        """
        point_forces = point_forces or []
        local, world = self.placements(q)
        n = len(self.chain)
        vel, acc, force = [None] * n, [None] * n, [None] * n
        zero = ca.SX.zeros(3)
        for i, ej in enumerate(self.chain):
            rot, pos = local[i]
            axis = ca.DM(ej.axis)
            if ej.kind == "R":
                s_lin, s_ang = zero, axis
            else:
                s_lin, s_ang = axis, zero
            if ej.parent < 0:
                vp_lin, vp_ang = zero, zero
                ap_lin, ap_ang = -ca.DM(gravity), zero
            else:
                vp_lin, vp_ang = vel[ej.parent]
                ap_lin, ap_ang = acc[ej.parent]
            rt = rot.T
            # motion transform parent -> child: v' = R^T (v - p x w), w' = R^T w
            v_ang = ca.mtimes(rt, vp_ang) + s_ang * dq[ej.iq]
            v_lin = ca.mtimes(rt, vp_lin - ca.cross(pos, vp_ang)) + s_lin * dq[ej.iq]
            sj_lin, sj_ang = s_lin * dq[ej.iq], s_ang * dq[ej.iq]
            a_ang = ca.mtimes(rt, ap_ang) + s_ang * ddq[ej.iq] + ca.cross(v_ang, sj_ang)
            a_lin = (ca.mtimes(rt, ap_lin - ca.cross(pos, ap_ang)) + s_lin * ddq[ej.iq]
                     + ca.cross(v_ang, sj_lin) + ca.cross(v_lin, sj_ang))
            vel[i], acc[i] = (v_lin, v_ang), (a_lin, a_ang)
            if ej.body >= 0:
                inertia = self.model.inertias[ej.body]
                m, c, ic = inertia.mass, ca.DM(inertia.lever), ca.DM(inertia.inertia)
                # I*a and v x* (I*v) with the spatial inertia about the frame origin
                f_lin = m * (a_lin - ca.cross(c, a_ang))
                f_ang = ca.mtimes(ic, a_ang) + ca.cross(c, f_lin)
                h_lin = m * (v_lin - ca.cross(c, v_ang))
                h_ang = ca.mtimes(ic, v_ang) + ca.cross(c, h_lin)
                f_lin = f_lin + ca.cross(v_ang, h_lin)
                f_ang = f_ang + ca.cross(v_ang, h_ang) + ca.cross(v_lin, h_lin)
                force[i] = [f_lin, f_ang]
            else:
                force[i] = [ca.SX.zeros(3), ca.SX.zeros(3)]
        accels = []
        for frame, f_world in point_forces:
            i = self.last_of_joint[frame.parentJoint]
            rot_w = world[i][0]
            c = ca.DM(frame.placement.translation)
            v_lin, v_ang = vel[i]
            a_lin, a_ang = acc[i]
            v_p = v_lin + ca.cross(v_ang, c)
            a_p = a_lin + ca.cross(a_ang, c) + ca.cross(v_ang, v_p)
            accels.append(ca.mtimes(rot_w, a_p) + ca.DM(gravity))  # remove the gravity offset
            if f_world is not None:
                f_loc = ca.mtimes(rot_w.T, f_world)
                force[i][0] = force[i][0] - f_loc
                force[i][1] = force[i][1] - ca.cross(c, f_loc)
        tau = [None] * n
        for i in reversed(range(n)):
            ej = self.chain[i]
            f_lin, f_ang = force[i]
            tau[i] = ca.dot(ca.DM(ej.axis), f_ang if ej.kind == "R" else f_lin)
            if ej.parent >= 0:
                rot, pos = local[i]
                pf_lin = ca.mtimes(rot, f_lin)
                pf_ang = ca.mtimes(rot, f_ang) + ca.cross(pos, pf_lin)
                force[ej.parent][0] = force[ej.parent][0] + pf_lin
                force[ej.parent][1] = force[ej.parent][1] + pf_ang
        out = [None] * n
        for i, ej in enumerate(self.chain):
            out[ej.iq] = tau[i]
        if point_forces:
            return ca.vertcat(*out), accels
        return ca.vertcat(*out)

    def center_of_mass(self, world):
        total, weighted = 0.0, ca.SX.zeros(3)
        for j in range(1, self.model.njoints):
            inertia = self.model.inertias[j]
            if inertia.mass == 0.0:
                continue
            rot, pos = self.joint_pose(world, j)
            weighted = weighted + inertia.mass * (pos + ca.mtimes(rot, ca.DM(inertia.lever)))
            total += inertia.mass
        return weighted / total


def build_functions(model, foot_frames, base_joint, gravity):
    """All named CasADi Functions of one robot (see :class:`quadhzd.model.robot.Robot`).

    ``foot_frames`` is a list of Pinocchio frame indices in leg order; ``base_joint`` the index of
    the Pinocchio joint whose frame is the body (the floating base).
    """
    tree = TreeKinematics(model)
    nq = model.nq
    q, dq, ddq = ca.SX.sym("q", nq), ca.SX.sym("dq", nq), ca.SX.sym("ddq", nq)
    _, world = tree.placements(q)
    tau = tree.rnea(q, dq, ddq, gravity)
    mass_matrix = ca.jacobian(tau, ddq)
    mass_matrix = 0.5 * (mass_matrix + mass_matrix.T)
    bias = ca.substitute(tau, ddq, ca.SX.zeros(nq))
    feet = ca.vertcat(*[tree.frame_position(world, model.frames[f]) for f in foot_frames])
    jac = ca.jacobian(feet, q)
    drift = ca.mtimes(ca.jacobian(ca.mtimes(jac, dq), q), dq)
    body_rot, body_pos = tree.joint_pose(world, base_joint)
    com = tree.center_of_mass(world)
    total_mass = sum(model.inertias[j].mass for j in range(1, model.njoints))
    kinetic = 0.5 * ca.dot(dq, ca.mtimes(mass_matrix, dq))
    potential = -total_mass * ca.dot(ca.DM(gravity), com)
    forces = ca.SX.sym("f_feet", 3 * len(foot_frames))
    tau_c, acc_c = tree.rnea(q, dq, ddq, gravity, [(model.frames[fr], forces[3 * i:3 * i + 3])
                                                   for i, fr in enumerate(foot_frames)])
    f = {
        "contact_dynamics": ca.Function("contact_dynamics", [q, dq, ddq, forces], [tau_c, ca.vertcat(*acc_c)],
                                        ["q", "dq", "ddq", "f_feet"], ["tau_net", "acc_feet"]),
        "mass_matrix": ca.Function("mass_matrix", [q], [mass_matrix], ["q"], ["D"]),
        "bias": ca.Function("bias", [q, dq], [bias], ["q", "dq"], ["H"]),
        "inverse_dynamics": ca.Function("inverse_dynamics", [q, dq, ddq], [tau],
                                        ["q", "dq", "ddq"], ["tau"]),
        "foot_positions": ca.Function("foot_positions", [q], [feet], ["q"], ["p_feet"]),
        "foot_jacobian": ca.Function("foot_jacobian", [q], [jac], ["q"], ["J"]),
        "foot_drift": ca.Function("foot_drift", [q, dq], [drift], ["q", "dq"], ["Jdot_dq"]),
        "body_pose": ca.Function("body_pose", [q], [body_pos, body_rot], ["q"], ["p_body", "R_body"]),
        "com": ca.Function("com", [q], [com], ["q"], ["p_com"]),
        "energy": ca.Function("energy", [q, dq], [kinetic, potential], ["q", "dq"],
                              ["kinetic", "potential"]),
    }
    return f

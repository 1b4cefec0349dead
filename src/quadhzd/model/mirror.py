"""The left/right relabeling (mirror) map of a quadruped, derived from its model.

Mirroring in the sagittal plane is the reflection S = diag(1, -1, 1).  A configuration maps to
``q_m = q_sign * q[q_perm]``: the base (x, y, z, yaw, pitch, roll) -> (x, -y, z, -yaw, pitch,
-roll) (because S Rz(a) S = Rz(-a), S Ry(b) S = Ry(b), S Rx(c) S = Rx(-c)), and each joint takes
the value of the joint at the same place in the mirrored leg (FL <-> FR, RL <-> RR) with a sign
from the axes: S R(a, t) S = R(S a, -t), so a revolute joint whose mirror partner has world axis
S a (at q = 0) flips sign, one whose partner has axis -S a keeps it.  For a prismatic joint the
rule is the opposite.  Velocities map the same way; torques like the joints; contact forces swap
feet and negate their y component.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import RobotModelError
from .symbolic import _classify

S = np.diag([1.0, -1.0, 1.0])
MIRROR_LEG = {"FL": "FR", "FR": "FL", "RL": "RR", "RR": "RL"}


@dataclass(frozen=True)
class Mirror:
    q_perm: np.ndarray
    q_sign: np.ndarray
    u_perm: np.ndarray
    u_sign: np.ndarray
    foot_perm: np.ndarray  # foot i of the mirrored state is foot foot_perm[i] of the original

    @classmethod
    def from_dict(cls, d):
        """The mirror of a gait file (``mirror`` of its meta_json, ``relabel`` in format 1 and 2;
        :meth:`as_dict`)."""
        return cls(np.asarray(d["q_perm"], int), np.asarray(d["q_sign"], float),
                   np.asarray(d["u_perm"], int), np.asarray(d["u_sign"], float),
                   np.asarray(d["foot_perm"], int))

    def q(self, q):
        """Mirror configurations or velocities (..., nq); CasADi columns too."""
        if isinstance(q, (ca.MX, ca.SX, ca.DM)):
            return ca.DM(self.q_sign) * q[self.q_perm.tolist()]
        return self.q_sign * np.asarray(q)[..., self.q_perm]

    def matrix(self, state=False):
        """The mirror as a signed permutation matrix P, ``P q = self.q(q)`` (nq x nq), or, with
        ``state``, of the state ``x = (q, dq)`` (2 nq x 2 nq)."""
        n = len(self.q_perm)
        p = np.zeros((n, n))
        p[np.arange(n), self.q_perm] = self.q_sign
        return np.kron(np.eye(2), p) if state else p

    def motors(self, mask):
        """A motor mask (12,) of the original as the mirrored robot's: motor ``u_perm[i]`` of
        the mirror is motor ``i``."""
        mask = np.asarray(mask, bool)
        out = np.zeros_like(mask)
        out[self.u_perm] = mask
        return out

    def x(self, x):
        """Mirror states (..., 2 nq)."""
        x = np.asarray(x)
        n = len(self.q_perm)
        return np.concatenate([self.q(x[..., :n]), self.q(x[..., n:])], axis=-1)

    def u(self, u):
        """Mirror torques (..., nu) (or any quantity per motor)."""
        return self.u_sign * np.asarray(u)[..., self.u_perm]

    def outputs(self, alpha):
        """Bezier coefficients (..., nu, M+1) of the mirrored outputs (a motor's row is the
        mirrored motor's, with its sign)."""
        alpha = np.asarray(alpha)
        return np.swapaxes(self.u(np.swapaxes(alpha, -1, -2)), -1, -2)

    def forces(self, lam):
        """Mirror stacked foot vectors (..., 3 F) in foot order (forces, positions minus y)."""
        lam = np.asarray(lam)
        nf = lam.shape[-1] // 3
        out = lam.reshape(lam.shape[:-1] + (nf, 3))[..., self.foot_perm, :] * np.array([1.0, -1.0, 1.0])
        return out.reshape(lam.shape)

    def stance(self, stance):
        """Per-foot flags (..., F) of the mirrored state."""
        return np.asarray(stance)[..., self.foot_perm]

    def as_dict(self):
        return {"q_perm": self.q_perm.tolist(), "q_sign": self.q_sign.tolist(),
                "u_perm": self.u_perm.tolist(), "u_sign": self.u_sign.tolist(),
                "foot_perm": self.foot_perm.tolist()}


def derive_mirror(robot) -> Mirror:
    import pinocchio as pin

    model = robot.model
    data = model.createData()
    q0 = pin.neutral(model)
    pin.forwardKinematics(model, data, q0)
    iq_to_joint = {model.joints[j].idx_q: j for j in range(2, model.njoints)}
    nq = model.nq
    perm = np.arange(nq)
    sign = np.ones(nq)
    sign[[1, 3, 5]] = -1.0  # y, yaw, roll
    legs = list(robot.legs)
    for leg in legs:
        other = MIRROR_LEG[leg]
        mine, theirs = robot.leg_joints[leg], robot.leg_joints[other]
        if len(mine) != len(theirs):
            raise RobotModelError(f"{robot.name}: legs {leg} and {other} have different joint counts")
        for a, b in zip(mine, theirs):
            ja, jb = iq_to_joint[a], iq_to_joint[b]
            kind_a, axis_a = _classify(model.joints[ja], model.names[ja])
            kind_b, axis_b = _classify(model.joints[jb], model.names[jb])
            wa = data.oMi[ja].rotation @ axis_a
            wb = data.oMi[jb].rotation @ axis_b
            if kind_a != kind_b:
                raise RobotModelError(f"{robot.name}: joints {model.names[ja]} and {model.names[jb]} "
                                      "are not mirror images (different types)")
            if np.allclose(wb, S @ wa, atol=1e-6):
                s = -1.0 if kind_a == "R" else 1.0
            elif np.allclose(wb, -S @ wa, atol=1e-6):
                s = 1.0 if kind_a == "R" else -1.0
            else:
                raise RobotModelError(f"{robot.name}: joint axes of {model.names[ja]} and "
                                      f"{model.names[jb]} are not mirror images")
            perm[a] = b
            sign[a] = s
    nu = nq - 6
    u_perm = perm[6:] - 6
    u_sign = sign[6:].copy()
    foot_perm = np.array([legs.index(MIRROR_LEG[leg]) for leg in legs])
    return Mirror(perm, sign, u_perm, u_sign, foot_perm) if nu else None

"""The feedback laws that run inside MuJoCo: the engine's own dynamics as seen by a controller
(:class:`MujocoDynamics`), the input-output linearization (on MuJoCo's quantities, solved by
:meth:`quadhzd.model.contact.ContactModel.io_qp` or ``io_least_squares``)
and the virtual-constraint controller (:class:`VCController`)."""

from __future__ import annotations

import numpy as np

from ..errors import QuadhzdError
from ..hybrid import mirror_feet
from ..model.contact import ContactModel
from ..sim.control import CONTACT_MAX_FRAC, CONTACT_MIN_FRAC, LIFT_FORCE_FRAC  # noqa: F401
from ..sim.runs import OUTPUT_LAWS
from .scene import MjcfLayout, _mujoco, euler_rate_matrix, euler_rate_matrix_dot


class MujocoDynamics:
    """MuJoCo's own model quantities of the current ``data`` in our coordinates.

    ``qvel = T(q) dq`` with ``T`` = I (world linear velocity), E(pitch, roll) (body angular
    velocity), I (joints), placed by :class:`MjcfLayout`.  With ``qacc = T ddq + Tdot dq`` and
    MuJoCo's ``M qacc + qfrc_bias = tau``, premultiplying by ``T^T`` (power-consistent forces):

    * ``D = T^T M T`` (``mj_fullM``), ``h = T^T (qfrc_bias + M Tdot dq)``,
    * foot Jacobian ``J = J_mj T`` (``mj_jacSite`` at the foot sites = the foot frames),
    * foot drift ``Jdot dq = J_mj Tdot dq + Jdot_mj qvel`` (``mj_jacDot``),
    * the joint torques map identically (``T``'s joint block is I).

    :meth:`update` needs ``mj_forward`` (or mj_step) to have run at the current state.
    """

    def __init__(self, model, robot, lay=None):
        self.mujoco = _mujoco()
        self.model, self.lay = model, lay or MjcfLayout.of(model, robot)
        self.nq = robot.nq
        self.site = {leg: self.mujoco.mj_name2id(model, self.mujoco.mjtObj.mjOBJ_SITE,
                                                 f"{leg}_foot_site") for leg in robot.legs}
        self.geom = {leg: self.mujoco.mj_name2id(model, self.mujoco.mjtObj.mjOBJ_GEOM,
                                                 f"{leg}_foot_contact") for leg in robot.legs}
        self.radius = {leg: float(model.geom_size[g][0]) for leg, g in self.geom.items()}
        self._m = np.zeros((model.nv, model.nv))
        self._jp, self._jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))

    def T(self, q):
        lay, t = self.lay, np.zeros((self.model.nv, self.nq))
        b = lay.free_dof
        t[b:b + 3, 0:3] = np.eye(3)
        t[b + 3:b + 6, 3:6] = euler_rate_matrix(q[4], q[5])
        t[lay.joint_dof, 6 + np.arange(len(lay.joint_dof))] = 1.0
        return t

    def Tdot_dq(self, q, dq):
        out, b = np.zeros(self.model.nv), self.lay.free_dof
        out[b + 3:b + 6] = euler_rate_matrix_dot(q[4], q[5], dq[4], dq[5]) @ dq[3:6]
        return out

    def state(self, data, yaw_ref=None):
        return self.lay.from_mujoco(data.qpos, data.qvel, yaw_ref)

    def mass_bias(self, data, q, dq):
        """(D, h) in our coordinates."""
        self.mujoco.mj_fullM(self.model, data, self._m)
        t = self.T(q)
        return t.T @ self._m @ t, t.T @ (data.qfrc_bias + self._m @ self.Tdot_dq(q, dq))

    def feet(self, data, q, dq, legs, contact=False):
        """(J (3k x nq), Jdot dq (3k,)) of the feet ``legs`` in our coordinates.

        ``contact=False``: the foot sites (the model's point feet, = Pinocchio's foot frames).
        ``contact=True``: MuJoCo's own contact constraint of a foot sphere (condim 3): the
        material point of the shank at the sphere's bottom, ``J_c = mj_jac(site - r z)``, and
        MuJoCo's constraint acceleration ``J_c qacc`` (its solver has no ``Jdot qvel`` term),
        i.e. drift ``J_c Tdot dq``.  The sphere can *roll* (its centre moves by ``omega x r``
        while the contact point sticks); the point-foot model pins the centre.
        """
        t, tdd = self.T(q), self.Tdot_dq(q, dq)
        js, drift = [], []
        if contact:
            for leg in legs:
                sid = self.site[leg]
                point = data.site_xpos[sid] - np.array([0.0, 0.0, self.radius[leg]])
                self.mujoco.mj_jac(self.model, data, self._jp, None, point,
                                   self.model.site_bodyid[sid])
                js.append(self._jp @ t)
                drift.append(self._jp @ tdd)
            if not js:
                return np.zeros((0, self.nq)), np.zeros(0)
            return np.vstack(js), np.concatenate(drift)
        for leg in legs:
            sid = self.site[leg]
            self.mujoco.mj_jacSite(self.model, data, self._jp, None, sid)
            jp = self._jp.copy()
            self.mujoco.mj_jacDot(self.model, data, self._jp, None, data.site_xpos[sid],
                                  self.model.site_bodyid[sid])
            js.append(jp @ t)
            drift.append(jp @ tdd + self._jp @ data.qvel)
        if not js:
            return np.zeros((0, self.nq)), np.zeros(0)
        return np.vstack(js), np.concatenate(drift)

    def foot_forces(self, data):
        """{leg: normal force [N]} from MuJoCo's active contacts of the foot spheres."""
        out = {leg: 0.0 for leg in self.geom}
        by_geom = {g: leg for leg, g in self.geom.items()}
        f6 = np.zeros(6)
        for i in range(data.ncon):
            c = data.contact[i]
            leg = by_geom.get(int(c.geom1), by_geom.get(int(c.geom2)))
            if leg is None or c.efc_address < 0:
                continue
            self.mujoco.mj_contactForce(self.model, data, i, f6)
            out[leg] += float(f6[0])
        return out


# ============================================================================ vc / io control
# io: "qp" the law as a contact-constrained QP on MuJoCo's M, bias and foot Jacobians
# (ContactModel.io_qp); "rigid" the same equations solved exactly, no contact constraints
# (ContactModel.io_least_squares);
# "engine" on MuJoCo's own torque response, contact solver included (VCController._engine_io)
IO_LINEARIZATIONS = ("qp", "rigid", "engine")


ENGINE_PROBE = 1.0  # N m: the unit torque of the engine probes (the response is affine in u)
IO_CONTACT_MODEL = False  # io: MuJoCo's rolling sphere contact (True) or the pinned point foot


# contact switching (CONTACT_MIN_FRAC, CONTACT_MAX_FRAC, LIFT_FORCE_FRAC: the rule of
# quadhzd.sim.control, shared with the laws' Poincare maps): a touchdown edge switches when the
# striking foot's force exceeds STRIKE_FORCE
STRIKE_FORCE = 1.0  # N: a striking foot touches when its contact force exceeds this


class VCController:
    """``vc`` (PD on the outputs) and ``io`` (IO linearization) in physical coordinates.

    Odd half cycles use the relabeled outputs: with ``P`` the mirror matrix (``q_rel = P q``),
    ``y = H_v (P q - q*)``, stance feet and motor mask mirrored, torques mapped back by the
    mirror (an involution).  Body attitude and rates come from the simulated free joint (an
    IMU), the joints from the encoders.

    * ``vc+ff``: ``vc`` plus the designed torques ``u*(s)`` of the domain (mirrored in odd
      halves; :class:`quadhzd.sim.runs.FeedForward`, the model's own definition).
    * ``vc``: ``u = mirror(-Kp y - Kd dy)`` on all 12 rows, the one gain rule of
      :func:`default_gains`; the joint part of the PD runs inside the actuators (implicit
      damping, as ``pd``), the rest (desired signal, attitude terms of ``H``) is held between
      control steps.
    * ``io``: per control step, from MuJoCo's ``M``, ``qfrc_bias``, stance-foot ``J``,
      ``Jdot dq`` (:class:`MujocoDynamics`) of the controller's model at the *measured* state,
      the equations of :class:`quadhzd.sim.control.IOController` in ``(ddq, lam, u_active)``:
      ``D ddq + h = J^T lam + B u``, ``J ddq + Jdot dq = 0`` (the planned stance feet),
      ``H_a ddq = ddb - 2 eps dy - eps^2 y``, filled into the package's contact model
      (:class:`quadhzd.model.contact.ContactModel`, ``set``).  ``linearization="qp"`` (default,
      :meth:`~quadhzd.model.contact.ContactModel.io_qp`)
      solves them as a QP under the contact constraints the ground imposes (Coulomb cones at
      the gait's design friction, no pulling) and the effort limit; ``"rigid"`` solves them
      exactly (:meth:`~quadhzd.model.contact.ContactModel.io_least_squares`) and clips the torque;
      ``"engine"`` replaces the model by MuJoCo's own torque response (:meth:`_engine_io`).
      Inactive motors 0; the torque is held between control steps.
    """

    def __init__(self, kind, outputs, robot, dyn, lim, kp, kd, epsilon=None, linearization="qp"):
        if linearization not in IO_LINEARIZATIONS:
            raise QuadhzdError(f"io linearization must be one of {', '.join(IO_LINEARIZATIONS)}, "
                               f"got {linearization!r}")
        self.linearization, self._scratch, self._model_data = linearization, None, None
        self._contacts = {}
        self.kind, self.out, self.robot, self.dyn = kind, outputs, robot, dyn
        self.lim, self.kp, self.kd = lim, kp, kd
        self.eps = float(epsilon or outputs.epsilon)
        self.contact_model = IO_CONTACT_MODEL
        self.mirror = robot.mirror
        self.P = self.mirror.matrix()

    def _engine_io(self, data, q, dq, ha, mask, acc):
        """The IO law on MuJoCo's own response to the torques: ``qacc(u) = a0 + G u`` measured
        by ``mj_forward`` on a scratch copy of ``data`` (u = 0, then a unit torque on each
        active motor), so the soft contacts' reaction to the torque is part of the model; then
        ``H_a T^-1 (a0 + G u - Tdot dq) = acc`` for the active torques (least squares).  With
        MuJoCo's contact solver linear in u at the current state, the realized output
        acceleration is the demanded one."""
        mujoco, m = self.dyn.mujoco, self.dyn.model
        if self._scratch is None:
            self._scratch = mujoco.MjData(m)
        sd = self._scratch
        idx = np.flatnonzero(mask)
        mujoco.mj_copyData(sd, m, data)
        sd.ctrl[:] = 0.0
        mujoco.mj_forward(m, sd)
        a0 = sd.qacc.copy()
        G = np.zeros((m.nv, idx.size))
        for c, i in enumerate(idx):
            mujoco.mj_copyData(sd, m, data)
            sd.ctrl[:] = 0.0
            sd.ctrl[i] = ENGINE_PROBE
            mujoco.mj_forward(m, sd)
            G[:, c] = (sd.qacc - a0) / ENGINE_PROBE
        hti = ha @ np.linalg.inv(self.dyn.T(q))
        ua = np.linalg.lstsq(hti @ G, acc - hti @ (a0 - self.dyn.Tdot_dq(q, dq)), rcond=1e-9)[0]
        u = np.zeros(self.robot.nu)
        u[idx] = ua
        return u

    def _contact(self, stance, mask):
        """The contact model (and its data) of physical stance feet and motor mask, cached."""
        key = (tuple(stance), np.asarray(mask, bool).tobytes())
        if key not in self._contacts:
            model = ContactModel(self.robot, stance, mask)
            self._contacts[key] = (model, model.create_data())
        return self._contacts[key]

    def _measured(self, q, dq):
        """The controller model's data (``dyn.model``: the nominal robot, whatever the
        simulated one carries) at the measured state ``(q, dq)``, after ``mj_forward``."""
        mujoco, m = self.dyn.mujoco, self.dyn.model
        if self._model_data is None:
            self._model_data = mujoco.MjData(m)
        md = self._model_data
        md.qpos[:], md.qvel[:] = self.dyn.lay.to_mujoco(q, dq)
        mujoco.mj_forward(m, md)
        return md

    def domain(self, v, half):
        """Physical (stance feet, motor mask) of domain v in half ``half``."""
        stance, mask = self.out.stance[v], self.out.masks[v]
        if half:
            return mirror_feet(stance), self.mirror.motors(mask)
        return stance, mask

    def outputs(self, v, s, half, q, dq):
        """(H_phys (12 x nq), y, dy, ddb) of domain v at local time s."""
        h = self.out.H[v] @ self.P if half else self.out.H[v]
        b, bd, bdd = self.out.desired(v, s)
        return h, h @ q - b, h @ dq - bd, bdd

    def torque(self, data, v, s, half, q, dq):
        """(u, y) in robot joint order: ``u`` the commanded torque (for ``vc`` the part that
        the actuators' built-in joint PD does not supply: ``u_vc + kp q_j + kd dq_j``)."""
        h, y, yd, bdd = self.outputs(v, s, half, q, dq)
        if self.kind in OUTPUT_LAWS:
            u_rel = -self.kp * y - self.kd * yd
            if self.kind == "vc+ff":
                u_rel = u_rel + self.out.feedforward(v, s)
            u = self.mirror.u(u_rel) if half else u_rel
            return u + self.kp * q[6:] + self.kd * dq[6:], y
        stance, mask = self.domain(v, half)
        mask_rel = self.out.masks[v]
        ha = h[mask_rel]
        if self.linearization == "engine":
            acc = bdd[mask_rel] - 2 * self.eps * yd[mask_rel] - self.eps**2 * y[mask_rel]
            u = self._engine_io(data, q, dq, ha, mask, acc)
            return np.clip(u, -self.lim, self.lim), y
        md = self._measured(q, dq)
        model, cdata = self._contact(stance, mask)
        # MuJoCo's quantities of the controller's model at the measured state, solved by the
        # package's one contact model
        d, bias = self.dyn.mass_bias(md, q, dq)
        j, drift = self.dyn.feet(md, q, dq, stance, contact=self.contact_model)
        model.set(cdata, d, bias, j, drift)
        acc = bdd[mask_rel] - 2 * self.eps * yd[mask_rel] - self.eps**2 * y[mask_rel]
        if self.linearization == "qp":
            _, _, ua = model.io_qp(cdata, ha, acc, self.out.mu, self.lim[mask])
        else:
            _, _, ua = model.io_least_squares(cdata, ha, acc)
        u = np.zeros(self.robot.nu)
        u[mask] = ua
        return np.clip(u, -self.lim, self.lim), y

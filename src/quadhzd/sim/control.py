"""Time-based virtual constraints and the controllers of the paper (eq. 3, 5, 9).

Outputs per domain v: ``y = H0_v q - b_v(s)`` with ``s`` the time since the domain began, the
desired ``b_v(s) = B_v(tau)``, ``tau = s / T_v`` a Bezier polynomial with coefficients alpha_v
(the paper's time-based virtual constraints), or any other desired signal (the stability layer
uses ``b_v(s) = H0_v(xi) q*(s)`` along an orbit).  By default H0_v selects the joints whose motors
act in domain v, so the decoupling matrix is square.

* :class:`IOController` — input-output linearization: u is chosen so that
  ``ydd = -2 eps yd - eps^2 y`` (plus, optionally, ``Gamma_v (x - x*(s))``, a state feedback
  that vanishes on an orbit ``x*``).  With the constrained dynamics this is one linear system in
  (qdd, lam, u_active), solved exactly (least squares if a domain has more outputs than free
  degrees of freedom, e.g. four feet down).
* :class:`PDController` — ``u = -Kp (q_a - B) - Kd (dq_a - dB)`` (eq. 9), for hardware-like runs.
* :class:`OutputPD` — the PD laws that run in MuJoCo (``vc`` on the file's outputs, ``pd`` on
  the joints): ``u = clip(-Kp y - Kd dy)`` on every motor, with the saturation pattern the
  stability layer needs for the law's Jacobian.
* :class:`ZeroTorque` — u = 0 (passive tests).

Every controller offers ``closed_loop(v, s, q, dq) -> (qdd, lam, u)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.bezier import bezier_time
from ..model.contact import ContactModel


@dataclass
class BezierOutputs:
    """Desired actuated-joint trajectories: alpha (V, 12, M+1) and durations (V,)."""

    alpha: np.ndarray
    durations: np.ndarray

    def __post_init__(self):
        self.alpha = np.asarray(self.alpha, dtype=float)
        self.durations = np.asarray(self.durations, dtype=float)
        if self.alpha.ndim != 3:
            raise ValueError(f"alpha: expected shape (domains, motors, degree+1), got {self.alpha.shape}")
        if self.durations.shape != (self.alpha.shape[0],):
            raise ValueError(f"durations: expected {self.alpha.shape[0]} values (one per domain), "
                             f"got shape {self.durations.shape}")
        if np.any(self.durations <= 0):
            raise ValueError("durations: every domain duration must be > 0")

    def desired(self, v, s):
        """(b, db/ds, d2b/ds2) of all 12 joints in domain v at local time s."""
        return bezier_time(self.alpha[v], s, self.durations[v])


class _Base:
    def __init__(self, robot, cycle, outputs=None):
        self.robot, self.cycle = robot, cycle
        self.outputs = outputs
        self.masks = [d.motor_mask() for d in cycle.domains]
        # one contact model and data per domain (quadhzd.model.contact); the data is refilled per call
        self.contact = [ContactModel.of(robot, d) for d in cycle.domains]
        self._contact_data = [m.create_data() for m in self.contact]
        if outputs is not None and len(outputs.durations) != len(cycle.domains):
            raise ValueError(f"outputs: {len(outputs.durations)} domains of Bezier coefficients for a "
                             f"cycle of {len(cycle.domains)} domains")
        if outputs is not None and outputs.alpha.shape[1] != robot.nu:
            raise ValueError(f"outputs: Bezier coefficients of {outputs.alpha.shape[1]} outputs for a "
                             f"robot of {robot.nu} motors")

    @property
    def durations(self):
        return None if self.outputs is None else self.outputs.durations

    def _calc(self, v, q, dq):
        model = self.contact[v]
        return model, model.calc(self._contact_data[v], q, dq)

    def _forward(self, v, q, dq, u):
        """(qdd, lam) of the constrained dynamics of domain v under the torque u."""
        model, data = self._calc(v, q, dq)
        return model.forward(data, u)


class ZeroTorque(_Base):
    def __init__(self, robot, cycle, durations=None):
        super().__init__(robot, cycle)
        self._durations = None if durations is None else np.asarray(durations, float)

    @property
    def durations(self):
        return self._durations

    def closed_loop(self, v, s, q, dq):
        u = np.zeros(self.robot.nu)
        qdd, lam = self._forward(v, q, dq, u)
        return qdd, lam, u


class PDController(_Base):
    """u_a = -Kp (q_a - B(tau)) - Kd (dq_a - dB/dt) on the motors of the domain (eq. 9)."""

    def __init__(self, robot, cycle, outputs, kp, kd, u_ff=None, clip=True):
        super().__init__(robot, cycle, outputs)
        self.kp = np.broadcast_to(np.asarray(kp, float), (robot.nu,)).copy()
        self.kd = np.broadcast_to(np.asarray(kd, float), (robot.nu,)).copy()
        self.u_ff = u_ff  # optional callable (v, s) -> (nu,) feed-forward torque
        self.clip = clip

    def torque(self, v, s, q, dq):
        b, bd, _ = self.outputs.desired(v, s)
        qa, dqa = q[self.robot.actuated], dq[self.robot.actuated]
        u = -self.kp * (qa - b) - self.kd * (dqa - bd)
        if self.u_ff is not None:
            u = u + self.u_ff(v, s)
        u = u * self.masks[v]
        if self.clip:
            u = np.clip(u, -self.robot.effort_limit, self.robot.effort_limit)
        return u

    def closed_loop(self, v, s, q, dq):
        u = self.torque(v, s, q, dq)
        qdd, lam = self._forward(v, q, dq, u)
        return qdd, lam, u


class OutputPD(_Base):
    """``u = clip(-Kp (H_v q - b_v(s)) - Kd (H_v dq - db_v(s)), -lim, lim)`` on all 12 motors.

    The deployed PD laws of :mod:`quadhzd.playback` in the cycle's (relabeled) coordinates:
    ``vc`` (:class:`quadhzd.playback.laws.VCController`, PD on the file's outputs, ``H_v`` the
    file's output matrix with the rows of the motors that are off selecting their joints) and
    ``pd`` (eq. 9 on every joint, ``H_v`` the joint selection, ``b_v`` the Bezier desired).
    Unlike :class:`PDController` (the simulator's eq. 9, torque on the domain's active motors
    only) every motor acts, as in MuJoCo, so the contact model of each domain has all motors on
    (``B_v = B``).  ``desired(v, s) -> (b, db)`` (12 rows each); ``H`` (V, 12, nq).

    ``u_ff(v, s) -> (nu,)`` (optional) adds a feed-forward torque inside the clip (``vc+ff``:
    the designed torques, so that the designed orbit, where ``y = dy = 0``, is a solution of
    the closed loop whatever the gains).

    :meth:`law` returns the torque and the rows where the clip is not active; there ``du/dx =
    -[Kp H_v, Kd H_v]`` (:meth:`torque_jacobian`), elsewhere 0.
    """

    def __init__(self, robot, cycle, outputs, H, desired, kp, kd, lim=None, label="vc",
                 u_ff=None):
        super().__init__(robot, cycle, outputs)
        n, nu = robot.nq, robot.nu
        self.H = np.asarray(H, float)
        if self.H.shape != (len(cycle.domains), nu, n):
            raise ValueError(f"H: expected shape ({len(cycle.domains)}, {nu}, {n}), got "
                             f"{self.H.shape}")
        self.kp = np.broadcast_to(np.asarray(kp, float), (nu,)).copy()
        self.kd = np.broadcast_to(np.asarray(kd, float), (nu,)).copy()
        lim = robot.effort_limit if lim is None else lim
        self.lim = np.broadcast_to(np.asarray(lim, float), (nu,)).copy()
        self._desired = desired
        self.u_ff = u_ff
        self.label = label
        self.contact = [ContactModel(robot, d.stance) for d in cycle.domains]  # every motor on
        self._contact_data = [m.create_data() for m in self.contact]

    def law(self, v, s, q, dq):
        """(u, free): the torque and the motors whose clip is not active."""
        b, bd = self._desired(v, s)
        h = self.H[v]
        raw = -self.kp * (h @ q - b) - self.kd * (h @ dq - bd)
        if self.u_ff is not None:
            raw = raw + self.u_ff(v, s)
        u = np.clip(raw, -self.lim, self.lim)
        return u, np.abs(raw) < self.lim

    def torque(self, v, s, q, dq):
        return self.law(v, s, q, dq)[0]

    def torque_jacobian(self, v, free):
        """``du/d(q, dq)`` (nu x 2 nq) with the clip pattern ``free`` of :meth:`law`."""
        h = self.H[v]
        out = -np.hstack([self.kp[:, None] * h, self.kd[:, None] * h])
        out[~free] = 0.0
        return out

    def closed_loop(self, v, s, q, dq):
        u = self.torque(v, s, q, dq)
        qdd, lam = self._forward(v, q, dq, u)
        return qdd, lam, u


class IOController(_Base):
    """Input-output linearizing controller (eq. 4) so that ydd = -2 eps yd - eps^2 y.

    ``H0`` is an optional list of output matrices per domain (m_v x nq, m_v = active motors);
    ``desired`` an optional callable (v, s) -> (b, db, ddb) of length m_v replacing the Bezier
    outputs (used by the stability layer).

    ``gamma`` (optional, with ``x_star``): a list of per-domain matrices (m_v x 2 nq) and a
    callable ``x_star(v, s) -> (2 nq,)``; the output dynamics become
    ``ydd = -2 eps yd - eps^2 y + gamma[v] (x - x_star(v, s))``.  On the orbit (``x = x*``,
    ``y = 0``) the extra term is 0, so the orbit is still a solution.
    """

    def __init__(self, robot, cycle, outputs, epsilon, H0=None, desired=None, gamma=None,
                 x_star=None):
        super().__init__(robot, cycle, outputs)
        self.epsilon = float(epsilon)
        if self.epsilon <= 0:
            raise ValueError(f"epsilon: must be > 0, got {epsilon}")
        n = robot.nq
        self.H0 = []
        for v, mask in enumerate(self.masks):
            default = np.eye(n)[robot.actuated[mask]]
            h0 = default if H0 is None else np.asarray(H0[v], dtype=float)
            if h0.shape != default.shape:
                raise ValueError(f"H0[{v}]: expected shape {default.shape} (active motors x nq), "
                                 f"got {h0.shape}")
            self.H0.append(h0)
        self._desired = desired
        if (gamma is None) != (x_star is None):
            raise ValueError("gamma and x_star: give both (the feedback acts on x - x_star(v, s)) "
                             "or neither")
        self.gamma, self.x_star = None, x_star
        if gamma is not None:
            if len(gamma) != len(self.masks):
                raise ValueError(f"gamma: expected {len(self.masks)} matrices (one per domain), "
                                 f"got {len(gamma)}")
            self.gamma = []
            for v, h0 in enumerate(self.H0):
                gm = np.asarray(gamma[v], dtype=float)
                if gm.shape != (h0.shape[0], 2 * n):
                    raise ValueError(f"gamma[{v}]: expected shape ({h0.shape[0]}, {2 * n}) "
                                     f"(active motors x 2 nq), got {gm.shape}")
                self.gamma.append(gm)

    def desired(self, v, s):
        if self._desired is not None:
            return self._desired(v, s)
        b, bd, bdd = self.outputs.desired(v, s)
        m = self.masks[v]
        return b[m], bd[m], bdd[m]

    def outputs_at(self, v, s, q, dq):
        """(y, dy) of domain v."""
        b, bd, _ = self.desired(v, s)
        return self.H0[v] @ q - b, self.H0[v] @ dq - bd

    def closed_loop(self, v, s, q, dq):
        model, data = self._calc(v, q, dq)
        h0 = self.H0[v]
        b, bd, bdd = self.desired(v, s)
        y, yd = h0 @ q - b, h0 @ dq - bd
        eps = self.epsilon
        acc = bdd - 2 * eps * yd - eps**2 * y  # H0 qdd
        if self.gamma is not None:
            acc = acc + self.gamma[v] @ (np.concatenate([q, dq]) - self.x_star(v, s))
        qdd, lam, ua = model.io(data, h0, acc)  # exact; least squares if singular
        u = np.zeros(self.robot.nu)
        u[self.masks[v]] = ua
        return qdd, lam, u


# --------------------------------------------------------------------------- switching of vc, io
# The output-feedback laws in MuJoCo switch on contact (quadhzd.playback.run), and their Poincare
# maps (quadhzd.stability.poincare.LawPoincare) follow the same rule: a touchdown edge when the
# striking foot touches, not before CONTACT_MIN_FRAC T_v and at CONTACT_MAX_FRAC T_v at the
# latest (a timeout); a pure lift-off edge when the lifting foot's force falls below
# LIFT_FORCE_FRAC of the weight, and on time (T_v) at the latest: a loaded foot the law stops
# pinning is lifted by its swing outputs, while waiting for it (to 1.5 T_v) ran the 35 ms
# three-foot phases of the trot 50 % long and tipped it over at 3.9 s.
CONTACT_MIN_FRAC = 0.5
CONTACT_MAX_FRAC = 1.5
LIFT_FORCE_FRAC = 0.02


# --------------------------------------------------------------------------- the PD gain rule
G = 9.81  # m/s^2
GAIN_DEFLECTION = 0.05  # rad, delta in Kp = m g h / (2 delta): see quadhzd.playback's docstring


def default_gains(robot):
    """(Kp, Kd) used for every gait: Kp = m g h / (2 delta), Kd = 2 sqrt(Kp I_hp).

    ``delta = GAIN_DEFLECTION`` rad, ``h`` the standing height and ``I_hp`` the mean
    hip-pitch diagonal entry of the mass matrix at the standing pose (swing-leg inertia).
    """
    kp = robot.mass * G * robot.standing_height / (2.0 * GAIN_DEFLECTION)
    diag = np.diag(robot.mass_matrix(robot.q_nominal))
    hp = np.asarray(robot.joint_groups["hip_pitch"]) + 6
    inertia = float(np.mean(diag[hp]))
    return float(kp), float(2.0 * np.sqrt(kp * inertia))

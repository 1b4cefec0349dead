"""Play a designed gait back in MuJoCo under the paper's time-based PD law (Section IV, eq. 10).

::

    res = playback(Gait.load("trot.npz"), load_robot("vision60"), seconds=20.0,
                   log_csv="run.csv", plot_png="run.png")
    print(res.summary())

The simulated robot (:func:`build_mjcf`) comes from the same URDF as the Pinocchio model: a
free joint on the root body, one torque motor per actuated joint (limited to
``robot.effort_limit``), one contact sphere per foot and a ground plane of friction ``mu``;
all other geometry is stripped.  The plane sits at ``z = -foot_radius``, so a foot *frame* at
``z = 0`` (the point-foot model) is a sphere resting on the ground: no height offset.

Coordinates (:class:`MjcfLayout`, exact both ways): our ``q = (x, y, z, yaw, pitch, roll,
joints)``, ``R = Rz(yaw) Ry(pitch) Rx(roll)``, ``dq = d/dt q``; MuJoCo's free joint has
``qpos = (position, quaternion w x y z)``, ``qvel = (world linear velocity, body angular
velocity)`` and ``omega_body = E(pitch, roll) (yaw', pitch', roll')`` (:func:`euler_rate_matrix`).

Control: ``u = clip(-Kp (q_a - B(t)) - Kd (dq_a - dB(t)) [+ u_ff(t)])``, switched by *time*:
domain ``v`` of half cycle ``h`` is active on ``[h T + s_v, h T + s_v + T_v)`` (``T_v`` the
domain durations, ``s_v`` their partial sums, ``T`` the half period) with phase
``tau = (t - h T - s_v) / T_v``; odd halves use the relabeled (mirrored) outputs of the
designed half, and the cycle repeats with period ``2 T``.  MuJoCo decides the contacts.  The
PD runs inside MuJoCo's actuators with the ``implicitfast`` integrator (damping implicit; an
explicit PD at 0.5 ms chatters on straight swing legs, see :func:`build_mjcf`).

Choices, one for every gait and robot (never tuned per gait):

* **Desired trajectory**: the Bezier outputs ``alpha`` when they reproduce the gait's joint
  rows to within ``BEZIER_TOL`` rad in every domain (``desired="auto"``), else a cubic
  Hermite interpolation of the ``q``/``dq`` rows (exact at the nodes).
* **Gains** (:func:`default_gains`): ``Kp = m g h / (2 delta)``, ``delta = 0.05`` rad (half
  the weight at the standing height ``h`` deflects a joint by 0.05 rad under PD alone;
  Vision 60: 1032 N m/rad) and ``Kd = 2 sqrt(Kp I_hp)`` (critically damped swing leg,
  ``I_hp`` the hip-pitch diagonal of the mass matrix at the standing pose; Vision 60:
  11.9 N m s/rad),
  on all 12 joints in every domain (the domains' "actuated" flags resolve the IO
  controller's redundancy; the robot's PD drives every motor).  With ``delta = 0.1`` rad the
  amble's two-foot diagonal phase lost about 1.2 deg of pitch per half cycle to the stance
  knees' sag (no feed-forward: torque only through tracking error), nose up, until the front
  feet stopped reaching the ground and it fell at 3.7 s; it survives 20 s for
  ``delta <= 0.09`` rad, and 0.05 keeps a margin (walk and trot survive either way).
* **Feed-forward**: off by default: eq. 10 as run on the robot, so that the torques compare
  with the paper's 7.73 / 9.46 / 16.17 N m.  ``feedforward=True`` adds the designed ``u(t)``
  (it removes the PD's static error: standing RMS joint error 0.0066 -> 0.0002 rad).
* **Fall**: body height below ``FALL_HEIGHT`` x standing height, or |roll| or |pitch| above
  ``FALL_TILT``.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

from .bezier import basis_matrix
from .errors import QuadhzdError, RobotModelError
from .fileio import atomic_write
from .control import G, GAIN_DEFLECTION, default_gains  # noqa: F401  (the one PD gain rule)
from .relabel import Mirror

PAPER_MEAN_TORQUE = {"hip_roll": 7.73, "hip_pitch": 9.46, "knee": 16.17}  # N m, amble, Sec. IV
GROUPS = ("hip_roll", "hip_pitch", "knee")
BEZIER_TOL = 0.02  # rad: max |B_v(tau_k) - q_a,k| over the rows for "auto" to use the Bezier
FALL_HEIGHT = 0.4  # fraction of the standing height
FALL_TILT = np.deg2rad(60.0)
DEFAULT_FOOT_RADIUS = 0.02
CONTACT_SOLREF = (0.002, 1.0)  # contact time constant [s], damping ratio (see build_mjcf)
CONTACT_SOLIMP = (0.99, 0.999, 0.001)  # contact impedance d0, d_width, width [m] (see build_mjcf)


def _mujoco():
    try:
        import mujoco
    except ImportError:
        raise QuadhzdError("MuJoCo playback needs the 'mujoco' package: "
                           "pip install quadhzd[mujoco]") from None
    return mujoco


# ============================================================================ MJCF model
def _foot_link_names(robot):
    return {leg: robot.model.frames[robot.foot_frames[leg]].name for leg in robot.legs}


def _strip_urdf(robot):
    """URDF text without visuals/collisions, with MuJoCo compiler options; foot sphere radius."""
    root = ET.fromstring(robot.urdf_path.read_text())
    feet = set(_foot_link_names(robot).values())
    radius = None
    for link in root.iter("link"):
        if link.get("name") in feet:
            for sph in link.findall("collision/geometry/sphere"):
                radius = float(sph.get("radius"))
        for tag in ("visual", "collision"):
            for e in link.findall(tag):
                link.remove(e)
    for m in root.findall("mujoco"):
        root.remove(m)
    mj = ET.SubElement(root, "mujoco")
    ET.SubElement(mj, "compiler", {"discardvisual": "true", "fusestatic": "false",
                                   "inertiafromgeom": "false", "balanceinertia": "true"})
    return ET.tostring(root, encoding="unicode"), radius


def build_spec(robot, mu=0.6, timestep=0.0005, foot_radius=None, solref=CONTACT_SOLREF,
               pd_gains=None, scenario=None, start=None, solimp=CONTACT_SOLIMP):
    """The :class:`mujoco.MjSpec` of :func:`build_mjcf` (before compilation); a
    :class:`quadhzd.robustness.Scenario` edits it last (terrain, friction, masses; ``start``
    the initial ``q``, which places a ground step)."""
    mujoco = _mujoco()
    text, urdf_radius = _strip_urdf(robot)
    radius = float(foot_radius or urdf_radius or DEFAULT_FOOT_RADIUS)
    try:
        spec = mujoco.MjSpec.from_string(text)
    except Exception as exc:
        raise RobotModelError(f"{robot.urdf_path}: MuJoCo cannot read this URDF "
                              f"({str(exc).strip().splitlines()[0]})") from None
    roots = list(spec.worldbody.bodies)  # direct children of the world
    if len(roots) != 1:
        raise RobotModelError(f"{robot.urdf_path}: expected one root link, MuJoCo found {len(roots)}")
    roots[0].add_freejoint(name="root")
    spec.option.timestep = float(timestep)
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.integrator = (mujoco.mjtIntegrator.mjINT_EULER if pd_gains is None
                              else mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
    friction = [float(mu), 0.005, 0.0001]
    spec.worldbody.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1],
                            pos=[0, 0, -radius], friction=friction, contype=0, conaffinity=1,
                            condim=3, solref=list(solref), solimp=list(solimp) + [0.5, 2.0])
    for leg, link in _foot_link_names(robot).items():
        body = spec.body(link)
        if body is None:
            raise RobotModelError(f"{robot.urdf_path}: foot link '{link}' is not a MuJoCo body")
        body.add_geom(name=f"{leg}_foot_contact", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                      size=[radius, 0, 0], friction=friction, contype=1, conaffinity=0,
                      condim=3, mass=0.0, solref=list(solref),
                      solimp=list(solimp) + [0.5, 2.0])
        body.add_site(name=f"{leg}_foot_site")
    for j, name in enumerate(robot.actuated_names):
        lim = float(robot.effort_limit[j])
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                                gear=[1, 0, 0, 0, 0, 0], forcelimited=True,
                                forcerange=[-lim, lim])
        if pd_gains is None:  # torque motor: ctrl = u
            act.ctrllimited, act.ctrlrange = True, [-lim, lim]
        else:  # force = ctrl - kp q - kd dq with ctrl = kp q_d + kd dq_d + u_ff
            kp, kd = pd_gains
            act.ctrllimited = False
            act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
            act.biasprm = [0.0, -float(kp), -float(kd)] + [0.0] * 7
    if scenario is not None:
        scenario.edit_spec(spec, robot, start)
    return spec


def build_mjcf(robot, mu=0.6, timestep=0.0005, foot_radius=None, solref=CONTACT_SOLREF,
               pd_gains=None, scenario=None, start=None, solimp=CONTACT_SOLIMP):
    """A compiled :class:`mujoco.MjModel` of ``robot`` (see the module docstring).

    ``mu`` is the ground friction (foot and plane geoms both carry it), ``timestep`` the
    physics step [s] and ``foot_radius`` the contact-sphere radius (default: the URDF's foot
    collision sphere, else 0.02 m).  Contacts: ``condim 3`` (point contact with friction, no
    torsional/rolling friction), elliptic (Coulomb) friction cone, ``solref`` time constant
    2 ms, damping ratio 1 (``CONTACT_SOLREF``; MuJoCo's default 20 ms lets a standing
    Vision 60 sink 3 cm into the ground, 2 ms = 4 steps of 0.5 ms keeps it under 1 mm) and
    ``solimp (0.99, 0.999, 0.001)`` (``CONTACT_SOLIMP``; MuJoCo's default ``(0.9, 0.95,
    0.001)`` lets a loaded contact accelerate by ``R f`` with ``R = (1-d)/d diag(J M^-1 J^T)``,
    about 10 % of what the force resists: a stance foot creeps and, with Vision 60's passive
    stance joints, its leg folds; d = 0.99 makes that 1 %.  A standing Vision 60 then sinks
    0.06 mm, :func:`static_sink`).  Actuator ``i`` drives
    ``robot.actuated_names[i]``: a torque motor (``ctrl = u``, semi-implicit Euler), or with
    ``pd_gains=(kp, kd)`` the joint PD itself, ``u = ctrl - kp q - kd dq`` (``ctrl = kp q_d +
    kd dq_d + u_ff``), integrated by ``implicitfast`` so that the damping is implicit.  Both
    clip the torque at the effort limit.  (An explicit PD at 0.5 ms chatters: a straight
    swing leg of Vision 60 has joint-space inverse inertia up to ~570 /(kg m^2), and
    ``dt kd lambda_max`` > 2 for kd = 8.4, the gain of an earlier rule; 11.9 now.)  ``scenario``,
    ``start``: see :func:`build_spec`.
    """
    spec = build_spec(robot, mu, timestep, foot_radius, solref, pd_gains, scenario, start, solimp)
    try:
        return spec.compile()
    except Exception as exc:
        raise RobotModelError(f"{robot.urdf_path}: MuJoCo cannot compile the model "
                              f"({str(exc).strip().splitlines()[0]})") from None


# ============================================================================ coordinates
def euler_rate_matrix(pitch, roll):
    """E with omega_body = E (yaw', pitch', roll') for R = Rz(yaw) Ry(pitch) Rx(roll)."""
    sp, cp, sr, cr = np.sin(pitch), np.cos(pitch), np.sin(roll), np.cos(roll)
    return np.array([[-sp, 0.0, 1.0], [sr * cp, cr, 0.0], [cr * cp, -sr, 0.0]])


def euler_to_quat(yaw, pitch, roll):
    """Quaternion (w, x, y, z) of Rz(yaw) Ry(pitch) Rx(roll)."""
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    return np.array([cy * cp * cr + sy * sp * sr, cy * cp * sr - sy * sp * cr,
                     cy * sp * cr + sy * cp * sr, sy * cp * cr - cy * sp * sr])


def quat_to_euler(quat):
    """(yaw, pitch, roll) of a quaternion (w, x, y, z); yaw, roll in (-pi, pi]."""
    w, x, y, z = np.asarray(quat, float) / np.linalg.norm(quat)
    r00, r10 = 1 - 2 * (y * y + z * z), 2 * (x * y + w * z)
    r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    return (np.arctan2(r10, r00), np.arcsin(np.clip(-r20, -1.0, 1.0)), np.arctan2(r21, r22))


@dataclass(frozen=True)
class MjcfLayout:
    """Where our coordinates live in a MuJoCo model: free joint and actuated-joint addresses."""

    free_qpos: int = 0
    free_dof: int = 0
    joint_qpos: np.ndarray = field(default_factory=lambda: np.arange(7, 19))
    joint_dof: np.ndarray = field(default_factory=lambda: np.arange(6, 18))
    nq: int = 19
    nv: int = 18

    @classmethod
    def of(cls, model, robot):
        """The layout of ``model`` (from :func:`build_mjcf`), joints matched by name."""
        mujoco = _mujoco()
        free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
        if len(free) != 1:
            raise RobotModelError(f"{robot.name}: MuJoCo model has {len(free)} free joints, expected 1")
        ids = []
        for name in robot.actuated_names:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise RobotModelError(f"{robot.name}: joint '{name}' missing from the MuJoCo model")
            ids.append(jid)
        return cls(int(model.jnt_qposadr[free[0]]), int(model.jnt_dofadr[free[0]]),
                   np.array([model.jnt_qposadr[j] for j in ids]),
                   np.array([model.jnt_dofadr[j] for j in ids]), int(model.nq), int(model.nv))

    def to_mujoco(self, q, dq):
        """(qpos, qvel) of our (q, dq)."""
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        qpos, qvel = np.zeros(self.nq), np.zeros(self.nv)
        a, b = self.free_qpos, self.free_dof
        yaw, pitch, roll = q[3:6]
        qpos[a:a + 3] = q[:3]
        qpos[a + 3:a + 7] = euler_to_quat(yaw, pitch, roll)
        qpos[self.joint_qpos] = q[6:]
        qvel[b:b + 3] = dq[:3]
        qvel[b + 3:b + 6] = euler_rate_matrix(pitch, roll) @ dq[3:6]
        qvel[self.joint_dof] = dq[6:]
        return qpos, qvel

    def from_mujoco(self, qpos, qvel, yaw_ref=None):
        """Our (q, dq) of MuJoCo's (qpos, qvel); ``yaw_ref`` picks the yaw branch nearest it."""
        qpos, qvel = np.asarray(qpos, float), np.asarray(qvel, float)
        a, b = self.free_qpos, self.free_dof
        n = 6 + len(self.joint_qpos)
        q, dq = np.zeros(n), np.zeros(n)
        yaw, pitch, roll = quat_to_euler(qpos[a + 3:a + 7])
        if yaw_ref is not None:
            yaw += 2 * np.pi * np.round((yaw_ref - yaw) / (2 * np.pi))
        q[:3] = qpos[a:a + 3]
        q[3:6] = yaw, pitch, roll
        q[6:] = qpos[self.joint_qpos]
        dq[:3] = qvel[b:b + 3]
        dq[3:6] = np.linalg.solve(euler_rate_matrix(pitch, roll), qvel[b + 3:b + 6])
        dq[6:] = qvel[self.joint_dof]
        return q, dq


def to_mujoco(q, dq, layout=None):
    """(qpos, qvel) of our (q, dq); ``layout`` defaults to free joint first, joints in q order."""
    return (layout or MjcfLayout()).to_mujoco(q, dq)


def from_mujoco(qpos, qvel, layout=None, yaw_ref=None):
    """Our (q, dq) of MuJoCo's (qpos, qvel) (inverse of :func:`to_mujoco`)."""
    return (layout or MjcfLayout()).from_mujoco(qpos, qvel, yaw_ref)


# ============================================================================ gains


# ============================================================================ reference
def _bezier_basis(tau, degree, order=0):
    """(N, degree+1) Bezier basis (or its ``order``-th tau-derivative) at phases ``tau``."""
    return basis_matrix(tau, degree, order)


def _hermite(s, h, q0, q1, v0, v1):
    """Cubic Hermite value and time derivative at normalized times ``s`` (N, 1), step ``h``."""
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
    safe = np.where(h > 0, h, 1.0)
    val = h00 * q0 + h10 * h * v0 + h01 * q1 + h11 * h * v1
    der = np.where(h > 0, (d00 * q0 + d01 * q1) / safe + d10 * v0 + d11 * v1, v0)
    return np.where(h > 0, val, q0), der


class Reference:
    """Time-based desired outputs of a gait, in the robot's actuated-joint order.

    ``sample(t) -> (qd, dqd, u_ff, half, domain)`` at simulation times ``t >= 0`` (``t = 0`` is
    the gait's first row); see the module docstring for the domain switching and the choice
    between Bezier outputs and row interpolation (``source``, ``bezier_error``).
    """

    def __init__(self, gait, robot, desired="auto"):
        meta = gait.meta
        self.durations = np.array([float(d["duration"]) for d in meta["domains"]])
        self.starts = np.concatenate([[0.0], np.cumsum(self.durations)[:-1]])
        self.half_period = float(self.durations.sum())
        names = list(meta.get("actuated", robot.actuated_names))
        q_names = list(meta.get("q_names", robot.q_names))
        if sorted(names) == sorted(robot.actuated_names):
            order = np.array([names.index(n) for n in robot.actuated_names])
        else:
            order = np.arange(len(robot.actuated_names))
        cols = ([q_names.index(a) for a in names] if all(a in q_names for a in names)
                else list(range(6, 6 + len(names))))
        self.order = order  # robot joint j is gait actuated index order[j]
        self.cols = np.asarray(cols)[order]  # q column of robot joint j
        rel = Mirror.from_dict(meta["relabel"])  # the file's mirror, in its column order
        q_perm, q_sign = rel.q_perm, rel.q_sign
        col_to_j = {int(c): j for j, c in enumerate(self.cols)}
        self.mirror_perm = np.array([col_to_j[int(q_perm[c])] for c in self.cols])
        self.mirror_sign = q_sign[self.cols]
        u_perm, u_sign = rel.u_perm, rel.u_sign
        inv = np.argsort(order)
        self.u_mirror_perm = inv[u_perm[order]]
        self.u_mirror_sign = u_sign[order]
        self.alpha = np.asarray(gait.alpha, float)[:, order, :]
        self.t, self.q = np.asarray(gait.t, float), np.asarray(gait.q, float)
        self.dq, self.u = np.asarray(gait.dq, float), np.asarray(gait.u, float)[:, order]
        self.domain = np.asarray(gait.domain)
        self.rows = [np.flatnonzero(self.domain == v) for v in range(len(self.durations))]
        for v, r in enumerate(self.rows):
            if r.size < 2:
                raise QuadhzdError(f"gait domain {v}: needs at least 2 rows, has {r.size}")
        self.bezier_error = self._bezier_error()
        if desired not in ("auto", "bezier", "rows"):
            raise QuadhzdError(f"desired must be 'auto', 'bezier' or 'rows', got {desired!r}")
        if desired == "auto":
            desired = "bezier" if self.bezier_error <= BEZIER_TOL else "rows"
        self.source = desired

    def _bezier_error(self):
        if not np.any(self.alpha):
            return float("inf")
        worst = 0.0
        for v, r in enumerate(self.rows):
            tau = np.clip((self.t[r] - self.t[r[0]]) / self.durations[v], 0.0, 1.0)
            basis = _bezier_basis(tau, self.alpha.shape[2] - 1)
            worst = max(worst, float(np.abs(basis @ self.alpha[v].T - self.q[r][:, self.cols]).max()))
        return worst

    def _half(self, th):
        """Designed-half (qd, dqd, u_ff, domain) at times ``th`` (N,) in [0, half_period]."""
        n, nj = th.size, len(self.cols)
        vs = np.clip(np.searchsorted(self.starts, th, side="right") - 1, 0, len(self.durations) - 1)
        qd, dqd, uff = np.zeros((n, nj)), np.zeros((n, nj)), np.zeros((n, nj))
        for v, r in enumerate(self.rows):
            sel = np.flatnonzero(vs == v)
            if not sel.size:
                continue
            tl = np.clip(th[sel] - self.starts[v], 0.0, self.durations[v])
            tr = self.t[r] - self.t[r[0]]
            # segment k with tr[k] <= tl < tr[k+1]; duplicated rows give zero-length segments
            k = np.clip(np.searchsorted(tr, tl, side="right") - 1, 0, r.size - 2)
            i0, i1 = r[k], r[k + 1]
            h = (tr[k + 1] - tr[k])[:, None]
            s = np.where(h > 0, (tl[:, None] - tr[k][:, None]) / np.where(h > 0, h, 1.0), 0.0)
            s = np.clip(s, 0.0, 1.0)  # rows spanning less than T_v: hold the last row
            uff[sel] = (1 - s) * self.u[i0] + s * self.u[i1]
            if self.source == "bezier":
                tau, deg = tl / self.durations[v], self.alpha.shape[2] - 1
                qd[sel] = _bezier_basis(tau, deg) @ self.alpha[v].T
                dqd[sel] = _bezier_basis(tau, deg, 1) @ self.alpha[v].T / self.durations[v]
            else:
                c = self.cols
                qd[sel], dqd[sel] = _hermite(s, h, self.q[i0][:, c], self.q[i1][:, c],
                                             self.dq[i0][:, c], self.dq[i1][:, c])
        return qd, dqd, uff, vs

    def sample(self, t):
        """(qd, dqd, u_ff, half, domain) at simulation times ``t`` (N,): arrays (N, 12), (N,)."""
        t = np.atleast_1d(np.asarray(t, float))
        tc = np.mod(t, 2.0 * self.half_period)
        half = (tc >= self.half_period).astype(int)
        qd, dqd, uff, vs = self._half(np.minimum(tc - half * self.half_period, self.half_period))
        m = half == 1
        qd[m] = self.mirror_sign * qd[m][:, self.mirror_perm]
        dqd[m] = self.mirror_sign * dqd[m][:, self.mirror_perm]
        uff[m] = self.u_mirror_sign * uff[m][:, self.u_mirror_perm]
        return qd, dqd, uff, half, vs


# ============================================================================ result
@dataclass
class PlaybackResult:
    """What :func:`playback` measured.  Times in s, lengths in m, angles in rad, torques N m.

    Speeds, drifts and torque statistics cover the simulated interval ``[0, t_end]``
    (``t_end`` the fall time when the robot fell).  ``forward`` is the gait's initial heading;
    drifts "per meter" divide by the forward distance (NaN when it is below 5 cm).  Logged
    arrays (``t``, ``q``, ``dq``, ``u``) are sampled at ``log_rate`` Hz, yaw unwrapped.
    """

    gait_name: str
    robot_name: str
    seconds: float
    survived: bool
    fall_time: float | None
    fall_reason: str
    t_end: float
    mean_speed: float
    designed_speed: float
    distance: float
    lateral_drift: float
    lateral_drift_per_m: float
    yaw_drift: float
    yaw_drift_per_m: float
    mean_abs_torque: dict
    max_abs_torque: dict
    max_abs_torque_all: float
    saturation_fraction: float
    joint_limit_fraction: float
    tracking_rms: float
    kp: float
    kd: float
    feedforward: bool
    desired_source: str
    bezier_error: float
    timestep: float
    mu: float
    t: np.ndarray = field(repr=False)
    q: np.ndarray = field(repr=False)
    dq: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    q_names: list = field(repr=False, default_factory=list)
    actuated_names: list = field(repr=False, default_factory=list)
    joint_groups: dict = field(repr=False, default_factory=dict)
    controller: str = "pd"
    switching: str = "time"
    rate: float | None = None  # control rate [Hz] (None: pd inside the actuators, every step)
    epsilon: float | None = None
    switches: int = 0  # domain switches made
    timeouts: int = 0  # contact switching: domains ended by the 1.5 T_v timeout

    def as_json(self):
        """The ``--json`` object (plain floats; NaN drifts when the robot did not travel)."""
        def num(x):
            return None if x is None or not np.isfinite(x) else float(x)
        return {"survived": bool(self.survived), "time": float(self.t_end),
                "fall_reason": self.fall_reason, "mean_speed": float(self.mean_speed),
                "design_speed": float(self.designed_speed),
                "speed_ratio": num(self.mean_speed / self.designed_speed)
                if abs(self.designed_speed) > 1e-9 else None,
                "distance": float(self.distance),
                "lateral_drift_per_m": num(self.lateral_drift_per_m),
                "yaw_drift_per_m": num(self.yaw_drift_per_m),
                "mean_abs_u": {g: float(v) for g, v in self.mean_abs_torque.items()},
                "max_abs_u": float(self.max_abs_torque_all),
                "saturation_fraction": float(self.saturation_fraction),
                "tracking_rms": float(self.tracking_rms),
                "controller": self.controller, "switching": self.switching,
                "rate": self.rate, "epsilon": self.epsilon, "kp": self.kp, "kd": self.kd,
                "switches": int(self.switches), "timeouts": int(self.timeouts),
                "gait": self.gait_name, "seconds": float(self.seconds)}

    def summary(self):
        """A readable table, with the paper's Section IV torques for comparison."""
        head = (f"playback of gait '{self.gait_name}' on {self.robot_name}: controller "
                f"{self.controller}" + (f" (epsilon {self.epsilon:g})" if self.epsilon else "")
                + f", {self.switching} switching"
                + (f", control {self.rate:g} Hz" if self.rate else "") + ", MuJoCo, dt "
                f"{self.timestep * 1e3:.2g} ms, mu {self.mu:g}, Kp {self.kp:.4g}, Kd {self.kd:.4g}, "
                f"feed-forward {'on' if self.feedforward else 'off'}, desired from "
                f"{self.desired_source} (Bezier fit error {self.bezier_error:.2g} rad)")
        if self.survived:
            status = f"survived     {self.t_end:.2f} s of {self.seconds:.2f} s"
        else:
            status = f"FELL         at t = {self.fall_time:.3f} s ({self.fall_reason})"
        ratio = (f" ({100 * self.mean_speed / self.designed_speed:.0f} %)"
                 if abs(self.designed_speed) > 1e-9 else "")

        def per_m(x, unit, scale=1.0):
            return "n/a (no travel)" if not np.isfinite(x) else f"{x * scale:+.3g} {unit}"

        lines = [head, status,
                 f"speed        {self.mean_speed:+.3f} m/s forward (designed "
                 f"{self.designed_speed:.3f} m/s){ratio}, distance {self.distance:+.3f} m",
                 f"drift        lateral {self.lateral_drift:+.3f} m = "
                 f"{per_m(self.lateral_drift_per_m, 'm/m')}; yaw "
                 f"{np.rad2deg(self.yaw_drift):+.2f} deg = "
                 f"{per_m(self.yaw_drift_per_m, 'deg/m', 180 / np.pi)}",
                 f"tracking     RMS joint error {self.tracking_rms:.3g} rad; torque at the limit "
                 f"{100 * self.saturation_fraction:.1f} %, joint within 1 mrad of its range end "
                 f"{100 * self.joint_limit_fraction:.1f} % of joint samples",
                 "",
                 f"{'|torque| [N m]':<24}{'hip roll':>10}{'hip pitch':>11}{'knee':>9}"]
        for label, vals in (("mean, this run", self.mean_abs_torque),
                            ("mean, paper (amble)", PAPER_MEAN_TORQUE),
                            ("max, this run", self.max_abs_torque)):
            lines.append(f"{label:<24}" + "".join(f"{vals.get(g, float('nan')):{w}.2f}"
                                                  for g, w in zip(GROUPS, (10, 11, 9))))
        lines += [f"max |torque| over all joints {self.max_abs_torque_all:.2f} N m",
                  "paper (Sec. IV): Vision 60 ambled at 0.3 m/s for 20 s under this PD law"]
        return "\n".join(lines)

    def write_csv(self, path):
        """Write the log (t, q, dq, u columns) to ``path`` atomically; returns the path."""
        header = ",".join(["t"] + list(self.q_names) + [f"d_{n}" for n in self.q_names]
                          + [f"u_{n}" for n in self.actuated_names])
        rows = np.column_stack([self.t, self.q, self.dq, self.u])
        return _atomic(path, lambda fh: np.savetxt(fh, rows, fmt="%.9g", delimiter=",",
                                                   header=header, comments=""), "w")

    def plot(self, path):
        """PNG of body x/y/z, roll/pitch/yaw and torques by joint group; atomic; returns path."""
        from matplotlib.figure import Figure  # no pyplot: no GUI backend, no global state

        fig = Figure(figsize=(10, 9), constrained_layout=True)
        axes = fig.subplots(3, 1, sharex=True)
        for k, name in enumerate("xyz"):
            axes[0].plot(self.t, self.q[:, k], label=name)
        axes[0].set_ylabel("body position [m]")
        for k, name in zip((5, 4, 3), ("roll", "pitch", "yaw")):
            axes[1].plot(self.t, np.rad2deg(self.q[:, k]), label=name)
        axes[1].set_ylabel("body angles [deg]")
        for g, idx in self.joint_groups.items():
            line, = axes[2].plot(self.t, np.abs(self.u[:, idx]).mean(axis=1), lw=0.8,
                                 label=f"{g.replace('_', ' ')} (run mean "
                                       f"{self.mean_abs_torque.get(g, float('nan')):.2f})")
            if g in PAPER_MEAN_TORQUE:
                axes[2].axhline(PAPER_MEAN_TORQUE[g], color=line.get_color(), ls="--", lw=1.2,
                                label=f"paper {g.replace('_', ' ')} {PAPER_MEAN_TORQUE[g]:.2f}")
        axes[2].set_ylabel("mean |torque| of group [N m]")
        axes[2].set_xlabel("t [s]")
        for ax in axes:
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
            if not self.survived:
                ax.axvline(self.fall_time, color="r", ls="--")
        status = "survived" if self.survived else f"fell at {self.fall_time:.2f} s"
        axes[0].set_title(f"{self.robot_name} / {self.gait_name}: {status}, "
                          f"{self.mean_speed:.3f} m/s (designed {self.designed_speed:.3f})")
        return _atomic(path, lambda fh: fig.savefig(fh, format="png", dpi=90), "wb")


def _atomic(path, writer, mode):
    return atomic_write(path, writer, mode)


# ============================================================================ MuJoCo dynamics
def euler_rate_matrix_dot(pitch, roll, dpitch, droll):
    """d/dt E(pitch, roll) (see :func:`euler_rate_matrix`)."""
    sp, cp, sr, cr = np.sin(pitch), np.cos(pitch), np.sin(roll), np.cos(roll)
    d_p = np.array([[-cp, 0.0, 0.0], [-sr * sp, 0.0, 0.0], [-cr * sp, 0.0, 0.0]])
    d_r = np.array([[0.0, 0.0, 0.0], [cr * cp, -sr, 0.0], [-sr * cp, -cr, 0.0]])
    return d_p * dpitch + d_r * droll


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
# io: "qp" the law as a contact-constrained QP on MuJoCo's M, bias and foot Jacobians (io_qp);
# "rigid" the same equations solved exactly, no contact constraints (io_solve);
# "engine" on MuJoCo's own torque response, contact solver included (VCController._engine_io)
IO_LINEARIZATIONS = ("qp", "rigid", "engine")
QP_REGULARIZATION = 1e-6  # weight of |lam|^2 and |u|^2 against |H ddq - demanded ydd|^2 (io_qp)
ENGINE_PROBE = 1.0  # N m: the unit torque of the engine probes (the response is affine in u)
IO_CONTACT_MODEL = False  # io: MuJoCo's rolling sphere contact (True) or the pinned point foot
# contact switching: a touchdown edge switches when the striking foot's force exceeds
# STRIKE_FORCE, not before CONTACT_MIN_FRAC T_v and at CONTACT_MAX_FRAC T_v at the latest (a
# timeout); a pure lift-off edge when the lifting foot's force falls below LIFT_FORCE_FRAC of
# the weight, and on time (T_v) at the latest: a loaded foot the law stops pinning is lifted by
# its swing outputs, while waiting for it (to 1.5 T_v) ran the 35 ms three-foot phases of the
# trot 50 % long and tipped it over at 3.9 s.
CONTACT_MIN_FRAC = 0.5
CONTACT_MAX_FRAC = 1.5
LIFT_FORCE_FRAC = 0.02
SINK_SETTLE = 0.5  # s: the robot stands this long under the joint PD to measure its sink


def static_sink(robot, timestep=0.0005, solref=CONTACT_SOLREF, solimp=CONTACT_SOLIMP):
    """How deep [m] the feet of ``robot`` standing still sink into a flat ground of these
    contact parameters: the robot at its nominal pose in :func:`build_mjcf`'s model, held
    0.5 s by the joint PD of :func:`default_gains`, the mean penetration of its foot contacts
    (Vision 60 on the default contacts: 0.064 mm).  The vc/io start is lowered by it, so that
    MuJoCo's contacts carry the robot at t = 0 (a scenario's payload, which sinks it a little
    more, is not counted).  Cached per robot and parameters."""
    key = (str(robot.urdf_path), robot.name, float(timestep), tuple(solref), tuple(solimp))
    if key in _SINKS:
        return _SINKS[key]
    mujoco = _mujoco()
    model = build_mjcf(robot, timestep=timestep, solref=solref, solimp=solimp)
    data = mujoco.MjData(model)
    lay = MjcfLayout.of(model, robot)
    kp, kd = default_gains(robot)
    q = np.asarray(robot.q_nominal, float)
    data.qpos[:], data.qvel[:] = lay.to_mujoco(q, np.zeros(robot.nq))
    lim = np.asarray(robot.effort_limit, float)
    for _ in range(int(round(SINK_SETTLE / timestep))):
        data.ctrl[:] = np.clip(kp * (q[6:] - data.qpos[lay.joint_qpos])
                               - kd * data.qvel[lay.joint_dof], -lim, lim)
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    dist = [-float(data.contact[i].dist) for i in range(data.ncon)]
    _SINKS[key] = float(np.mean(dist)) if dist else 0.0
    return _SINKS[key]


_SINKS = {}
STRIKE_FORCE = 1.0  # N: a striking foot touches when its contact force exceeds this


class GaitOutputs:
    """The file's virtual constraints ``y = H_v (q - q*_v(s))`` (12 rows, robot joint order).

    Stabilized file (extras ``H0`` and the recorded orbit, see :mod:`quadhzd.runs`): ``H_v`` the
    stored ``H0[v]`` and ``q*`` the orbit (splines of :class:`quadhzd.runs.StoredOrbit`), i.e.
    desired ``H0 q*, H0 dq*, H0 ddq*``.  Otherwise ``H_v`` selects the joints and the desired
    signal is the Bezier ``B_v(s / T_v)``.  The domain's active motors' rows are the IO
    controller's outputs; the PD law ``vc`` uses all 12 rows (every motor, as ``pd``), so the
    zero rows a stabilized ``H0`` has for the motors that are off become those joints' rows.
    """

    def __init__(self, gait, robot):
        from .runs import StoredOrbit, controller_kind

        meta = gait.meta
        if list(meta.get("actuated", robot.actuated_names)) != list(robot.actuated_names):
            raise QuadhzdError("vc/io playback needs the gait's actuated joints in the robot's order")
        self.durations = np.array([float(d["duration"]) for d in meta["domains"]])
        self.V = len(self.durations)
        self.stance = [tuple(d["stance"]) for d in meta["domains"]]
        self.masks = [np.asarray(d.get("actuated", [True] * 12), bool) for d in meta["domains"]]
        self.edges = list(meta["edges"])
        self.epsilon = float(gait.epsilon)
        self.mu = float(meta.get("mu", 0.6))  # the friction the gait was designed for
        self.kind = controller_kind(gait, "io")
        n = robot.nq
        if self.kind == "stabilized":
            self.H = np.array(gait.extras["H0"], float)
            for v, mask in enumerate(self.masks):  # a motor that is off has a zero row in H0;
                self.H[v][~mask] = np.eye(n)[robot.actuated[~mask]]  # vc holds its joint
            self.orbit = StoredOrbit(gait, self.V)
            q0, dq0 = self.orbit.q[0](0.0), self.orbit.dq[0](0.0)
        else:
            self.H = np.tile(np.eye(n)[robot.actuated], (self.V, 1, 1))
            self.orbit = None
            self.alpha = np.asarray(gait.alpha, float)
            q0, dq0 = np.asarray(gait.q[0], float), np.asarray(gait.dq[0], float)
        if self.H.shape != (self.V, 12, n):
            raise QuadhzdError(f"gait file: H0 has shape {self.H.shape}, expected ({self.V}, 12, {n})")
        if np.any(self.H[:, :, [0, 1, 3]]):
            raise QuadhzdError("gait file: H0 uses x, y or yaw (outputs must not depend on them)")
        self.q0, self.dq0 = q0, dq0

    def desired(self, v, s):
        """(b, db, ddb) of all 12 rows of domain v at local time s.

        Past the domain's duration (a late touchdown under contact switching) the signal is
        continued linearly: ``b(T) + db(T) (s - T)``, ``db(T)``, 0 -- the swing foot keeps its
        final velocity towards the ground.  (The Bezier or spline polynomial itself diverges
        fast: at 5 ms past the end of the amble, its cubic continuation is 18 mrad and 7.7
        rad/s away from the linear one.)"""
        tv = float(self.durations[v])
        if s > tv:
            b, db, ddb = self.desired(v, tv)
            return b + db * (s - tv), db, np.zeros_like(ddb)
        if self.orbit is not None:
            return self.orbit.desired(v, s, self.H[v])
        from .bezier import bezier_time

        return bezier_time(self.alpha[v], s, self.durations[v])

    def edge(self, v):
        e = self.edges[v]
        return int(e["target"]), bool(e.get("relabel", False)), list(e.get("strike", [])), \
            list(e.get("lift", []))


def io_solve(d, bias, j, drift, bv, ha, acc):
    """(ddq, lam, u) of the IO law: the dynamics ``D ddq + h = J^T lam + B u`` and the contact
    ``J ddq + Jdot dq = 0`` hold exactly, ``H ddq = acc`` in the least-squares sense (it is
    exact whenever it can be: one solution when the system is square and regular), the
    remaining freedom (e.g. internal forces with four feet down) the least-norm solution.

    Unlike a least-squares solve of the whole KKT system, an over-determined domain (four feet
    down: 12 outputs, 6 free accelerations) never trades dynamics residuals (N m) against output
    residuals (rad/s^2)."""
    n, k, m = d.shape[0], j.shape[0], bv.shape[1]
    a_eq = np.zeros((n + k, n + k + m))
    a_eq[:n, :n], a_eq[:n, n:n + k], a_eq[:n, n + k:] = d, -j.T, -bv
    a_eq[n:, :n] = j
    b_eq = np.concatenate([-bias, -drift])
    _, sv, vt = np.linalg.svd(a_eq)
    rank = int(np.sum(sv > sv[0] * 1e-10))
    z_p = np.linalg.lstsq(a_eq, b_eq, rcond=None)[0]
    null = vt[rank:].T
    c = np.zeros((ha.shape[0], n + k + m))
    c[:, :n] = ha
    w = np.linalg.lstsq(c @ null, acc - c @ z_p, rcond=1e-10)[0]
    z = z_p + null @ w
    return z[:n], z[n:n + k], z[n + k:]


def io_qp(d, bias, j, drift, bv, ha, acc, mu, lim, reg=QP_REGULARIZATION):
    """(ddq, lam, u) of the IO law as a QP: the least-squares output dynamics
    ``min |H ddq - acc|^2 + reg (|lam|^2 + |u|^2)`` subject to the dynamics
    ``D ddq + h = J^T lam + B u`` and the pinned stance feet ``J ddq + Jdot dq = 0`` (as
    :func:`io_solve`), and to what a ground can give and a motor can do: every stance force in
    its Coulomb cone ``|(f_x, f_y)| <= mu f_z`` (so ``f_z >= 0``: no pulling) and ``|u| <= lim``.

    Where the exact law (:func:`io_solve`) asks for a force the ground cannot give, this law
    gives up output tracking instead of lifting or sliding a stance foot.  Solved by Clarabel
    (second-order cones), a few hundred microseconds for the 40-odd variables."""
    import clarabel
    import scipy.sparse as sp

    n, k, m = d.shape[0], j.shape[0], bv.shape[1]
    nz = n + k + m
    p = np.zeros((nz, nz))
    p[:n, :n] = ha.T @ ha + 1e-9 * np.eye(n)
    p[n:, n:] += reg * np.eye(k + m)
    c = np.zeros(nz)
    c[:n] = -ha.T @ acc
    a_eq = np.zeros((n + k, nz))
    a_eq[:n, :n], a_eq[:n, n:n + k], a_eq[:n, n + k:] = d, -j.T, -bv
    a_eq[n:, :n] = j
    a_lim = np.zeros((2 * m, nz))
    a_lim[:m, n + k:], a_lim[m:, n + k:] = np.eye(m), -np.eye(m)
    cones = [np.zeros((3, nz)) for _ in range(k // 3)]
    for i, blk in enumerate(cones):  # s = (mu f_z, f_x, f_y) in the second-order cone
        blk[0, n + 3 * i + 2], blk[1, n + 3 * i], blk[2, n + 3 * i + 1] = -mu, -1.0, -1.0
    a = sp.csc_matrix(np.vstack([a_eq, a_lim] + cones))
    b = np.concatenate([-bias, -drift, np.concatenate([lim, lim]), np.zeros(3 * len(cones))])
    kinds = ([clarabel.ZeroConeT(n + k), clarabel.NonnegativeConeT(2 * m)]
             + [clarabel.SecondOrderConeT(3)] * len(cones))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    sol = clarabel.DefaultSolver(sp.csc_matrix(np.triu(p)), c, a, b, kinds, settings).solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        return io_solve(d, bias, j, drift, bv, ha, acc)
    z = np.asarray(sol.x)
    return z[:n], z[n:n + k], z[n + k:]


class VCController:
    """``vc`` (PD on the outputs) and ``io`` (IO linearization) in physical coordinates.

    Odd half cycles use the relabeled outputs: with ``P`` the mirror matrix (``q_rel = P q``),
    ``y = H_v (P q - q*)``, stance feet and motor mask mirrored, torques mapped back by the
    mirror (an involution).  Body attitude and rates come from the simulated free joint (an
    IMU), the joints from the encoders.

    * ``vc``: ``u = mirror(-Kp y - Kd dy)`` on all 12 rows, the one gain rule of
      :func:`default_gains`; the joint part of the PD runs inside the actuators (implicit
      damping, as ``pd``), the rest (desired signal, attitude terms of ``H``) is held between
      control steps.
    * ``io``: per control step, from MuJoCo's ``M``, ``qfrc_bias``, stance-foot ``J``,
      ``Jdot dq`` (:class:`MujocoDynamics`) of the controller's model at the *measured* state,
      the equations of :class:`quadhzd.control.IOController` in ``(ddq, lam, u_active)``:
      ``D ddq + h = J^T lam + B u``, ``J ddq + Jdot dq = 0`` (the planned stance feet),
      ``H_a ddq = ddb - 2 eps dy - eps^2 y``.  ``linearization="qp"`` (default, :func:`io_qp`)
      solves them as a QP under the contact constraints the ground imposes (Coulomb cones at
      the gait's design friction, no pulling) and the effort limit; ``"rigid"`` solves them
      exactly (:func:`io_solve`, least squares when over-determined) and clips the torque;
      ``"engine"`` replaces the model by MuJoCo's own torque response (:meth:`_engine_io`).
      Inactive motors 0; the torque is held between control steps.
    """

    def __init__(self, kind, outputs, robot, dyn, lim, kp, kd, epsilon=None, linearization="qp"):
        if linearization not in IO_LINEARIZATIONS:
            raise QuadhzdError(f"io linearization must be one of {', '.join(IO_LINEARIZATIONS)}, "
                               f"got {linearization!r}")
        self.linearization, self._scratch, self._model_data = linearization, None, None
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
        u = np.zeros(12)
        u[idx] = ua
        return u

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
        from .hybrid import mirror_feet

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
        if self.kind == "vc":
            u_rel = -self.kp * y - self.kd * yd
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
        d, bias = self.dyn.mass_bias(md, q, dq)
        j, drift = self.dyn.feet(md, q, dq, stance, contact=self.contact_model)
        bv = self.robot.B[:, mask]
        acc = bdd[mask_rel] - 2 * self.eps * yd[mask_rel] - self.eps**2 * y[mask_rel]
        if self.linearization == "qp":
            _, _, ua = io_qp(d, bias, j, drift, bv, ha, acc, self.out.mu, self.lim[mask])
        else:
            _, _, ua = io_solve(d, bias, j, drift, bv, ha, acc)
        u = np.zeros(12)
        u[mask] = ua
        return np.clip(u, -self.lim, self.lim), y


# ============================================================================ playback
def _fallen(qpos, fq, h_min, sin_tilt):
    """'' while upright, else why the robot counts as fallen (scalar math: called every step)."""
    w, x, y, z = qpos[fq + 3], qpos[fq + 4], qpos[fq + 5], qpos[fq + 6]
    r20, roll = 2 * (x * z - w * y), math.atan2(2 * (y * z + w * x), 1 - 2 * (x * x + y * y))
    if qpos[fq + 2] < h_min:
        return f"body height {qpos[fq + 2]:.3f} m < {h_min:.3f} m"
    if abs(r20) > sin_tilt or abs(roll) > FALL_TILT:
        pitch = math.degrees(math.asin(max(-1.0, min(1.0, -r20))))
        return f"tilt: roll {math.degrees(roll):+.0f} deg, pitch {pitch:+.0f} deg"
    return ""


def _finish(gait, robot, meta, seconds, q0, lay, applied, errors, logs, fall_time, fall_reason,
            lim, *, kp, kd, feedforward, desired_source, bezier_error, timestep, mu,
            controller="pd", switching="time", rate=None, epsilon=None, switches=0, timeouts=0):
    """The :class:`PlaybackResult` of a run's chunked logs (shared by every controller)."""
    ua, err = np.concatenate(applied), np.concatenate(errors)
    yaw_prev, qs, dqs = float(q0[3]), [], []
    log_qpos, log_qvel = np.concatenate([x[1] for x in logs]), np.concatenate([x[2] for x in logs])
    for qpos, qvel in zip(log_qpos, log_qvel):
        q, dq = lay.from_mujoco(qpos, qvel, yaw_ref=yaw_prev)
        yaw_prev = q[3]
        qs.append(q)
        dqs.append(dq)
    lt, qs = np.concatenate([x[0] for x in logs]), np.array(qs)
    t_end = float(lt[-1])
    fwd = np.array([np.cos(q0[3]), np.sin(q0[3])])
    disp = qs[-1, :2] - qs[0, :2]
    distance, lateral = float(disp @ fwd), float(disp @ np.array([-fwd[1], fwd[0]]))
    yaw_drift = float(qs[-1, 3] - qs[0, 3])
    per_m = (lambda x: x / distance) if abs(distance) >= 0.05 else (lambda x: float("nan"))
    if "speed" in meta or "mean_speed" in meta:
        designed = float(meta.get("speed", meta.get("mean_speed")))
    else:
        designed = float((gait.q[-1, 0] - gait.q[0, 0]) / max(gait.t[-1] - gait.t[0], 1e-12))
    groups = {g: list(idx) for g, idx in robot.joint_groups.items() if idx}
    lo, hi = robot.model.lowerPositionLimit[6:], robot.model.upperPositionLimit[6:]
    near = (qs[:, 6:] < lo + 1e-3) | (qs[:, 6:] > hi - 1e-3)  # MuJoCo enforces URDF ranges
    empty = ua.size == 0
    result = PlaybackResult(
        gait_name=str(getattr(gait, "gait", "gait")), robot_name=robot.name,
        seconds=float(seconds), survived=fall_time is None, fall_time=fall_time,
        fall_reason=fall_reason, t_end=t_end,
        mean_speed=distance / t_end if t_end > 0 else 0.0, designed_speed=designed,
        distance=distance, lateral_drift=lateral, lateral_drift_per_m=per_m(lateral),
        yaw_drift=yaw_drift, yaw_drift_per_m=per_m(yaw_drift),
        mean_abs_torque={g: 0.0 if empty else float(ua[:, i].mean()) for g, i in groups.items()},
        max_abs_torque={g: 0.0 if empty else float(ua[:, i].max()) for g, i in groups.items()},
        max_abs_torque_all=0.0 if empty else float(ua.max()),
        saturation_fraction=0.0 if empty else float(np.mean(ua >= lim * (1 - 1e-9))),
        joint_limit_fraction=float(near.mean()),
        tracking_rms=0.0 if empty else float(np.sqrt(np.mean(err**2))),
        kp=kp, kd=kd, feedforward=bool(feedforward), desired_source=desired_source,
        bezier_error=bezier_error, timestep=float(timestep), mu=mu,
        t=lt, q=qs, dq=np.array(dqs), u=np.concatenate([x[3] for x in logs]),
        q_names=list(robot.q_names), actuated_names=list(robot.actuated_names),
        joint_groups=groups, controller=controller, switching=switching, rate=rate,
        epsilon=epsilon, switches=switches, timeouts=timeouts)
    return result


def _playback_vc(gait, robot, seconds, controller, switching, rate, kp, kd, mu, timestep,
                 log_rate, epsilon=None, linearization="rigid", scenario=None):
    """Chunked logs of a ``vc``/``io`` run (see :func:`playback`)."""
    mujoco = _mujoco()
    out = GaitOutputs(gait, robot)
    lim = np.asarray(gait.meta.get("effort_limit", robot.effort_limit), float)
    lim = np.broadcast_to(lim, (12,)).astype(float)
    model = build_mjcf(robot, mu=mu, timestep=timestep,
                       pd_gains=(kp, kd) if controller == "vc" else None,
                       scenario=scenario, start=out.q0)
    data = mujoco.MjData(model)
    lay = MjcfLayout.of(model, robot)
    run = None if scenario is None else scenario.bind(model, robot, lay, kp, controller, mu)
    dyn = MujocoDynamics(model if run is None else run.controller_model, robot, lay)
    ctl = VCController(controller, out, robot, dyn, lim, kp, kd, epsilon, linearization)
    q0, dq0 = out.q0.copy(), out.dq0
    q0[2] -= static_sink(robot, timestep)  # MuJoCo's contacts active at t = 0
    data.qpos[:], data.qvel[:] = lay.to_mujoco(q0, dq0)
    if run is not None:
        run.start(data)  # a raised start platform lifts the start state
    mujoco.mj_forward(model, data)
    jq, jv, fq = lay.joint_qpos, lay.joint_dof, lay.free_qpos
    n_steps = int(round(seconds / timestep))
    every = max(1, int(round(1.0 / (rate * timestep))))
    log_every = max(1, int(round(1.0 / (log_rate * timestep))))
    h_min, sin_tilt = FALL_HEIGHT * robot.standing_height, math.sin(FALL_TILT)
    lift_force = LIFT_FORCE_FRAC * robot.mass * G
    v, half, t_start = 0, 0, 0.0  # domain, half-cycle parity, time the domain began
    switches = timeouts = 0
    yaw = float(q0[3])
    ts, qps, qvs, us, ys = [], [], [], [], []
    fall_time, fall_reason = None, ""
    ctrl = np.zeros(12)
    y = np.zeros(12)
    for i in range(n_steps + 1):
        t = i * timestep
        fall_reason = _fallen(data.qpos, fq, h_min, sin_tilt)
        stop = bool(fall_reason) or i == n_steps
        if i % every == 0 or stop:
            mujoco.mj_forward(model, data)
            q, dq = dyn.state(data, yaw)
            yaw = q[3]
            if run is not None:
                q, dq = run.sense(q, dq)  # sensor noise: what the controller measures
            s = t - t_start
            tv = out.durations[v]
            new = None
            if switching == "time":
                if s >= tv - 1e-9:
                    new = "time"
            else:
                target, relabel, strike, lift = out.edge(v)
                feet = strike or lift
                if strike and s >= CONTACT_MAX_FRAC * tv:
                    new = "timeout"
                elif not strike and s >= tv - 1e-9:  # lift-off (or none): at the latest on time
                    new = "time"
                elif feet and s >= CONTACT_MIN_FRAC * tv:
                    foot = feet[0]
                    if half:
                        from .hybrid import mirror_feet
                        foot = mirror_feet([foot])[0]
                    f = dyn.foot_forces(data)[foot]
                    if (strike and f > STRIKE_FORCE) or (not strike and f < lift_force):
                        new = "contact"
            if new:
                target, relabel, _, _ = out.edge(v)
                t_start = t if switching == "contact" else t_start + tv
                v, half = target, half ^ int(relabel)
                switches += 1
                timeouts += new == "timeout"
                s = t - t_start
            s = min(max(s, 0.0), CONTACT_MAX_FRAC * out.durations[v])
            ctrl, y = ctl.torque(data, v, s, half, q, dq)
            if run is not None and controller == "vc":
                ctrl = run.encoders(ctrl)  # the actuators' joint PD reads noisy encoders too
        if stop:
            fall_time = t if fall_reason else None
            u_now = (np.clip(ctrl - kp * data.qpos[jq] - kd * data.qvel[jv], -lim, lim)
                     if controller == "vc" else ctrl)
            ts.append(t), qps.append(data.qpos.copy()), qvs.append(data.qvel.copy())
            us.append(u_now), ys.append(y)
            break
        data.ctrl[:] = ctrl
        if run is not None:
            run.apply(data, t)  # push
        mujoco.mj_step(model, data)
        ts.append(t), qps.append(data.qpos.copy()), qvs.append(data.qvel.copy())
        us.append(data.actuator_force.copy()), ys.append(y)
    ua = np.abs(np.array(us[:-1])) if len(us) > 1 else np.zeros((0, 12))
    keep = [k for k in range(len(ts)) if k % log_every == 0 or k == len(ts) - 1]
    logs = [(np.array(ts)[keep], np.array(qps)[keep], np.array(qvs)[keep], np.array(us)[keep])]
    errors = [np.array(ys[:-1]) if len(ys) > 1 else np.zeros((0, 12))]
    return dict(q0=q0, lay=lay, applied=[ua], errors=errors, logs=logs, fall_time=fall_time,
                fall_reason=fall_reason, lim=lim, epsilon=ctl.eps if controller == "io" else None,
                switches=switches, timeouts=timeouts, source=out.kind)


def playback(gait, robot, seconds=20.0, kp=None, kd=None, engine="mujoco", log_csv=None,
             plot_png=None, feedforward=False, desired="auto", mu=None, timestep=0.0005,
             log_rate=200.0, controller="pd", switching=None, rate=1000.0, epsilon=None,
             io_model="qp", scenario=None):
    """Simulate ``gait`` on ``robot`` for ``seconds`` under the time-based PD law (eq. 10).

    ``controller="vc"``/``"io"`` run the file's virtual constraints (:class:`VCController`);
    ``io_model`` picks how the io law is solved: ``"qp"`` (default: MuJoCo's M, bias and
    stance-foot Jacobians, the stance forces kept in their friction cones, :func:`io_qp`),
    ``"rigid"`` (the same equations solved exactly, forces unconstrained) or ``"engine"``
    (MuJoCo's own torque response, soft contacts included).  ``switching``: ``"time"`` (the
    paper) or ``"contact"`` (MuJoCo's foot forces); default ``"time"`` for ``pd`` (eq. 10 is
    time-based) and ``"contact"`` for ``vc``/``io``.

    ``gait`` is a :class:`quadhzd.gaitfile.Gait` (or any object with its ``t, q, dq, u,
    domain, alpha, meta`` fields); the simulation starts at its first row ``(q[0], dq[0])``.
    ``kp``/``kd`` default to :func:`default_gains`; ``feedforward`` adds the designed torques;
    ``desired`` picks the reference ("auto", "bezier", "rows"); ``mu`` defaults to the
    gait's ``meta["mu"]`` (else 0.6).  The PD runs inside MuJoCo's actuators (see
    :func:`build_mjcf`), i.e. continuous-time eq. 10 with an implicit damping term; ``u`` is
    the applied (clipped) actuator torque.  Writes the log to ``log_csv`` and the plot to
    ``plot_png`` when given.  ``scenario``: a :class:`quadhzd.robustness.Scenario` (push,
    ground step, payload, friction, mass mismatch, sensor noise; see that module); the result's
    ``mu`` is then the ground's.  Returns a :class:`PlaybackResult`.
    """
    if engine != "mujoco":
        raise QuadhzdError(f"engine must be 'mujoco', got {engine!r}")
    for key, val in (("seconds", seconds), ("timestep", timestep), ("log_rate", log_rate)):
        if not val > 0:
            raise QuadhzdError(f"{key} must be positive, got {val}")
    mujoco = _mujoco()
    meta = gait.meta
    name = str(getattr(gait, "robot", robot.name))
    if name != robot.name or np.shape(gait.q)[1:] != (robot.nq,):
        raise QuadhzdError(f"gait was designed for robot '{name}' with {np.shape(gait.q)[1:]} "
                           f"coordinates, not for '{robot.name}' ({robot.nq})")
    mu = float(meta.get("mu", 0.6) if mu is None else mu)
    if controller not in ("pd", "vc", "io"):
        raise QuadhzdError(f"controller must be 'pd', 'vc' or 'io', got {controller!r}")
    if switching is None:  # the paper's time-based pd; the virtual constraints on contact
        switching = "time" if controller == "pd" else "contact"
    if switching not in ("time", "contact"):
        raise QuadhzdError(f"switching must be 'time' or 'contact', got {switching!r}")
    if controller == "pd" and switching != "time":
        raise QuadhzdError("the pd law (eq. 10) is time-based: --switching contact needs vc or io")
    if not rate > 0:
        raise QuadhzdError(f"rate must be positive, got {rate}")
    if io_model not in IO_LINEARIZATIONS:
        raise QuadhzdError(f"io_model must be one of {', '.join(IO_LINEARIZATIONS)}, got {io_model!r}")
    kp0, kd0 = default_gains(robot)
    kp, kd = (kp0 if kp is None else float(kp)), (kd0 if kd is None else float(kd))
    mu_run = mu if scenario is None or scenario.mu is None else float(scenario.mu)
    if controller != "pd":
        r = _playback_vc(gait, robot, seconds, controller, switching, float(rate), kp, kd, mu,
                         timestep, log_rate, epsilon, io_model, scenario)
        result = _finish(gait, robot, meta, seconds, r["q0"], r["lay"], r["applied"],
                         r["errors"], r["logs"], r["fall_time"], r["fall_reason"], r["lim"],
                         kp=kp, kd=kd, feedforward=False, desired_source=r["source"],
                         bezier_error=float("nan"), timestep=timestep, mu=mu_run,
                         controller=controller, switching=switching, rate=float(rate),
                         epsilon=r["epsilon"], switches=r["switches"], timeouts=r["timeouts"])
        if log_csv is not None:
            result.write_csv(log_csv)
        if plot_png is not None:
            result.plot(plot_png)
        return result
    ref = Reference(gait, robot, desired)
    q0 = np.asarray(gait.q[0], float)
    model = build_mjcf(robot, mu=mu, timestep=timestep, pd_gains=(kp, kd), scenario=scenario,
                       start=q0)
    data = mujoco.MjData(model)
    lay = MjcfLayout.of(model, robot)
    run = None if scenario is None else scenario.bind(model, robot, lay, kp, controller, mu)
    data.qpos[:], data.qvel[:] = lay.to_mujoco(q0, gait.dq[0])
    if run is not None:
        run.start(data)
    mujoco.mj_forward(model, data)

    lim = np.asarray(robot.effort_limit, float)
    jq, jv, fq = lay.joint_qpos, lay.joint_dof, lay.free_qpos
    n_steps = int(round(seconds / timestep))
    log_every = max(1, int(round(1.0 / (log_rate * timestep))))
    h_min, sin_tilt = FALL_HEIGHT * robot.standing_height, math.sin(FALL_TILT)
    applied, errors, logs = [], [], []  # per chunk: |u| applied, joint errors, logged rows
    fall_time, fall_reason = None, ""
    for c0 in range(0, n_steps + 1, 4096):  # the reference is sampled chunk by chunk
        times = np.arange(c0, min(c0 + 4096, n_steps + 1)) * timestep
        qd, dqd, uff, _, _ = ref.sample(times)
        ctrl = kp * qd + kd * dqd + (uff if feedforward else 0.0)
        qp, qv = np.zeros((times.size, model.nq)), np.zeros((times.size, model.nv))
        us = np.zeros((times.size, len(lim)))
        done, stop = times.size, False
        for i in range(times.size):
            qpos, qvel = data.qpos, data.qvel
            fall_reason = _fallen(qpos, fq, h_min, sin_tilt)
            qp[i], qv[i] = qpos, qvel
            if fall_reason or c0 + i == n_steps:  # record the final state, apply nothing
                fall_time = float(times[i]) if fall_reason else None
                us[i] = np.clip(ctrl[i] - kp * qpos[jq] - kd * qvel[jv], -lim, lim)
                done, stop = i + 1, True
                break
            data.ctrl[:] = ctrl[i]
            if run is not None:
                run.pd_step(data, float(times[i]))  # push; noisy encoders: ctrl - kp n
            mujoco.mj_step(model, data)
            us[i] = data.actuator_force  # computed from the state at the start of the step
        n_app = done - 1 if stop else done
        applied.append(np.abs(us[:n_app]))
        errors.append(qp[:n_app][:, jq] - qd[:n_app])
        keep = [i for i in range(done) if (c0 + i) % log_every == 0 or (stop and i == done - 1)]
        logs.append((times[keep], qp[keep], qv[keep], us[keep]))
        if stop:
            break

    result = _finish(gait, robot, meta, seconds, q0, lay, applied, errors, logs, fall_time,
                     fall_reason, lim, kp=kp, kd=kd, feedforward=feedforward,
                     desired_source=ref.source, bezier_error=ref.bezier_error,
                     timestep=timestep, mu=mu_run)
    if log_csv is not None:
        result.write_csv(log_csv)
    if plot_png is not None:
        result.plot(plot_png)
    return result

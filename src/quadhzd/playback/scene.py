"""The simulated robot: the MJCF model built from the URDF (contact spheres, torque motors, the
ground), the exact map between our coordinates and MuJoCo's, and the robot's static sink."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

from ..errors import QuadhzdError, RobotModelError
from ..sim.control import default_gains

DEFAULT_FOOT_RADIUS = 0.02
# The physics step [s] of every MuJoCo run (the controllers run at their own rate, 1 kHz by
# default).  0.125 ms is where the runs converge in the step: against 62.5 us, the shipped
# Vision 60 trot under vc+ff (torque motors, semi-implicit Euler) stays within 0.05 deg pitch and
# 0.3 deg roll over 3 s at 0.125 ms, but departs by 2.7 / 4.8 deg within 1 s and 11 / 16 deg
# within 2 s at 0.5 ms (the step used before), and 0.47 / 2.2 deg over 3 s at 0.25 ms.  At 0.5 ms
# the stiff 2 ms contacts are integrated in 4 steps: the closed loop seen there was partly the
# integrator's (a trot certified in the rigid model fell there at 3.3 s and walks 10 s at full
# speed once the step is converged).
PHYSICS_TIMESTEP = 1.25e-4
CONTROL_RATE = 1000.0  # Hz: the rate of the vc, vc+ff and io controllers (the pd law runs in MuJoCo)
CONTACT_SOLREF = (0.002, 1.0)  # contact time constant [s], damping ratio (see build_mjcf)
CONTACT_SOLIMP = (0.99, 0.999, 0.001)  # contact impedance d0, d_width, width [m] (see build_mjcf)


MUJOCO_WARNINGS: list = []  # MuJoCo's warnings of this process (the last 100), see _mujoco


def _keep_warning(message):
    MUJOCO_WARNINGS.append(str(message))
    del MUJOCO_WARNINGS[:-100]


def _mujoco():
    """The mujoco module, with its warning handler replaced: MuJoCo's default one prints and
    appends to MUJOCO_LOG.TXT in the working directory (mju_user_warning, MuJoCo's "error and
    memory" API), which left that file behind in whatever folder a command ran.  The warnings
    (e.g. "Nan, Inf or huge value in QACC") are kept in :data:`MUJOCO_WARNINGS` instead; the run
    itself reports a fall or an unstable state."""
    try:
        import mujoco
    except ImportError:
        raise QuadhzdError("MuJoCo playback needs the 'mujoco' package: "
                           "pip install quadhzd[mujoco]") from None
    if mujoco.get_mju_user_warning() is not _keep_warning:
        mujoco.set_mju_user_warning(_keep_warning)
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
        _repair_inertia(link)
    for m in root.findall("mujoco"):
        root.remove(m)
    mj = ET.SubElement(root, "mujoco")
    ET.SubElement(mj, "compiler", {"discardvisual": "true", "fusestatic": "false",
                                   "inertiafromgeom": "false", "balanceinertia": "true"})
    return ET.tostring(root, encoding="unicode"), radius


INERTIA_FLOOR = 1e-9  # kg m^2: the smallest principal inertia MuJoCo is given (see _repair_inertia)


def _repair_inertia(link):
    """A link's URDF inertia that MuJoCo refuses (it needs positive principal moments; Pinocchio
    takes any): principal moments below :data:`INERTIA_FLOOR` are raised to it, in the same
    principal axes, so the mass and the centre of mass stay as written (the compiler's
    ``balanceinertia`` then mends the triangle inequality).  Example: the 1e-6 kg dummy ``base``
    link of example-robot-data's Go1, whose inertia has the moments (~0, ~0, 3e-6)."""
    el = link.find("inertial/inertia")
    if el is None:
        return
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    try:
        a = {k: float(el.get(k, "0")) for k in keys}
    except ValueError:
        return  # Pinocchio loaded it; leave a value MuJoCo will name in its own error
    inertia = np.array([[a["ixx"], a["ixy"], a["ixz"]], [a["ixy"], a["iyy"], a["iyz"]],
                        [a["ixz"], a["iyz"], a["izz"]]])
    moments, axes = np.linalg.eigh(inertia)
    if moments.min() >= INERTIA_FLOOR or not np.any(inertia):
        return  # valid, or a massless link's zero inertia (MuJoCo takes it as no inertia)
    fixed = axes @ np.diag(np.maximum(moments, INERTIA_FLOOR)) @ axes.T
    for k, (i, j) in zip(keys, ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
        el.set(k, repr(float(fixed[i, j])))


def build_spec(robot, mu=0.6, timestep=PHYSICS_TIMESTEP, foot_radius=None, solref=CONTACT_SOLREF,
               pd_gains=None, scenario=None, start=None, solimp=CONTACT_SOLIMP):
    """The :class:`mujoco.MjSpec` of :func:`build_mjcf` (before compilation); a
    :class:`quadhzd.playback.robustness.Scenario` edits it last (terrain, friction, masses; ``start``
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


def build_mjcf(robot, mu=0.6, timestep=PHYSICS_TIMESTEP, foot_radius=None, solref=CONTACT_SOLREF,
               pd_gains=None, scenario=None, start=None, solimp=CONTACT_SOLIMP):
    """A compiled :class:`mujoco.MjModel` of ``robot`` (see the module docstring).

    ``mu`` is the ground friction (foot and plane geoms both carry it), ``timestep`` the
    physics step [s] (default :data:`PHYSICS_TIMESTEP`, 0.125 ms) and ``foot_radius`` the
    contact-sphere radius (default: the URDF's foot collision sphere, else 0.02 m).
    Contacts: ``condim 3`` (point contact with friction, no torsional/rolling friction),
    elliptic (Coulomb) friction cone, ``solref`` time constant
    2 ms, damping ratio 1 (``CONTACT_SOLREF``; MuJoCo's default 20 ms lets a standing
    Vision 60 sink 3 cm into the ground, 2 ms (16 physics steps) keeps it under 1 mm) and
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


# ============================================================================ MuJoCo dynamics
def euler_rate_matrix_dot(pitch, roll, dpitch, droll):
    """d/dt E(pitch, roll) (see :func:`euler_rate_matrix`)."""
    sp, cp, sr, cr = np.sin(pitch), np.cos(pitch), np.sin(roll), np.cos(roll)
    d_p = np.array([[-cp, 0.0, 0.0], [-sr * sp, 0.0, 0.0], [-cr * sp, 0.0, 0.0]])
    d_r = np.array([[0.0, 0.0, 0.0], [cr * cp, -sr, 0.0], [-sr * cp, -cr, 0.0]])
    return d_p * dpitch + d_r * droll


SINK_SETTLE = 0.5  # s: the robot stands this long under the joint PD to measure its sink


def static_sink(robot, timestep=PHYSICS_TIMESTEP, solref=CONTACT_SOLREF, solimp=CONTACT_SOLIMP):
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


_SINKS: dict[tuple, float] = {}

"""A fixed, documented robustness suite for MuJoCo playback (``quadhzd robustness``).

::

    res = run_suite(Gait.load("gaits/vision60_walk_stable.npz"), load_robot("vision60"))
    print(res.table())
    res.write_csv("walk_robustness.csv"); res.plot("walk_robustness.png")

Every run is one :func:`quadhzd.playback.playback` of ``seconds`` (default 20 s) with one
:class:`Scenario`, under each controller (``pd``, ``vc``, ``io``, the playback defaults: time
switching for pd, contact switching and 1 kHz control for vc/io, the ``qp`` io law).  None of
the disturbances is known to the gait or its controller.

The suite (:data:`SUITE`, in this order):

=========================  ==================================================================
``nominal``                no disturbance
``push_fwd_10Ns``          push of 10 N s forward at t = 5.0 s
``push_lat_5Ns``           push of 5 N s to the left at t = 5.0 s
``push_lat_10Ns``          push of 10 N s to the left at t = 5.0 s
``step_up_1cm``            the ground rises by 1 cm at the step line
``step_down_1cm``          the ground drops by 1 cm at the step line
``step_up_2cm``            the ground rises by 2 cm at the step line
``step_down_2cm``          the ground drops by 2 cm at the step line
``payload_10pct``          10 % of the body (root link) mass added to the body
``payload_20pct``          20 % of the body mass added to the body
``friction_0.4``           ground friction mu = 0.4 (the shipped gaits were designed for 0.6)
``mass_mismatch_10pct``    every link mass and inertia times 1 + U(-0.1, 0.1), seed 0
``sensor_noise``           joint angles +N(0, 0.005 rad), body roll and pitch +N(0, 0.01 rad), seed 0
=========================  ==================================================================

What each disturbance does in the simulation (:class:`Scenario`, :class:`ScenarioRun`):

* **Push** (``push = (forward, lateral)`` [N s], at ``push_time`` = 5.0 s): a constant force
  ``impulse / window`` on the root body's centre of mass (``data.xfrc_applied``) during
  ``push_window`` = 10 ms (80 physics steps of 0.125 ms), horizontal, in the robot's heading
  frame at the start of the window (forward = the body's current yaw direction, lateral =
  positive to the robot's left).  The robot's linear momentum changes by the impulse plus what
  gravity and the contacts add over those 10 ms; Vision 60 (26.3 kg): 10 N s = 0.38 m/s.
* **Ground step** (``step`` [m], positive up): the *step line* lies across the initial heading
  ``STEP_AHEAD`` = 0.3 m ahead of the foremost foot at t = 0 (foot frames = foot-sphere
  centres, measured from the start base position along the start heading), so every foot starts
  on the start level and the front feet reach the line after 0.3 m of travel (1.5 s at the
  walk's 0.2 m/s, 0.75 s at the trot's 0.4 m/s; the hind feet about 0.45 m later).  MuJoCo's
  ground plane sits at ``z = -foot_radius`` (:func:`quadhzd.playback.build_spec`: a foot frame
  at z = 0 is a sphere resting on the plane).  *Up*: a box ``step_up`` whose top is at
  ``z = -foot_radius + step`` from the line forward.  *Down*: the robot starts on a box
  ``start_platform`` whose top is at ``z = -foot_radius + |step|`` and which ends at the line;
  the plane is ``|step|`` below it and the start state is lifted by ``|step|``
  (:meth:`ScenarioRun.start`).  Both boxes are ``STEP_LENGTH`` = 20 m long (beyond resp.
  behind the line), ``2 STEP_HALF_WIDTH`` = 20 m wide, reach ``STEP_BELOW`` = 5 cm below the
  plane, yawed with the start heading, and carry the ground's friction and contact
  parameters.  The body-height fall test stays absolute (``z``): 2 cm do not matter against
  its 0.16 m.
* **Payload** (``payload``, a fraction of the root body's mass, Vision 60: 12 kg, so 10 % =
  1.2 kg): added to the root body, its inertia scaled alike (the centre of mass unchanged);
  the model's total mass grows by ``payload x root mass``.
* **Friction** (``mu``): the friction coefficient of the ground, the step boxes and the foot
  spheres (MuJoCo uses the larger of the two geoms').
* **Link-mass mismatch** (``mass_mismatch`` = f, ``mass_seed``): every link's mass and
  inertia times ``1 + U(-f, f)``, one factor per link drawn by
  ``numpy.random.default_rng(seed)`` in MuJoCo's body order (massless foot links stay 0).
* The controller does not know payload, mismatch or friction: the ``io`` law's model of the
  dynamics (:class:`quadhzd.playback.MujocoDynamics`: M, bias and foot Jacobians at the
  measured state, or the engine probes) runs on a copy of the model with the nominal masses,
  inertias and the design friction (:attr:`ScenarioRun.controller_model`); the terrain is not
  modelled (the qp law pins the planned stance feet wherever they are; the engine probes only
  see the contacts of the current state).  ``pd`` and ``vc`` use no model.
* **Sensor noise** (``noise_joint``, ``noise_attitude`` [rad], ``noise_seed``): Gaussian
  noise on the 12 joint angles and on the body's roll and pitch; velocities, yaw and the
  contact forces of contact switching are exact.  ``vc``/``vc+ff``/``io``: the ``(q, dq)``
  given to the controller is corrupted, resampled at every control step (1 kHz), and for
  ``vc``/``vc+ff`` the
  actuators' built-in joint PD (which reads MuJoCo's true joints) is shifted by ``-kp n`` so
  that it too acts on the noisy encoders.  ``pd``: the whole law runs inside the actuators on
  the true state, so noisy encoders are emulated by ``ctrl - kp n`` (``u = kp (q_d - q - n)
  - kd (dq_d - dq)``), ``n`` resampled at ``NOISE_RATE`` (1 kHz, as the other laws' sensors)
  and held between samples, whatever the physics step; the attitude does not
  enter the pd law.  Draws: 12 joint values, then (pitch, roll), per sample.

Results (:class:`RobustnessResult`): one row per scenario and controller with ``survived``,
``time`` (the fall time, else ``seconds``), ``speed_ratio`` (mean forward speed / designed
speed), ``lateral_drift_per_m`` [m/m] and ``yaw_drift_per_m`` [rad/m] (per metre travelled
forward, NaN / null below 5 cm of travel) as :class:`quadhzd.playback.PlaybackResult` defines
them.
"""

from __future__ import annotations

import copy
import csv
import math
import os
import tempfile
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from ..errors import QuadhzdError
from ..io.files import atomic_write
from ..io.gaitfile import Gait
from ..model.robot import load_robot, robot_ref
from ..sim.pools import process_pool
from .run import playback
from .scene import CONTROL_RATE, DEFAULT_FOOT_RADIUS, PHYSICS_TIMESTEP, _strip_urdf
from .scene import _mujoco as _scene_mujoco

CONTROLLERS = ("pd", "vc", "io")  # the default set of a suite or a margin search
KNOWN_CONTROLLERS = ("pd", "vc", "vc+ff", "io")  # every law playback runs
PUSH_TIME = 5.0  # s
PUSH_WINDOW = 0.01  # s: the push's force acts over 10 ms
STEP_AHEAD = 0.3  # m: step line ahead of the foremost foot at t = 0
STEP_LENGTH = 20.0  # m: the step box beyond the line, or the start platform behind it
STEP_HALF_WIDTH = 10.0  # m
STEP_BELOW = 0.05  # m: the boxes reach this far below the ground plane
NOISE_RATE = CONTROL_RATE  # Hz: the pd law's noisy encoders are sampled as the other laws' sensors


def _mujoco():
    return _scene_mujoco()


@dataclass(frozen=True)
class StepGeometry:
    """Where a ground-step box is (world frame; ``line`` the step line's point on the start
    heading, ``ahead`` its distance from the start base position along the heading)."""

    name: str
    line: tuple
    ahead: float
    top: float
    pos: tuple
    size: tuple  # MuJoCo box half sizes (along heading, across, vertical)
    quat: tuple


@dataclass(frozen=True)
class Scenario:
    """One disturbance of a playback run (see the module docstring for what each field does).

    ``push``: (forward, lateral) impulse [N s] in the heading frame at ``push_time`` over
    ``push_window``; ``step``: ground step height [m] (+ up, - down); ``payload``: fraction of
    the root body mass added to it; ``mu``: ground friction (None: the gait's); ``mass_mismatch``
    and ``mass_seed``: every link mass and inertia times 1 + U(-f, f); ``noise_joint`` /
    ``noise_attitude``: std [rad] of the joint-angle and roll/pitch noise, ``noise_seed``.
    """

    name: str
    description: str = ""
    push: tuple = (0.0, 0.0)
    push_time: float = PUSH_TIME
    push_window: float = PUSH_WINDOW
    step: float = 0.0
    payload: float = 0.0
    mu: float | None = None
    mass_mismatch: float = 0.0
    mass_seed: int = 0
    noise_joint: float = 0.0
    noise_attitude: float = 0.0
    noise_seed: int = 0

    def __post_init__(self):
        object.__setattr__(self, "push", tuple(float(x) for x in self.push))
        checks = ((len(self.push) == 2, "push must be (forward, lateral)"),
                  (self.push_window > 0, "push_window must be > 0"),
                  (self.push_time >= 0, "push_time must be >= 0"),
                  (self.payload > -1, "payload must be > -1"),
                  (self.mu is None or self.mu > 0, "mu must be > 0"),
                  (0 <= self.mass_mismatch < 1, "mass_mismatch must be in [0, 1)"),
                  (self.noise_joint >= 0 and self.noise_attitude >= 0, "noise std must be >= 0"),
                  (abs(self.step) < 1.0, "step must be below 1 m"))
        for ok, msg in checks:
            if not ok:
                raise QuadhzdError(f"scenario {self.name!r}: {msg}")

    # ------------------------------------------------------------------ model
    @property
    def start_lift(self):
        """[m] by which the start state is raised (the start platform of a step down)."""
        return max(0.0, -float(self.step))

    def mass_factors(self, n_links):
        """(n_links,) factors of the link masses and inertias (MuJoCo body order, root first)."""
        f = np.ones(n_links)
        if self.mass_mismatch:
            rng = np.random.default_rng(self.mass_seed)
            f = 1.0 + rng.uniform(-self.mass_mismatch, self.mass_mismatch, size=n_links)
        f[0] += self.payload  # payload = fraction of the (nominal) root mass
        return f

    def step_geometry(self, robot, start=None, plane_z=None):
        """The :class:`StepGeometry` of the step box for a run from ``start`` (default the
        robot's nominal pose) with the ground plane at ``plane_z`` (default -foot radius of the
        URDF, as :func:`quadhzd.playback.build_spec`); None without a step."""
        if not self.step:
            return None
        start = np.asarray(robot.q_nominal if start is None else start, float)
        if plane_z is None:
            plane_z = -float(_strip_urdf(robot)[1] or DEFAULT_FOOT_RADIUS)
        yaw = float(start[3])
        fwd = np.array([math.cos(yaw), math.sin(yaw)])
        feet = np.asarray(robot.foot_positions(start))[:, :2]
        ahead = float(np.max((feet - start[:2]) @ fwd)) + STEP_AHEAD
        line = start[:2] + ahead * fwd
        h = abs(float(self.step))
        top = plane_z + h
        half_z = 0.5 * (h + STEP_BELOW)
        sign = 1.0 if self.step > 0 else -1.0  # up: beyond the line; down: behind it
        centre = line + sign * 0.5 * STEP_LENGTH * fwd
        return StepGeometry(name="step_up" if self.step > 0 else "start_platform",
                            line=(float(line[0]), float(line[1])), ahead=ahead, top=top,
                            pos=(float(centre[0]), float(centre[1]), top - half_z),
                            size=(0.5 * STEP_LENGTH, STEP_HALF_WIDTH, half_z),
                            quat=(math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)))

    def edit_spec(self, spec, robot, start=None):
        """Apply terrain, friction and masses to a :func:`quadhzd.playback.build_spec` spec."""
        mujoco = _mujoco()
        ground = spec.geom("ground")
        if ground is None:
            raise QuadhzdError("scenario: the MuJoCo spec has no 'ground' geom")
        contact = [ground] + [g for g in spec.geoms if g.name.endswith("_foot_contact")]
        if self.mu is not None:
            for g in contact:
                g.friction = [float(self.mu), g.friction[1], g.friction[2]]
        geo = self.step_geometry(robot, start, plane_z=float(ground.pos[2]))
        if geo is not None:
            spec.worldbody.add_geom(name=geo.name, type=mujoco.mjtGeom.mjGEOM_BOX,
                                    size=list(geo.size), pos=list(geo.pos), quat=list(geo.quat),
                                    friction=list(ground.friction), contype=ground.contype,
                                    conaffinity=ground.conaffinity, condim=ground.condim,
                                    solref=list(ground.solref), solimp=list(ground.solimp))
        if self.payload or self.mass_mismatch:
            links = [b for b in spec.bodies if b.name != spec.worldbody.name]
            for body, f in zip(links, self.mass_factors(len(links))):
                if body.mass > 0:
                    body.mass = body.mass * f
                    body.fullinertia = np.asarray(body.fullinertia) * f
        return spec

    def controller_model(self, model, mu=None):
        """What the controller believes: a copy of ``model`` with the nominal masses and
        inertias and friction ``mu`` (the design value), or ``model`` itself if unchanged."""
        if not (self.payload or self.mass_mismatch or (self.mu is not None and mu is not None)):
            return model
        mujoco = _mujoco()
        m = copy.deepcopy(model)
        f = self.mass_factors(model.nbody - 1)
        m.body_mass[1:] = model.body_mass[1:] / f
        m.body_inertia[1:] = model.body_inertia[1:] / f[:, None]
        if self.mu is not None and mu is not None:
            m.geom_friction[:, 0] = float(mu)
        mujoco.mj_setConst(m, mujoco.MjData(m))
        return m

    def bind(self, model, robot, lay, kp, controller="pd", mu=None):
        """The per-run state (:class:`ScenarioRun`) for ``model`` (built with this scenario)."""
        return ScenarioRun(self, model, robot, lay, kp, controller, mu)


class ScenarioRun:
    """A scenario during one run: the hooks :func:`quadhzd.playback.playback` calls.

    * :meth:`start` once after the initial state is set (start platform lift);
    * :meth:`apply` before every ``mj_step`` (push); :meth:`pd_step` for the pd law (push and
      noisy encoders);
    * :meth:`sense` on the controller's measurement (vc/io) and :meth:`encoders` on vc's
      command.
    """

    def __init__(self, scenario, model, robot, lay, kp, controller="pd", mu=None):
        mujoco = _mujoco()
        self.scenario, self.model, self.kp = scenario, model, float(kp)
        self.fq = lay.free_qpos
        free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
        self.root = int(model.jnt_bodyid[free[0]])
        self.dt = float(model.opt.timestep)
        self.k0 = int(round(scenario.push_time / self.dt))
        self.k1 = self.k0 + max(1, int(round(scenario.push_window / self.dt)))
        self.impulse = np.array(scenario.push, float)
        self.pushing = bool(np.any(self.impulse))
        self._force = None  # world-frame force during the window
        self.rng = np.random.default_rng(scenario.noise_seed)
        self.noisy = scenario.noise_joint > 0 or scenario.noise_attitude > 0
        self.joint_noise = np.zeros(len(lay.joint_qpos))
        self._noise_sample = -1  # the pd law's last noise sample (see pd_step)
        self.controller_model = (scenario.controller_model(model, mu) if controller == "io"
                                 else model)

    def start(self, data):
        """Raise the start state onto the start platform (step down)."""
        data.qpos[self.fq + 2] += self.scenario.start_lift

    def apply(self, data, t):
        """The push force on the root body at time ``t`` (set in the window, cleared after)."""
        if not self.pushing:
            return
        k = int(round(t / self.dt))
        if self.k0 <= k < self.k1:
            if self._force is None:  # heading frame at the start of the window
                w, x, y, z = data.qpos[self.fq + 3:self.fq + 7]
                yaw = math.atan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))
                c, s = math.cos(yaw), math.sin(yaw)
                fwd, lat = self.impulse / ((self.k1 - self.k0) * self.dt)
                self._force = np.array([c * fwd - s * lat, s * fwd + c * lat, 0.0])
            data.xfrc_applied[self.root, :3] = self._force
            data.xfrc_applied[self.root, 3:] = 0.0
        elif self._force is not None:
            data.xfrc_applied[self.root, :] = 0.0
            self._force, self.pushing = None, False

    def sense(self, q, dq):
        """The controller's measurement of our ``(q, dq)``: noisy joints and roll/pitch."""
        if not self.noisy:
            return q, dq
        s = self.scenario
        q = np.array(q, float)
        self.joint_noise = self.rng.normal(0.0, s.noise_joint, size=q.size - 6)
        q[6:] += self.joint_noise
        q[4:6] += self.rng.normal(0.0, s.noise_attitude, size=2)
        return q, dq

    def encoders(self, ctrl):
        """An actuator-PD command shifted so that the PD acts on the last noisy joints."""
        return ctrl - self.kp * self.joint_noise if self.noisy else ctrl

    def pd_step(self, data, t):
        """pd law, before ``mj_step``: the push, and noisy encoders (``ctrl -= kp n``, n drawn
        afresh at each sample of ``NOISE_RATE`` and held in between)."""
        self.apply(data, t)
        if self.noisy and self.scenario.noise_joint > 0:
            k = int(math.floor(t * NOISE_RATE + 1e-9))
            if k != self._noise_sample:
                self._noise_sample = k
                self.joint_noise = self.rng.normal(0.0, self.scenario.noise_joint,
                                                   size=data.ctrl.size)
            data.ctrl[:] -= self.kp * self.joint_noise


SUITE = (
    Scenario("nominal", "no disturbance"),
    Scenario("push_fwd_10Ns", "push 10 N s forward at 5.0 s (10 ms)", push=(10.0, 0.0)),
    Scenario("push_lat_5Ns", "push 5 N s to the left at 5.0 s (10 ms)", push=(0.0, 5.0)),
    Scenario("push_lat_10Ns", "push 10 N s to the left at 5.0 s (10 ms)", push=(0.0, 10.0)),
    Scenario("step_up_1cm", "unseen step up 1 cm, 0.3 m ahead of the front feet", step=0.01),
    Scenario("step_down_1cm", "unseen step down 1 cm, 0.3 m ahead of the front feet", step=-0.01),
    Scenario("step_up_2cm", "unseen step up 2 cm, 0.3 m ahead of the front feet", step=0.02),
    Scenario("step_down_2cm", "unseen step down 2 cm, 0.3 m ahead of the front feet", step=-0.02),
    Scenario("payload_10pct", "payload 10 % of the body mass on the body", payload=0.10),
    Scenario("payload_20pct", "payload 20 % of the body mass on the body", payload=0.20),
    Scenario("friction_0.4", "ground friction mu = 0.4", mu=0.4),
    Scenario("mass_mismatch_10pct", "every link mass and inertia x (1 + U(-0.1, 0.1)), seed 0",
             mass_mismatch=0.10, mass_seed=0),
    Scenario("sensor_noise", "noise: joints 0.005 rad, roll/pitch 0.01 rad (std), seed 0",
             noise_joint=0.005, noise_attitude=0.01, noise_seed=0),
)
SCENARIOS = {s.name: s for s in SUITE}


def select_scenarios(names=None, option="scenarios"):
    """The suite's scenarios named ``names`` (in the given order, duplicates dropped; None: all
    of :data:`SUITE`); :class:`Scenario` objects pass through.  Unknown names raise a
    :class:`QuadhzdError` naming ``option`` and the allowed names."""
    if names is None:
        return SUITE
    if isinstance(names, (str, Scenario)):
        names = [names]
    out, seen = [], set()
    for n in names:
        s = n if isinstance(n, Scenario) else SCENARIOS.get(str(n).strip())
        if s is None:
            raise QuadhzdError(f"{option}: unknown scenario {str(n).strip()!r}; allowed: "
                               + ", ".join(SCENARIOS))
        if s.name not in seen:
            seen.add(s.name)
            out.append(s)
    if not out:
        raise QuadhzdError(f"{option}: no scenario given; allowed: " + ", ".join(SCENARIOS))
    return tuple(out)


def check_controllers(names=CONTROLLERS, option="controllers"):
    """``names`` as a tuple of playback controllers (duplicates dropped); unknown names raise a
    :class:`QuadhzdError` naming ``option`` and the allowed values."""
    if isinstance(names, str):
        names = [names]
    out = []
    for n in names:
        n = str(n).strip()
        if n not in KNOWN_CONTROLLERS:
            raise QuadhzdError(f"{option}: unknown controller {n!r}; allowed: "
                               + ", ".join(KNOWN_CONTROLLERS))
        if n not in out:
            out.append(n)
    if not out:
        raise QuadhzdError(f"{option}: no controller given; allowed: "
                           + ", ".join(KNOWN_CONTROLLERS))
    return tuple(out)


# ============================================================================ results
def _num(x):
    return None if x is None or not np.isfinite(x) else float(x)


@dataclass(frozen=True)
class SuiteRow:
    """One run: ``time`` [s] the fall time or the full run, ``speed_ratio`` mean/designed
    forward speed, drifts per metre travelled forward (``yaw_drift_per_m`` in rad/m)."""

    scenario: str
    controller: str
    survived: bool
    time: float
    speed_ratio: float
    lateral_drift_per_m: float
    yaw_drift_per_m: float
    fall_reason: str = ""

    def as_dict(self):
        return {"scenario": self.scenario, "controller": self.controller,
                "survived": bool(self.survived), "time": float(self.time),
                "speed_ratio": _num(self.speed_ratio),
                "lateral_drift_per_m": _num(self.lateral_drift_per_m),
                "yaw_drift_per_m": _num(self.yaw_drift_per_m), "fall_reason": self.fall_reason}


CSV_FIELDS = [f.name for f in fields(SuiteRow)]


def _row(res, scenario, controller):
    ratio = (res.mean_speed / res.designed_speed if abs(res.designed_speed) > 1e-9
             else float("nan"))
    return SuiteRow(scenario, controller, bool(res.survived), float(res.t_end), float(ratio),
                    float(res.lateral_drift_per_m), float(res.yaw_drift_per_m), res.fall_reason)


@dataclass
class RobustnessResult:
    """The suite's rows (scenario-major, in the order of ``scenarios`` and ``controllers``)."""

    gait: str
    robot: str
    seconds: float
    controllers: tuple
    scenarios: tuple
    rows: list = field(default_factory=list)
    timestep: float = PHYSICS_TIMESTEP  # MuJoCo's physics step [s] of every run
    rate: float = CONTROL_RATE  # the controllers' rate [Hz]

    def row(self, scenario, controller):
        for r in self.rows:
            if r.scenario == scenario and r.controller == controller:
                return r
        raise KeyError((scenario, controller))

    def as_dict(self):
        """A JSON-able dict (NaN as null)."""
        return {"gait": self.gait, "robot": self.robot, "seconds": float(self.seconds),
                "physics_timestep": float(self.timestep), "control_rate": float(self.rate),
                "controllers": list(self.controllers),
                "scenarios": [asdict(s) for s in self.scenarios],
                "rows": [r.as_dict() for r in self.rows]}

    def table(self):
        """A text table: one line per run."""
        def f(x, fmt, scale=1.0):
            return "n/a" if x is None or not np.isfinite(x) else format(x * scale, fmt)

        w = max([8] + [len(s.name) for s in self.scenarios])
        lines = [f"robustness of gait '{self.gait}' on {self.robot} in MuJoCo "
                 f"({self.timestep * 1e3:.3g} ms steps, control {self.rate:g} Hz), "
                 f"{self.seconds:g} s per run",
                 f"{'scenario':<{w}}  {'ctrl':<5}  {'result':<16}  {'speed':>6}  "
                 f"{'lateral':>8}  {'yaw':>8}",
                 f"{'':<{w}}  {'':<5}  {'':<16}  {'[%]':>6}  {'[m/m]':>8}  {'[deg/m]':>8}"]
        for r in self.rows:
            res = f"survived {r.time:.2f} s" if r.survived else f"FELL at {r.time:.2f} s"
            lines.append(f"{r.scenario:<{w}}  {r.controller:<5}  {res:<16}  "
                         f"{f(r.speed_ratio, '.0f', 100.0):>6}  "
                         f"{f(r.lateral_drift_per_m, '+.3f'):>8}  "
                         f"{f(r.yaw_drift_per_m, '+.2f', 180 / math.pi):>8}")
        n_ok = sum(r.survived for r in self.rows)
        lines.append(f"survived {n_ok} of {len(self.rows)} runs")
        return "\n".join(lines)

    def write_csv(self, path):
        """The rows as CSV (columns :data:`CSV_FIELDS`; empty cells for n/a), atomically."""
        def write(fh):
            wr = csv.writer(fh)
            wr.writerow(CSV_FIELDS)
            for r in self.rows:
                d = r.as_dict()
                wr.writerow(["" if d[k] is None else d[k] for k in CSV_FIELDS])
        return atomic_write(path, write, "w")

    def plot(self, path):
        """PNG of :meth:`figure`; atomic; returns the path."""
        fig = self.figure()
        return atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=90), "wb")

    def figure(self):
        """A scenario x controller grid: green survived, else the fall time (red early, yellow
        late); each cell labelled."""
        from matplotlib import colormaps
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize
        from matplotlib.figure import Figure

        ns, nc = len(self.scenarios), len(self.controllers)
        cmap, norm = colormaps["autumn"], Normalize(0.0, self.seconds)
        img = np.ones((ns, nc, 4))
        fig = Figure(figsize=(2.0 + 1.5 * nc, 1.3 + 0.42 * ns), constrained_layout=True)
        ax = fig.subplots()
        for i, s in enumerate(self.scenarios):
            for j, c in enumerate(self.controllers):
                try:
                    r = self.row(s.name, c)
                except KeyError:
                    img[i, j] = (0.85, 0.85, 0.85, 1.0)
                    continue
                if r.survived:
                    img[i, j] = (0.30, 0.69, 0.31, 1.0)
                    ratio = ("" if not np.isfinite(r.speed_ratio)
                             else f", {100 * r.speed_ratio:.0f} %")
                    text = f"ok{ratio}"
                else:
                    img[i, j] = cmap(norm(r.time))
                    text = f"fell {r.time:.2f} s"
                ax.text(j, i, text, ha="center", va="center", fontsize=8)
        ax.imshow(img, aspect="auto", interpolation="nearest")
        ax.set_xticks(range(nc), list(self.controllers))
        ax.set_yticks(range(ns), [s.name for s in self.scenarios])
        ax.set_xticks(np.arange(nc + 1) - 0.5, minor=True)
        ax.set_yticks(np.arange(ns + 1) - 0.5, minor=True)
        ax.grid(which="minor", color="w", lw=2)
        ax.tick_params(which="minor", length=0)
        ax.set_title(f"{self.robot} / {self.gait}: {self.seconds:g} s per run "
                     "(green: survived, % of the designed speed)", fontsize=9)
        fig.colorbar(ScalarMappable(norm, cmap), ax=ax, label="fall time [s]")
        return fig


# ============================================================================ running
_CACHE: dict[tuple, tuple] = {}


def _task(gait_path, robot_ref, scenario, controller, seconds):
    """One run in a worker process (the gait and robot loaded once per process)."""
    st = os.stat(gait_path)  # a file replaced under the same name is loaded again
    key = (str(gait_path), st.st_mtime_ns, st.st_size, robot_ref)
    if key not in _CACHE:
        _CACHE.clear()
        _CACHE[key] = (Gait.load(gait_path), load_robot(robot_ref))
    gait, robot = _CACHE[key]
    return _row(playback(gait, robot, seconds=seconds, controller=controller,
                         scenario=scenario), scenario.name, controller)


def _progress_line(k, n, row):
    res = f"survived {row.time:.2f} s" if row.survived else f"fell at {row.time:.2f} s"
    speed = ("" if not np.isfinite(row.speed_ratio)
             else f", speed {100 * row.speed_ratio:.0f} % of design")
    return f"robustness [{k}/{n}] {row.scenario} / {row.controller}: {res}{speed}"


def run_suite(gait, robot, controllers=CONTROLLERS, scenarios=None, seconds=20.0, workers=1,
              progress=None):
    """Play ``gait`` on ``robot`` under every scenario x controller; a :class:`RobustnessResult`.

    ``gait``: a :class:`quadhzd.io.gaitfile.Gait` or a gait file path; ``controllers`` of
    ``pd, vc, io``; ``scenarios``: names (or :class:`Scenario` objects), None for
    :data:`SUITE`; ``seconds`` per run.  ``workers > 1`` runs one playback per task in a
    :class:`concurrent.futures.ProcessPoolExecutor` (the gait goes by file path, a Gait object
    is saved to a temporary file first; the robot is reloaded by its built-in name or URDF
    path).  ``progress(line)`` is called once per finished run.
    """
    controllers = check_controllers(controllers)
    scenarios = select_scenarios(scenarios)
    if not seconds > 0:
        raise QuadhzdError(f"seconds must be positive, got {seconds}")
    if int(workers) != workers or workers < 1:
        raise QuadhzdError(f"workers must be a positive integer, got {workers}")
    workers = int(workers)
    path = Path(gait) if isinstance(gait, (str, os.PathLike)) else None
    gait_obj = Gait.load(path) if path is not None else gait
    tasks = [(s, c) for s in scenarios for c in controllers]
    result = RobustnessResult(str(getattr(gait_obj, "gait", "gait")), robot.name, float(seconds),
                              controllers, scenarios)
    rows = {}
    if workers == 1 or len(tasks) == 1:
        for k, (s, c) in enumerate(tasks, 1):
            row = _row(playback(gait_obj, robot, seconds=seconds, controller=c, scenario=s),
                       s.name, c)
            rows[(s.name, c)] = row
            if progress is not None:
                progress(_progress_line(k, len(tasks), row))
    else:
        from concurrent.futures import as_completed

        with tempfile.TemporaryDirectory(prefix="quadhzd_robustness_") as tmp:
            if path is None:
                path = gait_obj.save(Path(tmp) / "gait.npz")
            ref = robot_ref(robot)
            # left through an exception (SIGTERM, Ctrl-C, a failed run) it ends its workers
            with process_pool(max_workers=min(workers, len(tasks))) as pool:
                futures = {pool.submit(_task, str(path), ref, s, c, float(seconds)): (s, c)
                           for s, c in tasks}
                for k, fut in enumerate(as_completed(futures), 1):
                    row = fut.result()
                    rows[(row.scenario, row.controller)] = row
                    if progress is not None:
                        progress(_progress_line(k, len(tasks), row))
    result.rows = [rows[(s.name, c)] for s, c in tasks]
    return result


__all__ = ["Scenario", "ScenarioRun", "StepGeometry", "SUITE", "SCENARIOS", "CONTROLLERS",
           "KNOWN_CONTROLLERS",
           "SuiteRow", "RobustnessResult", "run_suite", "select_scenarios", "check_controllers"]

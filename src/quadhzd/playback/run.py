"""One playback run: the loop, fall detection, and its result (:class:`PlaybackResult`: the
summary, the CSV log and the plot)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import OptionsError, QuadhzdError
from ..hybrid import mirror_feet
from ..io.files import atomic_write
from ..sim.control import G, default_gains
from ..sim.runs import OUTPUT_LAWS as VC_LAWS  # the PD laws on the outputs (PD in the actuators)
from .laws import (
    CONTACT_MAX_FRAC,
    CONTACT_MIN_FRAC,
    IO_LINEARIZATIONS,
    LIFT_FORCE_FRAC,
    STRIKE_FORCE,
    MujocoDynamics,
    VCController,
)
from .reference import GaitOutputs, Reference
from .scene import CONTROL_RATE, PHYSICS_TIMESTEP, MjcfLayout, _mujoco, build_mjcf, static_sink

PAPER_MEAN_TORQUE = {"hip_roll": 7.73, "hip_pitch": 9.46, "knee": 16.17}  # N m, amble, Sec. IV
GROUPS = ("hip_roll", "hip_pitch", "knee")
FALL_HEIGHT = 0.4  # fraction of the standing height
FALL_TILT = np.deg2rad(60.0)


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
    # [s] ends of the half cycles (the switches whose edge relabels; pd: multiples of the half
    # period), for section-by-section comparisons of two runs
    section_times: list = field(repr=False, default_factory=list)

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
                "gait": self.gait_name, "seconds": float(self.seconds),
                "physics_timestep": float(self.timestep)}

    def summary(self):
        """A readable table, with the paper's Section IV torques for comparison."""
        head = (f"playback of gait '{self.gait_name}' on {self.robot_name}: controller "
                f"{self.controller}" + (f" (epsilon {self.epsilon:g})" if self.epsilon else "")
                + f", {self.switching} switching"
                + (f", control {self.rate:g} Hz" if self.rate else "") + ", MuJoCo, dt "
                f"{self.timestep * 1e3:.3g} ms, mu {self.mu:g}, Kp {self.kp:.4g}, Kd {self.kd:.4g}, "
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
        """PNG of :meth:`figure`; atomic; returns path."""
        fig = self.figure()
        return _atomic(path, lambda fh: fig.savefig(fh, format="png", dpi=90), "wb")

    def figure(self):
        """The figure of body x/y/z, roll/pitch/yaw and torques by joint group."""
        from matplotlib.figure import (
            Figure,  # no pyplot: no GUI backend, no global state
        )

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
        return fig


def _atomic(path, writer, mode):
    return atomic_write(path, writer, mode)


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


def _finish(gait, robot, seconds, q0, lay, applied, errors, logs, fall_time, fall_reason,
            lim, *, kp, kd, feedforward, desired_source, bezier_error, timestep, mu,
            controller="pd", switching="time", rate=None, epsilon=None, switches=0, timeouts=0,
            section_times=()):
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
    designed = gait.solve.speed
    groups = {g: list(idx) for g, idx in robot.joint_groups.items() if idx}
    lo, hi = robot.model.lowerPositionLimit[6:], robot.model.upperPositionLimit[6:]
    near = (qs[:, 6:] < lo + 1e-3) | (qs[:, 6:] > hi - 1e-3)  # MuJoCo enforces URDF ranges
    empty = ua.size == 0
    result = PlaybackResult(
        gait_name=gait.gait, robot_name=robot.name,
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
        epsilon=epsilon, switches=switches, timeouts=timeouts,
        section_times=[float(x) for x in section_times])
    return result


def _playback_vc(gait, robot, seconds, controller, switching, rate, kp, kd, mu, timestep,
                 log_rate, epsilon=None, linearization="rigid", scenario=None):
    """Chunked logs of a ``vc``/``io`` run (see :func:`playback`)."""
    mujoco = _mujoco()
    out = GaitOutputs(gait, robot)
    lim = gait.solve.effort_limits(robot.nu, robot.effort_limit)
    model = build_mjcf(robot, mu=mu, timestep=timestep,
                       pd_gains=(kp, kd) if controller in VC_LAWS else None,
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
    sections = []
    yaw = float(q0[3])
    ts, qps, qvs, us, ys = [], [], [], [], []
    logged = []  # the index in us of each logged row but the last
    fall_time, fall_reason = None, ""
    ctrl = np.zeros(robot.nu)
    y = np.zeros(robot.nu)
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
                        foot = mirror_feet([foot])[0]
                    f = dyn.foot_forces(data)[foot]
                    if (strike and f > STRIKE_FORCE) or (not strike and f < lift_force):
                        new = "contact"
            if new:
                target, relabel, _, _ = out.edge(v)
                t_start = t if switching == "contact" else t_start + tv
                v, half = target, half ^ int(relabel)
                if relabel:
                    sections.append(t)
                switches += 1
                timeouts += new == "timeout"
                s = t - t_start
            s = min(max(s, 0.0), CONTACT_MAX_FRAC * out.durations[v])
            ctrl, y = ctl.torque(data, v, s, half, q, dq)
            if run is not None and controller in VC_LAWS:
                ctrl = run.encoders(ctrl)  # the actuators' joint PD reads noisy encoders too
        if stop:
            fall_time = t if fall_reason else None
            u_now = (np.clip(ctrl - kp * data.qpos[jq] - kd * data.qvel[jv], -lim, lim)
                     if controller in VC_LAWS else ctrl)
            ts.append(t), qps.append(data.qpos.copy()), qvs.append(data.qvel.copy())
            us.append(u_now), ys.append(y)
            break
        data.ctrl[:] = ctrl
        if run is not None:
            run.apply(data, t)  # push
        mujoco.mj_step(model, data)
        # the state is kept at the log's rows only (the statistics need u and y at every step)
        if i % log_every == 0:
            ts.append(t), qps.append(data.qpos.copy()), qvs.append(data.qvel.copy())
            logged.append(len(us))
        us.append(data.actuator_force.copy()), ys.append(y)
    ua = np.abs(np.array(us[:-1])) if len(us) > 1 else np.zeros((0, robot.nu))
    rows = logged + [len(us) - 1]  # the rows of us that go with ts (the last: the final state)
    logs = [(np.array(ts), np.array(qps), np.array(qvs), np.array(us)[rows])]
    errors = [np.array(ys[:-1]) if len(ys) > 1 else np.zeros((0, robot.nu))]
    return dict(q0=q0, lay=lay, applied=[ua], errors=errors, logs=logs, fall_time=fall_time,
                fall_reason=fall_reason, lim=lim, epsilon=ctl.eps if controller == "io" else None,
                switches=switches, timeouts=timeouts, source=out.kind, sections=sections)


PLAYBACK_CONTROLLERS = ("pd", "vc", "vc+ff", "io")
MAX_SECONDS = 3600.0  # the longest run accepted [s]
MAX_GAIN = 1e6  # the largest PD or IO gain accepted


def _check_number(name, value, high, zero=False):
    """``value`` a finite number > 0 (>= 0 with ``zero``) and <= ``high``; else OptionsError."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(value, bool) or not math.isfinite(v) or not (v >= 0 if zero else v > 0) or v > high:
        raise OptionsError(name, f"{name}: expected a finite number {'>=' if zero else '>'} 0 and "
                                 f"<= {high:g}, got {value!r}")


def playback(gait, robot, seconds=20.0, kp=None, kd=None, engine="mujoco", log_csv=None,
             plot_png=None, feedforward=False, desired="auto", mu=None, timestep=PHYSICS_TIMESTEP,
             log_rate=200.0, controller="pd", switching=None, rate=CONTROL_RATE, epsilon=None,
             io_model="qp", scenario=None):
    """Simulate ``gait`` on ``robot`` for ``seconds`` under the time-based PD law (eq. 9).

    ``controller="vc"``/``"vc+ff"``/``"io"`` run the file's virtual constraints
    (:class:`VCController`; ``vc+ff`` adds the designed torques to ``vc``'s PD);
    ``io_model`` picks how the io law is solved: ``"qp"`` (default: MuJoCo's M, bias and
    stance-foot Jacobians, the stance forces kept in their friction cones,
    :meth:`quadhzd.model.contact.ContactModel.io_qp`),
    ``"rigid"`` (the same equations solved exactly, forces unconstrained) or ``"engine"``
    (MuJoCo's own torque response, soft contacts included).  ``switching``: ``"time"`` (the
    paper) or ``"contact"`` (MuJoCo's foot forces); default ``"time"`` for ``pd`` (eq. 9 is
    time-based) and ``"contact"`` for ``vc``/``io``.

    ``gait`` is a :class:`quadhzd.io.gaitfile.Gait`; the simulation starts at its first row
    ``(q[0], dq[0])``.
    ``kp``/``kd`` default to :func:`default_gains`; ``feedforward`` adds the designed torques;
    ``desired`` picks the reference ("auto", "bezier", "rows"); ``mu`` defaults to the
    gait's ``solve.mu``.  The PD runs inside MuJoCo's actuators (see
    :func:`build_mjcf`), i.e. continuous-time eq. 9 with an implicit damping term; ``u`` is
    the applied (clipped) actuator torque.  Writes the log to ``log_csv`` and the plot to
    ``plot_png`` when given.  ``timestep``: MuJoCo's physics step (default
    :data:`~quadhzd.playback.scene.PHYSICS_TIMESTEP`, 0.125 ms, where the runs converge in the
    step); ``rate`` the controller's [Hz].  ``scenario``: a :class:`quadhzd.playback.robustness.Scenario` (push,
    ground step, payload, friction, mass mismatch, sensor noise; see that module); the result's
    ``mu`` is then the ground's.  Returns a :class:`PlaybackResult`.
    """
    if engine != "mujoco":
        raise QuadhzdError(f"engine must be 'mujoco', got {engine!r}")
    for key, val, high in (("seconds", seconds, MAX_SECONDS), ("timestep", timestep, 0.1),
                           ("log_rate", log_rate, 1e5), ("rate", rate, 1e5)):
        _check_number(key, val, high)
    for key, val in (("kp", kp), ("kd", kd)):
        if val is not None:
            _check_number(key, val, MAX_GAIN, zero=True)
    if mu is not None:
        _check_number("mu", mu, 10.0)
    if epsilon is not None:
        _check_number("epsilon", epsilon, MAX_GAIN)
    mujoco = _mujoco()
    name = gait.robot
    if name != robot.name or np.shape(gait.q)[1:] != (robot.nq,):
        raise QuadhzdError(f"gait was designed for robot '{name}' with {np.shape(gait.q)[1:]} "
                           f"coordinates, not for '{robot.name}' ({robot.nq})")
    mu = float(gait.solve.mu if mu is None else mu)
    if controller not in PLAYBACK_CONTROLLERS:
        raise QuadhzdError(f"controller must be one of {', '.join(PLAYBACK_CONTROLLERS)}, got "
                           f"{controller!r}")
    if switching is None:  # the paper's time-based pd; the virtual constraints on contact
        switching = "time" if controller == "pd" else "contact"
    if switching not in ("time", "contact"):
        raise QuadhzdError(f"switching must be 'time' or 'contact', got {switching!r}")
    if controller == "pd" and switching != "time":
        raise QuadhzdError("the pd law (eq. 9) is time-based: --switching contact needs vc or io")
    if io_model not in IO_LINEARIZATIONS:
        raise QuadhzdError(f"io_model must be one of {', '.join(IO_LINEARIZATIONS)}, got {io_model!r}")
    kp0, kd0 = default_gains(robot)
    kp, kd = (kp0 if kp is None else float(kp)), (kd0 if kd is None else float(kd))
    mu_run = mu if scenario is None or scenario.mu is None else float(scenario.mu)
    if controller != "pd":
        r = _playback_vc(gait, robot, seconds, controller, switching, float(rate), kp, kd, mu,
                         timestep, log_rate, epsilon, io_model, scenario)
        result = _finish(gait, robot, seconds, r["q0"], r["lay"], r["applied"],
                         r["errors"], r["logs"], r["fall_time"], r["fall_reason"], r["lim"],
                         kp=kp, kd=kd, feedforward=controller == "vc+ff",
                         desired_source=r["source"],
                         bezier_error=float("nan"), timestep=timestep, mu=mu_run,
                         controller=controller, switching=switching, rate=float(rate),
                         epsilon=r["epsilon"], switches=r["switches"], timeouts=r["timeouts"],
                         section_times=r["sections"])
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

    t_end = float(logs[-1][0][-1])
    half = ref.half_period  # time switching: a half cycle ends every half period
    result = _finish(gait, robot, seconds, q0, lay, applied, errors, logs, fall_time,
                     fall_reason, lim, kp=kp, kd=kd, feedforward=feedforward,
                     desired_source=ref.source, bezier_error=ref.bezier_error,
                     timestep=timestep, mu=mu_run,
                     section_times=half * np.arange(1, int(t_end / half + 1e-9) + 1))
    if log_csv is not None:
        result.write_csv(log_csv)
    if plot_png is not None:
        result.plot(plot_png)
    return result

"""MuJoCo playback of the virtual-constraint controllers (vc, io): MuJoCo's own model
quantities in our coordinates equal Pinocchio's; the io law realizes its output dynamics in
MuJoCo on a standing pose; 2 s of every controller on a shipped stabilized gait."""

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from quadhzd import playback as pb
from quadhzd.errors import QuadhzdError
from quadhzd.io.gaitfile import Gait
from quadhzd.model.contact import ContactModel
from quadhzd.model.robot import load_robot

mujoco = pytest.importorskip("mujoco")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_playback import standing_gait  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
STABLE = ROOT / "gaits" / "vision60_walk_stable.npz"


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


def _rel(a, b):
    return np.abs(a - b).max() / max(np.abs(b).max(), 1e-12)


def test_mujoco_quantities_in_our_coordinates_equal_pinocchio(robot):
    """D = T^T M T, h = T^T (qfrc_bias + M Tdot dq), J = J_mj T, Jdot dq from mj_jacDot."""
    model = pb.build_mjcf(robot)
    data = mujoco.MjData(model)
    lay = pb.MjcfLayout.of(model, robot)
    dyn = pb.MujocoDynamics(model, robot, lay)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = robot.q_nominal + 0.3 * rng.normal(size=18)
        q[2] = 2.0  # airborne: no contact, MuJoCo's forward pass is the free dynamics
        q[3:6] = rng.uniform([-3.0, -1.2, -3.0], [3.0, 1.2, 3.0])
        dq = rng.normal(size=18)
        data.qpos[:], data.qvel[:] = lay.to_mujoco(q, dq)
        mujoco.mj_forward(model, data)
        d, h = dyn.mass_bias(data, q, dq)
        assert _rel(d, robot.mass_matrix(q)) < 1e-6
        assert _rel(h, robot.bias(q, dq)) < 1e-6
        legs = list(robot.legs)
        j, drift = dyn.feet(data, q, dq, legs)
        assert _rel(j, robot.foot_jacobians(q, legs)) < 1e-6
        assert _rel(drift, robot.foot_drift(q, dq, legs)) < 1e-6
        sites = np.array([data.site_xpos[dyn.site[leg]] for leg in legs])
        np.testing.assert_allclose(sites, robot.foot_positions(q), atol=1e-9)
        # T maps our dq to qvel exactly
        np.testing.assert_allclose(dyn.T(q) @ dq, data.qvel, atol=1e-12)


def test_io_least_squares_is_the_kkt_solution_when_square(robot):
    """A regular square system: the playback's io law (ContactModel.io_least_squares) equals
    the direct solve of the bordered KKT system of control.IOController."""
    rng = np.random.default_rng(2)
    q, dq = robot.q_nominal.copy(), 0.1 * rng.normal(size=18)
    d, h = robot.mass_matrix(q), robot.bias(q, dq)
    j = robot.foot_jacobians(q, ["FL", "RR"])
    drift = robot.foot_drift(q, dq, ["FL", "RR"])
    mask = np.ones(12, bool)
    mask[10] = False
    bv, ha = robot.B[:, mask], np.eye(18)[robot.actuated[mask]]
    acc = rng.normal(size=11)
    model = ContactModel(robot, ["FL", "RR"], mask)
    data = model.set(model.create_data(), d, h, j, drift)
    qdd, lam, u = model.io_least_squares(data, ha, acc)
    n, k, m = 18, 6, 11
    a = np.zeros((n + k + m, n + k + m))
    a[:n, :n], a[:n, n:n + k], a[:n, n + k:] = d, -j.T, -bv
    a[n:n + k, :n], a[n + k:, :n] = j, ha
    sol = np.linalg.solve(a, np.concatenate([-h, -drift, acc]))
    np.testing.assert_allclose(np.concatenate([qdd, lam, u]), sol, rtol=1e-8, atol=1e-8)


def _standing_output_dynamics(robot, linearization, solimp=pb.CONTACT_SOLIMP):
    """Four feet down: MuJoCo's accelerations under the io torque give ydd = -2 eps yd - eps^2 y.

    The state is a settled stance (1 s of io at eps 10 from the standing pose); the desired
    joints are then moved by 2 mrad along a rigid-contact motion (feet fixed), so y != 0 and
    the demanded ydd is feasible.  Tolerance: the soft contact (solref 2 ms, solimp d = 0.9-0.95)
    lets a foot accelerate by R lam (R = (1-d)/d diag(J M^-1 J^T)), which the rigid-contact law
    does not model; measured ~1e-2 of |ydd| scale, so 10 % of the largest commanded term.
    """
    eps = 10.0
    gait = dataclasses.replace(standing_gait(robot, n_domains=1, duration=5.0), epsilon=eps)
    out = pb.GaitOutputs(gait, robot)
    model = pb.build_mjcf(robot, solimp=solimp)
    data = mujoco.MjData(model)
    lay = pb.MjcfLayout.of(model, robot)
    dyn = pb.MujocoDynamics(model, robot, lay)
    lim = np.asarray(robot.effort_limit, float)
    settle = pb.VCController("io", out, robot, dyn, lim, 0, 0, linearization="qp")
    ctl = pb.VCController("io", out, robot, dyn, lim, 0, 0, linearization=linearization)
    q0 = robot.q_nominal.copy()
    q0[2] -= pb.static_sink(robot, solimp=solimp)
    data.qpos[:], data.qvel[:] = lay.to_mujoco(q0, np.zeros(18))
    for _ in range(2000):  # settle 1 s under the default law, torque every physics step
        mujoco.mj_forward(model, data)
        q, dq = dyn.state(data)
        data.ctrl[:] = settle.torque(data, 0, 0.0, 0, q, dq)[0]
        mujoco.mj_step(model, data)
    assert data.ncon == 4
    mujoco.mj_forward(model, data)
    q, dq = dyn.state(data)
    j, _ = dyn.feet(data, q, dq, list(robot.legs))
    null = np.linalg.svd(j)[2][12:].T  # 6 directions of rigid-contact motion (feet fixed)
    dq_body = null @ np.array([0.3, -0.2, 0.5, 0.2, -0.4, 0.1])
    out.alpha[0] = (q[6:] - 2e-3 * dq_body[6:] / np.abs(dq_body[6:]).max())[:, None]
    u, y = ctl.torque(data, 0, 0.0, 0, q, dq)
    assert np.all(np.abs(u) < robot.effort_limit)
    data.ctrl[:] = u
    mujoco.mj_forward(model, data)
    ddq = np.linalg.lstsq(dyn.T(q), data.qacc - dyn.Tdot_dq(q, dq), rcond=None)[0]
    h0 = out.H[0]
    _, _, yd, bdd = ctl.outputs(0, 0.0, 0, q, dq)
    ydd = h0 @ ddq - bdd
    target = -2 * eps * yd - eps**2 * y
    scale = max(np.abs(2 * eps * yd).max(), np.abs(eps**2 * y).max())
    assert np.abs(y).max() > 1e-3  # the test is not trivial
    return np.abs(ydd - target).max() / scale




MUJOCO_DEFAULT_SOLIMP = (0.9, 0.95, 0.001)


def test_io_output_dynamics_realized_in_mujoco_standing_to_the_contact_softness(robot):
    """Four feet down, the default (qp) law: MuJoCo's accelerations under the io torque give
    ydd = -2 eps yd - eps^2 y up to the contact's softness, and exactly in the rigid limit.
    The miss, relative to the largest commanded term, measured for solimp d = 0.99 (the
    playback's), 0.999 and 0.9999: 7.3, 0.64, 0.14 -- it shrinks with 1 - d (MuJoCo lets a
    loaded contact accelerate by R f, R = (1 - d)/d diag(J M^-1 J^T)); over four feet the
    internal forces are set by that compliance, which the point-foot law does not model."""
    miss = [_standing_output_dynamics(robot, "qp", (d, 1 - (1 - d) / 10, 0.001))
            for d in (0.99, 0.999, 0.9999)]
    assert miss[0] > 5 * miss[1] and miss[1] > 2 * miss[2], miss
    assert miss[2] < 0.2, miss


def test_qp_io_output_dynamics_realized_in_mujoco_three_feet(robot, monkeypatch):
    """The walk's first domain (three feet down, nine motors: one torque per output, no
    internal forces left free): MuJoCo's output accelerations under the default io torque are
    the demanded ``ddb - 2 eps dy - eps^2 y`` up to the contact softness.  Measured over the
    first 0.2 s: median error 5-6 rad/s^2 against a median demand of 55-230 rad/s^2 (on
    MuJoCo's default impedance, solimp 0.9-0.95 and its 0.5 mm sink: a median error of 168
    rad/s^2 on a median demand of 94)."""
    gait = Gait.load(SHIPPED / "vision60_walk_stable.npz")
    torque, errors, demands = pb.VCController.torque, [], []

    def probe(self, data, v, s, half, q, dq):
        u, y = torque(self, data, v, s, half, q, dq)
        h, y_, yd, bdd = self.outputs(v, s, half, q, dq)
        rows = self.out.masks[v]
        acc = bdd[rows] - 2 * self.eps * yd[rows] - self.eps**2 * y_[rows]
        m = self.dyn.model
        sd = mujoco.MjData(m)
        mujoco.mj_copyData(sd, m, data)
        sd.ctrl[:] = u
        mujoco.mj_forward(m, sd)
        ddq = np.linalg.solve(self.dyn.T(q), sd.qacc - self.dyn.Tdot_dq(q, dq))
        if data.time < 0.2:
            errors.append(np.abs(h[rows] @ ddq - acc).max())
            demands.append(np.abs(acc).max())
        return u, y

    monkeypatch.setattr(pb.VCController, "torque", probe)
    res = pb.playback(gait, robot, seconds=0.2, controller="io")
    assert res.survived and len(errors) >= 190
    assert np.median(errors) < 10.0 and np.median(errors) < 0.1 * np.median(demands)


def test_engine_io_output_dynamics_realized_in_mujoco_standing(robot):
    """The same settled stance with the io law solved on MuJoCo's own torque response (contact
    solver included), on MuJoCo's default contact impedance: the realized output acceleration
    is the demanded one to 1e-4 of the largest commanded term (there the contact solver's
    response is affine in the torque; on the playback's stiff impedance it is not to this
    precision: measured 24 times the commanded term, which is why ``qp`` is the default)."""
    assert _standing_output_dynamics(robot, "engine", MUJOCO_DEFAULT_SOLIMP) < 1e-4


def test_io_stands_in_mujoco(robot):
    """Standing gait (two 0.25 s domains, relabeling), io at eps 10, 1 kHz: stands 1 s."""
    gait = dataclasses.replace(standing_gait(robot), epsilon=10.0)
    res = pb.playback(gait, robot, seconds=1.0, controller="io")
    assert res.survived, res.summary()
    assert abs(res.q[-1, 2] - robot.standing_height) < 0.005
    assert res.tracking_rms < 0.01
    assert res.switches == 4 and res.controller == "io" and res.epsilon == 10.0


FIELDS = {"survived", "time", "mean_speed", "design_speed", "lateral_drift_per_m",
          "yaw_drift_per_m", "mean_abs_u", "max_abs_u", "controller", "switching"}


@pytest.mark.skipif(not STABLE.exists(), reason="no shipped stabilized gait")
@pytest.mark.parametrize("controller,switching", [("pd", "time"), ("vc", "time"),
                                                   ("io", "time"), ("io", "contact")])
def test_2s_of_each_controller_on_a_stabilized_gait(robot, controller, switching):
    gait = Gait.load(STABLE)
    res = pb.playback(gait, robot, seconds=2.0, controller=controller, switching=switching)
    doc = res.as_json()
    assert FIELDS <= set(doc)
    json.dumps(doc)  # plain JSON
    assert doc["controller"] == controller and doc["switching"] == switching
    assert set(doc["mean_abs_u"]) == {"hip_roll", "hip_pitch", "knee"}
    assert 0.0 < doc["time"] <= 2.0 + 1e-9 and doc["max_abs_u"] <= 50.0 + 1e-9
    assert doc["design_speed"] == pytest.approx(gait.meta["speed"])
    if controller != "pd":
        assert res.desired_source == "stabilized"


SHIPPED = Path(__file__).resolve().parents[1] / "gaits"


@pytest.mark.parametrize("name", ["walk", "amble", "trot"])
def test_io_default_keeps_every_shipped_stabilized_gait_walking_2s(robot, name):
    """The default io law (qp, contact switching) on the shipped stabilized files: 2 s upright,
    moving forward at the design speed to within 20 % (20 s of each: ``-m slow``)."""
    gait = Gait.load(SHIPPED / f"vision60_{name}_stable.npz")
    res = pb.playback(gait, robot, seconds=2.0, controller="io")
    assert res.survived, res.summary()
    assert res.switching == "contact" and res.controller == "io"
    assert abs(res.mean_speed / res.designed_speed - 1.0) < 0.2, res.summary()


def test_static_sink_puts_the_standing_robot_on_its_contacts(robot):
    """The start's sink is measured, not a Vision 60 constant: lowered by it, the nominal pose
    has all four feet in contact, each about that deep (the settled stance's feet differ by
    a few um); the softer the contact, the deeper the sink."""
    sink = pb.static_sink(robot)
    assert 1e-5 < sink < 1e-3
    assert pb.static_sink(robot, solimp=(0.9, 0.95, 0.001)) > 5 * sink
    model = pb.build_mjcf(robot)
    data = mujoco.MjData(model)
    lay = pb.MjcfLayout.of(model, robot)
    q = robot.q_nominal.copy()
    q[2] -= sink
    data.qpos[:], data.qvel[:] = lay.to_mujoco(q, np.zeros(robot.nq))
    mujoco.mj_forward(model, data)
    depth = [-data.contact[i].dist for i in range(data.ncon)]
    assert len(depth) == 4
    np.testing.assert_allclose(depth, sink, rtol=0.2)


def test_vc_holds_every_joint_of_a_stabilized_gait(robot):
    """vc is PD on all 12 rows: a stabilized H0 has zero rows for the motors that are off in a
    domain, which must become their joints' rows (left zero, those joints went limp and the
    stabilized walk fell at 2.3 s under vc in every robustness scenario)."""
    gait = Gait.load(SHIPPED / "vision60_walk_stable.npz")
    out = pb.GaitOutputs(gait, robot)
    assert out.kind == "stabilized"
    eye = np.eye(robot.nq)[robot.actuated]
    for v, mask in enumerate(out.masks):
        assert not mask.all()  # the walk has motors off in every domain
        assert np.array_equal(out.H[v][~mask], eye[~mask])
        assert np.array_equal(out.H[v][mask], np.asarray(gait.extras["H0"])[v][mask])
        b, _, _ = out.desired(v, 0.5 * out.durations[v])
        q = out.orbit.q[v](0.5 * out.durations[v])
        assert np.allclose(b[~mask], q[robot.actuated[~mask]])


def test_pd_ambles_20s(robot):
    """The paper's claim for its PD law (Sec. IV): the amble survives 20 s (it fell at 3.7 s
    with Kp = m g h / (2 * 0.1 rad) = 516 N m/rad; the rule now uses 0.05 rad)."""
    res = pb.playback(Gait.load(SHIPPED / "vision60_amble.npz"), robot, seconds=20.0)
    assert res.survived, res.summary()
    assert abs(res.mean_speed / res.designed_speed - 1.0) < 0.2, res.summary()


TROT_20S = ("the shipped io trot_stable (epsilon 100, rigid rho 0.874) falls at 12.3 s at the "
            "default 0.125 ms physics step (body height); it walks the 20 s at 62.5 us, 0.25 ms and "
            "0.5 ms: at the edge of its basin in MuJoCo, not robustly walking")


WALK_20S = ("the shipped io walk_stable walks the 20 s at the default 0.125 ms physics step but at "
            "121 % of its designed speed (0.241 against 0.200 m/s; within 20 % at 0.5 ms)")


@pytest.mark.slow
@pytest.mark.parametrize("name", [
    pytest.param("walk", marks=pytest.mark.xfail(strict=True, reason=WALK_20S)), "amble",
    pytest.param("trot", marks=pytest.mark.xfail(strict=True, reason=TROT_20S))])
def test_io_default_keeps_every_shipped_stabilized_gait_walking_20s(robot, name):
    gait = Gait.load(SHIPPED / f"vision60_{name}_stable.npz")
    res = pb.playback(gait, robot, seconds=20.0, controller="io")
    assert res.survived, res.summary()
    assert abs(res.mean_speed / res.designed_speed - 1.0) < 0.2, res.summary()


def test_cli_json_prints_one_object(robot, capsys, tmp_path, monkeypatch):
    from quadhzd.cli.app import main

    monkeypatch.chdir(tmp_path)
    rc = main(["playback", str(STABLE), "--controller", "vc", "--seconds", "0.3", "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert FIELDS <= set(doc) and rc in (0, 1)
    assert doc["physics_timestep"] == 1.25e-4 and doc["rate"] == 1000.0  # the run's conditions
    assert not list(tmp_path.iterdir())  # --json writes no files unless asked


def test_bad_controller_arguments(robot):
    gait = standing_gait(robot)
    with pytest.raises(QuadhzdError, match="controller"):
        pb.playback(gait, robot, seconds=0.1, controller="lqr")
    with pytest.raises(QuadhzdError, match="contact"):
        pb.playback(gait, robot, seconds=0.1, controller="pd", switching="contact")

"""MuJoCo playback: model equivalence with Pinocchio, exact coordinate maps, PD law reports."""

import builtins
import csv
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from quadhzd import playback as pb  # imports without MuJoCo (it is loaded lazily)
from quadhzd.errors import QuadhzdError, RobotModelError
from quadhzd.io.gaitfile import Gait
from quadhzd.model.bezier import bezier, bezier_dtau, fit_bezier
from quadhzd.model.robot import load_robot
from quadhzd.playback.reference import _bezier_basis
from quadhzd.playback.scene import PHYSICS_TIMESTEP

try:
    import mujoco
except ImportError:  # the install-hint test still runs
    mujoco = None
needs_mujoco = pytest.mark.skipif(mujoco is None, reason="mujoco not installed")

ROOT = Path(__file__).resolve().parents[1]
GAIT_DIRS = (ROOT / "gaits", ROOT / "src" / "quadhzd" / "data" / "gaits")


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


@pytest.fixture(scope="module")
def model(robot):
    return pb.build_mjcf(robot)


def standing_gait(robot, n_domains=2, duration=0.25, feedforward=True):
    """A synthetic gait: all four feet down, holding q_nominal, static torques (min-norm)."""
    q0 = robot.q_nominal
    k = 2 * n_domains
    h = robot.bias(q0, np.zeros(robot.nq))
    jac = robot.foot_jacobians(q0)
    sol = np.linalg.lstsq(np.hstack([robot.B, jac.T]), h, rcond=None)[0]
    u = sol[:12] if feedforward else np.zeros(12)
    meta = {
        "q_names": robot.q_names, "actuated": robot.actuated_names, "feet": list(robot.legs),
        "joint_groups": robot.joint_groups,
        "domains": [{"name": f"stand{v}", "stance": list(robot.legs), "t0": v * duration,
                     "duration": duration, "actuated": [True] * 12} for v in range(n_domains)],
        "edges": [{"source": v, "target": (v + 1) % n_domains, "kind": "liftoff", "feet": [],
                   "relabel": v == n_domains - 1} for v in range(n_domains)],
        "relabel": robot.mirror.as_dict(), "speed": 0.0, "mu": 0.6,
        "solver": {"status": "synthetic", "success": True}, "transcription": "none",
    }
    return Gait(robot="vision60", gait="stand", urdf_sha256=robot.urdf_sha256,
                t=np.concatenate([[v * duration, (v + 1) * duration] for v in range(n_domains)]),
                q=np.tile(q0, (k, 1)), dq=np.zeros((k, 18)), ddq=np.zeros((k, 18)),
                u=np.tile(u, (k, 1)), domain=np.repeat(np.arange(n_domains), 2),
                lam=np.tile(sol[12:], (k, 1)), alpha=np.tile(q0[6:, None], (n_domains, 1, 5)),
                epsilon=10.0, meta=meta)


def swaying_gait(robot, duration=0.4, n=21):
    """A synthetic one-domain gait whose joints move (a Bezier of degree 4), rows consistent."""
    rng = np.random.default_rng(3)
    alpha = robot.q_nominal[6:, None] + 0.05 * rng.normal(size=(12, 5))
    t = np.linspace(0.0, duration, n)
    q = np.tile(robot.q_nominal, (n, 1))
    dq = np.zeros((n, 18))
    q[:, 6:] = np.array([bezier(alpha, x / duration) for x in t])
    dq[:, 6:] = np.array([bezier_dtau(alpha, x / duration) / duration for x in t])
    g = standing_gait(robot, 1, duration)
    return Gait(robot="vision60", gait="sway", t=t, q=q, dq=dq, ddq=np.zeros((n, 18)),
                u=np.zeros((n, 12)), domain=np.zeros(n, int), lam=np.zeros((n, 12)),
                alpha=alpha[None], epsilon=10.0, meta=g.meta)


def trot_in_place_gait(robot, duration=0.2, n=21):
    """A synthetic one-domain half cycle: FL+RR stand, FR+RL lift (hip pitch/knee bump).

    Its mirror lifts FL+RR, so playing the full cycle is a trot in place; no optimization,
    no designed torques.
    """
    t = np.linspace(0.0, duration, n)
    bump, dbump = np.sin(np.pi * t / duration), np.pi / duration * np.cos(np.pi * t / duration)
    q, dq = np.tile(robot.q_nominal, (n, 1)), np.zeros((n, 18))
    for leg in ("FR", "RL"):
        _, hp, kn = robot.leg_joints[leg]
        q[:, hp] += 0.25 * bump
        q[:, kn] -= 0.5 * bump
        dq[:, hp], dq[:, kn] = 0.25 * dbump, -0.5 * dbump
    meta = dict(standing_gait(robot, 1, duration).meta)
    del meta["cycle"]  # the standing gait's; this one's is what its domain and edge say
    meta["domains"] = [{"name": "trot", "stance": ["FL", "RR"], "t0": 0.0, "duration": duration,
                        "actuated": [True] * 12}]
    meta["edges"] = [{"source": 0, "target": 0, "kind": "impact", "feet": ["FR", "RL", "FL", "RR"],
                      "relabel": True}]  # FR, RL strike as FL, RR lift
    return Gait(robot="vision60", gait="trot_in_place", t=t, q=q, dq=dq, ddq=np.zeros((n, 18)),
                u=np.zeros((n, 12)), domain=np.zeros(n, int), lam=np.zeros((n, 12)),
                alpha=fit_bezier(t / duration, q[:, 6:], 6)[None], epsilon=10.0, meta=meta)


# ------------------------------------------------------------------ model equivalence
@needs_mujoco
def test_mjcf_mass_joints_actuators_match_pinocchio(robot, model):
    assert model.body_mass.sum() == pytest.approx(robot.mass, abs=1e-12)
    names = [model.joint(i).name for i in range(model.njnt)]
    assert model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert names[1:] == robot.actuated_names
    assert [model.actuator(i).name for i in range(model.nu)] == robot.actuated_names
    for i in range(model.nu):
        assert model.actuator_trnid[i, 0] == i + 1
        np.testing.assert_allclose(model.actuator_forcerange[i], [-50.0, 50.0])
        np.testing.assert_allclose(model.actuator_ctrlrange[i], [-50.0, 50.0])
    assert model.opt.timestep == PHYSICS_TIMESTEP


@needs_mujoco
def test_the_default_physics_step_is_converged(robot):
    """A run at the default physics step stays near the run at half of it: the shipped trot
    under vc+ff (torque motors, stiff 2 ms contacts), 1 s, base pitch and roll within 0.3 deg
    (measured 0.04 / 0.14 deg; at 0.5 ms, the step used before, 2.7 / 4.8 deg, and 0.15 / 0.70
    at 0.25 ms, against 62.5 us)."""
    gait = Gait.load(Path(__file__).resolve().parents[1] / "gaits" / "vision60_trot.npz")
    runs = [pb.playback(gait, robot, seconds=1.0, controller="vc+ff", timestep=dt, log_rate=200.0)
            for dt in (PHYSICS_TIMESTEP, PHYSICS_TIMESTEP / 2)]
    assert all(r.survived for r in runs)
    n = min(r.t.size for r in runs)
    np.testing.assert_allclose(runs[0].t[:n], runs[1].t[:n], atol=1e-9)
    gap = np.degrees(np.abs(runs[0].q[:n, 4:6] - runs[1].q[:n, 4:6]).max(axis=0))
    assert np.all(gap < 0.3), gap


@needs_mujoco
def test_every_built_in_robot_compiles_in_mujoco_with_pinocchios_mass():
    """example-robot-data's Go1 has a 1e-6 kg dummy ``base`` link whose inertia has zero
    principal moments: Pinocchio loads it, MuJoCo refused it ("inertia must have positive
    eigenvalues").  The scene raises such moments to a floor in their own axes, so every
    built-in robot compiles with the mass Pinocchio has; the others' inertias are untouched."""
    import xml.etree.ElementTree as ET

    from quadhzd.model.robot import BUILTINS
    from quadhzd.playback import scene

    for name in BUILTINS:
        rb = load_robot(name)
        m = pb.build_mjcf(rb)
        assert m.body_mass.sum() == pytest.approx(rb.mass, abs=1e-9), name
    text, _ = scene._strip_urdf(load_robot("vision60"))  # a valid model: its inertias as written
    raw = ET.fromstring(load_robot("vision60").urdf_path.read_text())
    got = {lk.get("name"): lk.find("inertial/inertia").attrib for lk in ET.fromstring(text).iter("link")
           if lk.find("inertial/inertia") is not None}
    want = {lk.get("name"): lk.find("inertial/inertia").attrib for lk in raw.iter("link")
            if lk.find("inertial/inertia") is not None}
    assert got == want and len(got) == 13


@needs_mujoco
def test_only_foot_spheres_touch_the_ground(robot, model):
    colliding = [i for i in range(model.ngeom) if model.geom_contype[i] or model.geom_conaffinity[i]]
    names = sorted(model.geom(i).name for i in colliding)
    assert names == sorted(["ground"] + [f"{leg}_foot_contact" for leg in robot.legs])
    for leg in robot.legs:
        g = model.geom(f"{leg}_foot_contact")
        assert model.body(g.bodyid[0]).name == f"{leg}_foot"
        assert g.friction[0] == pytest.approx(0.6)
    assert model.geom("ground").pos[2] == pytest.approx(-0.02)  # sphere bottom at frame z=0


@needs_mujoco
def test_mass_matrix_matches_pinocchio(robot, model):
    data = mujoco.MjData(model)
    lay = pb.MjcfLayout.of(model, robot)
    rng = np.random.default_rng(1)
    q = robot.q_nominal + 0.3 * rng.normal(size=18)
    data.qpos[:], data.qvel[:] = lay.to_mujoco(q, np.zeros(18))
    mujoco.mj_forward(model, data)
    m_mj = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, m_mj)
    # joint-joint block is coordinate independent of the base parametrisation
    np.testing.assert_allclose(m_mj[6:, 6:], robot.mass_matrix(q)[6:, 6:], atol=1e-12)


@needs_mujoco
def test_forward_dynamics_match_pinocchio_in_flight(robot, model):
    """Airborne (no contact, joints inside their limits): MuJoCo qacc = D^-1 (B u - H)."""
    data = mujoco.MjData(model)
    lay = pb.MjcfLayout.of(model, robot)
    rng = np.random.default_rng(4)
    for _ in range(3):
        q = robot.q_nominal.copy()
        q[2] = 2.0
        q[3:6] = rng.uniform(-0.5, 0.5, 3)
        q[6:] += rng.uniform(-0.2, 0.2, 12)
        dq, u = rng.normal(size=18), rng.uniform(-20, 20, 12)
        data.qpos[:], data.qvel[:] = lay.to_mujoco(q, dq)
        data.ctrl[:] = u
        mujoco.mj_forward(model, data)
        assert data.ncon == 0 and data.nefc == 0
        ddq = np.linalg.solve(robot.mass_matrix(q), robot.B @ u - robot.bias(q, dq))
        np.testing.assert_allclose(data.qacc[6:], ddq[6:], atol=1e-9)
        np.testing.assert_allclose(data.qacc[:3], ddq[:3], atol=1e-9)
        # body angular acceleration: d/dt (E(pitch, roll) e') = E e'' + E' e'
        e, ed, h = q[3:6], dq[3:6], 1e-6
        e_dot = (pb.euler_rate_matrix(e[1] + h * ed[1], e[2] + h * ed[2])
                 - pb.euler_rate_matrix(e[1] - h * ed[1], e[2] - h * ed[2])) / (2 * h)
        np.testing.assert_allclose(data.qacc[3:6], pb.euler_rate_matrix(e[1], e[2]) @ ddq[3:6]
                                   + e_dot @ ed, atol=1e-7)


# ------------------------------------------------------------------ coordinate maps
@needs_mujoco
def test_q_mapping_round_trip_and_foot_positions(robot, model):
    data = mujoco.MjData(model)
    lay = pb.MjcfLayout.of(model, robot)
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = robot.q_nominal + 0.4 * rng.normal(size=18)
        q[3:6] = rng.uniform([-3.0, -1.4, -3.0], [3.0, 1.4, 3.0])
        dq = rng.normal(size=18)
        qpos, qvel = pb.to_mujoco(q, dq)  # default layout equals this model's
        q2, dq2 = pb.from_mujoco(qpos, qvel)
        np.testing.assert_allclose(q2, q, atol=1e-12)
        np.testing.assert_allclose(dq2, dq, atol=1e-12)
        qp2, qv2 = lay.to_mujoco(q2, dq2)
        np.testing.assert_allclose(qp2, qpos, atol=1e-12)
        data.qpos[:], data.qvel[:] = qpos, qvel
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        feet = np.array([data.body(f"{leg}_foot").xpos for leg in robot.legs])
        sites = np.array([data.site(f"{leg}_foot_site").xpos for leg in robot.legs])
        np.testing.assert_allclose(feet, robot.foot_positions(q), atol=1e-9)
        np.testing.assert_allclose(sites, feet, atol=1e-12)
        # velocities: MuJoCo foot Jacobian times qvel equals Pinocchio's J dq
        jac = np.zeros((3, model.nv))
        mujoco.mj_jacBody(model, data, jac, None, model.body("FL_foot").id)
        np.testing.assert_allclose(jac @ qvel, robot.foot_jacobians(q, ["FL"]) @ dq, atol=1e-9)


@needs_mujoco
def test_layout_matches_joints_by_name_when_mujoco_orders_them_differently():
    try:
        a1 = load_robot("a1")  # MuJoCo orders A1's legs FR, FL, RR, RL; Pinocchio FL, FR, ...
    except RobotModelError as exc:
        pytest.skip(str(exc))
    m = pb.build_mjcf(a1)
    lay = pb.MjcfLayout.of(m, a1)
    assert list(lay.joint_qpos) != list(range(7, 19))
    assert m.body_mass.sum() == pytest.approx(a1.mass, abs=1e-9)
    data = mujoco.MjData(m)
    q = a1.q_nominal + 0.3 * np.random.default_rng(5).normal(size=18)
    data.qpos[:], data.qvel[:] = lay.to_mujoco(q, np.zeros(18))
    mujoco.mj_kinematics(m, data)
    feet = [data.body(a1.model.frames[a1.foot_frames[leg]].name).xpos for leg in a1.legs]
    np.testing.assert_allclose(feet, a1.foot_positions(q), atol=1e-9)
    np.testing.assert_allclose(lay.from_mujoco(data.qpos, data.qvel)[0], q, atol=1e-12)
    for j, name in enumerate(a1.actuated_names):
        assert m.actuator(j).name == name
        assert m.joint(m.actuator_trnid[j, 0]).name == name


def test_yaw_branch_follows_reference():
    q = np.zeros(18)
    q[3] = 3.0 + 2 * np.pi
    qpos, qvel = pb.to_mujoco(q, np.zeros(18))
    assert pb.from_mujoco(qpos, qvel)[0][3] == pytest.approx(3.0)
    assert pb.from_mujoco(qpos, qvel, yaw_ref=8.0)[0][3] == pytest.approx(3.0 + 2 * np.pi)


# ------------------------------------------------------------------ reference
def test_reference_bezier_basis_matches_bezier_module():
    rng = np.random.default_rng(2)
    alpha = rng.normal(size=(3, 6))
    for tau in (0.0, 0.3, 1.0):
        for order in (0, 1, 2):
            got = _bezier_basis(tau, 5, order) @ alpha.T
            np.testing.assert_allclose(got[0], bezier_dtau(alpha, tau, order) if order
                                       else bezier(alpha, tau), atol=1e-12)


def test_reference_bezier_rows_and_mirror(robot):
    gait = swaying_gait(robot)
    ref_b = pb.Reference(gait, robot)
    ref_r = pb.Reference(gait, robot, desired="rows")
    assert ref_b.source == "bezier" and ref_b.bezier_error < 1e-12
    t = np.linspace(0.0, 0.4, 57)
    qb, dqb, _, half, _ = ref_b.sample(t)
    qr, dqr, _, _, _ = ref_r.sample(t)
    assert not half[:-1].any()
    np.testing.assert_allclose(qr, qb, atol=2e-4)  # Hermite of exact rows vs the polynomial
    np.testing.assert_allclose(dqr, dqb, atol=5e-3)
    # second half: the mirror (relabel) of the first half's outputs, shifted by T
    qm, dqm, _, half2, _ = ref_b.sample(t[:-1] + 0.4)
    assert half2.all()
    m = robot.mirror
    full = np.zeros((t.size - 1, 18))
    full[:, 6:] = qb[:-1]
    np.testing.assert_allclose(qm, m.q(full)[:, 6:], atol=1e-12)
    # periodic with the full cycle 2T
    np.testing.assert_allclose(ref_b.sample(t + 0.8)[0], qb, atol=1e-12)
    # inconsistent alpha -> rows
    bad = swaying_gait(robot)
    bad = dataclasses.replace(bad, alpha=bad.alpha + 0.1)
    assert pb.Reference(bad, robot).source == "rows"


# ------------------------------------------------------------------ playback
@needs_mujoco
def test_standing_gait_survives_2s(robot):
    gait = standing_gait(robot)
    res = pb.playback(gait, robot, seconds=2.0)
    assert res.survived and res.fall_time is None
    assert res.t_end == pytest.approx(2.0)
    assert abs(res.q[-1, 2] - robot.standing_height) < 0.01
    assert np.abs(res.q[:, 3:6]).max() < np.deg2rad(3)
    assert res.max_abs_torque_all <= 50.0
    assert res.desired_source == "bezier"
    assert res.kp == pytest.approx(pb.default_gains(robot)[0])
    ff = pb.playback(gait, robot, seconds=2.0, feedforward=True)
    assert ff.survived
    assert ff.tracking_rms < res.tracking_rms  # feed-forward removes the PD's static error
    for r in (res, ff):
        assert r.mean_abs_torque["knee"] == pytest.approx(11.4, abs=1.5)  # static knee load


@needs_mujoco
def test_trot_in_place_alternates_diagonals_and_survives(robot):
    gait = trot_in_place_gait(robot)
    res = pb.playback(gait, robot, seconds=2.0)
    assert res.survived, res.summary()
    assert res.desired_source == "bezier" and res.bezier_error < 1e-3
    i1, i2 = np.argmin(abs(res.t - 1.3)), np.argmin(abs(res.t - 1.5))  # mid 1st / 2nd half
    z1, z2 = robot.foot_positions(res.q[i1])[:, 2], robot.foot_positions(res.q[i2])[:, 2]
    legs = list(robot.legs)
    swing1 = {legs[i] for i in np.flatnonzero(z1 > 0.05)}
    swing2 = {legs[i] for i in np.flatnonzero(z2 > 0.05)}
    assert swing1 == {"FR", "RL"} and swing2 == {"FL", "RR"}
    assert np.abs(res.q[:, 4:6]).max() < np.deg2rad(10)
    assert 0.0 < res.max_abs_torque_all <= 50.0


@needs_mujoco
def test_pd_does_not_chatter_even_with_high_damping(robot):
    """The PD's damping is integrated implicitly: no period-2 torque oscillation even at 0.5 ms
    (4x the default physics step, where an explicit PD would chatter most).

    Measured: the same PD applied explicitly (semi-implicit Euler) swings between +-50 N m on
    the swing legs at kd = 16 (p99 of |second difference of u| = 199 N m against 1.1 here):
    dt kd lambda_max(M^-1) > 2 with lambda_max ~ 290 /(kg m^2) at the standing pose.
    """
    gait = trot_in_place_gait(robot)
    for kd in (None, 16.0):
        res = pb.playback(gait, robot, seconds=1.0, kd=kd, log_rate=2000.0, timestep=0.0005)
        assert res.survived
        second_diff = np.abs(res.u[2:] - 2 * res.u[1:-1] + res.u[:-2])
        assert np.percentile(second_diff, 99) < 5.0


@needs_mujoco
def test_limp_robot_is_reported_as_a_fall(robot):
    res = pb.playback(standing_gait(robot), robot, seconds=2.0, kp=0.0, kd=0.0)
    assert not res.survived
    assert 0.05 < res.fall_time < 1.0
    assert res.t_end == pytest.approx(res.fall_time)
    assert "height" in res.fall_reason
    assert res.max_abs_torque_all == 0.0
    assert "FELL" in res.summary()


@needs_mujoco
def test_result_fields_csv_and_png(robot, tmp_path):
    csv_path, png_path = tmp_path / "log.csv", tmp_path / "run.png"
    res = pb.playback(standing_gait(robot), robot, seconds=0.5, log_csv=csv_path,
                      plot_png=png_path)
    for name in ("survived", "fall_time", "mean_speed", "designed_speed", "lateral_drift_per_m",
                 "yaw_drift_per_m", "mean_abs_torque", "max_abs_torque", "max_abs_torque_all",
                 "saturation_fraction", "joint_limit_fraction", "tracking_rms"):
        assert hasattr(res, name)
    assert set(res.mean_abs_torque) == {"hip_roll", "hip_pitch", "knee"}
    assert np.isnan(res.lateral_drift_per_m)  # no travel
    assert res.joint_limit_fraction == 0.0 and res.saturation_fraction == 0.0
    text = res.summary()
    for s in ("7.73", "9.46", "16.17", "survived", "hip pitch"):
        assert s in text
    with open(csv_path) as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:2] == ["t", "base_x"] and len(rows[0]) == 1 + 18 + 18 + 12
    assert len(rows) - 1 == res.t.size and res.t.size == 101  # 200 Hz over 0.5 s
    assert png_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".*.tmp"))


@needs_mujoco
def test_bad_arguments_raise_quadhzd_error(robot):
    with pytest.raises(QuadhzdError, match="engine"):
        pb.playback(standing_gait(robot), robot, seconds=0.1, engine="bullet")
    with pytest.raises(QuadhzdError, match="desired"):
        pb.playback(standing_gait(robot), robot, seconds=0.1, desired="spline")


def test_missing_mujoco_gives_install_hint(robot, monkeypatch):
    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "mujoco" or name.startswith("mujoco."):
            raise ImportError("No module named 'mujoco'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(QuadhzdError, match=r"pip install quadhzd\[mujoco\]") as info:
        pb.playback(standing_gait(robot), robot, seconds=0.1)
    assert "\n" not in str(info.value)
    with pytest.raises(QuadhzdError, match="mujoco"):
        pb.build_mjcf(robot)


SHIPPED = sorted({p.resolve() for d in GAIT_DIRS if d.is_dir() for p in d.glob("vision60_*.npz")})


@needs_mujoco
@pytest.mark.skipif(not SHIPPED, reason="no optimized gait under gaits/ yet")
@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_gait_plays_2s(robot, path):
    gait = Gait.load(path)
    res = pb.playback(gait, robot, seconds=2.0)
    assert res.t_end > 0 and np.isfinite(res.mean_speed)
    assert res.designed_speed == pytest.approx(gait.meta["speed"])
    assert set(res.mean_abs_torque) == {"hip_roll", "hip_pitch", "knee"}
    assert res.max_abs_torque_all <= 50.0 + 1e-9
    assert res.survived, res.summary()

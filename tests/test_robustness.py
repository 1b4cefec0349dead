"""The robustness suite (quadhzd.playback.robustness): every scenario does what the module docstring
says in the MuJoCo model, the hooks reach both playback loops, and run_suite / the CLI report.
Every test simulates well under a second of robot time."""

import csv
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from quadhzd import playback as pb
from quadhzd.errors import QuadhzdError
from quadhzd.io.gaitfile import Gait
from quadhzd.model.robot import load_robot
from quadhzd.playback import robustness as rb

mujoco = pytest.importorskip("mujoco")

ROOT = Path(__file__).resolve().parents[1]
STABLE = ROOT / "gaits" / "vision60_walk_stable.npz"
S = rb.SCENARIOS


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


@pytest.fixture(scope="module")
def gait():
    return Gait.load(STABLE)


def _model(robot, scenario, start=None, pd=True):
    return pb.build_mjcf(robot, pd_gains=pb.default_gains(robot) if pd else None,
                         scenario=scenario, start=start)


def _momentum(model, data):
    mujoco.mj_forward(model, data)
    mujoco.mj_subtreeVel(model, data)
    return data.subtree_linvel[1] * model.body_subtreemass[1]


def test_suite_is_the_documented_list():
    assert [s.name for s in rb.SUITE] == [
        "nominal", "push_fwd_10Ns", "push_lat_5Ns", "push_lat_10Ns", "step_up_1cm",
        "step_down_1cm", "step_up_2cm", "step_down_2cm", "payload_10pct", "payload_20pct",
        "friction_0.4", "mass_mismatch_10pct", "sensor_noise"]
    assert S["push_fwd_10Ns"].push == (10.0, 0.0) and S["push_lat_5Ns"].push == (0.0, 5.0)
    assert S["push_lat_10Ns"].push == (0.0, 10.0)
    assert all(s.push_time == 5.0 and s.push_window == 0.01 for s in rb.SUITE)
    assert [S[f"step_{d}_{h}cm"].step for h in (1, 2) for d in ("up", "down")] == \
        [0.01, -0.01, 0.02, -0.02]
    assert (S["payload_10pct"].payload, S["payload_20pct"].payload) == (0.1, 0.2)
    assert S["friction_0.4"].mu == 0.4
    assert (S["mass_mismatch_10pct"].mass_mismatch, S["mass_mismatch_10pct"].mass_seed) == (0.1, 0)
    n = S["sensor_noise"]
    assert (n.noise_joint, n.noise_attitude, n.noise_seed) == (0.005, 0.01, 0)
    for s in rb.SUITE:
        assert s.name in rb.__doc__
    assert rb.select_scenarios(["payload_10pct", "nominal", "nominal"]) == (S["payload_10pct"],
                                                                            S["nominal"])


@pytest.mark.parametrize("yaw", [0.0, 0.7])
def test_push_changes_the_momentum_by_the_impulse_in_the_heading_frame(robot, yaw):
    """In the air (no contacts): the pushed run's linear momentum minus the unpushed run's is
    the impulse, rotated by the body's yaw; the force is off again after the 10 ms window."""
    s = replace(S["push_fwd_10Ns"], push=(10.0, 5.0), push_time=0.005)
    model = _model(robot, s)
    lay = pb.MjcfLayout.of(model, robot)
    q = robot.q_nominal.copy()
    q[2], q[3] = 2.0, yaw
    runs = []
    for scen in (s, None):
        data = mujoco.MjData(model)
        data.qpos[:], data.qvel[:] = lay.to_mujoco(q, np.zeros(18))
        data.ctrl[:] = pb.default_gains(robot)[0] * q[6:]
        run = s.bind(model, robot, lay, 0.0) if scen else None
        p0 = _momentum(model, data).copy()
        for i in range(int(round(0.03 / model.opt.timestep))):  # 30 ms: the window is 5-15 ms
            if run:
                run.apply(data, i * model.opt.timestep)
            mujoco.mj_step(model, data)
        runs.append(_momentum(model, data) - p0)
        assert not np.any(data.xfrc_applied)
    dp = runs[0] - runs[1]
    c, sn = math.cos(yaw), math.sin(yaw)
    expected = np.array([10 * c - 5 * sn, 10 * sn + 5 * c, 0.0])
    np.testing.assert_allclose(dp, expected, atol=1e-3 * 11.2)
    dv = dp / model.body_subtreemass[1]
    assert np.linalg.norm(dv) == pytest.approx(np.hypot(10, 5) / robot.mass, rel=1e-3)


@pytest.mark.parametrize("controller", ["pd", "vc"])
def test_push_reaches_both_playback_loops(robot, gait, controller):
    """Standing on the walk gait's start: the momentum gained over the window exceeds the
    unpushed run's by the impulse to within 15 % (the stance feet's friction resists: measured
    10.4 % short under vc, whose PD holds every joint; the exact impulse is checked in the
    air, above)."""
    s = replace(S["push_fwd_10Ns"], push_time=0.1)
    model = pb.build_mjcf(robot)
    data = mujoco.MjData(model)
    lay = pb.MjcfLayout.of(model, robot)
    gain = []
    for scen in (s, None):
        res = pb.playback(gait, robot, seconds=0.12, controller=controller, scenario=scen,
                          log_rate=2000.0)
        i0, i1 = np.searchsorted(res.t, [0.1 - 1e-9, 0.11 - 1e-9])
        p = []
        for i in (i0, i1):
            data.qpos[:], data.qvel[:] = lay.to_mujoco(res.q[i], res.dq[i])
            p.append(_momentum(model, data).copy())
        gain.append(p[1] - p[0])
        yaw = res.q[i0, 3]  # the heading at the window's start (the unpushed run's: equal)
    dp = gain[0] - gain[1]
    assert dp[:2] @ [math.cos(yaw), math.sin(yaw)] == pytest.approx(10.0, rel=0.15)
    assert abs(dp[:2] @ [-math.sin(yaw), math.cos(yaw)]) < 0.5


@pytest.mark.parametrize("name", ["step_up_2cm", "step_down_1cm", "step_down_2cm"])
def test_ground_step_geometry(robot, gait, name):
    s = S[name]
    q0 = gait.q[0]
    model = _model(robot, s, start=q0)
    geo = s.step_geometry(robot, q0)
    gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, geo.name)
    ground = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "ground")
    assert gid >= 0 and model.geom_type[gid] == mujoco.mjtGeom.mjGEOM_BOX
    radius = pb.DEFAULT_FOOT_RADIUS
    assert model.geom_pos[ground][2] == pytest.approx(-radius)
    np.testing.assert_allclose(model.geom_pos[gid], geo.pos, atol=1e-9)
    np.testing.assert_allclose(model.geom_size[gid], geo.size, atol=1e-9)
    yaw = q0[3]
    fwd = np.array([math.cos(yaw), math.sin(yaw)])
    # the top at the documented level: plane + |step|
    assert model.geom_pos[gid][2] + model.geom_size[gid][2] == pytest.approx(-radius + abs(s.step))
    # the box's edge on the step line (beyond it for up, behind it for down)
    edge = model.geom_pos[gid][:2] - np.sign(s.step) * model.geom_size[gid][0] * fwd
    np.testing.assert_allclose(edge, geo.line, atol=1e-9)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[gid])
    np.testing.assert_allclose(rot.reshape(3, 3)[:2, 0], fwd, atol=1e-9)
    # 0.3 m ahead of the foremost foot, measured along the start heading
    ahead = (robot.foot_positions(q0)[:, :2] - q0[:2]) @ fwd
    assert geo.ahead == pytest.approx(ahead.max() + rb.STEP_AHEAD)
    np.testing.assert_allclose(geo.line, q0[:2] + geo.ahead * fwd)
    assert (geo.line - q0[:2]) @ fwd - ahead.max() == pytest.approx(0.3)
    assert model.geom_friction[gid][0] == model.geom_friction[ground][0]
    assert s.start_lift == max(0.0, -s.step)


@pytest.mark.parametrize("name", ["nominal", "step_up_2cm", "step_down_2cm"])
def test_stance_feet_rest_on_the_start_level(robot, gait, name):
    """The vc/io start (static sink) and the pd start (on the surface, within 5 ms), the joint
    PD holding the first row: the stance feet of domain 0 carry load, on the start platform
    for a step down, and their foot frames are |step| above the plane there."""
    s = S[name]
    stance = gait.meta["domains"][0]["stance"]
    kp, kd = pb.default_gains(robot)
    for static in (True, False):
        model = _model(robot, s, start=gait.q[0])
        sink = pb.static_sink(robot) if static else 0.0
        data = mujoco.MjData(model)
        lay = pb.MjcfLayout.of(model, robot)
        run = s.bind(model, robot, lay, kp)
        q0 = gait.q[0].copy()
        q0[2] -= sink
        data.qpos[:], data.qvel[:] = lay.to_mujoco(q0, gait.dq[0])
        run.start(data)
        data.ctrl[:] = kp * q0[6:] + kd * gait.dq[0][6:]  # the joint PD holds the first row
        mujoco.mj_forward(model, data)
        dyn = pb.MujocoDynamics(model, robot, lay)
        forces = dyn.foot_forces(data)
        if not sink:  # the pd start, on the surface: each stance foot loaded within 5 ms
            for _ in range(10):
                mujoco.mj_step(model, data)
                mujoco.mj_forward(model, data)
                now = dyn.foot_forces(data)
                forces = {leg: max(forces[leg], now[leg]) for leg in forces}
        assert all(forces[leg] > 1.0 for leg in stance), (sink, forces)
        level = "start_platform" if s.step < 0 else "ground"
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, level)
        touched = {int(c.geom1) for c in data.contact[:data.ncon]} | \
            {int(c.geom2) for c in data.contact[:data.ncon]}
        assert gid in touched
        if s.step > 0:
            assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "step_up") not in touched
        for leg in stance:
            assert data.site_xpos[dyn.site[leg]][2] == pytest.approx(s.start_lift - sink, abs=2e-3)


@pytest.mark.parametrize("controller", ["pd", "vc"])
def test_playback_starts_on_the_start_platform(robot, gait, controller):
    """Both loops lift the start state by |step| for a step down (vc/io: less the static sink)
    and stay upright on the platform."""
    res = pb.playback(gait, robot, seconds=0.05, controller=controller, scenario=S["step_down_2cm"])
    ref = pb.playback(gait, robot, seconds=0.05, controller=controller)
    assert res.q[0, 2] - ref.q[0, 2] == pytest.approx(0.02, abs=1e-12)
    assert res.survived and res.q[-1, 2] - ref.q[-1, 2] == pytest.approx(0.02, abs=1e-4)


def test_payload_adds_its_fraction_of_the_body_mass(robot):
    nominal = _model(robot, None)
    root = nominal.body_mass[1]
    assert root == pytest.approx(12.0)
    for name, f in (("payload_10pct", 0.1), ("payload_20pct", 0.2)):
        m = _model(robot, S[name])
        assert m.body_mass.sum() == pytest.approx(nominal.body_mass.sum() + f * root, rel=1e-12)
        assert m.body_subtreemass[1] == pytest.approx(robot.mass + f * root)
        np.testing.assert_allclose(m.body_inertia[1], (1 + f) * nominal.body_inertia[1])
        np.testing.assert_allclose(m.body_mass[2:], nominal.body_mass[2:])
        np.testing.assert_allclose(m.body_ipos, nominal.body_ipos)
        # what the io controller believes: the nominal robot
        c = S[name].controller_model(m, 0.6)
        np.testing.assert_allclose(c.body_mass, nominal.body_mass, rtol=1e-12)
        np.testing.assert_allclose(c.body_subtreemass, nominal.body_subtreemass, rtol=1e-12)


def test_mass_mismatch_is_seeded_and_bounded(robot):
    nominal = _model(robot, None)
    s = S["mass_mismatch_10pct"]
    a, b = _model(robot, s), _model(robot, s)
    np.testing.assert_array_equal(a.body_mass, b.body_mass)
    other = _model(robot, replace(s, mass_seed=1))
    assert np.any(other.body_mass != a.body_mass)
    links = nominal.body_mass > 0
    ratio = a.body_mass[links] / nominal.body_mass[links]
    assert np.all(np.abs(ratio - 1) <= 0.1) and np.all(ratio != 1.0)
    assert len(set(np.round(ratio, 12))) == links.sum()  # one factor per link
    np.testing.assert_allclose(a.body_inertia[links], nominal.body_inertia[links] * ratio[:, None])
    np.testing.assert_array_equal(a.body_mass[~links], 0.0)
    assert a.body_mass.sum() != pytest.approx(nominal.body_mass.sum(), abs=1e-6)
    np.testing.assert_allclose(s.controller_model(a).body_mass, nominal.body_mass, rtol=1e-12)


def test_friction_scenario_sets_the_ground_and_foot_friction(robot, gait):
    s = S["friction_0.4"]
    m = _model(robot, s)
    names = ["ground"] + [f"{leg}_foot_contact" for leg in robot.legs]
    for n in names:
        assert m.geom(n).friction[0] == 0.4
    up = _model(robot, replace(s, step=0.01), start=gait.q[0])
    assert up.geom("step_up").friction[0] == 0.4
    assert s.controller_model(m, 0.6).geom("ground").friction[0] == 0.6
    assert s.controller_model(m, 0.6).geom("FL_foot_contact").friction[0] == 0.6
    res = pb.playback(gait, robot, seconds=0.01, scenario=s)
    assert res.mu == 0.4


def test_sensor_noise_is_seeded_and_reproducible(robot):
    s = S["sensor_noise"]
    model = _model(robot, s)
    lay = pb.MjcfLayout.of(model, robot)
    q, dq = robot.q_nominal.copy(), np.zeros(18)
    kp = pb.default_gains(robot)[0]

    def samples(scen, n=2000):
        run = scen.bind(model, robot, lay, kp, "vc")
        out = []
        for _ in range(n):
            qn, dqn = run.sense(q, dq)
            assert dqn is dq
            np.testing.assert_allclose(run.encoders(np.zeros(12)), -kp * (qn[6:] - q[6:]))
            out.append(qn - q)
        return np.array(out)

    a, b = samples(s), samples(s)
    np.testing.assert_array_equal(a, b)
    assert np.any(samples(replace(s, noise_seed=1)) != a)
    np.testing.assert_array_equal(a[:, :4], 0.0)  # x, y, z, yaw exact
    assert a[:, 6:].std() == pytest.approx(0.005, rel=0.05)
    assert a[:, 4:6].std() == pytest.approx(0.01, rel=0.05)
    # pd: ctrl shifted by -kp n, n fresh at every 1 kHz sample and held between, seeded
    shifts = []
    dt = model.opt.timestep
    for _ in range(2):
        run, data = s.bind(model, robot, lay, kp, "pd"), mujoco.MjData(model)
        rows = []
        for t in (0.0, dt, 1e-3, 1e-3 + dt, 2e-3):
            data.ctrl[:] = 1.0
            run.pd_step(data, t)
            rows.append((data.ctrl - 1.0) / -kp)
        shifts.append(np.array(rows))
    np.testing.assert_array_equal(shifts[0], shifts[1])
    np.testing.assert_array_equal(shifts[0][0], shifts[0][1])  # within one sample: held
    np.testing.assert_array_equal(shifts[0][2], shifts[0][3])
    assert np.all(shifts[0][0] != shifts[0][2]) and np.all(shifts[0][2] != shifts[0][4])
    # nothing when there is no noise
    quiet = S["nominal"].bind(model, robot, lay, kp, "vc")
    assert quiet.sense(q, dq)[0] is q


@pytest.mark.parametrize("controller", ["pd", "vc"])
def test_noisy_playback_is_reproducible(robot, gait, controller):
    s = S["sensor_noise"]
    a = pb.playback(gait, robot, seconds=0.1, controller=controller, scenario=s)
    b = pb.playback(gait, robot, seconds=0.1, controller=controller, scenario=s)
    c = pb.playback(gait, robot, seconds=0.1, controller=controller)
    np.testing.assert_array_equal(a.q, b.q)
    assert np.abs(a.q - c.q).max() > 1e-6


def test_run_suite_rows_csv_png(robot, tmp_path):
    lines = []
    res = rb.run_suite(STABLE, robot, controllers=("pd", "vc"),
                       scenarios=["nominal", "payload_20pct"], seconds=0.5, progress=lines.append)
    assert [(r.scenario, r.controller) for r in res.rows] == [
        ("nominal", "pd"), ("nominal", "vc"), ("payload_20pct", "pd"), ("payload_20pct", "vc")]
    assert len(lines) == 4 and all("robustness [" in x for x in lines)
    doc = json.loads(json.dumps(res.as_dict()))
    assert {"scenario", "controller", "survived", "time", "speed_ratio", "lateral_drift_per_m",
            "yaw_drift_per_m"} <= set(doc["rows"][0])
    assert [s["name"] for s in doc["scenarios"]] == ["nominal", "payload_20pct"]
    assert (doc["physics_timestep"], doc["control_rate"]) == (1.25e-4, 1000.0)
    assert "0.125 ms steps, control 1000 Hz" in res.table()
    for r in res.rows:
        assert r.survived and r.time == pytest.approx(0.5)
        assert 0.2 < r.speed_ratio < 2.0
    assert "payload_20pct" in res.table()
    csv_path, png = res.write_csv(tmp_path / "r.csv"), res.plot(tmp_path / "r.png")
    with open(csv_path) as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 4 and table[1]["controller"] == "vc"
    assert float(table[0]["speed_ratio"]) == pytest.approx(res.rows[0].speed_ratio)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.csv", "r.png"]  # no temp files


def test_run_suite_workers_match_a_serial_run(robot, gait):
    kw = dict(controllers=("pd",), scenarios=["nominal", "sensor_noise"], seconds=0.2)
    serial = rb.run_suite(gait, robot, **kw)
    parallel = rb.run_suite(gait, robot, workers=2, **kw)
    assert [r.as_dict() for r in parallel.rows] == [r.as_dict() for r in serial.rows]


def test_cli_json_prints_one_object(capsys, tmp_path, monkeypatch):
    from quadhzd.cli.app import main

    monkeypatch.chdir(tmp_path)
    rc = main(["robustness", str(STABLE), "--controller", "pd", "--scenarios",
               "nominal,step_down_1cm", "--seconds", "0.3", "--json"])
    out = capsys.readouterr()
    doc = json.loads(out.out)
    assert rc == 0 and len(doc["rows"]) == 2 and doc["files"] == []
    assert out.err.count("robustness [") == 2
    assert not list(tmp_path.iterdir())  # --json writes no files unless asked


def test_cli_writes_csv_and_png(capsys, tmp_path):
    from quadhzd.cli.app import main

    rc = main(["robustness", str(STABLE), "--controller", "pd", "--scenarios", "nominal",
               "--seconds", "0.2", "-o", str(tmp_path / "out")])
    assert rc == 0
    stem = STABLE.stem
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        f"{stem}_robustness.csv", f"{stem}_robustness.png"]
    assert "nominal" in capsys.readouterr().out


def test_bad_names_and_outputs(robot, gait, capsys, tmp_path):
    from quadhzd.cli.app import main

    with pytest.raises(QuadhzdError,
                       match="controllers: unknown controller 'lqr'; allowed: pd, vc, vc\\+ff, io"):
        rb.run_suite(gait, robot, controllers=("pd", "lqr"), seconds=0.1)
    with pytest.raises(QuadhzdError,
                       match="scenarios: unknown scenario 'quake'; allowed: nominal"):
        rb.run_suite(gait, robot, scenarios=["quake"], seconds=0.1)
    for argv, msg in ((["--controller", "pd,lqr"],
                       "--controller: unknown controller 'lqr'; allowed: pd, vc, vc+ff, io"),
                      (["--scenarios", "nominal,quake"],
                       "--scenarios: unknown scenario 'quake'; allowed: nominal, push_fwd_10Ns"),
                      (["--controller", ","], "--controller: no controller given"),
                      (["--seconds", "0"], "--seconds: must be > 0"),
                      (["--workers", "0"], "--workers: must be >= 1")):
        assert main(["robustness", str(STABLE)] + argv) == 2
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1
    # never overwrite the input: an output path that resolves to it is refused
    src = tmp_path / "walk.npz"
    src.write_bytes(STABLE.read_bytes())
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "walk_robustness.csv").symlink_to(src)
    assert main(["robustness", str(src), "--seconds", "0.1", "-o", str(tmp_path / "out")]) == 2
    assert "is the input file" in capsys.readouterr().err
    assert src.read_bytes() == STABLE.read_bytes()
    with pytest.raises(QuadhzdError, match="push_window"):
        rb.Scenario("x", push_window=0.0)

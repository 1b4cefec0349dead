"""The typed gait (issue 28, item 2): a frozen Gait of typed parts, a version-3 file that holds
them, today's files (versions 1 and 2) read and written back without loss, the sizes of any
robot (a Solo-12 gait round-trips with its own names and frames), and the flat ``meta``/``extras``
views the stability code still reads."""

import dataclasses
import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from quadhzd.errors import GaitFileError
from quadhzd.hybrid import GaitCycle, trot
from quadhzd.io.gaitfile import Gait, example_gait
from quadhzd.io.parts import Layout, Provenance, RecordedOrbit, SolveInfo, StabilizedController, same
from quadhzd.model.mirror import Mirror
from quadhzd.model.robot import load_robot

ROOT = Path(__file__).resolve().parents[1]
TODAY = sorted((ROOT / "gaits").glob("*.npz")) + sorted((ROOT / "tests" / "data").glob("*.npz")) + sorted(
    (ROOT / "src" / "quadhzd" / "data" / "gaits").glob("*.npz"))
STABLE = [p for p in TODAY if p.stem.endswith("_stable")]


def _raw(path):
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def _assert_fields_equal(a, b):
    """Every field of two gaits (and of each part) equal, named on failure."""
    for f in dataclasses.fields(Gait):
        if not f.compare:
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if dataclasses.is_dataclass(x) and not isinstance(x, GaitCycle):
            for g in dataclasses.fields(x):
                assert same(getattr(x, g.name), getattr(y, g.name)), f"{f.name}.{g.name}"
        assert same(x, y), f.name
    assert a == b


def test_the_typed_parts_are_frozen_and_the_arrays_read_only():
    g = Gait.load(STABLE[0])
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.epsilon = 3.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.solve.mu = 0.1
    with pytest.raises(ValueError, match="read-only"):
        g.q[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        g.controller.H0[0, 0, 0] = 1.0
    with pytest.raises(TypeError, match="view of a frozen Gait"):
        g.meta["law"] = "vc"
    with pytest.raises(TypeError, match="view of a frozen Gait"):
        g.extras["H0"] = np.zeros(3)
    back = pickle.loads(pickle.dumps(g))  # as a worker process receives it: equal, and read-only
    assert back == g and not back.q.flags.writeable and not back.controller.orbit.q.flags.writeable
    # another content is another gait
    other = dataclasses.replace(g, epsilon=20.0)
    assert other.epsilon == 20.0 and g.epsilon != 20.0 and other != g
    assert other.source == "<Gait>" and other.source_sha256 is None  # no longer the file read


@pytest.mark.parametrize("path", TODAY, ids=[f"{p.parent.name}/{p.name}" for p in TODAY])
def test_todays_files_load_and_round_trip(tmp_path, path):
    """Every gait of gaits/, tests/data and the package loads (format 1, 2 or 3) into typed
    parts; written (format 3) and read again it is equal in every field, and writing it again
    changes nothing."""
    g = Gait.load(path)
    assert g.format_version in (1, 2, 3)
    assert isinstance(g.layout, Layout) and isinstance(g.cycle, GaitCycle) and isinstance(g.mirror, Mirror)
    assert isinstance(g.solve, SolveInfo) and isinstance(g.provenance, Provenance)
    assert (g.controller is not None) == path.stem.endswith("_stable")
    back = Gait.load(g.save(tmp_path / "v3.npz"))
    assert back.format_version == 3
    _assert_fields_equal(g, back)
    assert back.meta == g.meta  # the flat view too
    first, again = _raw(tmp_path / "v3.npz"), _raw(back.save(tmp_path / "again.npz"))
    assert set(first) == set(again)
    for k in first:
        np.testing.assert_array_equal(first[k], again[k], err_msg=k)


@pytest.mark.parametrize("path", STABLE, ids=[f"{p.parent.name}/{p.name}" for p in STABLE])
def test_a_stabilized_file_round_trips_through_the_typed_gait(tmp_path, path):
    """The stabilized controller decoded once, into its typed part: H0 on the recorded orbit,
    the law, the certificate, the fixed point, the BMI's record; every field equal after a
    version-3 file."""
    g = Gait.load(path)
    c, raw = g.controller, _raw(path)
    V, nu, nq = len(g.cycle.domains), g.layout.nu, g.layout.nq
    assert c.law in ("io", "vc+ff") and g.law == c.law
    x_star, xi = (c.x_star, c.xi) if c.law == "io" else (c.law_x_star, c.law_xi)  # vc+ff: the law's
    assert c.H0.shape == (V, nu, nq) and x_star.shape == (2 * nq,) and xi.ndim == 1
    assert isinstance(c.orbit, RecordedOrbit) and c.orbit.q.shape == (c.orbit.t.size, nq)
    np.testing.assert_array_equal(c.orbit.q, raw["orbit_q"])
    structure = "xi_structure" if c.law == "io" else "law_xi_structure"
    np.testing.assert_array_equal(getattr(c, structure), raw[structure])
    assert c.eig_before.dtype == complex and c.bmi_log_json == str(raw["bmi_log_json"])
    stored = json.loads(str(raw["meta_json"]))
    assert c.certificate == (stored["stability"] if g.format_version < 3
                             else stored["controller"]["certificate"])
    assert c.stable is c.certificate["stable"]
    back = Gait.load(g.save(tmp_path / "stable.npz"))
    for f in dataclasses.fields(StabilizedController):
        assert same(getattr(c, f.name), getattr(back.controller, f.name)), f.name
    _assert_fields_equal(g, back)
    meta = json.loads(str(_raw(tmp_path / "stable.npz")["meta_json"]))
    assert meta["controller"] == {"law": c.law, "certificate": c.certificate}
    assert "stability" not in meta and "law" not in meta


# ------------------------------------------------------------------ the robot's own sizes
def synthetic_gait(robot, cycle=None, rows=4, with_controller=True):
    """A gait of ``robot`` built from its typed parts (its layout, mirror and standing pose), not
    dynamically consistent: what it tests is the sizes and names the file keeps."""
    cycle = cycle or trot()
    V, nq, nu = len(cycle.domains), robot.nq, robot.nu
    durations = tuple(0.1 + 0.02 * v for v in range(V))
    t = np.concatenate([np.linspace(s, s + d, rows) for s, d in zip(np.cumsum((0.0,) + durations[:-1]), durations)])
    domain = np.repeat(np.arange(V), rows)
    rng = np.random.default_rng(7)
    q = np.tile(robot.q_nominal, (t.size, 1)) + 0.01 * rng.normal(size=(t.size, nq))
    q[:, 0] = 0.3 * t
    lam = np.zeros((t.size, 3 * len(robot.legs)))
    lam[:, 2::3] = 20.0
    alpha = np.tile(robot.q_nominal[6:, None], (V, 1, 5))
    controller = None
    if with_controller:
        n = 5 * V
        orbit = RecordedOrbit(t=np.linspace(0.0, t[-1], n), q=np.tile(robot.q_nominal, (n, 1)),
                              dq=np.zeros((n, nq)), ddq=np.zeros((n, nq)), domain=np.repeat(np.arange(V), 5),
                              u=np.ones((n, nu)))
        controller = StabilizedController(law="vc+ff", certificate={"status": "stabilized", "stable": True},
                                          H0=np.tile(np.eye(nq)[6:], (V, 1, 1)), orbit=orbit,
                                          law_xi=np.zeros(3), law_xi_structure=np.zeros((3, 3), int),
                                          law_x_star=np.concatenate([robot.q_nominal, np.zeros(nq)]))
    return Gait(robot=robot.name, gait=cycle.name, urdf_sha256=robot.urdf_sha256, t=t, q=q,
                dq=np.zeros_like(q), ddq=np.zeros_like(q), u=np.zeros((t.size, nu)), domain=domain, lam=lam,
                alpha=alpha, epsilon=15.0, durations=durations, layout=Layout.of_robot(robot), cycle=cycle,
                mirror=robot.mirror,
                solve=SolveInfo(status="synthetic", success=True, speed=0.3, mu=0.8, transcription="none",
                                effort_limit=tuple(float(x) for x in robot.effort_limit), nodes=(rows,) * V),
                controller=controller)


@pytest.mark.parametrize("name", ["solo12", "go2"])
def test_a_gait_of_another_robot_round_trips_with_its_own_sizes(tmp_path, name):
    robot = load_robot(name)
    g = synthetic_gait(robot)
    assert g.layout.nq == robot.nq and g.layout.nu == robot.nu
    assert list(g.layout.q_names) == robot.q_names and g.foot_frames == robot.foot_frame_names
    back = Gait.load(g.save(tmp_path / f"{name}.npz"))
    _assert_fields_equal(g, back)
    assert back.robot == name and list(back.layout.actuated) == robot.actuated_names
    assert back.foot_frames == robot.foot_frame_names  # Solo-12's HL_FOOT, not a Vision 60 name
    assert back.controller.orbit.u.shape[1] == robot.nu and back.law == "vc+ff"
    np.testing.assert_array_equal(back.solve.effort_limits(robot.nu, 50.0), robot.effort_limit)
    meta = json.loads(str(_raw(tmp_path / f"{name}.npz")["meta_json"]))
    assert meta["layout"]["q_names"] == robot.q_names and meta["solve"]["nodes"] == [4] * 4


def test_solo12_names_reach_the_views_and_the_summary(tmp_path):
    robot = load_robot("solo12")
    g = Gait.load(synthetic_gait(robot).save(tmp_path / "solo.npz"))
    assert g.meta["q_names"][6:9] == ["FL_HAA", "FL_HFE", "FL_KFE"]
    assert g.meta["foot_frames"]["RL"] == "HL_FOOT"
    assert g.actuated_q_columns() == list(range(6, 18))
    assert "solo12" in g.summary() and "nq 18, nu 12" in g.summary()


def test_the_sizes_are_the_gaits_not_eighteen_and_twelve(tmp_path):
    """A gait with a 19th coordinate (a joint without a motor) round-trips: nothing in io/ assumes
    18 coordinates; its arrays are checked against its own layout."""
    g = example_gait()
    lay = g.layout
    layout = Layout(lay.q_names + ("tail",), lay.actuated, lay.feet, lay.joint_groups, foot_frames=lay.foot_frames)
    m = g.mirror
    mirror = Mirror(np.append(m.q_perm, 18), np.append(m.q_sign, 1.0), m.u_perm, m.u_sign, m.foot_perm)
    pad = [np.hstack([a, np.full((a.shape[0], 1), 0.1)]) for a in (g.q, g.dq, g.ddq)]
    wide = dataclasses.replace(g, q=pad[0], dq=pad[1], ddq=pad[2], layout=layout, mirror=mirror,
                               controller=StabilizedController(x_star=np.zeros(38)))
    back = Gait.load(wide.save(tmp_path / "wide.npz"))
    assert back == wide and back.q.shape[1] == 19 and back.controller.x_star.shape == (38,)
    with pytest.raises(GaitFileError, match=r"field 'q' has shape \(22, 18\), expected \(K=22, 19\) "
                                            r"\(layout.q_names\)"):
        dataclasses.replace(wide, q=g.q)
    with pytest.raises(GaitFileError, match=r"field 'x_star' has shape \(36,\), expected \(38,\)"):
        dataclasses.replace(wide, controller=StabilizedController(x_star=np.zeros(36)))
    with pytest.raises(GaitFileError, match=r"field 'mirror.q_perm' must be a permutation of 0..18"):
        dataclasses.replace(wide, mirror=g.mirror)


# ------------------------------------------------------------------ typed construction
@pytest.mark.parametrize("change, needle", [
    (dict(durations=(0.1,)), "field 'durations' has 1 entries, expected 2"),
    (dict(durations=(0.1, 0.2)), "field 'durations[0]'.duration 0.1 s differs from its rows' time span"),
    (dict(alpha=np.zeros((3, 12, 6))), "field 'alpha' has shape (3, 12, 6), expected (2, 12, M+1)"),
    (dict(solve="fast"), "field 'solve' must be a SolveInfo, got str"),
    (dict(controller={"H0": 1}), "field 'controller' must be a StabilizedController or None"),
    (dict(other={"speed": 1.0}), "field 'other' holds 'speed', a key of the typed parts"),
    (dict(extra_arrays={"H0": np.zeros(3)}), "extra field 'H0' is an array of the controller"),
    (dict(extra_arrays={"q": np.zeros(3)}), "extra field name 'q' is not allowed"),
])
def test_a_typed_gait_that_disagrees_with_itself_is_refused_in_one_line(change, needle):
    with pytest.raises(GaitFileError) as exc:
        dataclasses.replace(example_gait(), **change)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("<Gait>: ") and needle in msg, msg


@pytest.mark.parametrize("make, needle", [
    (lambda: SolveInfo(status="x", success=True, speed=0.3, mu=0.0, transcription="t"),
     "SolveInfo: field 'mu' must be a friction coefficient > 0 and <= 10, got 0"),
    (lambda: SolveInfo(status="x", success="yes", speed=0.3, mu=0.5, transcription="t"),
     "SolveInfo: field 'success' must be true or false"),
    (lambda: SolveInfo(status="x", success=True, speed=0.3, mu=0.5, transcription="t", record={"cost": 1}),
     "SolveInfo: field 'record' holds 'cost', which is a field of its own"),
    (lambda: SolveInfo(status="x", success=True, speed=0.3, mu=0.5, transcription="t", effort_limit=[1, -2]),
     "SolveInfo: field 'effort_limit[1]' must be a finite number > 0"),
    (lambda: StabilizedController(H0=np.zeros((2, 12, 18))), "has H0 but not the recorded orbit"),
    (lambda: StabilizedController(law="fast"), "field 'law' is 'fast', expected one of io, vc, vc+ff, pd"),
    (lambda: StabilizedController(), "holds nothing"),
    (lambda: StabilizedController(xi=np.array([1.0, np.nan])), "field 'xi' has a non-finite value"),
    (lambda: RecordedOrbit(t=np.arange(3.0), q=np.zeros((3, 18)), dq=np.zeros((2, 18)), ddq=np.zeros((3, 18)),
                           domain=np.zeros(3, int)), "field 'orbit_dq' has 2 rows, expected 3"),
    (lambda: Layout(("a",) * 7, ("b",), ("FL",), {"g": (1,)}),
     "field 'joint_groups.g' must list actuated indices 0..0"),
    (lambda: Provenance(created=3), "Provenance: field 'created' must be a string"),
])
def test_a_part_with_a_bad_value_is_refused_naming_its_field(make, needle):
    with pytest.raises(GaitFileError) as exc:
        make()
    assert "\n" not in str(exc.value) and needle in str(exc.value), str(exc.value)


def test_typed_parts_and_the_stored_form_are_not_mixed():
    g = example_gait()
    with pytest.raises(TypeError, match="not both"):
        Gait(robot=g.robot, gait=g.gait, t=g.t, q=g.q, dq=g.dq, ddq=g.ddq, u=g.u, domain=g.domain, lam=g.lam,
             alpha=g.alpha, epsilon=g.epsilon, meta=g.meta, solve=g.solve)
    with pytest.raises(TypeError, match="missing the typed part 'cycle'"):
        Gait(robot=g.robot, gait=g.gait, t=g.t, q=g.q, dq=g.dq, ddq=g.ddq, u=g.u, domain=g.domain, lam=g.lam,
             alpha=g.alpha, epsilon=g.epsilon, layout=g.layout, mirror=g.mirror, solve=g.solve)


# ------------------------------------------------------------------ the flat views
def test_the_flat_meta_is_a_view_whose_certificate_is_the_controllers(tmp_path):
    """The stabilizer builds a gait from a flat meta, then records its checks into
    ``meta["stability"]``: that dict is the controller's certificate, so the record reaches the
    file it writes."""
    g = Gait.load(STABLE[0])
    flat = dict(g.meta)
    flat["stability"] = {"status": "running"}
    out = Gait(robot=g.robot, gait=g.gait, urdf_sha256=g.urdf_sha256, t=g.t, q=g.q, dq=g.dq, ddq=g.ddq, u=g.u,
               domain=g.domain, lam=g.lam, alpha=g.alpha, epsilon=g.epsilon, meta=flat, extras=g.extras)
    assert out.controller.certificate == {"status": "running"} and out.controller.H0.shape == g.controller.H0.shape
    st = out.meta["stability"]
    assert st is out.controller.certificate
    st.update(status="stabilized", stable=True, checks=[{"push": 0.01, "converged": True}])
    assert out.meta.setdefault("stability", {}) is st
    back = Gait.load(out.save(tmp_path / "out.npz"))
    assert back.controller.certificate == {"status": "stabilized", "stable": True,
                                           "checks": [{"push": 0.01, "converged": True}]}
    assert back.law == "io"
    assert g.controller.certificate["status"] != "running"  # the input's own is untouched


def test_the_flat_views_hold_what_version_2_held():
    path = STABLE[0]
    g, raw = Gait.load(path), _raw(path)
    stored = json.loads(str(raw["meta_json"]))
    view = g.meta
    assert set(view) == set(stored)
    for key in stored:
        if key not in ("domains", "edges", "mean_speed"):
            assert view[key] == stored[key], key
    assert [d["duration"] for d in view["domains"]] == [d["duration"] for d in stored["domains"]]
    assert view["mean_speed"] == pytest.approx(stored["mean_speed"], abs=1e-12)
    assert [(e["source"], e["target"], e["kind"], e["feet"], e["relabel"]) for e in view["edges"]] == [
        (e["source"], e["target"], e["kind"], e["feet"], e["relabel"]) for e in stored["edges"]]
    extras = {k: v for k, v in raw.items() if k not in ("format_version", "robot", "urdf_sha256", "gait", "t", "q",
                                                         "dq", "ddq", "u", "domain", "lam", "alpha", "epsilon",
                                                         "meta_json")}
    assert set(g.extras) == set(extras)
    for k, v in extras.items():
        np.testing.assert_array_equal(g.extras[k], v, err_msg=k)
        assert g.extras[k].dtype == v.dtype, k


def test_the_controllers_arrays_are_named_alike_in_sim_and_io():
    """``quadhzd.sim.runs.CONTROLLER_EXTRAS`` (what the stability code drops from a gait it
    certifies for another law) is the list of the controller part's arrays."""
    from quadhzd.io.stored import CONTROLLER_EXTRAS as IO
    from quadhzd.sim.runs import CONTROLLER_EXTRAS as SIM

    assert sorted(SIM) == sorted(IO) and len(set(IO)) == len(IO)
    g = Gait.load(STABLE[0])
    assert set(g.controller.arrays()) <= set(IO)


def test_info_says_what_the_certificate_holds(capsys):
    """`quadhzd info` on the shipped stabilized trot: the rate before and after and the physics
    check stored with it (this io result measures worse than its input in MuJoCo, and says so)."""
    from quadhzd.cli import main

    assert main(["info", str(Path(__file__).parents[1] / "gaits" / "vision60_trot_stable.npz")]) == 0
    out = capsys.readouterr().out
    assert "rate 2.413 -> 0.8742, 2 BMI iteration(s)" in out
    assert "quick scenarios, input 5 of 7: worse than its input" in out
    assert "(io, 10 s, physics step not recorded)" in out  # a check from before the step was stored


def test_info_prints_the_physics_step_of_the_check(tmp_path, capsys):
    """A physics check records the step its runs used, and `info` prints it."""
    from quadhzd.io.gaitfile import _certificate_lines as certificate_lines
    from quadhzd.playback.validate import PhysicsCheck

    chk = PhysicsCheck("quick", "vc+ff", 10.0, before={"nominal": True}, after={"nominal": True})
    doc = chk.as_dict()
    assert (doc["physics_timestep"], doc["control_rate"]) == (1.25e-4, 1000.0)
    lines = certificate_lines({"physics": doc})
    assert any("(vc+ff, 10 s, 0.125 ms steps): survived 1 of 1" in x for x in lines), lines


def test_info_says_how_far_the_feedback_was_shrunk():
    """A certificate with the least-feedback stage prints |xi| before and after and the rate it
    keeps; one without prints no such line."""
    from quadhzd.io.gaitfile import _certificate_lines

    st = {"rho_before": 1.537, "rho_after": 0.87, "iterations": 2,
          "least": {"norm_before": 1.4268, "norm_after": 0.85323, "target": 0.9}}
    lines = _certificate_lines(st)
    assert "  feedback |xi| 1.427 -> 0.8532: the smallest that keeps the rate below 0.9" in lines
    assert not any("feedback" in x for x in _certificate_lines({"rho_after": 0.87}))


def test_info_says_which_certified_candidate_was_written():
    from quadhzd.io.gaitfile import _certificate_lines

    st = {"rho_after": 0.87, "choice": {"mode": "quick", "chosen": 0, "candidates": [
        {"norm": 1.36, "rate": 0.866, "score": 5}, {"norm": 0.81, "rate": 0.867, "score": 3}]}}
    line = [x for x in _certificate_lines(st) if "written" in x]
    assert line == ["  written: |xi| 1.36, of the certified candidates the one that survives most "
                    "in MuJoCo (scenarios survived: |xi| 1.36: 5, |xi| 0.81: 3)"]

"""The gait result file: exact round trip, one-line errors, atomic save, full-cycle mirror."""

import dataclasses
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from quadhzd.errors import GaitFileError
from quadhzd.io.gaitfile import FORMAT_VERSION, REQUIRED_FIELDS, Gait, contact_summary, example_gait, friction_ratio
from quadhzd.io.parts import StabilizedController

ARRAYS = ("t", "q", "dq", "ddq", "u", "domain", "lam", "alpha")
SHIPPED = Path(__file__).resolve().parents[1] / "gaits"


@pytest.fixture
def gait():
    """The example gait with a controller's arrays (no H0: those need an orbit) and two extras."""
    g = example_gait()
    controller = StabilizedController(
        xi=np.linspace(0.0, 1.0, 7), eig_after=np.array([0.8877, -0.1507 + 0.8661j, -0.1507 - 0.8661j]),
        bmi_log_json=json.dumps([{"iter": 1, "rho": 1.1}]))
    return dataclasses.replace(g, controller=controller,
                               extra_arrays={"grid": np.eye(12, 18), "note": np.array("kept as written")})


def _raw(path):
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def _write_raw(path, fields):
    np.savez(path, **fields)


def _assert_one_line(exc, *needles):
    msg = str(exc.value)
    assert "\n" not in msg, msg
    for n in needles:
        assert n in msg, msg


def test_round_trip_exact(tmp_path, gait):
    path = gait.save(tmp_path / "trot.npz")
    back = Gait.load(path)
    for name in ARRAYS:
        a, b = getattr(gait, name), getattr(back, name)
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(a, b)
    assert (back.robot, back.gait, back.urdf_sha256, back.epsilon) == (
        gait.robot, gait.gait, gait.urdf_sha256, gait.epsilon)
    assert back.meta == gait.meta
    assert back == gait
    assert set(back.extras) == set(gait.extras) == {"xi", "eig_after", "bmi_log_json", "grid", "note"}
    for name, arr in gait.extras.items():
        assert back.extras[name].dtype == arr.dtype
        np.testing.assert_array_equal(back.extras[name], arr)
    # saving the loaded gait again gives the same arrays
    again = _raw(back.save(tmp_path / "again.npz"))
    first = _raw(path)
    assert set(again) == set(first)
    for k in first:
        np.testing.assert_array_equal(again[k], first[k])


def test_numpy_alone_reads_the_documented_fields(tmp_path, gait):
    raw = _raw(gait.save(tmp_path / "g.npz"))
    assert set(REQUIRED_FIELDS) <= set(raw)
    assert int(raw["format_version"]) == FORMAT_VERSION == 3
    assert raw["robot"].shape == () and str(raw["robot"]) == "vision60"
    k = raw["t"].shape[0]
    assert raw["q"].shape == (k, 18) and raw["u"].shape == (k, 12) and raw["lam"].shape == (k, 12)
    meta = json.loads(str(raw["meta_json"]))
    assert list(meta) == ["layout", "cycle", "mirror", "domains", "step_period", "mean_speed", "solve",
                          "controller", "provenance"]
    assert len(meta["layout"]["q_names"]) == raw["q"].shape[1] and len(meta["layout"]["actuated"]) == 12
    assert len(meta["domains"]) == len(meta["cycle"]["domains"]) == raw["alpha"].shape[0]
    assert sum(d["duration"] for d in meta["domains"]) == pytest.approx(raw["t"][-1] - raw["t"][0])
    assert meta["step_period"] == pytest.approx(raw["t"][-1] - raw["t"][0])
    assert {"speed", "mu", "transcription", "solver"} <= set(meta["solve"])
    assert {"status", "success", "cost"} <= set(meta["solve"]["solver"])
    assert {"created", "quadhzd_version"} <= set(meta["provenance"])
    assert set(meta["mirror"]) == {"q_perm", "q_sign", "u_perm", "u_sign", "foot_perm"}


def test_missing_file_and_not_npz(tmp_path):
    with pytest.raises(GaitFileError) as exc:
        Gait.load(tmp_path / "nope.npz")
    _assert_one_line(exc, "nope.npz", "no such file")
    txt = tmp_path / "text.npz"
    txt.write_text("hello, not a zip\n")
    with pytest.raises(GaitFileError) as exc:
        Gait.load(txt)
    _assert_one_line(exc, "text.npz")
    npy = tmp_path / "arr.npz"
    with open(npy, "wb") as fh:
        np.save(fh, np.zeros(3))
    with pytest.raises(GaitFileError) as exc:
        Gait.load(npy)
    _assert_one_line(exc, "arr.npz", ".npy")


@pytest.mark.parametrize("keep", [0.3, 0.6, 0.95])
def test_truncated_file(tmp_path, gait, keep):
    path = gait.save(tmp_path / "g.npz")
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(GaitFileError) as exc:
        Gait.load(path)
    _assert_one_line(exc, "g.npz")


def test_corrupt_member(tmp_path, gait):
    path = gait.save(tmp_path / "g.npz")
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("q.npy")
    # flip bytes inside q's data: the zip CRC check fails when the member is read
    start = info.header_offset + 30 + len(info.filename) + 200
    data[start:start + 16] = bytes(16)
    path.write_bytes(bytes(data))
    with pytest.raises(GaitFileError) as exc:
        Gait.load(path)
    _assert_one_line(exc, "g.npz", "'q'")


@pytest.mark.parametrize("field", REQUIRED_FIELDS)
def test_missing_field(tmp_path, gait, field):
    raw = _raw(gait.save(tmp_path / "g.npz"))
    del raw[field]
    _write_raw(tmp_path / "bad.npz", raw)
    with pytest.raises(GaitFileError) as exc:
        Gait.load(tmp_path / "bad.npz")
    _assert_one_line(exc, "bad.npz", f"'{field}'")


@pytest.mark.parametrize("field, shape, expected", [
    ("u", (22, 11), "expected (K=22, 12)"),
    ("q", (22, 17), "expected (K=22, 18)"),
    ("dq", (21, 18), "expected (K=22, 18)"),
    ("domain", (20,), "expected (K=22,)"),
    ("lam", (22, 13), "expected (K=22, 12) (meta 'layout.feet' names 4 feet)"),
    ("alpha", (2, 11, 6), "expected (V, 12, M+1)"),
])
def test_wrong_shape(tmp_path, gait, field, shape, expected):
    raw = _raw(gait.save(tmp_path / "g.npz"))
    raw[field] = np.zeros(shape, dtype=raw[field].dtype)
    _write_raw(tmp_path / "bad.npz", raw)
    with pytest.raises(GaitFileError) as exc:
        Gait.load(tmp_path / "bad.npz")
    _assert_one_line(exc, "bad.npz", f"field '{field}' has shape {shape}", expected)


def test_bad_version(tmp_path, gait):
    raw = _raw(gait.save(tmp_path / "g.npz"))
    raw["format_version"] = np.array(7)
    _write_raw(tmp_path / "v7.npz", raw)
    with pytest.raises(GaitFileError) as exc:
        Gait.load(tmp_path / "v7.npz")
    assert str(exc.value) == (f"{tmp_path / 'v7.npz'}: format_version 7 is not supported "
                              "(this quadhzd reads 1, 2 and 3)")


def test_object_array_rejected(tmp_path, gait):
    raw = _raw(gait.save(tmp_path / "g.npz"))
    raw["junk"] = np.array([{"a": 1}, None], dtype=object)
    np.savez(tmp_path / "obj.npz", allow_pickle=True, **raw)
    with pytest.raises(GaitFileError) as exc:
        Gait.load(tmp_path / "obj.npz")
    _assert_one_line(exc, "obj.npz", "'junk'", "object")
    # and a Gait refuses to carry one, given in the stored form or as a typed part
    with pytest.raises(GaitFileError) as exc:
        Gait(**_kwargs(gait), extras={"junk": np.array([None], dtype=object)})
    _assert_one_line(exc, "'junk'")
    with pytest.raises(GaitFileError) as exc:
        dataclasses.replace(gait, extra_arrays={"junk": np.array([None], dtype=object)})
    _assert_one_line(exc, "'junk'", "object")


def _kwargs(g):
    return dict(robot=g.robot, gait=g.gait, urdf_sha256=g.urdf_sha256, t=g.t, q=g.q, dq=g.dq,
                ddq=g.ddq, u=g.u, domain=g.domain, lam=g.lam, alpha=g.alpha, epsilon=g.epsilon,
                meta=g.meta)


@pytest.mark.parametrize("mutate, needle", [
    (lambda m: m.pop("mirror"), "lacks key 'mirror'"),
    (lambda m: m["mirror"].update(q_perm=list(range(17)) + [0]), "meta 'mirror.q_perm' must be a permutation"),
    (lambda m: m["mirror"].update(foot_perm=[1, 2, 3, 0]), "meta 'mirror.foot_perm' is not an involution"),
    (lambda m: m["domains"].pop(), "meta 'domains' must be a list of 2 domains"),
    (lambda m: m["domains"][0].update(stance=["XX"]), "meta 'domains[0]'.stance must list names from meta "
                                                      "'layout.feet'"),
    (lambda m: m["domains"][1].update(duration=0.5), "meta 'domains[1]'.duration 0.5 s differs"),
    (lambda m: m["cycle"]["edges"][0].update(kind="bounce"), "meta 'cycle': cycle 'example': 'edges[0].kind'"),
    (lambda m: m["domains"][0].update(stance=["FL", "FR"]), "meta 'cycle' domain 0 (diag) stands on"),
    (lambda m: m["layout"].update(actuated=["a"] * 11), "(meta 'layout.actuated' names 11 motors)"),
    (lambda m: m["layout"].pop("feet"), "lacks key 'layout.feet'"),
    (lambda m: m.update(step_period=0.5), "meta 'step_period' 0.5 differs from t[-1] - t[0]"),
    (lambda m: m["solve"]["solver"].pop("success"), "meta 'solve.solver' must be an object with at least"),
    (lambda m: m["solve"]["solver"].update(iterations="many"), "meta 'solve.solver.iterations' must be an integer"),
    (lambda m: m["solve"].update(mu=0), "meta 'solve.mu' must be a friction coefficient > 0"),
    (lambda m: m["solve"].update(nodes=[3]), "meta 'solve.nodes' must be a list of 2 node counts"),
    (lambda m: m.pop("solve"), "lacks key 'solve'"),
    (lambda m: m.update(controller={"law": "sway"}), "meta 'controller.law' is 'sway', expected one of"),
    (lambda m: m.update(other={"cycle": 1}), "meta 'other.cycle' is the key of a part"),
    (lambda m: m.update(speed=0.3), "unknown key 'speed'"),
    (lambda m: m["solve"].update(sped=0.3), "meta 'solve.sped' is not a key of solve (expected effort_limit, mu,"),
    (lambda m: m["layout"].update(legs=[]), "meta 'layout.legs' is not a key of layout"),
])
def test_bad_meta(tmp_path, gait, mutate, needle):
    """A version-3 file's meta_json, broken: one line naming the key by its path."""
    raw = _raw(gait.save(tmp_path / "g.npz"))
    meta = json.loads(str(raw["meta_json"]))
    mutate(meta)
    raw["meta_json"] = np.array(json.dumps(meta))
    _write_raw(tmp_path / "bad.npz", raw)
    with pytest.raises(GaitFileError) as exc:
        Gait.load(tmp_path / "bad.npz")
    _assert_one_line(exc, "bad.npz", needle)


@pytest.mark.parametrize("mutate, needle", [
    (lambda m: m.pop("relabel"), "lacks key 'relabel'"),
    (lambda m: m["relabel"].update(q_perm=list(range(17)) + [0]), "meta 'relabel.q_perm' must be a permutation"),
    (lambda m: m["relabel"].update(foot_perm=[1, 2, 3, 0]), "foot_perm"),
    (lambda m: m["domains"].pop(), "domains"),
    (lambda m: m["domains"][0].update(stance=["XX"]), "domains[0]"),
    (lambda m: m["edges"][0].update(kind="bounce"), "edges[0]"),
    (lambda m: m["edges"][1].update(target=5), "edges[1]"),
    (lambda m: m.update(actuated=["a"] * 11), "(meta 'actuated' names 11 motors)"),
    (lambda m: m.update(step_period=0.5), "step_period"),
    (lambda m: m["solver"].pop("success"), "meta 'solver' must be an object"),
    (lambda m: m["solver"].update(success="yes"), "meta 'solver.success' must be true or false"),
    (lambda m: m.update(law=["io"]), "meta 'law' must be a string"),
    (lambda m: m.update(stability=[]), "meta 'stability' must be an object"),
])
def test_bad_meta_of_a_version_2_file(tmp_path, mutate, needle):
    """Today's files (version 2, flat meta_json) are read with the messages they had."""
    raw = _raw(SHIPPED / "vision60_walk_stable.npz")
    meta = json.loads(str(raw["meta_json"]))
    mutate(meta)
    raw["meta_json"] = np.array(json.dumps(meta))
    _write_raw(tmp_path / "bad.npz", raw)
    with pytest.raises(GaitFileError) as exc:
        Gait.load(tmp_path / "bad.npz")
    _assert_one_line(exc, "bad.npz", needle)


def test_meta_not_json_and_domain_out_of_range(tmp_path, gait):
    raw = _raw(gait.save(tmp_path / "g.npz"))
    bad = dict(raw, meta_json=np.array("{not json"))
    _write_raw(tmp_path / "j.npz", bad)
    with pytest.raises(GaitFileError) as exc:
        Gait.load(tmp_path / "j.npz")
    _assert_one_line(exc, "j.npz", "'meta_json'", "JSON")
    dom = raw["domain"].copy()
    dom[3] = 2
    _write_raw(tmp_path / "d.npz", dict(raw, domain=dom))
    with pytest.raises(GaitFileError) as exc:
        Gait.load(tmp_path / "d.npz")
    _assert_one_line(exc, "d.npz", "'domain'")
    t = raw["t"].copy()
    t[5] = -1.0
    _write_raw(tmp_path / "t.npz", dict(raw, t=t))
    with pytest.raises(GaitFileError) as exc:
        Gait.load(tmp_path / "t.npz")
    _assert_one_line(exc, "t.npz", "'t'", "non-decreasing")


def test_save_is_atomic(tmp_path, gait, monkeypatch):
    path = gait.save(tmp_path / "trot.npz")
    before = path.read_bytes()
    changed = example_gait(speed=0.9)

    real_savez = np.savez

    def broken_savez(file, *args, **kwargs):
        # write part of an archive, then die mid-way
        file.write(b"PK\x03\x04 half an archive")
        raise RuntimeError("disk full")

    monkeypatch.setattr(np, "savez", broken_savez)
    with pytest.raises(RuntimeError, match="disk full"):
        changed.save(path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trot.npz"]
    monkeypatch.setattr(np, "savez", real_savez)
    changed.save(path)
    assert Gait.load(path).solve.speed == 0.9
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trot.npz"]


def test_full_cycle_mirror_and_time(gait):
    k = gait.t.size
    p, s = gait.mirror.q_perm, gait.mirror.q_sign
    np.testing.assert_array_equal(p[p], np.arange(18))
    np.testing.assert_array_equal(s * s[p], np.ones(18))
    np.testing.assert_array_equal(gait.mirror_q(gait.mirror_q(gait.q)), gait.q)
    np.testing.assert_array_equal(gait.mirror_u(gait.mirror_u(gait.u)), gait.u)
    np.testing.assert_array_equal(gait.mirror_lam(gait.mirror_lam(gait.lam)), gait.lam)

    t, q, dq, u, lam, dom = gait.full_cycle(n_half=3)
    assert t.shape == (3 * k,) and q.shape == (3 * k, 18) and lam.shape == (3 * k, 12)
    assert np.all(np.diff(t) >= 0)
    for h in (1, 2):  # boundary rows coincide in time: continuous
        assert t[h * k] == pytest.approx(t[h * k - 1])
    assert t[-1] - t[0] == pytest.approx(3 * gait.step_period)
    dx = gait.q[-1, 0] - gait.q[0, 0]
    # second half is the mirror, shifted in time and x
    np.testing.assert_allclose(q[k:2 * k, 1:], gait.mirror_q(gait.q)[:, 1:])
    np.testing.assert_allclose(q[k:2 * k, 0], gait.q[:, 0] + dx)
    np.testing.assert_allclose(u[k:2 * k], gait.mirror_u(gait.u))
    # third half: mirror applied twice is the original, shifted by two half cycles
    np.testing.assert_allclose(q[2 * k:, 1:], gait.q[:, 1:])
    np.testing.assert_allclose(q[2 * k:, 0], gait.q[:, 0] + 2 * dx)
    np.testing.assert_allclose(dq[2 * k:], gait.dq)
    np.testing.assert_allclose(lam[2 * k:], gait.lam)
    np.testing.assert_array_equal(dom, np.tile(gait.domain, 3))
    # x is continuous across the half-cycle seam (the example's x is linear in time)
    assert q[k, 0] == pytest.approx(q[k - 1, 0])
    # stance in the mirrored half: FL+RR becomes FR+RL
    st = gait.full_cycle_stance(2)
    assert list(st[k]) == [False, True, True, False] and list(st[0]) == [True, False, False, True]


def test_mirrored_forces_negate_fy(gait):
    m = gait.mirror_lam(gait.lam).reshape(-1, 4, 3)
    f = gait.lam.reshape(-1, 4, 3)
    np.testing.assert_array_equal(m[:, 0], f[:, 1] * [1, -1, 1])  # FL <- FR
    np.testing.assert_array_equal(m[:, 3], f[:, 2] * [1, -1, 1])  # RR <- RL


def test_desired_outputs_follow_bezier(gait):
    d0 = gait.domain == 0
    tl = gait.t[d0] - gait.t[d0][0]
    y = gait.desired_outputs(tl, 0)
    assert y.shape == (tl.size, 12)
    np.testing.assert_allclose(y, gait.q[d0][:, 6:], atol=1e-4)  # fitted to the joints
    y0, dy0, ddy0 = gait.desired_outputs(0.0, 1, derivatives=True)
    assert y0.shape == dy0.shape == ddy0.shape == (12,)
    np.testing.assert_allclose(y0, gait.alpha[1][:, 0])
    with pytest.raises(IndexError):
        gait.desired_outputs(0.0, 2)


def test_friction_ratio_leaves_out_a_foot_lifting_off():
    """At a designed lift-off both force components vanish: 1e-10 N over 1e-30 N is not a
    friction ratio.  Loaded feet keep theirs; swing feet are NaN."""
    lam = np.zeros((3, 12))
    lam[:, 0:3] = [[30.0, 40.0, 100.0], [3.0, 4.0, 50.0], [1e-10, 0.0, 1e-30]]  # FL lifts at k = 2
    lam[:, 9:12] = [10.0, 0.0, 200.0]  # RR stands
    stance = np.array([[True, False, False, True]] * 3)
    fn, ratio = friction_ratio(lam, stance)
    assert ratio[0, 0] == pytest.approx(0.5) and ratio[1, 0] == pytest.approx(0.1)
    assert np.isnan(ratio[2, 0]) and fn[2, 0] == 1e-30  # the force is reported, its ratio is not
    assert np.isnan(fn[:, 1]).all() and np.isnan(ratio[:, 1]).all()
    assert contact_summary(lam, stance) == (1e-30, pytest.approx(0.5))
    assert contact_summary(np.zeros((2, 12)), np.zeros((2, 4), bool)) == (0.0, 0.0)


def test_summary_and_success(gait):
    text = gait.summary()
    for needle in ("trot", "vision60", "diag", "FL+RR", "step period 0.3", "hip roll",
                   "knee", "min normal force", "|f_t|/f_n", "xi", "eig_after", "status"):
        assert needle in text, needle
    assert gait.success is True
    assert len(text.splitlines()) >= 8


def test_meta_is_strict_json_and_numpy_values_are_accepted(tmp_path):
    g = example_gait()
    meta = dict(g.meta, solver=dict(g.meta["solver"], cost=float("inf"),
                                    wall_time=np.float64(1.5), iterations=np.int64(3)),
                options={"range": (0.7, 1.4), "grid": np.arange(3)})
    g2 = Gait(robot=g.robot, gait=g.gait, t=g.t, q=g.q, dq=g.dq, ddq=g.ddq, u=g.u,
              domain=g.domain, lam=g.lam, alpha=g.alpha, epsilon=g.epsilon, meta=meta)
    assert g2.solve.cost is None and g2.solve.iterations == 3 and g2.solve.wall_time == 1.5
    assert g2.solve.options == {"range": [0.7, 1.4], "grid": [0, 1, 2]}
    raw = _raw(g2.save(tmp_path / "g.npz"))
    text = str(raw["meta_json"])
    assert "Infinity" not in text and "NaN" not in text
    back = json.loads(text)
    assert "cost" not in back["solve"]["solver"] and back["solve"]["solver"]["iterations"] == 3
    assert back["solve"]["options"] == {"range": [0.7, 1.4], "grid": [0, 1, 2]}
    assert list(back["solve"]["options"]) == ["range", "grid"]  # key order kept
    assert Gait.load(tmp_path / "g.npz").meta == g2.meta
    assert Gait.load(tmp_path / "g.npz") == g2
    assert "cost None" in g2.summary()

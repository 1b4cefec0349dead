"""``quadhzd export``: the controller export of a gait file (quadhzd.io.export).

The round trip rebuilds the actuated joints' q(t) from the exported JSON alone, with the
Bezier polynomials evaluated here from the documented basis and normalization (not with
quadhzd's Bezier code), and matches the gait file's rows.
"""

import csv
import hashlib
import json
import shutil
import subprocess
from math import comb
from pathlib import Path

import numpy as np
import pytest

from quadhzd.cli.app import main
from quadhzd.io.gaitfile import Gait

GAITS = Path(__file__).resolve().parents[1] / "src" / "quadhzd" / "data" / "gaits"
NOMINAL = GAITS / "vision60_walk.npz"
TROT = GAITS / "vision60_trot.npz"
STABLE = GAITS / "vision60_trot_stable.npz"
WALK_STABLE = GAITS / "vision60_walk_stable.npz"


def _export(src, out, fmt="json"):
    assert main(["export", str(src), "--format", fmt, "-o", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    return {src.name: json.loads(_export(src, d / f"{src.stem}.json").read_text())
            for src in (NOMINAL, TROT, STABLE, WALK_STABLE)}


def _bezier(coefs, tau):
    """sum_k a_k C(M,k) tau^k (1-tau)^(M-k), the export's documented basis."""
    m = len(coefs) - 1
    return sum(a * comb(m, k) * tau**k * (1 - tau) ** (m - k) for k, a in enumerate(coefs))


def _rebuild(doc, t_half, domain, half):
    """(K, 12) desired joint positions and (K, 12) active flags from the export alone, at
    half-cycle times ``t_half`` of domain ``domain`` in half ``half`` (0 or 1)."""
    mir = doc["mirror"]
    out, active = [], []
    for t, v in zip(t_half, domain):
        d = doc["domains"][v]
        tau = (t - d["t0"]) / d["duration"]
        b = [_bezier(row, tau) for row in d["alpha"]]
        act = list(d["active"])
        if half:
            b = [mir["u_sign"][j] * b[mir["u_perm"][j]] for j in range(len(b))]
            act = [act[mir["u_perm"][j]] for j in range(len(act))]
        out.append(b)
        active.append(act)
    return np.array(out), np.array(active, bool)


@pytest.mark.parametrize("src", [NOMINAL, TROT, STABLE], ids=lambda p: p.stem)
def test_json_rebuilds_the_actuated_joints(exported, src):
    doc = exported[src.name]
    gait = Gait.load(src)
    assert doc["format"] == "quadhzd-controller" and doc["format_version"] == 1
    assert doc["half_period"] == pytest.approx(gait.step_period, abs=1e-9)
    # the file's closed-loop NLP makes each active joint equal its Bezier output at every row
    cols = doc["joint_q_columns"]
    t, q, _, _, _, dom = gait.full_cycle(2)
    k = gait.t.size
    worst = 0.0
    for half in (0, 1):  # the designed half, then its mirror (second half cycle)
        rows = slice(half * k, (half + 1) * k)
        t_half = t[rows] - half * gait.step_period
        b, act = _rebuild(doc, t_half, dom[rows], half)
        err = np.abs(b - q[rows][:, cols])
        assert act.sum(axis=1).min() >= 6  # most motors act in every row
        worst = max(worst, float(err[act].max()))
    assert worst < 1e-6, worst
    # stance feet of both halves, mirrored by foot_perm
    st = gait.full_cycle_stance(2)
    feet, perm = doc["feet"], doc["mirror"]["foot_perm"]
    for r, (v, half) in enumerate(zip(dom, np.repeat([0, 1], k))):
        stance = doc["domains"][v]["stance"]
        flags = [(feet[perm[i]] if half else f) in stance for i, f in enumerate(feet)]
        assert flags == st[r].tolist()


def test_json_documents_the_controller(exported):
    from quadhzd.model.robot import load_robot
    from quadhzd.sim.control import default_gains

    doc = exported[NOMINAL.name]
    gait = Gait.load(NOMINAL)
    kp, kd = default_gains(load_robot("vision60"))
    assert (doc["pd"]["kp"], doc["pd"]["kd"]) == (kp, kd)
    assert doc["epsilon"] == gait.epsilon and doc["controller"] == "nominal"
    assert doc["stabilized"] is None
    assert doc["bezier"]["degree"] == gait.alpha.shape[2] - 1
    assert [d["duration"] for d in doc["domains"]] == [d["duration"] for d in gait.meta["domains"]]
    assert [d["active"] for d in doc["domains"]] == [d["actuated"] for d in gait.meta["domains"]]
    assert np.array_equal([d["alpha"] for d in doc["domains"]], gait.alpha)
    rel = gait.meta["relabel"]
    assert all(doc["mirror"][key] == rel[key] for key in rel)
    joints = doc["joints"]
    assert [m["from"] for m in doc["mirror"]["joints"]] == [joints[p] for p in rel["u_perm"]]
    assert [e["relabel"] for e in doc["edges"]][-1] is True


@pytest.mark.parametrize("src", [STABLE, WALK_STABLE], ids=lambda p: p.stem)
def test_stabilized_h0_and_orbit_exported(exported, src):
    from scipy.interpolate import CubicHermiteSpline, CubicSpline

    from quadhzd.sim.runs import StoredOrbit

    doc = exported[src.name]
    gait = Gait.load(src)
    stab = doc["stabilized"]
    assert doc["controller"] == "stabilized" and doc["epsilon"] == gait.epsilon
    assert np.array_equal(np.array(stab["H0"]), gait.extras["H0"])
    V = len(doc["domains"])
    orbit = StoredOrbit(gait.controller.orbit, V)
    for v, o in enumerate(stab["orbit"]):
        sel = gait.extras["orbit_domain"] == v
        assert np.array_equal(o["q"], gait.extras["orbit_q"][sel])
        # the documented interpolation is the stored controller's
        s = np.array(o["s"])
        qs = CubicHermiteSpline(s, o["q"], o["dq"], axis=0)
        dqs = CubicHermiteSpline(s, o["dq"], o["ddq"], axis=0)
        ddqs = CubicSpline(s, o["ddq"], axis=0)
        H = np.array(stab["H0"][v])
        for si in (0.3 * s[-1], 0.77 * s[-1], 1.05 * s[-1]):
            want = orbit.desired(v, si, H)
            got = (H @ qs(si), H @ dqs(si), H @ ddqs(si))
            for a, b in zip(got, want):
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_all_formats_written_and_agree(tmp_path, exported):
    doc = exported[STABLE.name]
    paths = {fmt: _export(STABLE, tmp_path / f"trot{suffix}", fmt)
             for fmt, suffix in (("json", ".json"), ("csv", ".csv"), ("c-header", ".h"))}
    assert json.loads(paths["json"].read_text()) == doc
    rows = list(csv.DictReader(paths["csv"].open()))
    assert list(rows[0]) == ["field", "domain", "name", "i", "k", "value"]
    alpha = np.zeros(np.shape([d["alpha"] for d in doc["domains"]]))
    h0 = np.zeros(np.shape(doc["stabilized"]["H0"]))
    for r in rows:
        if r["field"] == "alpha":
            alpha[int(r["domain"]), int(r["i"]), int(r["k"])] = float(r["value"])
        elif r["field"] == "H0":
            h0[int(r["domain"]), int(r["i"]), int(r["k"])] = float(r["value"])
    assert np.array_equal(alpha, [d["alpha"] for d in doc["domains"]])
    assert np.array_equal(h0, doc["stabilized"]["H0"])
    n_alpha = sum(r["field"] == "alpha" for r in rows)
    assert n_alpha == alpha.size  # one row per (domain, joint, coefficient)
    text = paths["c-header"].read_text()
    assert "#define QHZD_BEZIER_DEGREE 5" in text and "qhzd_H0[QHZD_N_DOMAINS]" in text


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc")
@pytest.mark.parametrize("src", [NOMINAL, STABLE], ids=lambda p: p.stem)
def test_c_header_compiles(tmp_path, src):
    header = _export(src, tmp_path / "gait_controller.h", "c-header")
    main_c = tmp_path / "use.c"
    main_c.write_text('#include "gait_controller.h"\n'
                      "double first(void) { return qhzd_alpha[0][0][QHZD_BEZIER_DEGREE] "
                      "* QHZD_KP + qhzd_duration[QHZD_N_DOMAINS - 1] + QHZD_EPSILON; }\n")
    # the header as a C file on its own (its arrays unused there), and included (no warnings)
    for target, extra in ((header, ["-Wno-unused-const-variable"]), (main_c, [])):
        res = subprocess.run(["gcc", "-fsyntax-only", "-std=c99", "-Wall", "-Wextra", "-Werror",
                              *extra, "-x", "c", str(target)],
                             capture_output=True, text=True, cwd=tmp_path, timeout=60)
        assert res.returncode == 0, res.stderr


def _one_line_error(capsys, argv):
    code = None
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    return err


def test_bad_inputs_exit_2_with_one_line(tmp_path, capsys):
    gait = tmp_path / "g.npz"
    shutil.copy(NOMINAL, gait)
    before = hashlib.sha256(gait.read_bytes()).hexdigest()
    (tmp_path / "sub").mkdir()
    err = _one_line_error(capsys, ["export", str(gait), "-o", str(tmp_path / "sub" / ".." / "g.npz")])
    assert "input file" in err and err.startswith("quadhzd: error: -o/--output")
    assert hashlib.sha256(gait.read_bytes()).hexdigest() == before
    assert "does not exist" in _one_line_error(capsys, ["export", str(gait), "-o",
                                                        str(tmp_path / "none" / "x.json")])
    assert "directory" in _one_line_error(capsys, ["export", str(gait), "-o", str(tmp_path)])
    text = tmp_path / "notes.txt"
    text.write_text("not a gait\n")
    assert "notes.txt" in _one_line_error(capsys, ["export", str(text), "-o",
                                                   str(tmp_path / "x.json")])
    assert "invalid choice" in _one_line_error(capsys, ["export", str(gait), "--format", "xml",
                                                        "-o", str(tmp_path / "x.xml")])
    assert not (tmp_path / "x.json").exists() and not (tmp_path / "x.xml").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.npz", "notes.txt", "sub"]

"""Figures are built from the gait file's data, named predictably, and written atomically."""

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.colors import to_hex

from quadhzd.io.gaitfile import Gait, example_gait
from quadhzd.viz import plots

PNG = b"\x89PNG\r\n\x1a\n"
FIXED = ["joints", "torques", "contact_forces", "footfall", "body"]


@pytest.fixture(scope="module")
def gait():
    return example_gait()


def _expected_phase_names(g):
    return [f"phase_{f}_{grp}" for f in g.meta["feet"] for grp in ("hip_roll", "hip_pitch", "knee")]


def _runs(g, n=2):
    _, q, dq, *_ = g.full_cycle(2)
    return [(q * (1 + 0.01 * i), dq * (1 - 0.02 * i)) for i in range(1, n + 1)]


def test_save_all_png_names_and_files(tmp_path, gait):
    paths = plots.save_all(gait, tmp_path / "figs", runs=_runs(gait))
    names = [p.name for p in paths]
    expected = [f"{n}.png" for n in _expected_phase_names(gait) + FIXED + ["compare_phase"]]
    assert names == expected
    assert len([n for n in names if n.startswith("phase_")]) == len(gait.meta["actuated"]) == 12
    for p in paths:
        data = p.read_bytes()
        assert data.startswith(PNG) and len(data) > 5000, p
    # nothing else (no temporary files) in the folder
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == sorted(expected)


def test_save_all_pdf_without_runs(tmp_path, gait):
    paths = plots.save_all(gait, tmp_path, fmt="pdf")
    assert [p.name for p in paths] == [f"{n}.pdf" for n in _expected_phase_names(gait) + FIXED]
    assert all(p.read_bytes().startswith(b"%PDF") for p in paths)


@pytest.mark.parametrize("fmt", ["jpg", "PNG", "", "svg"])
def test_invalid_format(tmp_path, gait, fmt):
    with pytest.raises(ValueError, match="fmt"):
        plots.save_all(gait, tmp_path / "out", fmt=fmt)
    assert not (tmp_path / "out").exists()


def test_phase_names_follow_the_gait_meta(gait):
    meta = dict(gait.meta, joint_feet=["RR"] * 3 + ["RL"] * 3 + ["FR"] * 3 + ["FL"] * 3,
                actuated=[f"j{i}" for i in range(12)])
    g = Gait(robot=gait.robot, gait=gait.gait, t=gait.t, q=gait.q, dq=gait.dq, ddq=gait.ddq,
             u=gait.u, domain=gait.domain, lam=gait.lam, alpha=gait.alpha,
             epsilon=gait.epsilon, meta=meta)
    names = list(plots.phase_portraits(g))
    assert names[:3] == ["phase_RR_hip_roll", "phase_RR_hip_pitch", "phase_RR_knee"]
    assert len(names) == 12 and len(set(names)) == 12


def test_torque_figure_uses_the_file_data(tmp_path, gait):
    k = gait.t.size
    path = gait.save(tmp_path / "g.npz")
    loaded = Gait.load(path)
    fig = plots.torques(loaded)
    ax = fig.axes[0]  # hip roll panel, legs in meta["feet"] order
    hr = gait.meta["joint_groups"]["hip_roll"]
    for i, j in enumerate(hr):
        np.testing.assert_array_equal(ax.lines[i].get_ydata()[:k], gait.u[:, j])
        np.testing.assert_array_equal(ax.lines[i].get_ydata()[k:], gait.mirror_u(gait.u)[:, j])
    # the limit lines: +-50 N m by default
    assert sorted(float(line.get_ydata()[0]) for line in ax.lines[4:6]) == [-50.0, 50.0]
    # change the torque array in the file: the plotted data changes with it
    raw = dict(np.load(path, allow_pickle=False))
    raw["u"] = raw["u"] * 1.5 + 3.0
    np.savez(tmp_path / "h.npz", **raw)
    changed = plots.torques(Gait.load(tmp_path / "h.npz")).axes[0].lines[0].get_ydata()
    np.testing.assert_allclose(changed[:k], gait.u[:, hr[0]] * 1.5 + 3.0)
    assert not np.allclose(changed[:k], ax.lines[0].get_ydata()[:k])


def test_effort_limit_from_meta(gait):
    g = example_gait()
    g = dataclasses.replace(g, solve=dataclasses.replace(g.solve, effort_limit=(87.5,) * 12))
    ax = plots.torques(g).axes[1]
    assert sorted(float(line.get_ydata()[0]) for line in ax.lines[4:6]) == [-87.5, 87.5]


def test_leg_colours_are_consistent(gait):
    for fig in (plots.torques(gait), plots.joint_trajectories(gait), plots.contact_forces(gait)):
        for line in fig.axes[0].lines[:4]:
            assert to_hex(line.get_color()) == plots.LEG_COLORS[line.get_label()]


def test_phase_portrait_data_and_markers(gait):
    figs = plots.phase_portraits(gait)
    ax = figs["phase_FL_knee"].axes[0]
    col = gait.meta["q_names"].index("FL_knee")
    d0 = gait.domain == 0
    np.testing.assert_array_equal(ax.lines[0].get_xdata(), gait.q[d0, col])
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), gait.dq[d0, col])
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert {"diag", "quad", "diag\u2032", "quad\u2032", "domain switch"} <= set(labels)
    assert any("impact" in lab for lab in labels)
    assert "rad/s" in ax.get_ylabel() and "[rad]" in ax.get_xlabel()
    assert "FL knee" in ax.get_title()


def test_contact_forces_nan_in_swing(gait):
    k = gait.t.size
    ax_n, ax_r = plots.contact_forces(gait).axes[:2]
    fr = ax_n.lines[1].get_ydata()[:k]  # FR swings in domain 0
    assert np.all(np.isnan(fr[gait.domain == 0]))
    fl = ax_n.lines[0].get_ydata()[:k]
    np.testing.assert_array_equal(fl, gait.lam[:, 2])  # FL stands all half cycle
    assert "N" in ax_n.get_ylabel() and "mu" in ax_r.get_ylabel()
    ratio = ax_r.lines[0].get_ydata()[:k]
    f = gait.lam[:, :3]
    np.testing.assert_allclose(ratio, np.hypot(f[:, 0], f[:, 1]) / f[:, 2] / gait.meta["mu"])


def test_footfall_and_body(gait):
    fig = plots.footfall_diagram(gait)
    ax = fig.axes[0]
    assert len(ax.collections) == 4
    assert [t.get_text() for t in ax.get_yticklabels()] == gait.meta["feet"][::-1]
    body = plots.body_states(gait)
    assert len(body.axes) == 4
    np.testing.assert_allclose(body.axes[0].lines[0].get_ydata()[: gait.t.size], gait.q[:, 2])
    assert "m/s" in body.axes[3].get_ylabel()


def test_compare_phase_portraits(gait):
    runs = _runs(gait, 3)
    fig = plots.compare_phase_portraits(gait, runs)
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(axes) == 12
    ax = axes[0]
    cols = [to_hex(line.get_color()) for line in ax.lines]
    assert cols == [plots.SIMULATED_COLOR] * 3 + [plots.DESIGNED_COLOR]
    c = gait.meta["q_names"].index("FL_hip_roll")
    np.testing.assert_array_equal(ax.lines[0].get_xdata(), runs[0][0][:, c])
    with pytest.raises(ValueError, match=r"runs\[1\]"):
        plots.compare_phase_portraits(gait, [runs[0], (runs[0][0][:, :17], runs[0][1])])


def test_save_figure_is_atomic(tmp_path, gait, monkeypatch):
    fig = plots.body_states(gait)
    path = plots.save_figure(fig, tmp_path / "body.png")
    before = path.read_bytes()

    def boom(fh, **kwargs):
        fh.write(b"\x89PNG partial")
        raise RuntimeError("renderer died")

    monkeypatch.setattr(fig, "savefig", boom)
    with pytest.raises(RuntimeError):
        plots.save_figure(fig, path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["body.png"]


def test_library_does_not_use_pyplot():
    code = ("import sys, quadhzd.viz.plots, quadhzd.viz.animate, quadhzd.io.gaitfile; "
            "sys.exit(1 if 'matplotlib.pyplot' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


class FakeRobot:
    """Duck-typed stand-in: a box body and straight legs to feet below the hips."""

    hips = np.array([[0.3, 0.2, 0.0], [0.3, -0.2, 0.0], [-0.3, 0.2, 0.0], [-0.3, -0.2, 0.0]])

    def __init__(self):
        self.calls = 0

    def foot_positions(self, q):
        self.calls += 1
        p = self.hips + q[:3]
        p[:, 2] = 0.0
        p[:, 0] += 0.1 * np.sin(q[6:][[1, 4, 7, 10]])
        return p

    def segments(self, q):
        hips = self.hips + q[:3]
        outline = [(hips[a], hips[b]) for a, b in ((0, 1), (1, 3), (3, 2), (2, 0))]
        legs = [(h, f) for h, f in zip(hips, self.foot_positions(q))]
        return np.array(outline + legs)


def _gif_frames(path):
    from PIL import Image

    with Image.open(path) as im:
        assert im.format == "GIF"
        return im.n_frames, im.size


def test_animate_fake_robot(tmp_path, gait):
    from quadhzd.viz.animate import animate, sample_cycle

    robot = FakeRobot()
    out = animate(gait, robot, tmp_path / "trot.gif", half_cycles=2, fps=20, dpi=50)
    n_expected = int(np.floor(2 * gait.step_period * 20 + 1e-9)) + 1
    assert _gif_frames(out)[0] == n_expected
    assert [p.name for p in tmp_path.iterdir()] == ["trot.gif"]
    ts, qs, stance, names = sample_cycle(gait, 2, 20)
    assert ts.size == n_expected and np.all(np.diff(ts) > 0)
    assert qs[0, 0] == pytest.approx(gait.q[0, 0])
    assert names[0] == "diag" and names[-1].endswith("\u2032")
    # mirrored half: FR and RL stand in diag'
    i = next(n for n, name in enumerate(names) if name == "diag\u2032")
    assert list(stance[i]) == [False, True, True, False]


def test_animate_rejects_bad_input(tmp_path, gait):
    from quadhzd.viz.animate import animate

    with pytest.raises(ValueError, match="gif"):
        animate(gait, FakeRobot(), tmp_path / "x.mp4")
    with pytest.raises(ValueError, match="robot"):
        animate(gait, object(), tmp_path / "x.gif")
    assert list(tmp_path.iterdir()) == []


def test_animate_real_vision60(tmp_path, gait):
    from quadhzd.model.robot import load_robot
    from quadhzd.viz.animate import animate

    robot = load_robot("vision60")
    assert robot.q_names[6:] == gait.meta["actuated"]
    q0 = gait.q[0]
    assert robot.segments(q0).shape[1:] == (2, 3)
    assert robot.foot_positions(q0).shape == (4, 3)
    out = animate(gait, robot, tmp_path / "vision60.gif", half_cycles=2, fps=15, dpi=50)
    n, size = _gif_frames(out)
    assert n == int(np.floor(2 * gait.step_period * 15 + 1e-9)) + 1 and size[0] > 100

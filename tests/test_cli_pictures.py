"""CLI of the pictures, runs and playback (issue 6) on a shipped gait."""

import subprocess
import sys
from pathlib import Path

import pytest

GAIT = Path(__file__).parents[1] / "gaits" / "vision60_amble.npz"


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "quadhzd.cli", *args], capture_output=True, text=True, cwd=cwd)


def test_plot_writes_one_phase_portrait_per_joint_and_the_other_figures(tmp_path):
    res = run("plot", str(GAIT), "-o", str(tmp_path / "p"))
    assert res.returncode == 0, res.stderr
    files = sorted(p.name for p in (tmp_path / "p").iterdir())
    phase = [f for f in files if f.startswith("phase_")]
    assert len(phase) == 12 and "phase_FL_hip_roll.png" in phase
    for name in ("torques.png", "contact_forces.png", "footfall.png", "body.png", "joints.png"):
        assert name in files
    assert all((tmp_path / "p" / f).stat().st_size > 1000 for f in files)


def test_animate_writes_a_gif(tmp_path):
    out = tmp_path / "g.gif"
    res = run("animate", str(GAIT), "-o", str(out), "--half-cycles", "1", "--fps", "10")
    assert res.returncode == 0, res.stderr
    assert out.read_bytes()[:3] == b"GIF"


def test_simulate_writes_the_phase_portrait(tmp_path):
    res = run("simulate", str(GAIT), "--steps", "2", "-o", str(tmp_path / "s"))
    assert res.returncode in (0, 1), res.stderr
    assert "half cycles" in res.stdout
    assert (tmp_path / "s" / "compare_phase.png").stat().st_size > 1000


def test_playback_reports_and_logs(tmp_path):
    pytest.importorskip("mujoco")
    res = run("playback", str(GAIT), "--seconds", "0.5", "--csv", str(tmp_path / "l.csv"),
              "--png", str(tmp_path / "l.png"))
    assert res.returncode == 0, res.stdout + res.stderr
    assert "survived" in res.stdout and "hip roll" in res.stdout and "7.73" in res.stdout
    assert (tmp_path / "l.csv").exists() and (tmp_path / "l.png").exists()


@pytest.mark.parametrize("args, message", [
    (["plot", "/nonexistent.npz"], "/nonexistent.npz"),
    (["simulate", str(GAIT), "--steps", "0"], "--steps: must be an integer >= 1"),
    (["playback", str(GAIT), "--seconds", "-1"], "--seconds: must be > 0"),
    (["animate", str(GAIT), "-o", "x.gif", "--half-cycles", "0"], "--half-cycles: must be >= 1"),
])
def test_bad_input_is_one_line_exit_2(args, message, tmp_path):
    res = run(*args, cwd=tmp_path)
    assert res.returncode == 2, res.stdout + res.stderr
    assert message in res.stderr and len(res.stderr.strip().splitlines()) == 1

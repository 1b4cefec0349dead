"""Issue 15, case by case: no input is ever overwritten, no non-finite value gets through, every
output path is checked before the work; and issue 16's first point: the default outputs go to
the current folder and never replace a file that was not named.  Commands run in-process in a
temporary working folder (tests/clicontract.py); the work of a command is stubbed where a case
is about what happens before it."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from quadhzd.errors import GaitFileError, OptionsError, QuadhzdError, RobotModelError
from quadhzd.io.gaitfile import MAX_ARRAY_BYTES, Gait
from quadhzd.io.paths import check_output
from quadhzd.model.robot import load_robot
from quadhzd.opt import ProblemOptions, SolverOptions

from clicontract import (
    GAITS,
    ROOT,
    WALK,
    WALK_STABLE,
    Reached,
    assert_one_line_error,
    fake_npy_member,
    raw,
    run,
    snapshot,
    stub_work,
    write_raw,
)

ENV = dict(os.environ, PYTHONPATH=str(ROOT / "src"))


@pytest.fixture
def work(tmp_path):
    """A working folder holding a copy of the shipped walk as ``t.npz``."""
    shutil.copy(WALK, tmp_path / "t.npz")
    return tmp_path


# ------------------------------------------------------------------ 1-2: output paths
OUTPUT_CASES = [  # (argv, needle); T = the input gait t.npz, folders made by the fixture
    (["playback", "T", "--seconds", "0.5", "--csv", "T"], "--csv: t.npz is the input file"),
    (["playback", "T", "--seconds", "0.5", "--png", "T"], "--png: t.npz is the input file"),
    (["playback", "T", "--seconds", "0.5", "--png", "link.npz"], "is the input file"),  # symlink
    (["playback", "T", "--seconds", "0.5", "--png", "hard.npz"], "is the input file"),  # hard link
    (["playback", "T", "--seconds", "0.5", "--csv", "no_such_dir/x.csv"], "folder no_such_dir does not exist"),
    (["playback", "T", "--seconds", "0.5", "--csv", "x.out", "--png", "x.out"], "also the output of"),
    (["optimize", "--gait", "walk", "--nodes", "3", "-q", "-o", "folder"], "folder is a directory"),
    (["optimize", "--gait", "walk", "--nodes", "3", "-q", "-o", "folder/../t.npz", "--robot", "T"],
     "is the input file"),
    (["simulate", "T", "--steps", "2", "-o", "T"], "t.npz exists and is not a folder"),
    (["plot", "T", "-o", "T"], "t.npz exists and is not a folder"),
    (["animate", "T", "-o", "T"], "is the input file"),
    (["export", "T", "-o", "./folder/../t.npz"], "is the input file"),
    (["stabilize", "T", "-o", "T"], "is the input file"),
    (["stabilize", "T", "--save-failed", "T"], "--save-failed: t.npz is the input file"),
    (["stabilize", "T", "-o", "x.npz", "--save-failed", "x.npz"], "also the output of"),
    (["robustness", "T", "-o", "T"], "not a folder"),
    (["optimize", "--gait", "walk", "-o", "fifo"], "not a regular file"),
]


@pytest.mark.parametrize("argv, needle", OUTPUT_CASES, ids=[" ".join(a) for a, _ in OUTPUT_CASES])
def test_bad_output_paths_are_refused_before_any_work(work, monkeypatch, argv, needle):
    (work / "folder").mkdir()
    (work / "link.npz").symlink_to(work / "t.npz")
    os.link(work / "t.npz", work / "hard.npz")
    os.mkfifo(work / "fifo")
    stub_work(monkeypatch, work)
    before = snapshot(work)
    code, out, err = run([("t.npz" if a == "T" else a) for a in argv], work)
    assert_one_line_error(code, err, needle)
    assert snapshot(work) == before  # the input intact, nothing written


def test_an_unwritable_output_folder_is_refused_before_any_work(work, monkeypatch):
    """As root a chmod'ed folder stays writable, so the probe's failure is simulated; the real
    chmod case runs for other users."""
    import quadhzd.io.paths as files

    stub_work(monkeypatch, work)
    real = files.tempfile.mkstemp

    def read_only(*args, dir=None, **kwargs):
        if Path(dir).resolve() == (work / "ro").resolve():
            raise PermissionError(13, "Permission denied")
        return real(*args, dir=dir, **kwargs)

    (work / "ro").mkdir()
    monkeypatch.setattr(files.tempfile, "mkstemp", read_only)
    for argv, needle in ((["stabilize", "t.npz", "-o", "ro/x.npz"], "-o/--output: folder ro is not writable"),
                         (["playback", "t.npz", "--csv", "ro/x.csv"], "--csv: folder ro is not writable"),
                         (["plot", "t.npz", "-o", "ro/p"], "folder ro is not writable"),
                         (["optimize", "--gait", "walk", "-o", "ro/w.npz"], "folder ro is not writable")):
        code, _, err = run(argv, work)
        assert_one_line_error(code, err, needle)
    with pytest.MonkeyPatch.context() as m:  # the working folder itself (plot, playback defaults)
        m.chdir(work / "ro")
        code, _, err = run(["playback", str(work / "t.npz")], work / "ro")
        assert_one_line_error(code, err, "folder . is not writable")


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write into a read-only folder")
def test_a_read_only_folder_really_is_refused(work):
    ro = work / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(OptionsError, match="not writable"):
            check_output(ro / "x.npz", "-o")
    finally:
        ro.chmod(0o755)


def test_atomic_write_refuses_a_protected_input_as_a_last_resort(work):
    from quadhzd.io.files import ProtectedInput, atomic_write, protect

    with protect([work / "t.npz"]), pytest.raises(ProtectedInput, match="input file"):
        atomic_write(work / "t.npz", lambda fh: fh.write(b"x"))
    assert Gait.load(work / "t.npz").gait == "walk"
    atomic_write(work / "t.npz", lambda fh: fh.write(b"x"))  # outside protect(): a plain write
    assert (work / "t.npz").read_bytes() == b"x"


# ------------------------------------------------------------------ 3: numbers in gait files
def _corrupt(path, field, index, value):
    fields = raw(WALK_STABLE if field in ("H0", "x_star", "orbit_q", "xi") else WALK)
    arr = fields[field].astype(float)
    arr[index] = value
    fields[field] = arr
    return write_raw(path, fields)


FIELD_CASES = [("q", (3, 7), np.nan), ("dq", (0, 0), np.inf), ("ddq", (5, 17), -np.inf),
               ("u", (2, 11), np.nan), ("lam", (1, 2), np.inf), ("alpha", (1, 3, 2), np.nan),
               ("t", (4,), np.nan), ("epsilon", (), np.nan), ("epsilon", (), -10.0), ("epsilon", (), 0.0),
               ("H0", (0, 1, 2), np.nan), ("x_star", (5,), np.inf), ("orbit_q", (10, 3), np.nan),
               ("xi", (0,), np.nan)]


@pytest.mark.parametrize("field, index, value", FIELD_CASES, ids=[f"{f}{list(i)}={v}" for f, i, v in FIELD_CASES])
def test_a_non_finite_number_in_a_gait_file_is_refused_naming_field_and_index(tmp_path, field, index, value):
    path = _corrupt(tmp_path / "bad.npz", field, index, value)
    with pytest.raises(GaitFileError) as info:
        Gait.load(path)
    msg = str(info.value)
    assert "\n" not in msg and "bad.npz" in msg and f"'{field}'" in msg, msg
    if index:
        assert f"[{', '.join(map(str, index))}]" in msg, msg


@pytest.mark.parametrize("argv", [["analyze", "bad.npz"], ["playback", "bad.npz", "--seconds", "0.5"],
                                  ["simulate", "bad.npz", "--steps", "2"], ["stabilize", "bad.npz"],
                                  ["plot", "bad.npz"], ["export", "bad.npz"], ["info", "bad.npz"]])
@pytest.mark.parametrize("field", ["dq", "alpha", "epsilon"])
def test_every_command_refuses_a_non_finite_gait_at_once(tmp_path, argv, field):
    _corrupt(tmp_path / "bad.npz", field, (0, 0) if field == "dq" else (0, 0, 0) if field == "alpha" else (),
             np.nan)
    before = snapshot(tmp_path)
    t = time.perf_counter()
    code, _, err = run(argv, tmp_path)
    assert_one_line_error(code, err, "bad.npz", f"'{field}'")
    assert time.perf_counter() - t < 5  # analyze of alpha NaN ran for minutes
    assert snapshot(tmp_path) == before


# ------------------------------------------------------------------ 4: options
OPTION_CASES = [
    (["optimize", "--speed", "nan"], "--speed"), (["optimize", "--speed", "inf"], "--speed"),
    (["optimize", "--speed", "1e300"], "--speed"), (["optimize", "--clearance", "nan"], "--clearance"),
    (["optimize", "--mu", "nan"], "--mu"), (["optimize", "--max-iter", "-5"], "--max-iter"),
    (["optimize", "--nodes", "1000000"], "--nodes"), (["optimize", "--durations", "0.1,inf,0.1,0.1"], "--durations"),
    (["optimize", "--stable", "--target", "nan"], "--target"),
    (["playback", "t.npz", "--seconds", "inf"], "--seconds"), (["playback", "t.npz", "--kp", "nan"], "--kp"),
    (["playback", "t.npz", "--kp=-100"], "--kp"), (["playback", "t.npz", "--kd", "inf"], "--kd"),
    (["playback", "t.npz", "--rate", "0"], "--rate"),
    (["analyze", "t.npz", "--epsilon=-1"], "--epsilon"), (["stabilize", "t.npz", "--epsilon", "nan"], "--epsilon"),
    (["stabilize", "t.npz", "--target", "inf"], "--target"), (["simulate", "t.npz", "--perturb", "nan"], "--perturb"),
    (["simulate", "t.npz", "--steps", "99999999"], "--steps"),
    (["robustness", "t.npz", "--seconds", "nan"], "--seconds"),
    (["animate", "t.npz", "-o", "a.gif", "--fps", "0"], "--fps"),
    (["library", "build", "--speeds", "0.1:1e300:0.1"], "--speeds"),
    (["library", "build", "--speeds", "0.2", "--nodes", "1000000"], "--nodes"),
]


@pytest.mark.parametrize("argv, flag", OPTION_CASES, ids=[" ".join(a) for a, _ in OPTION_CASES])
def test_non_finite_or_absurd_options_are_refused_naming_the_flag(work, monkeypatch, argv, flag):
    stub_work(monkeypatch, work)
    before = snapshot(work)
    code, _, err = run(argv, work)
    assert_one_line_error(code, err, flag)
    assert snapshot(work) == before


@pytest.mark.parametrize("cls, kw, field", [
    (ProblemOptions, dict(mu=float("nan")), "mu"), (ProblemOptions, dict(nodes=2.5), "nodes"),
    (ProblemOptions, dict(nodes=1000000), "nodes"), (ProblemOptions, dict(speed=1e300), "speed"),
    (ProblemOptions, dict(durations=(0.1, 1e9)), "durations"), (SolverOptions, dict(max_iter=-5), "max_iter"),
    (SolverOptions, dict(max_iter=10**9), "max_iter"), (SolverOptions, dict(tol=float("inf")), "tol"),
])
def test_options_refuse_bad_values_at_construction(cls, kw, field):
    with pytest.raises(OptionsError) as info:
        cls(**kw)
    assert info.value.field == field and str(info.value).startswith(f"{field}: ")


@pytest.mark.parametrize("height", [float("nan"), -1.0, 0.0, float("inf"), "0.4"])
def test_load_robot_refuses_a_bad_height(height):
    with pytest.raises(RobotModelError, match="height"):
        load_robot("vision60", height=height)


def test_library_calls_raise_quadhzd_errors_for_user_errors(tmp_path):
    from quadhzd.playback import playback
    from quadhzd.playback.scene import _mujoco

    pytest.importorskip("mujoco")
    _mujoco()
    robot = load_robot("vision60")
    gait = Gait.load(WALK)
    for kw, field in ((dict(kp=float("nan")), "kp"), (dict(kd=-1.0), "kd"), (dict(seconds=float("inf")), "seconds"),
                      (dict(rate=0.0), "rate"), (dict(mu=float("nan")), "mu")):
        with pytest.raises(OptionsError) as info:
            playback(gait, robot, **kw)
        assert info.value.field == field
    for bad in (dict(leg_guess=(0.0, float("nan"), 1.0)), dict(feet=["FL"]), dict(name_or_path=42)):
        with pytest.raises(RobotModelError):
            load_robot(**{"name_or_path": "vision60", **bad})
    for bad in (tmp_path / "none" / "g.npz", tmp_path):  # a folder missing, a folder
        with pytest.raises(QuadhzdError):
            gait.save(bad)
    (tmp_path / "d.urdf").mkdir()
    with pytest.raises(RobotModelError, match="directory"):
        load_robot(str(tmp_path / "d.urdf"))
    (tmp_path / "bin.urdf").write_bytes(b"\xff\xfe\x00<robot")
    with pytest.raises(RobotModelError, match="UTF-8"):
        load_robot(str(tmp_path / "bin.urdf"))


# ------------------------------------------------------------------ 5, 7: pipes and Ctrl-C
def test_a_closed_stdout_pipe_still_writes_the_gait(tmp_path):
    """`quadhzd optimize --gait walk --nodes 3 -o w.npz | head -1`: exit 141, gait written."""
    p = subprocess.Popen([sys.executable, "-m", "quadhzd.cli", "optimize", "--gait", "walk", "--nodes", "3",
                          "-o", "w.npz"], cwd=tmp_path, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.readline()
    p.stdout.close()  # what head does after its first line
    err = p.stderr.read().decode()
    assert p.wait(timeout=300) == 141, err
    assert "Traceback" not in err and "Error" not in err, err
    assert Gait.load(tmp_path / "w.npz").success


def test_ctrl_c_during_ipopt_exits_130_with_one_line(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "quadhzd.cli", "optimize", "--gait", "trot", "--nodes", "4",
                          "-o", "t.npz"], cwd=tmp_path, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    for line in p.stdout:
        if " iter " in line:  # inside Ipopt
            p.send_signal(signal.SIGINT)
            break
    out, err = p.communicate(timeout=300)
    assert p.returncode == 130, err
    assert err.strip().splitlines() == ["quadhzd: interrupted"], err
    assert not (tmp_path / "t.npz").exists()


# ------------------------------------------------------------------ 6: declared sizes
def test_a_small_archive_declaring_a_huge_array_is_refused_before_reading(tmp_path):
    fields = raw(WALK)
    del fields["q"]
    path = fake_npy_member(write_raw(tmp_path / "bomb.npz", fields), "q", (8_000_000, 18))
    assert path.stat().st_size < 100_000
    t = time.perf_counter()
    with pytest.raises(GaitFileError, match=r"'q' declares 1,152,000,000 bytes .* over the cap"):
        Gait.load(path)
    assert time.perf_counter() - t < 1.0
    fake_npy_member(write_raw(tmp_path / "extra.npz", raw(WALK)), "junk", (MAX_ARRAY_BYTES // 8 + 1,))
    with pytest.raises(GaitFileError, match="'junk' declares"):
        Gait.load(tmp_path / "extra.npz")


def test_the_cap_is_far_above_the_largest_shipped_gait():
    largest = max(max(a.nbytes for a in raw(p).values()) for p in GAITS.glob("*.npz"))
    assert largest * 100 < MAX_ARRAY_BYTES


# ------------------------------------------------------------------ 7: the smaller ones
def test_a_folder_fifo_or_device_given_as_gait_file_gets_its_own_message(tmp_path):
    os.mkfifo(tmp_path / "pipe.npz")
    (tmp_path / "dir.npz").mkdir()
    for path, needle in ((tmp_path / "dir.npz", "is a directory"), (tmp_path / "pipe.npz", "not a regular file"),
                         (Path("/dev/null"), "not a regular file"), (tmp_path / "none.npz", "no such file")):
        code, _, err = run(["info", path], tmp_path)
        assert_one_line_error(code, err, str(path), needle)
    (tmp_path / "dir.json").mkdir()
    (tmp_path / "deep.json").write_text("[" * 100000)
    for name, needle in (("dir.json", "is a directory or special file"), ("deep.json", "nested too deeply")):
        code, _, err = run(["optimize", "--cycle", name], tmp_path)  # a cycle file, the same
        assert_one_line_error(code, err, name, needle)


@pytest.mark.parametrize("text, needle", [("[1, 2]", "is a JSON list, expected a JSON object"),
                                          ("3", "is a JSON number"), ("[" * 100000, "nested too deeply"),
                                          ('{"a": NaN}', "lacks key")])
def test_meta_json_that_is_not_an_object(tmp_path, text, needle):
    path = write_raw(tmp_path / "m.npz", dict(raw(WALK), meta_json=np.array(text)))
    code, _, err = run(["info", path], tmp_path)
    assert_one_line_error(code, err, "m.npz", "'meta_json'" if "lacks" not in needle else "meta_json", needle)


@pytest.mark.parametrize("argv", [[], ["robot"], ["cycle"], ["library"]])
def test_no_command_prints_usage_on_stderr_and_exits_2(tmp_path, argv):
    code, out, err = run(argv, tmp_path)
    assert_one_line_error(code, err, "usage:")
    assert out == ""


def test_mujoco_leaves_no_log_file_in_the_working_folder(tmp_path, monkeypatch):
    pytest.importorskip("mujoco")
    from quadhzd.playback.scene import MUJOCO_WARNINGS, _mujoco

    monkeypatch.chdir(tmp_path)
    mujoco = _mujoco()
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><freejoint/><geom size='.1'/></body>"
                                           "</worldbody></mujoco>")
    data = mujoco.MjData(model)
    data.qpos[0] = np.nan  # MuJoCo warns: "Nan, Inf or huge value in QPOS"
    mujoco.mj_step(model, data)
    assert "QPOS" in MUJOCO_WARNINGS[-1]
    assert list(tmp_path.iterdir()) == []


def test_urdfdom_lines_go_into_the_one_line_error(tmp_path):
    """Pinocchio's URDF parser prints its reasons on file descriptor 2 (hence a subprocess)."""
    (tmp_path / "r.urdf").write_text('<robot name="r"><link name="base"/><link name="base"/></robot>')
    res = subprocess.run([sys.executable, "-m", "quadhzd.cli", "robot", "info", "r.urdf"], cwd=tmp_path,
                         env=ENV, capture_output=True, text=True)
    assert_one_line_error(res.returncode, res.stderr, "r.urdf", "link 'base' is not unique")


# ------------------------------------------------------------------ issue 16.1: default outputs
def test_optimize_writes_to_the_current_folder_and_leaves_gaits_untouched(tmp_path, monkeypatch):
    shipped = snapshot(GAITS)
    code, out, err = run(["optimize", "--gait", "walk", "--nodes", "3", "--max-iter", "300", "-q"], tmp_path)
    assert code == 0, err
    assert Gait.load(tmp_path / "vision60_walk.npz").success and "wrote        vision60_walk.npz" in out
    assert snapshot(GAITS) == shipped
    # a second run refuses the existing default output before solving ...
    stub_work(monkeypatch, tmp_path)
    before = snapshot(tmp_path)
    code, _, err = run(["optimize", "--gait", "walk", "--nodes", "3", "-q"], tmp_path)
    assert_one_line_error(code, err, "vision60_walk.npz exists", "-o/--output", "--force")
    assert snapshot(tmp_path) == before
    # ... unless -o names it or --force is given
    for extra in (["-o", "vision60_walk.npz"], ["--force"]):
        assert run(["optimize", "--gait", "walk", "--nodes", "3", "-q", *extra], tmp_path)[0] == "reached"


@pytest.mark.parametrize("argv, existing", [
    (["stabilize", "t.npz"], "t_stable.npz"), (["export", "t.npz"], "t.json"),
    (["playback", "t.npz"], "t_playback.csv"), (["plot", "t.npz"], "t_plots/x.png"),
    (["simulate", "t.npz"], "t_sim/compare_phase.png"), (["robustness", "t.npz"], "t_robustness/x"),
    (["optimize", "--gait", "walk", "--stable", "-o", "w.npz"], "w_stable.npz"),
])
def test_every_default_output_is_kept_unless_named_or_forced(work, monkeypatch, argv, existing):
    (work / existing).parent.mkdir(exist_ok=True)
    (work / existing).write_text("keep me")
    stub_work(monkeypatch, work)
    before = snapshot(work)
    code, _, err = run(argv, work)
    assert_one_line_error(code, err, "--force")
    assert snapshot(work) == before
    assert run([*argv, "--force"], work)[0] == "reached"


def test_stabilize_writes_its_default_output_in_the_current_folder(work, monkeypatch):
    import quadhzd.stability.gait_stability as gs

    seen = {}

    def record(path, **kw):
        seen.update(kw)
        raise Reached

    monkeypatch.setattr(gs, "stabilize", record)
    (work / "sub").mkdir()
    shutil.move(work / "t.npz", work / "sub" / "t.npz")
    assert run(["stabilize", "sub/t.npz"], work)[0] == "reached"
    assert Path(seen["output"]) == Path("t_stable.npz")  # not sub/t_stable.npz


@pytest.mark.slow
def test_the_readme_main_command_leaves_gaits_untouched(tmp_path):
    """`quadhzd optimize --gait trot` (the README's first command), run from the repository like
    a new user would: the result lands in ./vision60_trot.npz, which git ignores."""
    shipped = snapshot(GAITS)
    res = subprocess.run([sys.executable, "-m", "quadhzd.cli", "optimize", "--gait", "trot", "-q"], cwd=tmp_path,
                         env=ENV, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "vision60_trot.npz").is_file() and snapshot(GAITS) == shipped
    ignored = subprocess.run(["git", "-C", str(ROOT), "check-ignore", "-q", "vision60_trot.npz"])
    assert ignored.returncode == 0

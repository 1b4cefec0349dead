"""Issue 30, item 4: SIGTERM (and SIGHUP) end the whole process tree.  A command that gets one
while its worker pool runs ends every worker, removes its temporary files and locks, and exits
143 with one last line on stderr, ``quadhzd: terminated`` (``(SIGHUP)`` after it for SIGHUP), and
no traceback or leaked-semaphore warning.  Each case runs the real command in a subprocess,
waits until its pool works (a line it prints), lists its child processes, sends the signal and
checks that none of them is left a few seconds later."""

import os
import signal
import subprocess
import sys
import threading
import time

import psutil
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from clicontract import GAITS, ROOT, WALK, snapshot

ENV = dict(os.environ, PYTHONPATH=str(ROOT / "src"))


class _Lines:
    """The lines a process writes on one stream, read by a thread as they come."""

    def __init__(self, stream):
        self.lines, self._stream = [], stream
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        for line in self._stream:
            self.lines.append(line.rstrip("\n"))

    def join(self, timeout):
        self._thread.join(timeout)


def _default_signals():
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)


def _terminate_while_working(argv, cwd, marker, sig=signal.SIGTERM, workers=2, start_timeout=90,
                             at_signal=None):
    """Run ``quadhzd ARGV`` in ``cwd`` (temporary files in ``cwd/tmp``), send ``sig`` once a
    line holding ``marker`` was printed and at least ``workers`` child processes run; returns
    (exit code, stderr lines, children that were alive at the signal and still are 5 s after
    the command ended).  ``at_signal()`` is called just before the signal is sent."""
    tmp = cwd / "tmp"
    tmp.mkdir()
    env = dict(ENV, TMPDIR=str(tmp))
    # as a shell starts a command: the signals at their defaults (a test run under nohup ignores
    # SIGHUP, and quadhzd rightly leaves an ignored signal ignored)
    p = subprocess.Popen([sys.executable, "-m", "quadhzd.cli", *map(str, argv)], cwd=cwd, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=_default_signals)
    out, err = _Lines(p.stdout), _Lines(p.stderr)
    proc = psutil.Process(p.pid)
    kids = []
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < start_timeout and p.poll() is None:
            kids = proc.children(recursive=True)
            if len(kids) >= workers and any(marker in line for line in out.lines + err.lines):
                break
            time.sleep(0.1)
        assert p.poll() is None, f"ended before the signal: {err.lines[-5:]}"
        assert any(marker in line for line in out.lines + err.lines), (out.lines[-5:], err.lines[-5:])
        kids = proc.children(recursive=True)
        assert len(kids) >= workers, kids
        if at_signal is not None:
            at_signal()
        p.send_signal(sig)
        code = p.wait(timeout=90)  # a loaded machine (the full suite beside other jobs) is slow
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    out.join(5)
    err.join(5)
    _gone, alive = psutil.wait_procs(kids, timeout=5)
    for k in alive:  # do not leave them to the next test either
        k.kill()
    return code, err.lines, alive


def _assert_terminated(code, err, alive, cwd, before, sig=signal.SIGTERM):
    text = "\n".join(err)
    assert code == 143, (code, text[-2000:])  # SIGHUP as SIGTERM (issue 30)
    assert not alive, f"worker processes left alive: {alive}"
    assert "Traceback" not in text and "leaked" not in text and "Warning" not in text, text[-2000:]
    last = "quadhzd: terminated" if sig == signal.SIGTERM else f"quadhzd: terminated ({sig.name})"
    assert err and err[-1] == last, text[-2000:]
    assert sum("quadhzd:" in line for line in err) == 1, text[-2000:]
    assert not list((cwd / "tmp").iterdir()), list((cwd / "tmp").iterdir())
    assert snapshot(cwd) == before, "files written or left behind"


CASES = [  # (name, argv, marker printed once the pool works, worker processes)
    # runs long enough that the signal, sent after the first one ends, finds the others running
    ("robustness", ["robustness", WALK, "--workers", "2", "--seconds", "30",
                    "--scenarios", "nominal,step_up_1cm", "--controller", "pd,vc"], "robustness [", 2),
    ("stabilize", ["stabilize", GAITS / "vision60_walk_stable.npz", "--max-iter", "0", "--workers", "2",
                   "--validate", "none", "--check-steps", "5", "-o", "s.npz"], "[check] push", 2),
    # no pool: inside Ipopt, which turns the signal into a stopped solve (as it does Ctrl-C)
    ("optimize", ["optimize", "--gait", "trot", "--nodes", "4", "-o", "t.npz"], " iter ", 0),
]


@pytest.mark.parametrize("argv, marker, workers", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_sigterm_ends_the_workers_and_exits_143(tmp_path, argv, marker, workers):
    before = snapshot(tmp_path)
    code, err, alive = _terminate_while_working(argv, tmp_path, marker, workers=workers)
    _assert_terminated(code, err, alive, tmp_path, before)


def test_sighup_does_the_same(tmp_path):
    before = snapshot(tmp_path)
    code, err, alive = _terminate_while_working(CASES[0][1], tmp_path, CASES[0][2], sig=signal.SIGHUP)
    _assert_terminated(code, err, alive, tmp_path, before, sig=signal.SIGHUP)


def test_sigterm_of_a_library_build_removes_its_lock(tmp_path):
    lib = tmp_path / "lib"
    before = snapshot(tmp_path)

    def locked():
        assert (lib / ".quadhzd-build.lock").is_file()  # the build is under way

    code, err, alive = _terminate_while_working(
        ["library", "build", "-o", lib, "--speeds", "0.5,0.6", "--nodes", "4", "--max-iter", "5",
         "--workers", "2"], tmp_path, "ETA", at_signal=locked)
    assert not (lib / ".quadhzd-build.lock").exists()
    # what a build writes before its first entry (the folder, an index) may stay; nothing else
    left = {p.name for p in lib.rglob("*")} if lib.exists() else set()
    assert left <= {"index.csv"}, left
    now = {k: v for k, v in snapshot(tmp_path).items() if not k.startswith(str(lib))}
    assert now == before
    text = "\n".join(err)
    assert code == 143, text[-2000:]
    assert not alive, f"worker processes left alive: {alive}"
    assert "Traceback" not in text and "leaked" not in text, text[-2000:]
    assert err[-1].split("\r")[-1] == "quadhzd: terminated", text[-2000:]


@settings(deadline=None, derandomize=True, database=None, max_examples=3,
          suppress_health_check=list(HealthCheck))
@given(delay=st.floats(0.0, 1.5), sig=st.sampled_from([signal.SIGTERM, signal.SIGHUP]))
def test_a_signal_at_any_moment_of_the_pool_ends_the_tree(tmp_path_factory, delay, sig):
    """Property: whenever during the pool's work the signal comes (a random delay after the
    first finished run), the command ends with its code and one line, and leaves nothing."""
    cwd = tmp_path_factory.mktemp("sig")
    before = snapshot(cwd)
    code, err, alive = _terminate_while_working(CASES[0][1], cwd, CASES[0][2], sig=sig,
                                                at_signal=lambda: time.sleep(delay))
    _assert_terminated(code, err, alive, cwd, before, sig=sig)


def test_only_the_closed_scheduler_heartbeat_is_dropped():
    """The local cluster's worker filter drops the one shutdown record (the heartbeat finding
    the scheduler's connection closed) and keeps a heartbeat failing otherwise, and all else."""
    import logging

    from distributed.comm.core import CommClosedError

    from quadhzd.library.quiet import HEARTBEAT_LOST, _ClosedSchedulerHeartbeat

    def record(msg, exc):
        info = (type(exc), exc, None) if exc is not None else None
        return logging.LogRecord("distributed.worker", logging.ERROR, __file__, 1, msg, (), info)

    f = _ClosedSchedulerHeartbeat()
    assert not f.filter(record(HEARTBEAT_LOST + ".", CommClosedError("in <TCP (closed)>: Stream is closed")))
    assert f.filter(record(HEARTBEAT_LOST + ".", ConnectionRefusedError("refused")))
    assert f.filter(record("Compute Failed", CommClosedError("closed")))
    assert f.filter(record("something else", None))

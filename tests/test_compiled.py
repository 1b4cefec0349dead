"""Compiled point derivatives (opt/compiled.py): equal to the virtual machine, cached, and a
clean fallback when there is no compiler or it fails."""

import stat

import numpy as np
import pytest

from quadhzd.hybrid import builtin_cycle
from quadhzd.model.robot import load_robot
from quadhzd.opt import ProblemOptions, SolverOptions, compiled, optimize
from quadhzd.opt.problem import GaitProblem

pytestmark = [pytest.mark.skipif(compiled.find_compiler() is None, reason="no C compiler on this machine"),
              pytest.mark.xdist_group("compiled-cache")]  # one worker: the later tests reuse the cache

OPEN = dict(nodes=2, closed_loop=False)  # small point functions: a quick compile


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("quadhzd-cache")


@pytest.fixture
def compile_on(cache, monkeypatch):
    monkeypatch.setenv("QUADHZD_COMPILE", "1")
    monkeypatch.setenv("QUADHZD_CACHE", str(cache))
    monkeypatch.delenv("CC", raising=False)


@pytest.fixture(scope="module")
def problem():
    return GaitProblem(load_robot("vision60"), builtin_cycle("amble"), ProblemOptions(**OPEN))


def _evaluate(sd, problem, seed=0):
    import casadi as ca

    rng = np.random.default_rng(seed)
    x0, *_ = problem.bounds()
    x = x0 + 1e-2 * rng.standard_normal(x0.shape)
    lam = rng.standard_normal(problem.g.shape[0])
    g_fun = ca.Function("g", [problem.x], [problem.g])
    J = sd.jac_g(g_fun)(x, [])[1]
    H = sd.hess_lag()(x, [], 1.0, lam)
    return np.array(ca.densify(J)), np.array(ca.densify(H))


def test_compiled_derivatives_equal_the_virtual_machine_and_are_cached(problem, compile_on, cache):
    said = []
    sd = problem.structured("auto", said.append)
    # a Jacobian and a Hessian for each point function: two domains' dynamics, the foot heights
    # of the three legs that swing (clearance and apex rows) and the two impacts
    kinds = sorted(name.split("_")[0] for name in {blk.fun.name() for blk in problem.b.points})
    assert kinds == ["dyn"] * 2 + ["foot"] * 3 + ["impact"] * 2
    assert len(sd.compiled) == 14, said
    assert any("compiling 14 point function" in s for s in said), said
    libs = sorted(p.name for p in cache.glob("*.so"))
    assert len(libs) == 14
    # the impacts (one point each) are built without optimization, the rest with FLAGS
    assert sorted(sd.quick) == sorted(f"{blk.fun.name()}_{kind}" for blk in problem.b.points
                                      if "impact" in blk.name for kind in ("jac", "hess"))
    for name in sd.compiled:
        assert compiled.library_path(name, name in sd.quick).exists()
        assert not compiled.library_path(name, name not in sd.quick).exists()
    J_c, H_c = _evaluate(sd, problem)
    J_v, H_v = _evaluate(problem.structured("never"), problem)
    np.testing.assert_allclose(J_c, J_v, rtol=1e-12, atol=1e-12 * np.abs(J_v).max())
    np.testing.assert_allclose(H_c, H_v, rtol=1e-12, atol=1e-12 * np.abs(H_v).max())
    again = []
    sd2 = problem.structured("auto", again.append)  # from the cache: nothing compiled, nothing said
    assert sorted(sd2.compiled) == sorted(sd.compiled) and again == []
    assert sorted(p.name for p in cache.glob("*.so")) == libs


def test_background_compilation_serves_the_next_solve_and_never_builds_twice(problem, compile_on, cache,
                                                                            monkeypatch, tmp_path):
    """A cache that lacks one library (the first test filled ``cache``; one Jacobian is taken
    out): a solve uses the whole pairs it has, starts one background build of the missing
    library, is not held up by it, and the next solve uses all fourteen."""
    import shutil
    import time

    partial = tmp_path / "partial"
    if any(cache.glob("impact_*_jac_*.so")):
        shutil.copytree(cache, partial)
        monkeypatch.setenv("QUADHZD_CACHE", str(partial))
    else:  # run alone, or on another worker than the first test: fill a cache of its own
        partial.mkdir()
        monkeypatch.setenv("QUADHZD_CACHE", str(partial))
        assert len(problem.structured("auto").compiled) == 14
    # an impact's Jacobian: built without optimization, which the job file must carry over
    missing = min(partial.glob("impact_*_jac_*.so"), key=lambda p: p.stat().st_size)
    missing.unlink()
    said = []
    sd = problem.structured("background", said.append)  # returns at once
    # a point function's Jacobian and Hessian are used as a pair: its Hessian waits with it
    assert len(sd.compiled) == 12 and len(sd.background) == 1, said
    assert sd.background[0] in sd.quick and compiled.library_path(sd.background[0], True) == missing
    assert any("in the background" in s for s in said), said
    again = problem.structured("background")  # while it builds: not started twice
    assert again.background == [] and len(again.compiled) == 12
    J_v, H_v = _evaluate(problem.structured("never"), problem)
    deadline = time.monotonic() + 240
    while compiled.pending(sd.background, sd.quick) and time.monotonic() < deadline:
        time.sleep(0.2)
    log = partial / ".background.log"
    assert missing.exists(), log.read_text() if log.exists() else "no log"
    assert not list(partial.glob(".job-*")) and not list(partial.glob("*.claim"))
    later = problem.structured("background", said.append)  # the next solve: all compiled
    assert len(later.compiled) == 14 and later.background == []
    J_c, H_c = _evaluate(later, problem)
    np.testing.assert_allclose(J_c, J_v, rtol=1e-12, atol=1e-12 * np.abs(J_v).max())
    np.testing.assert_allclose(H_c, H_v, rtol=1e-12, atol=1e-12 * np.abs(H_v).max())


def test_a_solve_with_compiled_code_matches_the_virtual_machine(compile_on):
    robot = load_robot("vision60")
    options = ProblemOptions(duration_range=None, **OPEN)
    a = optimize(robot, "amble", options, SolverOptions(compile="auto"))
    b = optimize(robot, "amble", options, SolverOptions(compile="never"))
    assert a.success and b.success
    assert a.stats[-1].cost == pytest.approx(b.stats[-1].cost, rel=1e-6)


def test_no_compiler_means_the_virtual_machine(problem, compile_on, monkeypatch, tmp_path):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setenv("QUADHZD_CACHE", str(tmp_path / "empty"))
    assert compiled.find_compiler() is None and not compiled.enabled()
    said = []
    sd = problem.structured("auto", said.append)
    assert sd.compiled == [] and said == []
    np.testing.assert_allclose(_evaluate(sd, problem)[1], _evaluate(problem.structured("never"), problem)[1])


def test_a_failing_compiler_falls_back_with_a_note_and_leaves_no_library(problem, compile_on, monkeypatch, tmp_path):
    cc = tmp_path / "broken-cc"
    cc.write_text("#!/bin/sh\necho 'broken-cc: internal compiler error' >&2\nexit 1\n")
    cc.chmod(cc.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("CC", str(cc))
    monkeypatch.setenv("QUADHZD_CACHE", str(tmp_path / "cache"))
    said = []
    sd = problem.structured("auto", said.append)
    assert sd.compiled == []
    notes = [s for s in said if "stays on CasADi's virtual machine" in s]
    assert len(notes) == 14 and "internal compiler error" in notes[0], said
    assert list((tmp_path / "cache").glob("*.so")) == []
    assert list((tmp_path / "cache").glob(".build-*")) == []


def test_compile_never_and_the_environment_switch(problem, compile_on, monkeypatch):
    assert problem.structured("never").compiled == []
    monkeypatch.setenv("QUADHZD_COMPILE", "0")
    assert not compiled.enabled("auto")
    with pytest.raises(ValueError, match="compile: expected one of 'background', 'auto', 'never'"):
        SolverOptions(compile="yes")



def test_a_background_compiler_that_cannot_start_releases_its_claims(monkeypatch, tmp_path):
    """The job is written and the compiler started by a thread (the solve does not wait for
    the serialization): when the process cannot start, the claims are released (a later solve
    compiles the library), no job file is left and the solve is told it stays on the VM."""
    import subprocess
    import threading

    import casadi as ca

    monkeypatch.setenv("QUADHZD_COMPILE", "1")
    monkeypatch.setenv("QUADHZD_CACHE", str(tmp_path))

    def no_process(*_a, **_k):
        raise OSError("no such file")
    monkeypatch.setattr(subprocess, "Popen", no_process)
    x = ca.SX.sym("x", 2)
    f = ca.Function("claims_test_f", [x], [ca.sin(x)])
    said = []
    assert compiled.compile_in_background([f], "background", said.append) == ["claims_test_f"]
    for th in threading.enumerate():
        if th.name == "quadhzd-compile-job":
            th.join(30)
    assert not list(tmp_path.glob("*.claim")) and not list(tmp_path.glob(".job-*"))
    assert any("could not start the background compiler (no such file)" in s for s in said), said
    assert not compiled.pending(["claims_test_f"])


def _run_background_job(job):
    """The background compiler on a job file, as compile_in_background starts it."""
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-c", compiled.BACKGROUND_ENTRY, str(job)], capture_output=True,
                          text=True, timeout=300)


def test_the_background_compiler_reads_flagged_jobs_and_those_of_older_versions(compile_on, monkeypatch, tmp_path):
    """A job line is ``quick|full <tab> function``; a line without flags (written by an older
    version while it was upgraded) is built with the default flags.  Each library lands under
    its own flags' key and the claims are released."""
    import casadi as ca

    monkeypatch.setenv("QUADHZD_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 2)
    fast, plain, old = (ca.Function(name, [x], [ca.sin(x) * k]) for k, name in
                        enumerate(("job_quick_f", "job_full_f", "job_old_f"), 1))
    for f, quick in ((fast, True), (plain, False), (old, False)):
        assert compiled._claim(f.name(), quick)
    job = tmp_path / ".job-test.casadi"
    job.write_text(f"quick\t{fast.serialize()}\nfull\t{plain.serialize()}\n{old.serialize()}\n")
    proc = _run_background_job(job)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert compiled.library_path("job_quick_f", quick=True).exists()
    assert not compiled.library_path("job_quick_f").exists()
    assert compiled.library_path("job_full_f").exists() and compiled.library_path("job_old_f").exists()
    assert not list(tmp_path.glob("*.claim")) and not job.exists()
    assert float(compiled.load("job_old_f")([0.5, 1.0])[1]) == pytest.approx(3 * np.sin(1.0))


def test_a_job_that_fails_to_parse_releases_the_claims_of_the_lines_before(compile_on, monkeypatch, tmp_path):
    import casadi as ca

    monkeypatch.setenv("QUADHZD_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 2)
    good = ca.Function("job_good_f", [x], [ca.cos(x)])
    assert compiled._claim("job_good_f")
    job = tmp_path / ".job-bad.casadi"
    job.write_text(f"full\t{good.serialize()}\nfull\tnot a serialized function\n")
    proc = _run_background_job(job)
    assert proc.returncode != 0
    assert not list(tmp_path.glob("*.claim")) and not job.exists()

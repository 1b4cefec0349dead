"""The CLI's contract, as the reliability tests check it (docs/cli.md: Exit codes and guarantees).

:func:`run` calls ``quadhzd.cli.app.main`` in-process in a given working folder, with stdout and
stderr captured (a subprocess costs 2 s).  :func:`snapshot` records the files of folders (name
-> sha256), so a test can assert that no input changed and no partial output was left.
"""

import contextlib
import hashlib
import io
import os
from pathlib import Path

import numpy as np

from quadhzd.cli.app import main

ROOT = Path(__file__).parents[1]
GAITS = ROOT / "gaits"
WALK = GAITS / "vision60_walk.npz"
WALK_STABLE = GAITS / "vision60_walk_stable.npz"


class Reached(BaseException):
    """Raised by a stub of a command's work: the command got past its checks.  A BaseException,
    so that no ``except Exception`` on the way swallows it."""


def run(argv, cwd):
    """(exit code or "reached", stdout, stderr) of ``quadhzd ARGV`` run in ``cwd``."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.chdir(cwd), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exc:  # argparse
            code = exc.code
        except Reached:
            code = "reached"
    return code, out.getvalue(), err.getvalue()


def snapshot(*folders):
    """{path: sha256} of every file under ``folders`` (recursively, hidden files included)."""
    files = {}
    for folder in folders:
        for p in sorted(Path(folder).rglob("*")):
            if p.is_file() and not p.is_symlink():
                files[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
            elif not p.is_dir():
                files[str(p)] = "special"
    return files


def assert_one_line_error(code, err, *needles):
    """Exit 2, exactly one line on stderr, no traceback, every needle in it."""
    lines = err.strip().splitlines()
    assert code == 2, (code, err)
    assert len(lines) == 1, err
    assert "Traceback" not in err and "error" in lines[0], err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def raw(path):
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def write_raw(path, fields):
    np.savez(path, **fields)
    return path


def fake_npy_member(path, name, shape, dtype="<f8"):
    """Add to the archive ``path`` a member ``name.npy`` whose header declares ``shape`` but
    holds no data (a "bomb" of declared size)."""
    import zipfile

    from numpy.lib import format as npformat

    buf = io.BytesIO()
    npformat.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False, "shape": tuple(shape)})
    with zipfile.ZipFile(path, "a") as zf:
        zf.writestr(name + ".npy", buf.getvalue() + b"\0" * 64)
    return path


def stub_work(monkeypatch, cwd, keep=()):
    """Replace every command's work with a stub that checks nothing was written in ``cwd`` yet
    (besides ``keep``) and raises :class:`Reached`."""
    import quadhzd.io.export
    import quadhzd.library
    import quadhzd.opt
    import quadhzd.playback
    import quadhzd.playback.robustness
    import quadhzd.stability.design
    import quadhzd.stability.gait_stability
    import quadhzd.viz.animate
    import quadhzd.viz.plots

    before = sorted(os.listdir(cwd))

    def reached(*args, **kwargs):
        now = sorted(os.listdir(cwd))
        assert now == before, f"written before the work started: {set(now) - set(before)}"
        raise Reached

    for module, name in ((quadhzd.opt, "optimize"), (quadhzd.stability.design, "optimize_stable"),
                         (quadhzd.viz.plots, "save_all"), (quadhzd.viz.animate, "animate"),
                         (quadhzd.stability.gait_stability, "run_gait"),
                         (quadhzd.stability.gait_stability, "analyze"),
                         (quadhzd.stability.gait_stability, "stabilize"),
                         (quadhzd.playback, "playback"), (quadhzd.playback.robustness, "run_suite"),
                         (quadhzd.io.export, "controller_doc"), (quadhzd.library, "build")):
        monkeypatch.setattr(module, name, reached)

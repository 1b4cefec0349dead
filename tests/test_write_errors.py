"""A full or failing disk while an output is written (issue 30: "ENOSPC while writing"):
:func:`quadhzd.io.files.atomic_write` raises :class:`WriteFailed` naming the output, removes
its temporary file and leaves the old file as it was; the CLI prints one line and exits 1 (a
full disk is neither bad input, exit 2, nor a computation of ours; 1 is "did not succeed").
"""

import errno
import os

import pytest

from quadhzd.io import files
from quadhzd.io.gaitfile import Gait

from clicontract import WALK, run, snapshot

REAL_FDOPEN = os.fdopen
DEVICE = {"ENOSPC": (errno.ENOSPC, "no space left on device"),
          "EDQUOT": (errno.EDQUOT, "disk quota exceeded"),
          "EIO": (errno.EIO, "input/output error")}


class _FullDisk:
    """A file object whose write puts half the bytes on disk, then fails with ``code``."""

    def __init__(self, fh, code, seen, folder):
        self.fh, self.code, self.seen, self.folder = fh, code, seen, folder

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.fh.close()

    def write(self, data):
        self.fh.write(data[:len(data) // 2])
        self.fh.flush()
        self.seen.extend(os.listdir(self.folder))
        raise OSError(self.code, os.strerror(self.code))

    def __getattr__(self, name):
        return getattr(self.fh, name)


def _full_disk(monkeypatch, code, where, folder):
    """Make atomic_write fail with ``code``: in the write (``where="write"``, a partial
    temporary file is then in ``folder``) or when the temporary file is made (``"create"``)."""
    seen = []
    if where == "write":
        def fdopen(fd, *args, **kwargs):
            fh = REAL_FDOPEN(fd, *args, **kwargs)
            return _FullDisk(fh, code, seen, folder)
        monkeypatch.setattr(files.os, "fdopen", fdopen)
    else:
        real = files.tempfile.mkstemp

        def mkstemp(*args, prefix="", **kwargs):  # the disk fills after the door's probe
            if prefix.startswith(".quadhzd-probe-"):
                return real(*args, prefix=prefix, **kwargs)
            raise OSError(code, os.strerror(code))
        monkeypatch.setattr(files.tempfile, "mkstemp", mkstemp)
    return seen


@pytest.mark.parametrize("where", ["write", "create"])
@pytest.mark.parametrize("name", DEVICE, ids=DEVICE.keys())
@pytest.mark.parametrize("fmt", ["json", "c-header"])
def test_export_on_a_full_disk_is_one_line_and_keeps_the_old_file(tmp_path, monkeypatch, name, where, fmt):
    code_, text = DEVICE[name]
    (tmp_path / "g.npz").write_bytes(WALK.read_bytes())
    (tmp_path / "out.x").write_text("the old export\n")
    before = snapshot(tmp_path)
    with monkeypatch.context() as m:
        seen = _full_disk(m, code_, where, tmp_path)
        code, out, err = run(["export", "g.npz", "--format", fmt, "-o", "out.x"], tmp_path)
    lines = err.strip().splitlines()
    assert code == 1, (code, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("quadhzd: error: cannot write out.x: ") and text in lines[0], lines[0]
    if where == "write":  # the partial temporary file was there, and is gone
        assert any(n.startswith(".out.x.") for n in seen), seen
    assert snapshot(tmp_path) == before  # the old file untouched, no temporary file left


def test_gait_save_on_a_full_disk_raises_write_failed(tmp_path, monkeypatch):
    gait = Gait.load(WALK)
    target = tmp_path / "g.npz"
    target.write_bytes(b"old")
    with monkeypatch.context() as m:
        _full_disk(m, errno.ENOSPC, "write", tmp_path)
        with pytest.raises(files.WriteFailed) as info:
            gait.save(target)
    assert str(target) in str(info.value) and "no space left on device" in str(info.value)
    assert sorted(os.listdir(tmp_path)) == ["g.npz"] and target.read_bytes() == b"old"


def test_a_by_name_writer_on_a_full_disk(tmp_path):
    def writer(tmp):
        with open(tmp, "wb") as fh:
            fh.write(b"half")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(files.WriteFailed, match="no space left on device"):
        files.atomic_write(tmp_path / "a.gif", writer, by_name=True)
    assert os.listdir(tmp_path) == []


def test_other_os_errors_are_not_reported_as_a_full_disk(tmp_path):
    def writer(fh):
        raise OSError(errno.EACCES, os.strerror(errno.EACCES))

    with pytest.raises(OSError) as info:
        files.atomic_write(tmp_path / "x", writer)
    assert not isinstance(info.value, files.WriteFailed)
    assert os.listdir(tmp_path) == []


def test_every_json_on_stdout_is_strict(tmp_path, monkeypatch):
    """A non-finite number in a command's --json object is written as null (no NaN/Infinity)."""
    import json as _json

    from quadhzd.stability import gait_stability as gs

    from clicontract import GAITS, run

    real = gs.analyze

    def nan_rho(*a, **k):
        res = real(*a, **k)
        res.rho_fd, res.fd_rel_error = float("nan"), float("inf")
        return res

    monkeypatch.setattr(gs, "analyze", nan_rho)
    code, out, err = run(["analyze", GAITS / "vision60_walk_stable.npz", "--json"], tmp_path)
    assert code == 0, err
    doc = _json.loads(out, parse_constant=lambda c: pytest.fail(f"{c} in --json"))
    assert doc["rho_fd"] is None and doc["fd_rel_error"] is None

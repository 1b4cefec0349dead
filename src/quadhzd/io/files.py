"""Output files: checked before any work, written atomically, never over an input.

:func:`check_output` is the one check every command runs on every path it will write, *before*
it loads or computes anything: the path is not an existing folder (or FIFO, device), its folder
exists and is writable (probed by creating and removing a temporary file there, so a read-only
file system counts too), it is none of the command's inputs (resolved paths, symlinks
included, and :func:`os.path.samefile` for hard links), and an existing file is replaced only
when its path was named explicitly or ``force`` is given.  :func:`check_folder` does the same
for an output folder.  A refusal is an :class:`~quadhzd.errors.OptionsError` (a
:class:`~quadhzd.errors.QuadhzdError`) whose one-line message starts with the option's name.

:func:`atomic_write` writes to a temporary file in the target folder, then renames: a reader
never sees a half-written file, and a failed write leaves the previous file intact.  New files
get the usual permissions (0666 minus the umask), not mkstemp's private 0600.  Within
:func:`protect` (the CLI wraps every command in it) it also refuses to replace any of the
protected inputs, a last line of defence behind :func:`check_output`.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from pathlib import Path

from ..errors import OptionsError

_PROTECTED: list[Path] | None = None  # inputs of the running command, within protect()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def same_file(a, b) -> bool:
    """Whether paths ``a`` and ``b`` name the same file: equal once resolved (symlinks followed),
    or the same inode (:func:`os.path.samefile`, hard links) where both exist."""
    a, b = Path(a), Path(b)
    try:
        if os.path.samefile(a, b):
            return True
    except OSError:  # one of them does not exist (or cannot be stat'ed)
        pass
    return Path(os.path.realpath(a)) == Path(os.path.realpath(b))


@contextlib.contextmanager
def protect(paths=()):
    """Within the block :func:`atomic_write` refuses to replace any of ``paths`` (and of the
    inputs :func:`check_output` registers)."""
    global _PROTECTED
    saved = _PROTECTED
    _PROTECTED = list(saved or ()) + [Path(p) for p in paths if p is not None]
    try:
        yield
    finally:
        _PROTECTED = saved


def _register(inputs):
    if _PROTECTED is not None:
        _PROTECTED.extend(Path(p) for p in inputs if p is not None)


def _fail(option, message):
    raise OptionsError(option, f"{option}: {message}")


def _writable_folder(option, folder):
    """``folder`` exists, is a folder and a file can be created in it."""
    shown = folder if str(folder) else Path(".")
    if not folder.exists():
        _fail(option, f"folder {shown} does not exist")
    if not folder.is_dir():
        _fail(option, f"{shown} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".quadhzd-probe-", dir=folder)
    except OSError as exc:
        _fail(option, f"folder {shown} is not writable ({exc.strerror or type(exc).__name__})")
    os.close(fd)
    os.unlink(probe)


def _check_inputs(option, path, inputs):
    for src in inputs:
        if src is not None and same_file(path, src):
            _fail(option, f"{path} is an input file of this command ({src}); refusing to overwrite it, "
                          "choose another path")
    _register(inputs)


def check_output(path, option="output", inputs=(), *, explicit=True, force=False, nameable=True):
    """Check ``path`` as a file to be written, before any work (see the module doc); returns it
    as a :class:`~pathlib.Path`.  ``explicit``: the user named the path (an existing file there
    is replaced); a default or derived path that exists is refused unless ``force`` (the message
    says ``option`` can name it, unless ``nameable`` is False: a path derived from another)."""
    if path is None or not str(path).strip():
        _fail(option, "empty output path")
    out = Path(path)
    if out.is_dir():
        _fail(option, f"{out} is a directory")
    if out.exists() and not stat.S_ISREG(out.stat().st_mode):
        _fail(option, f"{out} is not a regular file (a FIFO, device or socket)")
    _writable_folder(option, out.parent)  # the temporary file and the rename happen there
    _check_inputs(option, out, inputs)
    if out.exists() and not explicit and not force:
        how = f"name it with {option} or pass --force" if nameable else "pass --force"
        _fail(option, f"{out} exists; not replaced: {how} to replace it")
    return out


def check_folder(path, option="output", inputs=(), contents=(), *, explicit=True, force=False):
    """Check ``path`` as an output folder (created by the writer if missing; its parent must
    exist), before any work; ``contents`` are the file names to be written in it, checked
    against ``inputs``.  A default folder (not ``explicit``) that exists and is not empty is
    refused unless ``force``."""
    if path is None or not str(path).strip():
        _fail(option, "empty output folder")
    out = Path(path)
    if out.exists():
        if not out.is_dir():
            _fail(option, f"{out} exists and is not a folder")
        _writable_folder(option, out)
        if not explicit and not force and any(out.iterdir()):
            _fail(option, f"folder {out} exists and is not empty; name it with {option} to write "
                          "into it, or pass --force")
    else:
        _writable_folder(option, out.parent)
    for name in contents:
        _check_inputs(option, out / name, inputs)
    _register(inputs)
    return out


def check_distinct(named):
    """``named``: (option, path) pairs of one command's outputs; no two may be the same file."""
    seen = []
    for option, path in named:
        if path is None:
            continue
        for other_option, other in seen:
            if same_file(path, other):
                _fail(option, f"{path} is also the output of {other_option}; choose another path")
        seen.append((option, path))


def atomic_write(path, writer, mode="wb", suffix=".tmp", by_name=False):
    """Call ``writer(fh)`` (or ``writer(tmp_path)`` with ``by_name``) and rename onto ``path``."""
    path = Path(path)
    for src in _PROTECTED or ():
        if same_file(path, src):
            raise OptionsError("output", f"{path} is an input file of this command; refusing to "
                                         "overwrite it")
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise OptionsError("output", f"{path}: is a directory; cannot write a file there")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=folder)
    except OSError as exc:  # folder missing or not writable: the caller's path, one line
        raise OptionsError("output", f"{path}: cannot write here ({exc.strerror or type(exc).__name__})") from None
    try:
        if by_name:
            os.close(fd)
            writer(tmp)
        else:
            extra = {"newline": ""} if "b" not in mode else {}
            with os.fdopen(fd, mode, **extra) as fh:
                writer(fh)
                fh.flush()
                os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path

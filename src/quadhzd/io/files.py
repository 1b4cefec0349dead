"""Output files: written atomically, never over an input of the running command.

(The checks of an output path before any work are :mod:`quadhzd.io.paths`; this module is a
robot-free core and imports nothing from quadhzd.)

:func:`atomic_write` writes to a temporary file in the target folder, then renames: a reader
never sees a half-written file, and a failed write leaves the previous file intact.  New files
get the usual permissions (0666 minus the umask), not mkstemp's private 0600.  Within
:func:`protect` (the CLI wraps every command in it) it also refuses to replace any of the
protected inputs (raising :class:`ProtectedInput`), a last line of defence behind
:func:`quadhzd.io.paths.check_output`.  A full or failing device (ENOSPC, EDQUOT, EIO, EFBIG)
raises :class:`WriteFailed`, naming the output, after the temporary file is removed.
"""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from pathlib import Path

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


class ProtectedInput(PermissionError):
    """:func:`atomic_write` was asked to replace an input of the running command (within
    :func:`protect`); the CLI reports it as a one-line error, exit 2."""


class WriteFailed(OSError):
    """:func:`atomic_write` could not write its output for want of room or of a working device
    (ENOSPC, EDQUOT, EIO, EFBIG): the temporary file is removed, the old file left as it was.  The
    CLI reports it as one line naming the file, exit 1 (neither bad input nor a computation)."""

    def __init__(self, path, code):
        super().__init__(code, os.strerror(code), str(path))
        self.path = Path(path)

    def __str__(self):
        return (f"cannot write {self.path}: {self.strerror[:1].lower()}{self.strerror[1:]} "
                "(nothing written; an existing file is left as it was)")


# the errors of a full or failing device, not of the path or the data
DEVICE_ERRORS = frozenset(e for e in (errno.ENOSPC, getattr(errno, "EDQUOT", None), errno.EIO,
                                      getattr(errno, "EFBIG", None)) if e is not None)


def register(inputs):
    """Add ``inputs`` to the protected paths of the running :func:`protect` block (if any)."""
    if _PROTECTED is not None:
        _PROTECTED.extend(Path(p) for p in inputs if p is not None)


# atomic_write's temporary file is ".NAME.XXXXXXXX<suffix>" (mkstemp's 8 random characters; the
# longest suffix used is animate's ".tmp.gif"): a name fits when it fits with these bytes
TEMP_OVERHEAD = len(".") + len(".") + 8 + len(".tmp.gif")


def name_max(folder) -> int:
    """The longest file name (bytes) the file system of ``folder`` takes (255 if unknown)."""
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError, TypeError):
        return 255


def atomic_write(path, writer, mode="wb", suffix=".tmp", by_name=False):
    """Call ``writer(fh)`` (or ``writer(tmp_path)`` with ``by_name``) and rename onto ``path``."""
    path = Path(path)
    for src in _PROTECTED or ():
        if same_file(path, src):
            raise ProtectedInput(f"{path} is the input file of this command; refusing to overwrite it")
    folder = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=folder)
    except OSError as exc:
        if exc.errno in DEVICE_ERRORS:  # no room even for an empty file (no free inode)
            raise WriteFailed(path, exc.errno) from exc
        raise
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
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError) and not isinstance(exc, WriteFailed) and exc.errno in DEVICE_ERRORS:
            raise WriteFailed(path, exc.errno) from exc
        raise
    return path

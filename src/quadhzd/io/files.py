"""Output files: written atomically, never over an input of the running command.

(The checks of an output path before any work are :mod:`quadhzd.io.paths`; this module is a
robot-free core and imports nothing from quadhzd.)

:func:`atomic_write` writes to a temporary file in the target folder, then renames: a reader
never sees a half-written file, and a failed write leaves the previous file intact.  New files
get the usual permissions (0666 minus the umask), not mkstemp's private 0600.  Within
:func:`protect` (the CLI wraps every command in it) it also refuses to replace any of the
protected inputs (raising :class:`ProtectedInput`), a last line of defence behind
:func:`quadhzd.io.paths.check_output`.
"""

from __future__ import annotations

import contextlib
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
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=folder)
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

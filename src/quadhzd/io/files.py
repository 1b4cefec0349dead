"""Atomic output files: write to a temporary file in the target folder, then rename.

A reader never sees a half-written file, and a failed write leaves the previous file intact.
New files get the usual permissions (0666 minus the umask), not mkstemp's private 0600.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path, writer, mode="wb", suffix=".tmp", by_name=False):
    """Call ``writer(fh)`` (or ``writer(tmp_path)`` with ``by_name``) and rename onto ``path``."""
    path = Path(path)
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

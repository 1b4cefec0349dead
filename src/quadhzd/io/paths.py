"""Output paths, checked before any work.

:func:`check_output` is the one check every command runs on every path it will write, *before*
it loads or computes anything: the path is not an existing folder (or FIFO, device), its folder
exists and is writable (probed by creating and removing a temporary file there, so a read-only
file system counts too), it is none of the command's inputs (resolved paths, symlinks
included, and :func:`os.path.samefile` for hard links), and an existing file is replaced only
when its path was named explicitly or ``force`` is given.  :func:`check_folder` does the same
for an output folder, :func:`check_distinct` keeps a command's outputs apart.  A refusal is an
:class:`~quadhzd.errors.OptionsError` (a :class:`~quadhzd.errors.QuadhzdError`) whose one-line
message starts with the option's name.  The inputs checked are also registered with
:func:`quadhzd.io.files.protect`, so that :func:`~quadhzd.io.files.atomic_write` refuses them
too.
"""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

from ..errors import OptionsError
from .files import TEMP_OVERHEAD, name_max, register, same_file


def _fail(option, message):
    raise OptionsError(option, f"{option}: {message}")


def _name_fits(option, path, overhead=TEMP_OVERHEAD, what="file"):
    """The last component of ``path`` fits the file system's name length with ``overhead`` bytes
    more (the temporary file of :func:`~quadhzd.io.files.atomic_write`), checked before any work:
    too long a name would fail with ENAMETOOLONG after it."""
    name = Path(path).name
    folder = Path(path).parent if str(Path(path).parent) else Path(".")
    size = len(os.fsencode(name))
    most = name_max(folder if folder.exists() else Path(".")) - overhead
    if size > most:
        shown = name if len(name) <= 40 else f"{name[:24]}...{name[-8:]}"
        _fail(option, f"the {what} name '{shown}' is {size} bytes long; at most {most} bytes (the file "
                      f"system takes {most + overhead}" + (f", and the temporary file written first adds {overhead})"
                                                           if overhead else ")"))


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
            _fail(option, f"{path} is the input file {src} of this command; refusing to overwrite it, "
                          "choose another path")
    register(inputs)


def check_output(path, option="output", inputs=(), *, explicit=True, force=False, nameable=True):
    """Check ``path`` as a file to be written, before any work (see the module doc); returns it
    as a :class:`~pathlib.Path`.  ``explicit``: the user named the path (an existing file there
    is replaced); a default or derived path that exists is refused unless ``force`` (the message
    says ``option`` can name it, unless ``nameable`` is False: a path derived from another)."""
    if path is None or not str(path).strip():
        _fail(option, "empty output path")
    out = Path(path)
    _name_fits(option, out)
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
    _name_fits(option, out, 0, "folder")
    for name in contents:
        _name_fits(option, out / name)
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
    register(inputs)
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

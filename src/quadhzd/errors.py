"""User-facing errors.

Every error that a user can cause by bad input (a file, a field, an option) is raised as a
:class:`QuadhzdError` (or a subclass) whose message is one line naming the file, field or option
and what was expected.  The CLI prints it on stderr and exits with code 2; library users can
catch it.  ``QuadhzdError`` subclasses ``ValueError`` so that ``except ValueError`` also works.
"""


class QuadhzdError(ValueError):
    """A one-line, user-facing error (bad input, unsupported model, malformed file)."""


class RobotModelError(QuadhzdError):
    """The robot description cannot be loaded or used (missing file, bad URDF, unknown feet)."""


class GaitFileError(QuadhzdError):
    """A gait file is missing, malformed, or of an unsupported version."""


class CycleError(QuadhzdError):
    """A gait cycle (its dict or JSON file) is malformed: unknown key, bad foot, not one closed
    cycle, contact bookkeeping that does not add up."""


class LibraryIndexError(QuadhzdError):
    """A gait library's ``index.csv`` cannot be used: malformed, or a row names a file that is
    not inside the library folder (absolute, ``..``, a symlink out of it, an empty cell)."""


class OptionsError(QuadhzdError):
    """An option has a bad value.  ``field`` names the option's field (e.g. ``"nodes"``), so a
    program can report it under its own name for it (the CLI names its flag)."""

    def __init__(self, field, message):
        super().__init__(message)
        self.field = field

    def __reduce__(self):  # rebuilt with both arguments (e.g. raised in a worker process)
        return (type(self), (self.field, str(self)))


class ComputationFailed(QuadhzdError):
    """A computation that did not succeed on valid input (the closed loop of a gait does not
    complete a half cycle at any gain tried, ...): the CLI prints its one line and exits 1, not 2.
    ``reason`` is the message without its ``hint`` (what to try next), e.g. for a log line per
    attempt; ``str()`` is both."""

    def __init__(self, reason, hint=None):
        super().__init__(f"{reason}; {hint}" if hint else reason)
        self.reason, self.hint = reason, hint

    def __reduce__(self):  # rebuilt with both arguments (e.g. raised in a worker process)
        return (type(self), (self.reason, self.hint))


class Terminated(KeyboardInterrupt):
    """Raised by the CLI's SIGTERM/SIGHUP handler (``signum`` is the signal), so that every
    ``with``/``finally`` on the way runs as for Ctrl-C: pools end their worker processes,
    temporary files and locks are removed.  A subclass of ``KeyboardInterrupt``: code that stops
    cleanly on Ctrl-C (Ipopt's callback, for one) stops the same way on it; ``main()`` tells
    the two apart by the signal it recorded and exits 128 + signum."""

    def __init__(self, signum=15):
        super().__init__(signum)
        self.signum = signum

"""How a command of the ``quadhzd`` command line runs: a stdout that survives its reader going
away, and Ctrl-C, SIGTERM and SIGHUP recorded even where a library swallows them, so that
:func:`quadhzd.cli.app.main` exits with one line and the code of what happened
(:mod:`quadhzd.cli.common`: the exit codes)."""

from __future__ import annotations

import os
import signal
import threading

from ..errors import Terminated


class PipeSafeStdout:
    """sys.stdout for a command: when the reader goes away (``quadhzd ... | head -1``), the
    rest of the output is discarded (file descriptor 1 onto os.devnull, the recipe of the Python
    docs' "Note on SIGPIPE") and the command goes on: its files are still written.  ``closed``
    records that it happened; main() then exits with 141 (128 + SIGPIPE, what a shell reports
    for a command killed by the closed pipe)."""

    def __init__(self, stream):
        self._stream, self.closed_pipe = stream, False

    def _discard(self):
        self.closed_pipe = True
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._stream.fileno())
            os.close(devnull)
        except (OSError, ValueError, AttributeError):
            pass
        self._stream = open(os.devnull, "w")  # noqa: SIM115 (lives as long as the command)

    def write(self, text):
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self._discard()
            return len(text)

    def flush(self):
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._discard()

    def __getattr__(self, name):
        return getattr(self._stream, name)


class Interrupts:
    """Records a Ctrl-C (SIGINT) even where a library swallows the KeyboardInterrupt: CasADi
    turns one inside Ipopt into a failed solve ("User_Requested_Stop").  Commands call
    :func:`check_interrupt` after such calls; main() exits 130 either way.

    SIGTERM and SIGHUP raise :class:`~quadhzd.errors.Terminated` (a KeyboardInterrupt) the same
    way, once, so that every ``with``/``finally`` runs (pools end their workers, temporary files
    and locks are removed; a second signal while that runs is ignored); main() exits 143 for
    either (the line names SIGHUP).  A worker process forked from this one inherits the handlers:
    there they restore the default and die of the signal, as a plain process would."""

    seen = False
    terminated = None  # the number of the SIGTERM/SIGHUP received, if one was
    TERMINATING = ("SIGTERM", "SIGHUP")

    def __enter__(self):
        self.installed, self.restore = False, {}
        Interrupts.seen, Interrupts.terminated = False, None
        if threading.current_thread() is not threading.main_thread():
            return self
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            def handler(signum, frame):
                Interrupts.seen = True
                raise KeyboardInterrupt
            signal.signal(signal.SIGINT, handler)
            self.installed = True
        owner = os.getpid()

        def terminate(signum, frame):
            if os.getpid() != owner:  # a forked worker: die of the signal
                signal.signal(signum, signal.SIG_DFL)
                os.kill(os.getpid(), signum)
                return
            if Interrupts.terminated is not None:
                return  # already ending: let the cleanup run
            Interrupts.seen, Interrupts.terminated = True, signum
            raise Terminated(signum)

        for name in self.TERMINATING:
            sig = getattr(signal, name, None)
            if sig is not None and signal.getsignal(sig) == signal.SIG_DFL:
                self.restore[sig] = signal.signal(sig, terminate)
        return self

    def __exit__(self, *exc):
        if self.installed:
            signal.signal(signal.SIGINT, signal.default_int_handler)
        for sig, before in self.restore.items():
            signal.signal(sig, before)
        return False


class QuietAfterInterrupt:
    """sys.stderr for a command: once Ctrl-C was pressed, what the libraries still print (CasADi:
    ``WARNING("KeyboardInterruptException")``) is dropped, so the one line is main()'s."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text):
        if Interrupts.seen:
            return len(text)
        return self._stream.write(text)

    def __getattr__(self, name):
        return getattr(self._stream, name)


def signal_name(signum):
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def check_interrupt():
    """Raise KeyboardInterrupt if Ctrl-C was pressed during the command (even if swallowed),
    :class:`~quadhzd.errors.Terminated` if SIGTERM or SIGHUP was received."""
    if Interrupts.terminated is not None:
        raise Terminated(Interrupts.terminated)
    if Interrupts.seen:
        raise KeyboardInterrupt

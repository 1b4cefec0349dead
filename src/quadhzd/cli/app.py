"""The ``quadhzd`` command line: the parser of every command group and :func:`main`, which runs
one command and turns what happened into its exit code.  The commands themselves live in one
module per group (:data:`COMMANDS`), each registering its own; they parse arguments, call the
public API and print.

Exit codes (:mod:`.common`): 0 success, 1 a computation that did not succeed (failed solve,
unstable result), 2 bad input (unknown robot or gait, missing or malformed file, bad option): a
one-line message on stderr, never a traceback.
"""

from __future__ import annotations

import sys

from .. import __version__
from ..errors import ComputationFailed, OptionsError, QuadhzdError
from ..io.files import ProtectedInput, WriteFailed, protect
from . import export, gait, library, pictures, robot, sim, stability
from .common import (
    BAD_INPUT,
    FAILED,
    INTERRUPTED,
    OK,
    PIPE_CLOSED,
    TERMINATED,
    Parser,
    flag_message,
    need_command,
    one_line,
)
from .runtime import Interrupts, PipeSafeStdout, QuietAfterInterrupt, check_interrupt, signal_name

# command group -> its register(subparsers), in the order of `quadhzd --help`
COMMANDS = {"robot": robot.register, "opt": gait.register, "pictures": pictures.register,
            "sim": sim.register, "stability": stability.register, "export": export.register,
            "library": library.register}


def build_parser():
    parser = Parser(prog="quadhzd", description="Hybrid zero dynamics gaits for quadruped robots")
    parser.add_argument("--version", action="version", version=f"quadhzd {__version__}")
    sub = parser.add_subparsers(dest="command", parser_class=Parser)
    for register in COMMANDS.values():
        register(sub)
    return parser


def run(parser, args, saved_err):
    """Run the command of ``args``; its exit code (every error the command may raise is turned
    into one line on stderr)."""
    try:
        with Interrupts(), protect():
            code = int(args.func(args) or OK)
            check_interrupt()
    except ComputationFailed as exc:  # valid input, a computation that did not succeed
        print(f"quadhzd: {exc}", file=sys.stderr)
        code = FAILED
    except OptionsError as exc:  # a library field: name it by this command's flag
        print(f"quadhzd: error: {flag_message(parser, args, exc)}", file=sys.stderr)
        code = BAD_INPUT
    except (QuadhzdError, ProtectedInput) as exc:
        print(f"quadhzd: error: {one_line(exc)}", file=sys.stderr)
        code = BAD_INPUT
    except WriteFailed as exc:  # a full or failing disk: not bad input, so not 2
        print(f"quadhzd: error: {one_line(exc)}", file=sys.stderr)
        code = FAILED
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM/SIGHUP (Terminated, or swallowed and re-raised)
        if Interrupts.terminated is not None:
            name = signal_name(Interrupts.terminated)
            print("quadhzd: terminated" if name == "SIGTERM" else f"quadhzd: terminated ({name})",
                  file=saved_err)
            code = TERMINATED  # SIGHUP too: one code for "terminated" (issue 30)
        else:
            print("quadhzd: interrupted", file=saved_err)
            code = INTERRUPTED
    return code


def main(argv=None) -> int:
    """Run one command; returns its exit code: 0 ok, 1 a computation that did not succeed (or an
    output that could not be written: a full disk, one line naming the file), 2 bad
    input (one line on stderr), 130 interrupted (Ctrl-C), 143 terminated (SIGTERM or SIGHUP:
    one line, workers ended, temporary files and locks removed), 141 stdout
    closed early (the command still finished and wrote its files)."""
    parser = build_parser()
    if argv is None:
        argv = sys.argv[1:]
    if not argv:  # usage on stderr, one line like any other bad invocation
        return need_command(parser)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a bad flag (one line on stderr, 2), --help or --version (0)
        return exc.code if isinstance(exc.code, int) else BAD_INPUT
    if not getattr(args, "func", None):
        return need_command(parser)
    saved, out = sys.stdout, PipeSafeStdout(sys.stdout)
    saved_err = sys.stderr
    sys.stdout, sys.stderr = out, QuietAfterInterrupt(saved_err)
    try:
        code = run(parser, args, saved_err)
    finally:
        try:
            out.flush()
        finally:
            sys.stdout, sys.stderr = saved, saved_err
    if out.closed_pipe:
        return PIPE_CLOSED if code in (OK, PIPE_CLOSED) else code
    return code


if __name__ == "__main__":
    sys.exit(main())

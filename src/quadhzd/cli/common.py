"""What every command of the ``quadhzd`` command line shares: the parser, the argument types,
the output-path checks, the ``--json`` printing, the progress callbacks, the exit codes, and the
flags that name the library's fields in its error messages.

Exit codes: :data:`OK` success, :data:`FAILED` a computation that did not succeed (failed solve,
unstable result, an output that could not be written), :data:`BAD_INPUT` bad input (unknown
robot or gait, missing or malformed file, bad option: one line on stderr, never a traceback),
:data:`INTERRUPTED` Ctrl-C, :data:`PIPE_CLOSED` stdout closed early, :data:`TERMINATED` SIGTERM
or SIGHUP.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .. import Gait
from ..errors import QuadhzdError
from ..io.numbers import NumberError, bounds, expectation, parse_number, shown, strict_dumps
from ..io.paths import check_folder, check_output

OK, FAILED, BAD_INPUT = 0, 1, 2
INTERRUPTED, PIPE_CLOSED, TERMINATED = 130, 141, 143

# bounds of the CLI's own numeric options (the optimizer's are ProblemOptions'/SolverOptions')
MAX_SECONDS = 3600.0  # a playback or robustness run [s]
MAX_GAIN = 1e6  # PD gains, IO gains
MAX_STEPS = 10000  # half cycles of a simulation or check
MAX_COUNT = 10000  # half cycles, directions, workers: far above any real use


class Parser(argparse.ArgumentParser):
    """The parser of the command and of every command group."""

    def error(self, message):  # one line, exit 2, like every other bad-input path
        self.exit(BAD_INPUT, f"{self.prog}: error: {message}\n")


def need_command(parser):
    """A command group run without its command: usage on stderr (one line), exit 2."""
    choices = next((a.choices for a in parser._actions if isinstance(a, argparse._SubParsersAction)), {})
    print(f"{parser.prog}: error: a command is required; usage: {parser.prog} "
          f"{{{','.join(choices)}}} ... (--help explains each)", file=sys.stderr)
    return BAD_INPUT


def group(sub, name, help, dest):
    """A command group ``name`` (``quadhzd robot info``): its subparsers; run without a command
    it prints its usage (:func:`need_command`)."""
    p = sub.add_parser(name, help=help)
    p.set_defaults(func=lambda a, p=p: need_command(p))
    return p.add_subparsers(dest=dest, parser_class=Parser)


# ------------------------------------------------------------------------------ argument types
def number(low=None, high=None, *, above=False):
    """An argparse type: a finite number >= ``low`` (> ``low`` with ``above``) and <= ``high``;
    anything else (nan, inf, 1e300, -1, text, 401 digits) is refused by the parser with one line
    naming the flag (the rules of :func:`quadhzd.io.numbers.parse_number`)."""
    expected = expectation(low, high, above=above)

    def parse(text):
        try:
            return parse_number(text, low, high, above=above)
        except NumberError as exc:
            what = expected if exc.syntax else (bounds(low, high, above=above) or "finite")
            raise argparse.ArgumentTypeError(f"must be {what}, got {shown(text)}") from None

    parse.__name__ = "number"
    return parse


def count(low, high):
    """An argparse type: an integer in ``[low, high]`` (:func:`quadhzd.io.numbers.parse_number`)."""
    def parse(text):
        try:
            return parse_number(text, low, high, integer=True)
        except NumberError:
            raise argparse.ArgumentTypeError(f"must be {expectation(low, high, integer=True)}, "
                                             f"got {shown(text)}") from None

    parse.__name__ = "integer"
    return parse


def positive_int(text):
    """An argparse type: an integer from 1 to :data:`MAX_COUNT`."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if not 1 <= v <= MAX_COUNT:
        raise argparse.ArgumentTypeError(f"expected a positive integer <= {MAX_COUNT}, got {text!r}")
    return v


def names(text):
    """The items of a comma-separated flag value (``pd,vc``), blanks dropped."""
    return [x.strip() for x in str(text).split(",") if x.strip()]


def in_range(flag, value, low, high):
    """``value`` (an integer flag parsed by ``type=int``) within ``[low, high]``, else a one-line
    error naming ``flag``."""
    if not low <= value <= high:
        raise QuadhzdError(f"{flag}: must be >= {low} and <= {high}, got {value}")
    return value


# ------------------------------------------------------------------------------ files
def is_file_input(text):
    """``text`` (e.g. ``--robot``'s value) as an input file, or None for a built-in name."""
    return text if text is not None and Path(text).is_file() else None


def stem(path):
    """The file name of ``path`` without its suffix (default outputs are named after it)."""
    return Path(path).with_suffix("").name


def check_out(args, path, option, inputs, *, explicit=True, nameable=True):
    """``path`` as an output file of this command, checked before any work
    (:func:`quadhzd.io.paths.check_output`; ``--force`` replaces an existing default file)."""
    return check_output(path, option, inputs, explicit=explicit, nameable=nameable,
                        force=bool(getattr(args, "force", False)))


def check_dir(args, path, option, inputs, contents=(), *, explicit=True):
    """``path`` as an output folder of this command (:func:`quadhzd.io.paths.check_folder`)."""
    return check_folder(path, option, inputs, contents, explicit=explicit,
                        force=bool(getattr(args, "force", False)))


def gait_and_robot(path, *, warn=False):
    """The gait file ``path`` and the robot it names, loaded (bad input: one-line errors that
    name the file or the robot).  ``warn``: say on stderr when the gait was designed on
    another version of the robot's URDF (the public functions say it themselves, through
    their callbacks: only the commands without one warn here)."""
    from .. import load_robot  # Pinocchio: only when a command loads a robot

    gait = Gait.load(path)
    robot = load_robot(gait.robot)
    if warn and gait.urdf_sha256 and robot.urdf_sha256 != gait.urdf_sha256:
        warning(f"{path} was designed on another version of the {gait.robot} URDF")
    return gait, robot


# ------------------------------------------------------------------------------ output
def print_json(doc):
    """The one JSON object of ``--json`` (strict: a non-finite number is null)."""
    print(strict_dumps(doc))


def err(message):
    """A line on stderr (progress of a command whose stdout is its result)."""
    print(message, file=sys.stderr, flush=True)


def warning(message):
    err(f"quadhzd: warning: {message}")


def note(message):
    err(f"quadhzd: note: {message}")


def progress(printer=print, *, quiet=False, warn=warning):
    """The callback of a public function (:class:`quadhzd.TextProgress`): its lines with
    ``printer`` (none with ``quiet``), its warnings with ``warn`` (on stderr, however quiet)."""
    from ..api.progress import TextProgress  # the public API: loaded by the commands that call it (fast --help)

    return TextProgress(printer=(lambda _line: None) if quiet else printer, warn=warn)


# ------------------------------------------------------------------------------ errors
# library field -> argparse dest, where the flag is named otherwise
FIELD_DESTS = {"rounds": "stable_rounds", "plot_dir": "plot", "controllers": "controller"}


def flag_message(parser, args, exc):
    """The message of an :class:`~quadhzd.errors.OptionsError` with its leading field
    (``nodes: ...``, ``StabilizeOptions.target: ...``) replaced by the flag (or argument) of
    the command that ran (``--nodes: ...``, ``--target: ...``)."""
    field = exc.field.rpartition(".")[2]
    dest = FIELD_DESTS.get(field, field)
    flags, stack = {}, [parser]
    while stack:
        p = stack.pop()
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                chosen = getattr(args, action.dest, None)
                if chosen in action.choices:
                    stack.append(action.choices[chosen])
            elif action.option_strings:
                flags[action.dest] = "/".join(action.option_strings)
            else:
                flags[action.dest] = action.dest.upper()
    message = str(exc)
    head, sep, rest = message.partition(":")
    if sep and dest in flags and head.rpartition(".")[2] == field:
        return flags[dest] + sep + rest
    return message


# what str.splitlines() breaks at, each as its escape
LINE_BREAKS = {ord(c): c.encode("unicode_escape").decode("ascii")
               for c in "\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"}


def one_line(exc):
    """The message of ``exc`` on one line: a line break in a name it quotes (a file name, an
    index cell) is shown as its escape."""
    return str(exc).translate(LINE_BREAKS)

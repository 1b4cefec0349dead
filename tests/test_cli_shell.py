"""The command line as a thin shell over the public API (issue 28, item 4): one module per
command group, each registering its own commands, none importing another module's private
names; the commands with a public function reach it (stubbed here) with the options of their
flags and a text progress callback; the library's field names become the command's flags in
its one-line errors; the public functions' warnings and notes go to stderr.  In-process
(tests/clicontract.py)."""

import argparse
import ast
import dataclasses
import json
import shutil
from pathlib import Path

import pytest

import quadhzd.api as api
from quadhzd.cli import app, common
from quadhzd.errors import OptionsError

from clicontract import WALK, Reached, assert_one_line_error, run, snapshot

CLI = Path(app.__file__).parent


def _ours(node):
    """Whether an ``import`` / ``from ... import`` node imports from quadhzd."""
    if isinstance(node, ast.ImportFrom):
        return node.level > 0 or (node.module or "").startswith("quadhzd")
    return any(a.name.startswith("quadhzd") for a in node.names)


def _private(name):
    return name.startswith("_") and not name.startswith("__")


def test_no_cli_module_uses_a_private_name_of_another_module():
    for path in sorted(CLI.glob("*.py")):
        tree = ast.parse(path.read_text())
        modules = set()  # names bound to a quadhzd module or package in this file
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)) and _ours(node):
                private = [a.name for a in node.names if _private(a.name)]
                assert not private, f"cli/{path.name} imports {private}"
                modules.update((a.asname or a.name).split(".")[0] for a in node.names)
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
                if node.value.id in modules and _private(node.attr):
                    raise AssertionError(f"cli/{path.name} uses {node.value.id}.{node.attr}")


def _leaves(sub):
    """The parsers of the commands under a subparsers action (through command groups)."""
    for parser in sub.choices.values():
        inner = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if inner:
            yield from _leaves(inner[0])
        else:
            yield parser


def test_every_command_group_registers_its_own_commands():
    seen = set()
    for register in app.COMMANDS.values():
        sub = common.Parser(prog="t").add_subparsers(parser_class=common.Parser)
        register(sub)
        funcs = [p.get_default("func") for p in _leaves(sub)]
        assert funcs and all(f.__module__ == register.__module__ for f in funcs), register.__module__
        seen.add(register.__module__)
    with_commands = {f"quadhzd.cli.{p.stem}" for p in CLI.glob("*.py") if "\ndef cmd_" in p.read_text()}
    assert with_commands == seen  # and every module with commands is a group of the parser


# command -> (argv, public function, what its options must hold)
CALLS = {
    "optimize": (["optimize", "--gait", "walk", "--nodes", "4", "--max-iter", "7"], "optimize",
                 lambda kw: kw["options"].nodes == 4 and kw["solver"].max_iter == 7),
    "analyze": (["analyze", "G", "--law", "vc", "--fd"], "analyze",
                lambda kw: kw["options"].law == "vc" and kw["options"].fd),
    "stabilize": (["stabilize", "G", "--target", "0.8", "--no-region", "--validate", "none"], "stabilize",
                  lambda kw: kw["options"].target == 0.8 and not kw["options"].region
                  and kw["options"].output == Path("g_stable.npz")),
    "simulate": (["simulate", "G", "--steps", "7", "--perturb", "0.01", "--json"], "simulate",
                 lambda kw: kw["options"].steps == 7 and kw["options"].perturb == 0.01),
    "playback": (["playback", "G", "--seconds", "0.5", "--kp", "30", "--json"], "playback",
                 lambda kw: kw["options"].seconds == 0.5 and kw["options"].kp == 30.0),
    "robustness": (["robustness", "G", "--controller", "pd", "--scenarios", "nominal", "--json"],
                   "robustness", lambda kw: kw["options"].controllers == ("pd",)
                   and kw["options"].scenarios == ("nominal",)),
    "plot": (["plot", "G", "--format", "pdf"], "plot",
             lambda kw: kw["options"].format == "pdf" and kw["options"].output == Path("g_plots")),
}


@pytest.mark.parametrize("command", CALLS)
def test_a_command_calls_its_public_function_with_the_options_of_its_flags(command, tmp_path, monkeypatch):
    argv, name, holds = CALLS[command]
    shutil.copy(WALK, tmp_path / "g.npz")
    seen = {}

    def stub(*args, **kw):
        seen.update(kw, args=args)
        raise Reached

    monkeypatch.setattr(api, name, stub)
    before = snapshot(tmp_path)
    code, out, err = run(["g.npz" if a == "G" else a for a in argv], tmp_path)
    assert code == "reached", err
    assert holds(seen), seen
    callbacks = seen.get("callbacks")
    if command == "optimize":  # TextProgress, less the stages' summaries (printed at the end)
        assert callable(callbacks) and callbacks.__closure__
    elif command != "plot":  # plot prints the files it wrote, after the call
        assert isinstance(callbacks, api.TextProgress)
    assert snapshot(tmp_path) == before  # nothing written before the call


def test_a_field_of_the_public_api_is_named_by_the_flag_of_the_command(tmp_path):
    shutil.copy(WALK, tmp_path / "g.npz")
    before = snapshot(tmp_path)
    code, out, err = run(["stabilize", "g.npz", "--plot", "nope", "--validate", "none"], tmp_path)
    assert_one_line_error(code, err, "quadhzd: error: --plot: folder nope does not exist")
    assert snapshot(tmp_path) == before
    parser = app.build_parser()
    args = parser.parse_args(["stabilize", "g.npz"])
    for field, message, shown in (
            ("target", "StabilizeOptions.target: expected a number in (0, 1], got 2",
             "--target: expected a number in (0, 1], got 2"),
            ("StabilizeOptions.output", "StabilizeOptions.output: folder x does not exist",
             "-o/--output: folder x does not exist"),
            ("max_iter", "max_iter: must be >= 0, got -1", "--max-iter: must be >= 0, got -1"),
            ("target", "the target: not a field name first", "the target: not a field name first"),
            ("bmi", "bmi: no such flag", "bmi: no such flag")):
        assert common.flag_message(parser, args, OptionsError(field, message)) == shown


def test_the_public_functions_warnings_and_notes_go_to_stderr(tmp_path):
    from quadhzd import Gait

    g = dataclasses.replace(Gait.load(WALK), urdf_sha256="f" * 64)
    g.save(tmp_path / "other.npz")
    code, out, err = run(["simulate", "other.npz", "--controller", "vc", "--steps", "1", "--json"],
                         tmp_path)
    assert json.loads(out)["controller"] == "vc", err  # stdout: the one JSON object
    lines = [line for line in err.splitlines() if line.startswith("quadhzd: ")]
    assert lines[0] == "quadhzd: warning: other.npz was designed on another version of the vision60 URDF"
    assert lines[1].startswith("quadhzd: note: the file stores no fixed point of the vc law")

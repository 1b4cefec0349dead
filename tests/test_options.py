"""The gait optimization's options (what is solved apart from how: frozen, validated on
construction, errors naming the field) and its progress callbacks."""

import dataclasses
import json

import pytest

from quadhzd.errors import OptionsError, QuadhzdError
from quadhzd.hybrid import builtin_cycle
from quadhzd.model.robot import load_robot
from quadhzd.opt import (
    History,
    Iteration,
    Note,
    ProblemOptions,
    SolverOptions,
    StageDone,
    Verbose,
    optimize,
)
from quadhzd.opt.problem import GaitProblem


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


BAD_PROBLEM = [
    ("speed", -0.1), ("speed", float("nan")), ("durations", (0.1, 0.0)), ("durations", "abc"),
    ("durations", ()), ("duration_range", (1.4, 0.7)), ("duration_range", (0.0, 1.0)),
    ("nodes", 1), ("nodes", 2.5), ("nodes", (4, 1)), ("nodes", ()), ("transcription", "euler"),
    ("mu", 0.0), ("mu", "0.6"), ("clearance", -0.01), ("torque_limit", 0.0), ("epsilon", 0),
    ("degree", 2), ("degree", True), ("closed_loop", 1), ("output_form", "implicit"),
    ("height_range", (1.1,)), ("joint_margin", -0.1), ("posture_range", float("inf")),
    ("max_tilt", 0.0), ("strike_speed", float("nan")), ("liftoff_rate", -1.0),
    ("min_normal_force", -0.01), ("touchdown_speed", 0.0), ("velocity_weight", -1.0),
]
BAD_SOLVER = [
    ("seed", "random"), ("open_loop_first", "yes"), ("derivatives", "fast"), ("compile", "yes"),
    ("threads", 0), ("threads", 1.5), ("max_iter", -1), ("tol", 0.0), ("ipopt", ["tol", 1e-3]),
    ("ipopt", {1: 2}),
]


@pytest.mark.parametrize("name, value", BAD_PROBLEM, ids=[f"{n}={v!r}" for n, v in BAD_PROBLEM])
def test_bad_problem_option_names_its_field(name, value):
    with pytest.raises(OptionsError) as info:
        ProblemOptions(**{name: value})
    assert info.value.field == name
    assert str(info.value).startswith(f"{name}: expected ") and "\n" not in str(info.value)
    assert isinstance(info.value, QuadhzdError) and isinstance(info.value, ValueError)


@pytest.mark.parametrize("name, value", BAD_SOLVER, ids=[f"{n}={v!r}" for n, v in BAD_SOLVER])
def test_bad_solver_option_names_its_field(name, value):
    with pytest.raises(OptionsError) as info:
        SolverOptions(**{name: value})
    assert info.value.field == name and str(info.value).startswith(f"{name}: expected ")


def test_options_are_frozen_and_replace_validates_again():
    p = ProblemOptions()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.nodes = 3
    assert dataclasses.replace(p, nodes=[4, 5]).nodes == (4, 5)  # normalized to a tuple
    with pytest.raises(OptionsError, match="^mu: "):
        dataclasses.replace(p, mu=-1.0)
    given = {"print_level": 3}
    s = SolverOptions(ipopt=given)
    given["print_level"] = 5  # the options keep their own copy ...
    assert s.ipopt["print_level"] == 3
    with pytest.raises(TypeError):  # ... and it is read-only
        s.ipopt["tol"] = 1.0


def test_problem_options_round_trip_through_json_with_a_stable_digest():
    p = ProblemOptions(speed=0.5, durations=(0.2, 0.25), nodes=(6, 7), torque_limit=50.0)
    back = ProblemOptions(**json.loads(json.dumps(p.as_dict())))
    assert back == p and back.digest() == p.digest()
    assert ProblemOptions().digest() == ProblemOptions().digest()
    assert dataclasses.replace(p, mu=0.5).digest() != p.digest()
    assert len(p.digest()) == 16 and int(p.digest(), 16) >= 0


def test_the_problem_checks_the_options_against_its_cycle(robot):
    with pytest.raises(OptionsError, match="nodes: expected one count per domain of trot") as info:
        GaitProblem(robot, builtin_cycle("trot"), ProblemOptions(nodes=(3, 3)))
    assert info.value.field == "nodes"
    with pytest.raises(OptionsError, match="durations: expected 4 values"):
        GaitProblem(robot, builtin_cycle("trot"), ProblemOptions(durations=(0.2, 0.2)))
    with pytest.raises(TypeError, match="options: expected a ProblemOptions"):
        GaitProblem(robot, builtin_cycle("trot"), {"nodes": 3})


def test_callbacks_see_every_iterate_and_the_default_is_silent(robot, capsys):
    hist, lines = History(), []
    res = optimize(robot, "amble", ProblemOptions(nodes=2, closed_loop=False),
                   SolverOptions(max_iter=4, compile="never"), callbacks=[hist, Verbose(lines.append)])
    (stats,) = res.stats
    assert [e.iteration for e in hist.iterations] == list(range(stats.iterations + 1))
    assert all(isinstance(e, Iteration) and e.stage == "open-loop" for e in hist.iterations)
    assert hist.objective("open-loop") == hist.objective() and len(hist.violation()) == len(hist.iterations)
    assert [s.stats for s in hist.stages] == [stats] and isinstance(hist.stages[0], StageDone)
    assert isinstance(hist.notes[0], Note) and "open-loop stage" in hist.notes[0].text
    assert lines[0] == hist.notes[0].text
    assert sum("iter" in line for line in lines) == len(hist.iterations)
    # the gait file records both option sets
    meta = res.gait.meta
    assert ProblemOptions(**meta["options"]) == ProblemOptions(nodes=2, closed_loop=False)
    assert meta["options_digest"] == ProblemOptions(**meta["options"]).digest()
    assert meta["solver_options"]["max_iter"] == 4 and meta["solver_options"]["seed"] == "sketch"
    capsys.readouterr()
    optimize(robot, "amble", ProblemOptions(nodes=2, closed_loop=False), SolverOptions(max_iter=0))
    assert capsys.readouterr().out == ""
    with pytest.raises(TypeError, match="callbacks: expected callables"):
        optimize(robot, "amble", callbacks=[42])
    with pytest.raises(TypeError, match="solver: expected a SolverOptions"):
        optimize(robot, "amble", ProblemOptions(), {"max_iter": 3})


def test_cli_names_the_flag_of_a_library_field(capsys, tmp_path):
    from quadhzd.cli.app import main

    for argv, head in ((["optimize", "--nodes", "1"], "--nodes: "),
                       (["optimize", "--clearance", "-1"], "--clearance: "),
                       (["optimize", "--max-tilt", "2"], "--max-tilt: "),
                       (["optimize", "--max-iter", "-3"], "--max-iter: "),
                       (["optimize", "--stable", "--stable-rounds", "7"], "--stable-rounds: ")):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"quadhzd: error: {head}") and "\n" not in err, err


def test_cli_design_margins_reach_the_problem_options():
    """--max-tilt, --min-normal-force and --strike-speed set their ProblemOptions fields (the
    rest stay at the defaults)."""
    from quadhzd.cli.app import build_parser
    from quadhzd.cli.gait import problem_options

    args = build_parser().parse_args(["optimize", "--gait", "trot", "--max-tilt", "0.1",
                                      "--min-normal-force", "0.1", "--strike-speed", "0.2"])
    options, _ = problem_options(args, None)
    assert (options.max_tilt, options.min_normal_force, options.strike_speed) == (0.1, 0.1, 0.2)
    assert options.clearance == ProblemOptions().clearance

"""``library interpolate`` over entries made from the shipped gaits (issue 30): their
``meta["options"]`` were written when ``seed`` was a ProblemOptions field, and
``ProblemOptions(**meta["options"])`` raised a TypeError (a traceback).  The direct solve is
stubbed: the command must get to it."""


import pytest

from quadhzd.errors import OptionsError
from quadhzd.opt import ProblemOptions
from test_library_index import _library

from clicontract import GAITS, run, snapshot, stub_work


@pytest.mark.parametrize("path", sorted(GAITS.glob("*.npz")), ids=lambda p: p.name)
def test_the_options_of_every_shipped_gait_are_its_problem_again(path):
    from quadhzd.io.gaitfile import Gait

    stored = dict(Gait.load(path).solve.options)  # where the file's format keeps them
    options = ProblemOptions.from_dict(stored)
    nodes = stored["nodes"]  # a count per domain, or one count for all (today's files)
    assert options.nodes == (tuple(nodes) if isinstance(nodes, (list, tuple)) else nodes)
    assert options.degree == stored["degree"]
    with pytest.raises(OptionsError, match="unknown ProblemOptions field 'nodez'"):
        ProblemOptions.from_dict({**stored, "nodez": 3})
    with pytest.raises(OptionsError, match="nodes"):
        ProblemOptions.from_dict({**stored, "nodes": 1})


def test_library_interpolate_over_the_shipped_walk_gets_to_the_direct_solve(tmp_path, monkeypatch):
    lib = _library(tmp_path / "lib")
    stub_work(monkeypatch, tmp_path)
    import quadhzd.opt

    seen = {}

    def direct(robot, gait, options, solver=None, warm=None, **kw):
        seen["options"] = options
        from clicontract import Reached
        raise Reached
    monkeypatch.setattr(quadhzd.opt, "optimize", direct)
    before = snapshot(lib)
    code, out, err = run(["library", "interpolate", "lib", "--gait", "walk", "--speed", "0.25"], tmp_path)
    assert code == "reached", err
    assert seen["options"].speed == 0.25 and seen["options"].nodes in ((8, 8), 8)
    assert snapshot(lib) == before

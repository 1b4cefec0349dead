"""Issue 30, item 1: a cycle's or a domain's name never reaches CasADi raw.  The user's names
stay for display and metadata; CasADi function names are derived (quadhzd.model.idents), so
``optimize --cycle`` with spaces, '/', '-', non-ASCII letters, a leading digit or a CasADi
keyword in its names builds its problem and goes on to Ipopt (here stopped at 0 iterations:
exit 1, one line, no traceback), and leaves its input unchanged."""

import json

import casadi as ca
import pytest

from quadhzd.hybrid import builtin_cycle
from quadhzd.model.idents import casadi_name

from clicontract import run, snapshot

HOSTILE = ["D 1", "D/1", "D-1", "Dé", "1D", "jac", "D__1", "_", "\u00e9\u00e8", "a*/b"]


def _cycle_file(path, cycle_name, domain_name):
    d = builtin_cycle("trot").as_dict()
    old = d["domains"][0]["name"]
    d["name"], d["domains"][0]["name"] = cycle_name, domain_name
    for e in d["edges"]:
        for k in ("source", "target"):
            if e[k] == old:
                e[k] = domain_name
    path.write_text(json.dumps(d))
    return path


@pytest.mark.parametrize("cycle_name, domain_name",
                         [("trot", n) for n in ["D 1", "D/1", "D-1", "Dé", "1D", "jac"]]
                         + [("my trot/2-1", "D 1"), ("9é", "D1")],
                         ids=lambda v: repr(v))
def test_optimize_accepts_any_cycle_or_domain_name(tmp_path, cycle_name, domain_name):
    src = _cycle_file(tmp_path / "c.json", cycle_name, domain_name)
    before = snapshot(tmp_path)
    code, out, err = run(["optimize", "--cycle", src, "--nodes", "3", "--max-iter", "0", "-o", "g.npz"],
                         tmp_path)
    lines = err.strip().splitlines()
    assert code == 1, err  # Ipopt ran (and stopped): not a traceback, not a refusal
    assert "Traceback" not in err and "Function name is not valid" not in err, err
    assert lines == ["quadhzd: optimization failed; no gait file written"], err
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("name", HOSTILE + ["D1", "null", "hess", "x" * 100, "\ud800"])
def test_casadi_name_is_always_a_valid_function_name(name):
    ident = casadi_name("dyn", name)
    x = ca.SX.sym("x")
    assert ca.Function(ident, [x], [2 * x]).name() == ident
    assert casadi_name(name) not in ("null", "jac", "hess")
    ca.Function(casadi_name(name), [x], [x])


def test_casadi_name_keeps_valid_names_and_separates_sanitized_ones():
    assert casadi_name("dyn", "D1") == "dyn_D1"
    names = {casadi_name("dyn", n) for n in ["D 1", "D-1", "D/1", "D_1"]}
    assert len(names) == 4

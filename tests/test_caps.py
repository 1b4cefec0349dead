"""Caps (issue 30): at most 64 domains in a cycle (a cycle of 1000 domains ran for over 75 s
with no output), names of at most 100 characters in a cycle, and an output file name that fits
the file system together with the temporary file written first (a 245-character name passed
the path check and failed with ENAMETOOLONG after the work).  Each refused before any work, in
one line, writing nothing."""

import json
import shutil
import time

import numpy as np
import pytest

from quadhzd.errors import QuadhzdError
from quadhzd.hybrid import GaitCycle
from quadhzd.hybrid.cycle import MAX_DOMAINS, Domain, Edge
from quadhzd.io.files import TEMP_OVERHEAD, name_max

from clicontract import WALK, assert_one_line_error, raw, run, snapshot, stub_work, write_raw

ALL = ["FL", "FR", "RL", "RR"]


def _cycle(n, name="many", domain_name=None):
    """A cycle of ``n`` domains (``n`` even): all four feet down, then FL lifted, and again."""
    names = [domain_name or f"d{i}" for i in range(n)] if domain_name is None else \
        [domain_name] + [f"d{i}" for i in range(1, n)]
    domains = [{"name": names[i], "stance": ALL if i % 2 == 0 else ALL[1:]} for i in range(n)]
    edges = [{"source": names[i], "target": names[(i + 1) % n], **({"lift": ["FL"]} if i % 2 == 0 else
                                                                   {"strike": ["FL"]})} for i in range(n)]
    return {"name": name, "allow_flight": False, "domains": domains, "edges": edges}


CYCLE_CASES = [
    ("1000 domains", _cycle(1000), ["'domains': 1000 domains", f"at most {MAX_DOMAINS} domains"]),
    ("66 domains", _cycle(66), ["'domains': 66 domains"]),
    ("a 101-character cycle name", _cycle(2, name="n" * 101), ["'name': is 101 characters long; at most 100"]),
    ("a 300-character domain name", _cycle(2, domain_name="x" * 300),
     ["'domains[0].name': is 300 characters long; at most 100"]),
]


@pytest.mark.parametrize("argv", [["cycle", "show", "c.json"],
                                  ["optimize", "--cycle", "c.json", "--nodes", "3", "-q", "-o", "o.npz"]],
                         ids=["cycle show", "optimize --cycle"])
@pytest.mark.parametrize("cycle, needles", [c[1:] for c in CYCLE_CASES], ids=[c[0] for c in CYCLE_CASES])
def test_a_cycle_over_the_caps_is_refused_at_once(tmp_path, monkeypatch, cycle, needles, argv):
    (tmp_path / "c.json").write_text(json.dumps(cycle))
    stub_work(monkeypatch, tmp_path)
    before = snapshot(tmp_path)
    t0 = time.perf_counter()
    code, out, err = run(argv, tmp_path)
    assert time.perf_counter() - t0 < 10
    assert_one_line_error(code, err, "c.json", *needles)
    assert snapshot(tmp_path) == before


def test_a_cycle_at_the_caps_is_accepted(tmp_path):
    (tmp_path / "c.json").write_text(json.dumps(_cycle(MAX_DOMAINS, name="n" * 100)))
    code, out, err = run(["cycle", "show", "c.json"], tmp_path)
    assert code == 0, err
    assert "d63" in out


def test_a_cycle_built_in_python_is_capped_too():
    domains = [Domain(f"d{i}", tuple(ALL) if i % 2 == 0 else tuple(ALL[1:])) for i in range(MAX_DOMAINS + 2)]
    edges = [Edge(f"d{i}", f"d{(i + 1) % len(domains)}", () if i % 2 == 0 else ("FL",), ("FL",) if i % 2 == 0 else ())
             for i in range(len(domains))]
    with pytest.raises(ValueError, match=f"66 domains and 66 edges; at most {MAX_DOMAINS} domains"):
        GaitCycle("many", tuple(domains), tuple(edges))
    GaitCycle("ok", tuple(domains[:MAX_DOMAINS]), tuple(edges[:MAX_DOMAINS - 1]) + (
        Edge(f"d{MAX_DOMAINS - 1}", "d0", ("FL",), ()),))


def test_a_gait_file_of_more_domains_than_the_cap_is_refused(tmp_path):
    fields = raw(WALK)
    fields["alpha"] = np.zeros((MAX_DOMAINS + 1, 12, 6))
    write_raw(tmp_path / "g.npz", fields)
    before = snapshot(tmp_path)
    code, out, err = run(["info", "g.npz"], tmp_path)
    assert_one_line_error(code, err, "g.npz", "field 'alpha' has V=65 domains", f"at most {MAX_DOMAINS}")
    assert snapshot(tmp_path) == before


# ---------------------------------------------------------------------------- name lengths
LIMIT = name_max(".") - TEMP_OVERHEAD  # 237 bytes on the usual 255-byte file systems

NAME_CASES = [  # (argv with NAME for the output name, needles)
    (["export", "g.npz", "-o", "NAME"], ["-o/--output", "bytes long; at most"]),
    (["optimize", "--gait", "walk", "--nodes", "3", "-q", "-o", "NAME"], ["bytes long"]),
    (["animate", "g.npz", "-o", "NAME"], ["bytes long"]),
]
NAMES = [("245 characters", "a" * 241 + ".npz"), ("one byte over", "b" * (LIMIT - 3) + ".npz"),
         ("120 two-byte characters", "é" * 118 + ".npz")]


@pytest.mark.parametrize("name", [n for _, n in NAMES], ids=[i for i, _ in NAMES])
@pytest.mark.parametrize("argv, needles", NAME_CASES, ids=[a[0] for a, _ in NAME_CASES])
def test_an_output_name_too_long_for_its_temporary_file_is_refused_before_any_work(tmp_path, monkeypatch, argv,
                                                                                   needles, name):
    shutil.copy(WALK, tmp_path / "g.npz")
    if argv[0] == "animate":
        name = name.removesuffix(".npz") + ".gif"
    stub_work(monkeypatch, tmp_path)
    before = snapshot(tmp_path)
    code, out, err = run([name if a == "NAME" else a for a in argv], tmp_path)
    line = assert_one_line_error(code, err, *needles)
    assert str(len(name.encode())) in line and len(line) < 300, line
    assert snapshot(tmp_path) == before


def test_an_output_name_at_the_limit_is_written(tmp_path):
    shutil.copy(WALK, tmp_path / "g.npz")
    name = "c" * (LIMIT - 5) + ".json"
    assert len(name.encode()) == LIMIT
    code, out, err = run(["export", "g.npz", "-o", name], tmp_path)
    assert code == 0, err
    assert (tmp_path / name).is_file() and not list(tmp_path.glob(".c*"))


def test_an_output_folder_name_too_long_is_refused(tmp_path, monkeypatch):
    shutil.copy(WALK, tmp_path / "g.npz")
    stub_work(monkeypatch, tmp_path)
    before = snapshot(tmp_path)
    code, out, err = run(["plot", "g.npz", "-o", "f" * 256], tmp_path)
    assert_one_line_error(code, err, "folder name", "256 bytes long")
    assert snapshot(tmp_path) == before
    with pytest.raises(QuadhzdError, match="bytes long"):
        from quadhzd.io.paths import check_output

        check_output(tmp_path / ("d" * 250))

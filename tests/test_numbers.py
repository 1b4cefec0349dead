"""One number parser (io/numbers.py, issue 30): every number read from a file or an option is
finite, in range and of a bounded digit count.  Case by case, in-process (tests/clicontract.py):
a 401-digit integer in a gait file's metadata or a cycle JSON, an epsilon of 1e300, a huge
``x_star``, bad cells of a library index, a denormal speed step and a 401-digit option value
each exit 2 with one line naming the file and field (or the flag), and change nothing."""

import json
import math
import shutil

import numpy as np
import pytest

from quadhzd.hybrid import builtin_cycle
from quadhzd.io.numbers import MAX_DIGITS, NumberError, json_loads, parse_number

from clicontract import (
    WALK,
    WALK_STABLE,
    assert_one_line_error,
    raw,
    run,
    snapshot,
    stub_work,
    write_raw,
)

BIG = "1" * 401  # the text of a 401-digit integer


# ------------------------------------------------------------------------- the parser itself
PARSE = [  # (value, keywords, expected result or None for NumberError)
    ("3", {}, 3.0), (" 3", {"integer": True}, 3), ("1_000", {}, 1000.0), ("-0", {"low": 0}, 0.0),
    ("5e-324", {"low": 0, "above": True}, 5e-324), ("12.0", {"integer": True, "integral_floats": True}, 12),
    (7, {"integer": True}, 7), (np.float64(2.5), {}, 2.5), ("9" * MAX_DIGITS, {"integer": True}, int("9" * MAX_DIGITS)),
    ("2.0", {"integer": True}, None), (BIG, {}, None), (BIG, {"integer": True}, None), ("1" * 5000, {}, None),
    (10**400, {}, None), ("1e400", {}, None), ("nan", {}, None), ("-inf", {}, None), (math.inf, {}, None),
    (True, {}, None), (None, {}, None), ("abc", {}, None), ("0x10", {}, None), ([1], {}, None),
    ("11", {"high": 10}, None), ("0", {"low": 0, "above": True}, None), (3.5, {"integer": True}, None),
]


@pytest.mark.parametrize("value, kw, expected", PARSE, ids=[f"{str(v)[:12]}-{k}" for v, k, _ in PARSE])
def test_parse_number(value, kw, expected):
    if expected is None:
        with pytest.raises(NumberError) as info:
            parse_number(value, **kw)
        assert len(str(info.value)) < 200 and "\n" not in str(info.value)
    else:
        got = parse_number(value, **kw)
        assert got == expected and type(got) is type(expected)


def test_json_loads_refuses_long_literals_and_nulls_non_finite_ones():
    assert json_loads('{"a": NaN, "b": [Infinity, 1e400, -2.5, 12]}') == {"a": None, "b": [None, None, -2.5, 12]}
    for literal in (BIG, "1" * 5000, "0." + "1" * 40, "-" + BIG):
        with pytest.raises(NumberError, match=r"at most 30 digits, got a number of \d+ digits at char 15 \(key 'b'\)"):
            json_loads('{"a": 1, "b": [' + literal + "]}")


# ------------------------------------------------------------------------- gait files
def _meta_edit(edit):
    def spoil(fields):
        text = str(fields["meta_json"])
        meta = json.loads(text)
        edit(meta)
        fields["meta_json"] = np.array(json.dumps(meta).replace('"__BIG__"', BIG))
    return spoil


def _set(*path):
    def edit(meta):
        node = meta
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = "__BIG__"
    return edit


def _scalar(name, value):
    def spoil(fields):
        fields[name] = np.array(value)
    return spoil


def _scaled(name, factor):
    def spoil(fields):
        fields[name] = fields[name] * factor
    return spoil


GAIT_CASES = [  # (id, base file, spoil, needles)
    ("speed 401 digits", WALK, _meta_edit(_set("speed")), ["field 'meta_json'", "401 digits", "key 'speed'"]),
    ("mean_speed 401 digits", WALK, _meta_edit(_set("mean_speed")), ["401 digits", "key 'mean_speed'"]),
    ("mu 401 digits", WALK, _meta_edit(_set("mu")), ["401 digits", "key 'mu'"]),
    ("step_period 401 digits", WALK, _meta_edit(_set("step_period")), ["key 'step_period'"]),
    ("iterations 401 digits", WALK, _meta_edit(_set("solver", "iterations")), ["key 'iterations'"]),
    ("duration 401 digits", WALK, _meta_edit(lambda m: m["domains"][0].update(duration="__BIG__")),
     ["key 'duration'"]),
    ("speed 1e300", WALK, _meta_edit(lambda m: m.update(speed=1e300)),
     ["meta 'speed' must be a finite number >= -100 and <= 100, got 1e+300"]),
    ("mu 1e300", WALK, _meta_edit(lambda m: m.update(mu=1e300)), ["meta 'mu' must be a friction coefficient"]),
    ("mu true", WALK, _meta_edit(lambda m: m.update(mu=True)), ["meta 'mu'", "got True"]),
    ("duration 1e300", WALK, _meta_edit(lambda m: m["domains"][1].update(duration=1e300)),
     ["meta 'domains[1]'.duration must be a finite number > 0"]),
    ("effort_limit -1", WALK, _meta_edit(lambda m: m.update(effort_limit=-1)), ["meta 'effort_limit'", "got -1"]),
    ("epsilon 1e300", WALK, _scalar("epsilon", 1e300), ["field 'epsilon' is 1e+300", "<= 1e+06"]),
    ("epsilon true", WALK, _scalar("epsilon", True), ["field 'epsilon'"]),
    ("huge x_star", WALK_STABLE, _scaled("x_star", 1e300), ["field 'x_star'", "over the bound of 1e+09"]),
    ("huge H0", WALK_STABLE, _scaled("H0", 1e12), ["field 'H0'", "over the bound"]),
    ("huge ddq", WALK, _scaled("ddq", 1e200), ["field 'ddq'", "at index"]),
]
COMMANDS = {"info": ["info", "g.npz"], "export": ["export", "g.npz", "-o", "out.json"],
            "cycle show": ["cycle", "show", "g.npz"], "plot": ["plot", "g.npz", "-o", "plots"]}


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("base, spoil, needles", [c[1:] for c in GAIT_CASES], ids=[c[0] for c in GAIT_CASES])
def test_a_gait_file_with_a_bad_number_is_refused(tmp_path, monkeypatch, base, spoil, needles, command):
    fields = raw(base)
    spoil(fields)
    write_raw(tmp_path / "g.npz", fields)
    stub_work(monkeypatch, tmp_path)
    before = snapshot(tmp_path)
    code, out, err = run(COMMANDS[command], tmp_path)
    assert_one_line_error(code, err, "g.npz", *needles)
    assert snapshot(tmp_path) == before


def test_every_shipped_gait_still_loads():
    from pathlib import Path

    from quadhzd.io.gaitfile import Gait

    root = Path(__file__).parents[1]
    files = sorted(root.glob("gaits/*.npz")) + sorted((root / "src/quadhzd/data/gaits").glob("*.npz")) + sorted(
        (root / "tests/data").glob("*.npz"))
    assert len(files) >= 14
    for f in files:
        Gait.load(f)


# ------------------------------------------------------------------------- cycle JSON
def _cycle_text(literal, where="allow_flight"):
    d = builtin_cycle("walk").to_dict()
    if where == "allow_flight":
        d["allow_flight"] = "__BIG__"
    else:
        d["edges"][0]["feet"] = "__BIG__"
    return json.dumps(d).replace('"__BIG__"', literal)


CYCLE_CASES = [
    ("401 digits", _cycle_text(BIG), ["c.json", "401 digits", "key 'allow_flight'"]),
    ("5000 digits", _cycle_text("1" * 5000), ["c.json", "5000 digits"]),
    ("a number as edge feet", _cycle_text("3", "feet"), ["c.json", "'edges[0].feet'"]),
]


@pytest.mark.parametrize("argv", [["cycle", "show", "c.json"],
                                  ["optimize", "--cycle", "c.json", "--nodes", "3", "-q", "-o", "o.npz"]],
                         ids=["cycle show", "optimize --cycle"])
@pytest.mark.parametrize("text, needles", [c[1:] for c in CYCLE_CASES], ids=[c[0] for c in CYCLE_CASES])
def test_a_cycle_json_with_a_bad_number_is_refused(tmp_path, monkeypatch, text, needles, argv):
    (tmp_path / "c.json").write_text(text)
    stub_work(monkeypatch, tmp_path)
    before = snapshot(tmp_path)
    code, out, err = run(argv, tmp_path)
    assert_one_line_error(code, err, *needles)
    assert snapshot(tmp_path) == before


# ------------------------------------------------------------------------- library index
def _index(folder, **cells):
    """A library of one walk entry (a.npz), its index row's ``cells`` replaced by text."""
    from quadhzd.io.gaitfile import Gait
    from quadhzd.library.index import COLUMNS, Index

    folder.mkdir()
    gait = Gait.load(WALK)
    shutil.copy(WALK, folder / "a.npz")
    idx = Index(folder)
    idx.put({"robot": gait.robot, "urdf_sha256": gait.urdf_sha256, "gait": gait.gait, "speed": 0.2,
             "status": "ok", "file": "a.npz", "options_digest": "d" * 16, "iterations": 12, "attempts": 1,
             "cost": 3.5, "cost_of_transport": 0.4})
    text = idx.text().splitlines()
    row = text[1].split(",")
    for column, value in cells.items():
        row[COLUMNS.index(column)] = value
    (folder / "index.csv").write_text(text[0] + "\n" + ",".join(row) + "\n")
    return folder


INDEX_CASES = [  # (cells, needles)
    ({"iterations": "1e400"}, ["column 'iterations'", "expected an integer >= 0", "'1e400'"]),
    ({"iterations": BIG}, ["column 'iterations'", "over 30 digits"]),
    ({"attempts": "-1"}, ["column 'attempts'", "got '-1'"]),
    ({"speed": "inf"}, ["column 'speed'", "expected a finite number >= 0 and <= 10", "'inf'"]),
    ({"speed": "1e400"}, ["column 'speed'", "'1e400'"]),
    ({"speed": "nan"}, ["column 'speed'", "'nan'"]),
    ({"speed": BIG}, ["column 'speed'", "over 30 digits"]),
    ({"speed": "11"}, ["column 'speed'", "<= 10"]),
    ({"cost_of_transport": "nan"}, ["column 'cost_of_transport'", "'nan'"]),
    ({"cost": "-inf"}, ["column 'cost'"]),
    ({"robot": ""}, ["column 'robot' is empty"]),
    ({"options_digest": ""}, ["column 'options_digest' is empty"]),
    ({"urdf_sha256": " "}, ["column 'urdf_sha256' is empty"]),
    ({"gait": ""}, ["column 'gait' is empty"]),
]


LIBRARY_COMMANDS = [["library", "info", "lib"], ["library", "info", "lib", "--json"],
                    ["library", "interpolate", "lib", "--gait", "walk", "--speed", "0.25", "-o", "i.npz"]]


@pytest.mark.parametrize("argv", LIBRARY_COMMANDS, ids=["info", "info --json", "interpolate"])
@pytest.mark.parametrize("cells, needles", INDEX_CASES, ids=[",".join(f"{k}={v[:8]}" for k, v in c.items())
                                                             for c, _ in INDEX_CASES])
def test_a_library_index_with_a_bad_cell_is_refused(tmp_path, cells, needles, argv):
    _index(tmp_path / "lib", **cells)
    before = snapshot(tmp_path)
    code, out, err = run(argv, tmp_path)
    assert_one_line_error(code, err, "index.csv", "line 2", *needles)
    assert snapshot(tmp_path) == before


def test_library_info_json_is_strict_json(tmp_path, monkeypatch):
    """Whatever the summary holds (a NaN cost of transport), --json prints strict JSON: null."""
    from quadhzd.library import Library

    _index(tmp_path / "lib")
    real = Library.summary

    def with_nan(self):
        out = real(self)
        out["gaits"] = out.get("gaits", [])
        out["nan"], out["inf"] = float("nan"), [float("inf")]
        return out
    monkeypatch.setattr(Library, "summary", with_nan)
    code, out, err = run(["library", "info", "lib", "--json"], tmp_path)
    assert code == 0, err

    def refuse(constant):
        raise AssertionError(f"{constant} in the output")
    doc = json.loads(out, parse_constant=refuse)
    assert doc["nan"] is None and doc["inf"] == [None] and doc["entries"] == 1


# ------------------------------------------------------------------------- options
OPTION_CASES = [
    (["library", "build", "-o", "lib", "--speeds", "0:10:5e-324"], ["--speeds", "the step must be >= 1e-06 m/s"]),
    (["library", "build", "-o", "lib", "--speeds", "0:1e300:0.5"], ["--speeds"]),
    (["library", "build", "-o", "lib", "--speeds", f"0.2,{BIG}"], ["--speeds", "expected a number"]),
    (["simulate", "g.npz", "--steps", BIG], ["--steps", "must be an integer >= 1 and <= 10000", "401 characters"]),
    (["simulate", "g.npz", "--seed", "1" * 5000], ["--seed", "5000 characters"]),
    (["playback", "g.npz", "--seconds", BIG], ["--seconds", "must be a finite number > 0 and <= 3600"]),
    (["playback", "g.npz", "--seconds", "1e400"], ["--seconds", "must be > 0 and <= 3600, got '1e400'"]),
    (["simulate", "g.npz", "--perturb", "nan"], ["--perturb", "got 'nan'"]),
]


@pytest.mark.parametrize("argv, needles", OPTION_CASES, ids=[" ".join(a)[:60] for a, _ in OPTION_CASES])
def test_an_option_with_a_bad_number_is_refused(tmp_path, monkeypatch, argv, needles):
    shutil.copy(WALK, tmp_path / "g.npz")
    stub_work(monkeypatch, tmp_path)
    before = snapshot(tmp_path)
    code, out, err = run(argv, tmp_path)
    line = assert_one_line_error(code, err, *needles)
    assert len(line) < 300, line
    assert snapshot(tmp_path) == before

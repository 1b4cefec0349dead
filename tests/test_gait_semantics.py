"""A gait file's time grid and domains agree (io/gaitfile.py ``_check_grid``, issue 30): each
domain's rows one block of at least two rows, the blocks in cycle order, time strictly
increasing within a domain, each domain's t0 and duration those of its rows.  Before, a gait
whose durations did not sum to its grid, with a constant ``t``, an empty domain or its domains in
reverse order passed ``info``, ``export`` and ``plot`` (the export then stated a half period of
5.21 s for a 0.42 s gait)."""

import json

import numpy as np
import pytest

from clicontract import GAITS, WALK, assert_one_line_error, raw, run, snapshot, stub_work, write_raw

TROT = GAITS / "vision60_trot.npz"


def _meta(edit):
    def spoil(f):
        meta = json.loads(str(f["meta_json"]))
        edit(meta)
        f["meta_json"] = np.array(json.dumps(meta))
    return spoil


def _constant_t(f):
    f["t"] = np.full_like(f["t"], 0.1)


def _without_domain_1(f):  # the trot's domain 1 rows labelled 0: domain 1 has none
    f["domain"] = np.where(f["domain"] == 1, 0, f["domain"])


def _reversed_domains(f):
    f["domain"] = f["domain"][::-1].copy()


def _split_domain(f):
    d = f["domain"].copy()
    d[3] = 1
    f["domain"] = d


def _one_row_domain(f):  # the walk's domain 1 reduced to its last row
    d = f["domain"].copy()
    d[np.flatnonzero(d == 1)[:-1]] = 0
    f["domain"] = d


def _shifted_domain_1(f):  # the boundary's two rows at different times
    t = f["t"].copy()
    t[f["domain"] == 1] += 0.01
    f["t"] = t


def _repeated_time(f):
    t = f["t"].copy()
    t[3] = t[2]
    f["t"] = t


CASES = [  # (id, base, spoil, needles)
    ("durations do not sum to the grid", WALK, _meta(lambda m: m["domains"][0].update(duration=5.0)),
     ["meta 'domains[0]'.duration 5 s differs from its rows' time span", "sum to the time grid"]),
    ("constant t", WALK, _constant_t, ["field 't'", "inside domain 0", "strictly increasing"]),
    ("repeated time inside a domain", WALK, _repeated_time, ["t[2]", "t[3]", "strictly increasing"]),
    ("empty domain", TROT, _without_domain_1, ["field 'domain': domain 1 has no rows"]),
    ("domains in reverse order", WALK, _reversed_domains,
     ["field 'domain': domain 1 comes where domain 0 should", "cycle order 0..1"]),
    ("a domain in two blocks", WALK, _split_domain, ["field 'domain': domain 0 has two blocks of rows"]),
    ("a one-row domain", WALK, _one_row_domain, ["field 'domain': domain 1 has one row"]),
    ("t0 off the grid", TROT, _meta(lambda m: m["domains"][2].update(t0=m["domains"][2]["t0"] + 0.05)),
     ["meta 'domains[2]'.t0", "differs from its first row's time"]),
    ("boundary rows at two times", WALK, _shifted_domain_1, ["ends domain 0 but domain 1 starts at"]),
    ("edges out of cycle order", TROT, _meta(lambda m: m["edges"][0].update(target=2)),
     ["meta 'edges[0]' goes from domain 0 to 2; expected 1"]),
]
COMMANDS = {"info": ["info", "g.npz"], "export": ["export", "g.npz", "-o", "out.json"],
            "plot": ["plot", "g.npz", "-o", "plots"]}


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("base, spoil, needles", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_a_gait_whose_grid_and_domains_disagree_is_refused(tmp_path, monkeypatch, base, spoil, needles, command):
    fields = raw(base)
    spoil(fields)
    write_raw(tmp_path / "g.npz", fields)
    stub_work(monkeypatch, tmp_path)
    before = snapshot(tmp_path)
    code, out, err = run(COMMANDS[command], tmp_path)
    assert_one_line_error(code, err, "g.npz", *needles)
    assert snapshot(tmp_path) == before


def test_the_export_of_a_good_gait_states_its_half_period(tmp_path):
    fields = raw(TROT)
    write_raw(tmp_path / "g.npz", fields)
    code, out, err = run(["export", "g.npz", "-o", "out.json"], tmp_path)
    assert code == 0, err
    doc = json.loads((tmp_path / "out.json").read_text())
    span = float(fields["t"][-1] - fields["t"][0])
    assert doc["half_period"] == pytest.approx(span, abs=1e-9)
    assert sum(d["duration"] for d in doc["domains"]) == pytest.approx(span, abs=1e-9)

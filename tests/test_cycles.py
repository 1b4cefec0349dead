"""Gait cycles as data: GaitCycle.to_dict/from_dict, the cycle stored in a gait file (format 2),
version-1 files read with their built-in cycle, and a gait of a renamed cycle simulated and
analyzed exactly like the original; ``quadhzd cycle show`` and ``optimize --cycle``."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from quadhzd.errors import CycleError, GaitFileError
from quadhzd.hybrid import (
    Domain,
    Edge,
    GaitCycle,
    amble,
    builtin_cycle,
    mirror_cycle,
    standing,
    trot,
    walk,
)
from quadhzd.io.cycles import cycle_from, load_cycle
from quadhzd.io.gaitfile import Gait, example_gait

TROT = Path(__file__).parent / "data" / "vision60_trot_n5.npz"
WALK_FILE = Path(__file__).resolve().parents[1] / "gaits" / "vision60_walk.npz"
RENAME = {"D1": "diagA", "D2": "tripleA", "D3": "diagB", "D4": "tripleB"}


def run(*args):
    return subprocess.run([sys.executable, "-m", "quadhzd.cli", *args], capture_output=True,
                          text=True)


def renamed(cycle, names, name):
    """The same cycle with its domains renamed (and a new name)."""
    d = cycle.to_dict()
    d["name"] = name
    for dom in d["domains"]:
        dom["name"] = names[dom["name"]]
    for e in d["edges"]:
        e["source"], e["target"] = names[e["source"]], names[e["target"]]
    return GaitCycle.from_dict(d)


def with_cycle(g, cycle, gait_name=None):
    """``g`` with ``cycle`` stored as its cycle (and optionally another gait name)."""
    meta = dict(g.meta, cycle=cycle.to_dict())
    return Gait(robot=g.robot, gait=gait_name or g.gait, urdf_sha256=g.urdf_sha256, t=g.t, q=g.q,
                dq=g.dq, ddq=g.ddq, u=g.u, domain=g.domain, lam=g.lam, alpha=g.alpha,
                epsilon=g.epsilon, meta=meta, extras=dict(g.extras))


def _raw(path):
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


# ------------------------------------------------------------------ to_dict / from_dict
@pytest.mark.parametrize("make", [walk, amble, trot, standing])
def test_round_trip_builtin(make):
    c = make()
    d = c.to_dict()
    back = GaitCycle.from_dict(json.loads(json.dumps(d)))  # through JSON text
    assert back == c and back.allow_flight == c.allow_flight
    assert back.to_dict() == d
    assert c.as_dict() == d  # as_dict (meta domains/edges) is the same dict
    for dom, dd in zip(c.domains, d["domains"]):
        assert dd["actuated"] == dom.motor_mask().tolist() and dd["motors"] is None


def test_round_trip_explicit_motors_flight_and_relabel():
    pace = GaitCycle("pace", (Domain("D1", ("FL", "RL"), (True,) * 6 + (False,) * 6),
                              Domain("F1", ())),
                     (Edge("D1", "F1", lift=("FL", "RL")),
                      Edge("F1", "D1", strike=("FR", "RR"), relabel=True)), allow_flight=True)
    for c in (pace, mirror_cycle(trot()), renamed(walk(), {"D1": "a", "D2": "b"}, "w")):
        back = GaitCycle.from_dict(json.loads(json.dumps(c.to_dict())))
        assert back == c
        assert [d.motors for d in back.domains] == [d.motors for d in c.domains]
        assert back.allow_flight == c.allow_flight


def test_from_dict_minimal_and_mask_only():
    c = GaitCycle.from_dict({"name": "stand", "domains": [{"name": "D1",
                                                           "stance": ["RR", "FL", "FR", "RL"]}],
                             "edges": [{"source": "D1", "target": "D1", "relabel": True}]})
    assert c == standing()
    # a mask only ("actuated", as in a version-1 meta): the default motors when it is the default
    d = trot().to_dict()
    for dom in d["domains"]:
        del dom["motors"]
    assert GaitCycle.from_dict(d) == trot()
    d["domains"][0]["actuated"] = [True] * 12
    assert GaitCycle.from_dict(d).domains[0].motors == (True,) * 12


def _bad(mutate):
    d = trot().to_dict()
    mutate(d)
    return d


BAD = [
    (lambda d: d.pop("name"), "'name': missing"),
    (lambda d: d.update(name=""), "'name': must be a non-empty string"),
    (lambda d: d.update(speed=1), "key 'speed': unknown"),
    (lambda d: d.update(allow_flight="no"), "'allow_flight': must be true or false"),
    (lambda d: d.update(domains=[]), "'domains': must be a non-empty list"),
    (lambda d: d["domains"][1].update(stance=["FL", "XX"]), "'domains[1].stance': unknown foot 'XX'"),
    (lambda d: d["domains"][1].update(stance=["FL", "FL"]), "'domains[1].stance': a foot is listed twice"),
    (lambda d: d["domains"][0].update(stnace=[]), "'domains[0].stnace': unknown key"),
    (lambda d: d["domains"][2].pop("stance"), "'domains[2].stance': missing"),
    (lambda d: d["domains"][0].update(motors=[True] * 11), "'domains[0].motors': must be a list of 12 booleans"),
    (lambda d: d["domains"][0].update(actuated=[True] * 12), "'domains[0].actuated': disagrees with its 'motors'"),
    (lambda d: d["domains"][1].update(name="D1"), "duplicate domain names"),
    (lambda d: d["edges"][0].update(target="D9"), "edge D1->D9 names unknown domain D9"),
    (lambda d: d["edges"][0].update(source=1), "'edges[0].source': must be a domain name"),
    (lambda d: d["edges"][3].update(relabel=1), "'edges[3].relabel': must be true or false"),
    (lambda d: d["edges"][0].update(kind="liftoff"), "'edges[0].kind': is 'liftoff' but the edge is 'impact'"),
    (lambda d: d["edges"][0].update(strike=["RL"], feet=["RL"]), "edge D1->D2 leaves feet"),
    (lambda d: d["edges"][1].update(lift=["RL"], feet=["RL"]), "lifts RL, which is not a stance foot"),
    (lambda d: d["edges"].pop(), "domain D4 has no outgoing edge"),
]


@pytest.mark.parametrize("mutate, needle", BAD)
def test_bad_dicts_name_the_field(mutate, needle):
    with pytest.raises(CycleError) as exc:
        GaitCycle.from_dict(_bad(mutate))
    msg = str(exc.value)
    assert needle in msg and "\n" not in msg, msg
    assert isinstance(exc.value, ValueError)


def test_not_an_object():
    with pytest.raises(CycleError, match="expected a JSON object, got list"):
        GaitCycle.from_dict([1, 2])


def test_load_cycle_and_cycle_from(tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps(walk().to_dict()))
    assert load_cycle(path) == walk() == cycle_from(str(path)) == cycle_from("walk")
    assert cycle_from("stand") == standing()
    assert cycle_from(str(TROT)) == trot()
    path.write_text("{not json")
    with pytest.raises(CycleError, match=r"c\.json: not valid JSON"):
        load_cycle(path)
    with pytest.raises(CycleError, match="not a built-in cycle"):
        cycle_from("canter")


# ------------------------------------------------------------------ gait files
def test_version_1_file_loads_with_the_builtin_cycle():
    raw = _raw(TROT)
    assert int(raw["format_version"]) == 1 and "cycle" not in json.loads(str(raw["meta_json"]))
    g = Gait.load(TROT)
    assert g.format_version == 1
    assert g.cycle == builtin_cycle("trot")
    assert g.foot_frames == {leg: f"{leg}_foot" for leg in ("FL", "FR", "RL", "RR")}
    assert "format 1" in g.summary()


def test_save_writes_version_3_with_cycle_and_foot_frames(tmp_path):
    g = Gait.load(TROT)
    path = g.save(tmp_path / "trot.npz")
    raw = _raw(path)
    assert int(raw["format_version"]) == 3
    meta = json.loads(str(raw["meta_json"]))
    assert meta["cycle"] == trot().to_dict()
    assert meta["layout"]["foot_frames"] == g.foot_frames
    back = Gait.load(path)
    assert back.format_version == 3 and back.cycle == g.cycle and back.meta == g.meta and back == g


def test_custom_cycle_survives_save_and_load(tmp_path):
    custom = renamed(trot(), RENAME, "mytrot")
    g = with_cycle(Gait.load(TROT), custom, "mytrot")
    back = Gait.load(g.save(tmp_path / "mytrot.npz"))
    assert back.cycle == custom and back.gait == "mytrot"
    assert [d.name for d in back.cycle.domains] == list(RENAME.values())
    # explicit motor masks too (the example gait's cycle has them)
    ex = example_gait()
    back = Gait.load(ex.save(tmp_path / "ex.npz"))
    assert back.cycle == ex.cycle and back.cycle.domains[1].motors is not None


def test_stored_cycle_must_match_the_domains(tmp_path):
    g = Gait.load(TROT)
    with pytest.raises(GaitFileError, match="meta 'cycle' has 2 domains, the file 4"):
        with_cycle(g, walk())
    swapped = mirror_cycle(trot())  # same domain count, other stance feet
    with pytest.raises(GaitFileError, match=r"meta 'cycle' domain 0 \(D1\) stands on"):
        with_cycle(g, swapped)
    bad = dict(g.meta, cycle={"name": "x", "domains": [], "edges": []})
    with pytest.raises(GaitFileError, match="meta 'cycle': cycle 'x': 'domains': must be"):
        Gait(robot=g.robot, gait=g.gait, t=g.t, q=g.q, dq=g.dq, ddq=g.ddq, u=g.u, domain=g.domain,
             lam=g.lam, alpha=g.alpha, epsilon=g.epsilon, meta=bad)


def test_no_stored_cycle_and_an_unknown_gait_name_the_domains_and_edges_give_it():
    """A flat meta without a cycle whose gait name is no built-in cycle: its cycle is the one its
    domains and edges describe (the edges' strike and lift, or for a version-1 edge its feet:
    one standing in the source domain lifts, another strikes); none, a one-line error."""
    g = Gait.load(TROT)
    meta = {k: v for k, v in g.meta.items() if k != "cycle"}
    other = Gait(robot=g.robot, gait="canter", t=g.t, q=g.q, dq=g.dq, ddq=g.ddq, u=g.u,
                 domain=g.domain, lam=g.lam, alpha=g.alpha, epsilon=g.epsilon, meta=meta)
    assert other.cycle.name == "canter"
    assert other.cycle.domains == trot().domains and other.cycle.edges == trot().edges
    v1 = dict(meta, edges=[{k: e[k] for k in ("source", "target", "kind", "feet", "relabel")}
                           for e in meta["edges"]])
    walk_file = Gait.load(WALK_FILE)
    flat = {k: v for k, v in walk_file.meta.items() if k != "cycle"}
    flat["edges"] = [{k: e[k] for k in ("source", "target", "kind", "feet", "relabel")} for e in flat["edges"]]
    kw = dict(robot=g.robot, t=walk_file.t, q=walk_file.q, dq=walk_file.dq, ddq=walk_file.ddq, u=walk_file.u,
              domain=walk_file.domain, lam=walk_file.lam, alpha=walk_file.alpha, epsilon=walk_file.epsilon)
    assert Gait(gait="amble2", meta=flat, **kw).cycle.edges == walk().edges  # an edge that strikes and lifts
    assert Gait(robot=g.robot, gait="canter", t=g.t, q=g.q, dq=g.dq, ddq=g.ddq, u=g.u, domain=g.domain,
                lam=g.lam, alpha=g.alpha, epsilon=g.epsilon, meta=v1).cycle.edges == trot().edges
    flat["edges"][1]["relabel"] = False  # then no edge relabels: not the cycle its stances make
    with pytest.raises(GaitFileError, match="stores no cycle .* not a built-in gait, and its domains and edges "
                                            "make no cycle .*leaves feet"):
        Gait(gait="amble2", meta=flat, **kw)


# ------------------------------------------------------------------ simulate / analyze
@pytest.fixture(scope="module")
def robot():
    from quadhzd.model.robot import load_robot

    return load_robot("vision60")


@pytest.fixture(scope="module")
def custom_files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cycles")
    g = Gait.load(TROT)
    files = {"renamed": with_cycle(g, renamed(trot(), RENAME, "mytrot"), "mytrot"),
             "trot_as_mytrot": with_cycle(g, trot(), "mytrot")}
    return g, {k: Gait.load(v.save(tmp / f"{k}.npz")) for k, v in files.items()}


def test_renamed_cycle_simulates_like_the_original(robot, custom_files):
    from quadhzd.stability.poincare import normalize_state
    from quadhzd.stability.verification import run_gait

    g, files = custom_files
    x0 = normalize_state(np.concatenate([g.q[0], g.dq[0]]))
    ref = run_gait(robot, g, steps=2, x_star=x0)
    assert ref.trajectory.ok
    for name, other in files.items():
        run = run_gait(robot, other, steps=2, x_star=x0)
        assert run.trajectory.status == ref.trajectory.status, name
        np.testing.assert_array_equal(run.trajectory.x, ref.trajectory.x)
        np.testing.assert_array_equal(run.errors, ref.errors)


def test_renamed_cycle_analyzes_like_the_original(robot, custom_files):
    from quadhzd.stability.analysis import analyze

    g, files = custom_files
    ref = analyze(g, robot=robot)
    an = analyze(files["renamed"], robot=robot)
    assert an.model.cycle.name == "mytrot"
    np.testing.assert_allclose(an.x_star, ref.x_star, rtol=0, atol=1e-12)
    assert an.rho == pytest.approx(ref.rho, rel=1e-12)


def test_renamed_cycle_plays_back_like_the_original(robot, custom_files):
    """MuJoCo playback reads the cycle stored in the file, not a preset of the gait's name: a
    renamed cycle (other domain names, another gait name) plays back exactly as the original."""
    pytest.importorskip("mujoco")
    from quadhzd.playback import playback

    g, files = custom_files
    for controller in ("pd", "io"):
        ref = playback(g, robot, seconds=0.3, controller=controller)
        run = playback(files["renamed"], robot, seconds=0.3, controller=controller)
        assert run.survived == ref.survived and run.fall_time == ref.fall_time, controller
        np.testing.assert_array_equal(run.q, ref.q)


def test_optimizer_stores_the_cycle_it_used(robot):
    from quadhzd.opt import ProblemOptions, SolverOptions, optimize

    custom = renamed(walk(), {"D1": "left", "D2": "right"}, "mywalk")
    res = optimize(robot, options=ProblemOptions(nodes=2), solver=SolverOptions(max_iter=1),
                   cycle=custom)
    g = res.gait
    assert g.gait == "mywalk" and g.cycle == custom
    assert g.foot_frames == robot.foot_frame_names
    assert [d.name for d in g.cycle.domains] == ["left", "right"]


# ------------------------------------------------------------------ CLI
def test_cli_cycle_show_json_is_one_object_from_dict_accepts():
    res = run("cycle", "show", "trot", "--json")
    assert res.returncode == 0, res.stderr
    assert len(res.stdout.strip().splitlines()) == 1
    assert GaitCycle.from_dict(json.loads(res.stdout)) == trot()


def test_cli_cycle_show_text():
    res = run("cycle", "show", "walk")
    assert res.returncode == 0, res.stderr
    out = res.stdout
    assert "cycle walk: 2 domains" in out and "stance FR+RL+RR" in out
    assert "motors off: FR hip_pitch, RL hip_pitch, RR hip_roll" in out
    assert "D2 -> D1: impact+liftoff strike RR, lift FR, relabel" in out
    res = run("cycle", "show", "canter")
    assert res.returncode == 2 and "not a built-in cycle" in res.stderr


@pytest.mark.parametrize("text, needle", [
    ("{not json", "not valid JSON"),
    ("[1, 2]", "expected a JSON object"),
    (json.dumps(dict(trot().to_dict(), speed=1)), "key 'speed': unknown"),
    (json.dumps(_bad(lambda d: d["domains"][1].update(stance=["FL", "XX"]))),
     "'domains[1].stance': unknown foot 'XX'"),
])
def test_cli_optimize_bad_cycle_file(tmp_path, text, needle):
    path = tmp_path / "bad.json"
    path.write_text(text)
    res = run("optimize", "--cycle", str(path), "-o", str(tmp_path / "out.npz"))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and needle in lines[0], res.stderr
    assert not (tmp_path / "out.npz").exists()


def test_cli_optimize_cycle_option_checks(tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps(walk().to_dict()))
    res = run("optimize", "--cycle", str(path), "--durations", "0.3,0.3,0.3")
    assert res.returncode == 2 and "--durations: cycle walk has 2 domains, got 3" in res.stderr
    res = run("optimize", "--cycle", str(path), "--gait", "walk")
    assert res.returncode == 2 and "not allowed with" in res.stderr
    res = run("optimize", "--cycle", str(tmp_path / "nope.json"))
    assert res.returncode == 2 and "nope.json: no such file" in res.stderr

"""Gait libraries (issue 13, items 1-4): a small library (walk and amble x 3 speeds, 3 nodes) built
on a real local Dask cluster of 2 worker processes, interrupted and resumed; the index; info,
plot and interpolate from the command line; Library.gait_at and its feasibility report; bad
speed ranges."""

import importlib
import json
import os

import numpy as np
import pytest

from quadhzd.cli import main
from quadhzd.errors import OptionsError
from quadhzd.io.gaitfile import Gait
from quadhzd.library import COLUMNS, INDEX_NAME, Library, build, outward_order, parse_speeds
from quadhzd.opt import ProblemOptions

GAITS = ["walk", "amble"]  # start speeds (their presets): walk 0.2, amble 0.3 m/s
SPEEDS = [0.2, 0.25, 0.3]
OPTIONS = ProblemOptions(nodes=3)


class Interrupted(Exception):
    pass


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A build interrupted after its first two entries, then resumed from the command line."""
    folder = tmp_path_factory.mktemp("lib") / "library"
    seen = []

    def interrupt(p):
        if p.row is not None:
            seen.append(p.row)
        if len(seen) == 2:
            raise Interrupted

    with pytest.raises(Interrupted):
        build(folder, gaits=GAITS, speeds=SPEEDS, options=OPTIONS, workers=2, progress=interrupt)
    first = {(r["gait"], r["speed"]): r for r in Library(folder).rows}
    return folder, seen, first


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def resumed(built):
    folder, _, _ = built
    rep = build(folder, gaits=GAITS, speeds=SPEEDS, options=OPTIONS, workers=2)
    return folder, rep


def test_interrupted_build_kept_what_it_had_written(built):
    folder, seen, first = built
    assert len(first) == 2 and sorted(first) == sorted((r["gait"], r["speed"]) for r in seen)
    for r in first.values():
        assert r["status"] == "ok" and (folder / r["file"]).is_file()
    assert not list(folder.glob(".*.tmp"))  # atomic writes leave no temporary files


def test_resume_solves_only_what_is_missing(built, resumed):
    folder, _, first = built
    _, rep = resumed
    assert (rep.total, rep.skipped, rep.solved, rep.failed, rep.lost) == (6, 2, 4, 0, 0)
    rows = {(r["gait"], r["speed"]): r for r in Library(folder).rows}
    assert sorted(rows) == sorted((g, s) for g in GAITS for s in SPEEDS)
    for key, r in first.items():  # the entries written before the interruption are untouched
        assert rows[key] == r
    assert {(r["gait"], r["speed"]) for r in rep.rows} == set(rows) - set(first)


def test_the_library_ran_in_two_worker_processes(resumed):
    folder, rep = resumed
    rows = Library(folder).rows
    pids = {r["worker"].rsplit(":", 1)[1] for r in rows}
    assert str(os.getpid()) not in pids
    assert len({r["worker"] for r in rep.rows}) == 2  # one chain per gait, on two processes
    assert rep.workers == 2


def test_index_rows_and_continuation(resumed):
    folder, _ = resumed
    lib = Library(folder)
    header = (folder / INDEX_NAME).read_text().splitlines()[0].split(",")
    assert tuple(header) == COLUMNS
    for gait, start in (("walk", 0.2), ("amble", 0.3)):
        rows = lib.entries(gait)
        assert [r["speed"] for r in rows] == SPEEDS
        for r in rows:
            g = Gait.load(folder / r["file"])
            assert g.gait == gait and g.success
            assert abs(g.meta["mean_speed"] - r["speed"]) < 1e-6
            assert r["robot"] == "vision60" and r["urdf_sha256"] == g.urdf_sha256
            assert r["cost"] > 0 and r["cost_of_transport"] > 0 and r["max_abs_u"] > 0
            assert r["min_normal_force"] > 0 and r["solve_time"] > 0 and r["rho"] is None
            assert r["nodes"] == "3" and r["attempts"] == 1
            # the start speed from the seed; the others from the neighbour on the start's side
            if r["speed"] == start:
                assert r["warm_from"] == "seed"
            else:
                assert float(r["warm_from"]) == pytest.approx(r["speed"] + (0.05 if r["speed"] < start else -0.05))
    assert len({r["options_digest"] for r in lib.rows}) == 1


def test_rerun_is_a_no_op_and_info_json(resumed, capsys):
    folder, _ = resumed
    before = (folder / INDEX_NAME).read_text()
    code, out, err = _run(capsys, "library", "build", "--gaits", "walk,amble", "--speeds", "0.2:0.3:0.05",
                          "--nodes", "3", "-o", str(folder), "--json", "-q")
    assert code == 0, err
    doc = json.loads(out)
    assert (doc["total"], doc["skipped"], doc["solved"]) == (6, 6, 0)
    assert (folder / INDEX_NAME).read_text() == before
    code, out, err = _run(capsys, "library", "info", str(folder), "--json")
    assert code == 0 and len(out.strip().splitlines()) == 1
    info = json.loads(out)
    assert info["entries"] == 6 and info["ok"] == 6
    assert {g["gait"] for g in info["gaits"]} == set(GAITS)
    assert [c["speed"] for c in info["cheapest_gait"]] == SPEEDS
    code, out, _ = _run(capsys, "library", "info", str(folder))
    assert code == 0 and "walk" in out and "amble" in out


def test_plot(resumed, capsys, tmp_path):
    folder, _ = resumed
    png = tmp_path / "lib.png"
    code, out, err = _run(capsys, "library", "plot", str(folder), "-o", str(png), "--json")
    assert code == 0, err
    assert json.loads(out)["files"] == [str(png)]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_gait_at_blends_the_two_neighbours(resumed):
    folder, _ = resumed
    lib = Library(folder)
    a, b = (lib.load(r) for r in lib.entries("walk")[:2])  # 0.2 and 0.25 m/s
    g = lib.gait_at("walk", 0.2125)
    w = 0.25
    dur = lambda x: np.array([d["duration"] for d in x.meta["domains"]])  # noqa: E731
    assert np.allclose(dur(g), (1 - w) * dur(a) + w * dur(b))
    assert np.allclose(g.alpha, (1 - w) * a.alpha + w * b.alpha)
    assert g.step_period == pytest.approx(dur(g).sum())
    assert g.meta["solver"]["status"] == "interpolated" and g.meta["interpolated"]["weight"] == pytest.approx(w)
    assert 0.2 < g.meta["mean_speed"] < 0.25
    same = lib.gait_at("walk", 0.25)  # an entry's own speed: the entry itself
    assert np.array_equal(same.alpha, b.alpha)
    with pytest.raises(OptionsError) as exc:
        lib.gait_at("walk", 0.4)
    assert exc.value.field == "speed"
    with pytest.raises(OptionsError):
        lib.gait_at("trot", 0.25)


def test_feasibility_of_the_blend_against_a_direct_solve(resumed):
    folder, _ = resumed
    rep = Library(folder).feasibility("walk", 0.225)
    assert rep.neighbours == [0.2, 0.25] and rep.weight == pytest.approx(0.5)
    assert rep.direct_success
    # the direct solve satisfies the dynamics to solver precision; the blend does not, but is close
    assert rep.direct["dynamics"] < 1e-5 and rep.direct["periodic"] < 1e-5
    assert rep.direct["dynamics"] < rep.interpolated["dynamics"] < 1.0
    assert rep.mean_speed["interpolated"] == pytest.approx(0.225, abs=0.005)
    assert rep.cost["interpolated"] == pytest.approx(rep.cost["direct"], rel=0.05)
    assert any("interpolated" in line for line in rep.lines())


def test_interpolate_command(resumed, capsys, tmp_path):
    folder, _ = resumed
    out_file = tmp_path / "walk_0.275.npz"
    code, out, err = _run(capsys, "library", "interpolate", str(folder), "--gait", "walk", "--speed", "0.275",
                          "--no-direct", "--json", "-o", str(out_file))
    assert code == 0, err
    doc = json.loads(out)
    assert doc["neighbours"] == [0.25, 0.3] and doc["residuals"]["direct"] is None
    assert Gait.load(out_file).meta["interpolated"]["weight"] == pytest.approx(0.5)
    code, _, err = _run(capsys, "library", "interpolate", str(folder), "--gait", "walk", "--speed", "0.9",
                        "--no-direct")
    assert code == 2 and err.startswith("quadhzd: error: --speed:") and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("bad", ["0.5:0.1:0.1", "0.1:0.5:0", "0.1:0.5:-0.1", "0.1:x:0.1", "0.1:0.5", "fast", ""])
def test_bad_speed_ranges_exit_2_with_one_line(bad, capsys, tmp_path):
    code, out, err = _run(capsys, "library", "build", "--speeds", bad, "-o", str(tmp_path / "lib"))
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and err.startswith("quadhzd: error: --speeds:")
    assert not (tmp_path / "lib").exists()


def test_parse_speeds_and_outward_order():
    s = parse_speeds("0.1:0.8:0.05")
    assert len(s) == 15 and s[0] == 0.1 and s[-1] == 0.8
    assert parse_speeds("0.3, 0.2,0.3") == [0.2, 0.3]
    assert outward_order([0.1, 0.2, 0.3, 0.4], 0.3) == [0.3, 0.4, 0.2, 0.1]
    assert outward_order([0.1, 0.2, 0.3], 0.0) == [0.1, 0.2, 0.3]


def test_info_of_a_folder_without_index(tmp_path, capsys):
    code, _, err = _run(capsys, "library", "info", str(tmp_path))
    assert code == 2 and len(err.strip().splitlines()) == 1 and "index" in err


def test_a_second_build_of_the_same_folder_is_refused(tmp_path):
    from quadhzd.errors import QuadhzdError
    from quadhzd.library.build import LOCK_NAME, _lock

    lock = _lock(tmp_path)
    assert lock.name == LOCK_NAME and lock.read_text().endswith(f":{os.getpid()}")
    with pytest.raises(QuadhzdError, match="another build"):
        _lock(tmp_path)
    import socket

    lock.write_text(f"{socket.gethostname()}:999999999")  # a dead process: taken over
    assert _lock(tmp_path).read_text().endswith(f":{os.getpid()}")


def test_plan_skips_what_is_there_and_redoes_a_missing_file(resumed, tmp_path):
    import shutil

    from quadhzd.library import plan
    from quadhzd.opt import SolverOptions

    folder, _ = resumed
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    _, chains, total, skipped = plan(copy, ["vision60"], GAITS, SPEEDS, OPTIONS, SolverOptions())
    assert (chains, total, skipped) == ([], 6, 6)
    row = Library(copy).entries("walk")[2]  # 0.3 m/s
    (copy / row["file"]).unlink()
    _, chains, _, skipped = plan(copy, ["vision60"], GAITS, SPEEDS, OPTIONS, SolverOptions())
    assert skipped == 5 and [(c.gait, c.todo, c.start) for c in chains] == [("walk", [0.3], 0.2)]
    assert sorted(chains[0].known) == [0.25]  # its solved neighbour goes along as a warm start
    _, chains, _, _ = plan(copy, ["vision60"], GAITS, SPEEDS, ProblemOptions(nodes=4), SolverOptions())
    assert sum(len(c.todo) for c in chains) == 6  # other options: other entries


def test_plan_of_several_robots_is_one_chain_per_robot_and_gait_and_keys_on_the_robot(resumed, tmp_path):
    """Robots run in parallel like gaits: a second robot gets chains of its own, and the entries of
    the first (same gait, speed and options) do not count for it."""
    import shutil

    from quadhzd.library import plan
    from quadhzd.model.robot import load_robot
    from quadhzd.opt import SolverOptions

    folder, _ = resumed
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    _, chains, total, skipped = plan(copy, ["vision60", "go2"], GAITS, SPEEDS, OPTIONS, SolverOptions())
    assert total == 12 and skipped == 6  # vision60's six entries are there, go2's are not
    go2 = load_robot("go2")
    assert sorted((c.robot_name, c.gait, tuple(c.todo)) for c in chains) == [
        ("go2", g, tuple(SPEEDS)) for g in sorted(GAITS)]
    assert all(c.urdf_sha256 == go2.urdf_sha256 and c.known == {} for c in chains)


def test_build_on_an_existing_scheduler(resumed, tmp_path, capsys):
    """--scheduler: the same command on a cluster it did not start (here a local one)."""
    import logging
    import shutil

    from distributed import Client, LocalCluster

    folder, _ = resumed
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    row = Library(copy).entries("amble")[0]  # 0.2 m/s, the end of amble's chain
    (copy / row["file"]).unlink()
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0",
                      worker_dashboard_address=":0", silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        pids = set(client.run(os.getpid).values())
        code, out, err = _run(capsys, "library", "build", "--gaits", "walk,amble", "--speeds", "0.2:0.3:0.05",
                              "--nodes", "3", "-o", str(copy), "--scheduler", cluster.scheduler_address, "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert (doc["skipped"], doc["solved"], doc["workers"]) == (5, 1, 1)
    new = Library(copy).entries("amble")[0]
    assert int(new["worker"].rsplit(":", 1)[1]) in pids
    assert new["warm_from"] == "0.25" and (copy / new["file"]).is_file()


def test_a_failed_speed_is_retried_and_recorded(monkeypatch):
    """The chain's continuation with a fake solver (no NLP): a failed warm start is retried from
    the seed, then after the pass from the other neighbour; what still fails keeps its reasons."""
    from dataclasses import replace
    from types import SimpleNamespace

    from quadhzd.io.gaitfile import example_gait
    from quadhzd.library import Chain, solve_chain

    build_module = importlib.import_module("quadhzd.library.build")  # the module, not build()
    calls = []

    def attempt(gait_solver, speed, warm):
        src = "seed" if warm is None else warm.meta["speed"]
        calls.append((speed, src))
        ok = {0.1: False, 0.4: src == 0.5}.get(speed, True)
        status = "Solve_Succeeded" if ok else "Infeasible_Problem_Detected"
        return SimpleNamespace(success=ok, gait=example_gait(speed=speed), status=status), status, 0.5

    monkeypatch.setattr(build_module, "_attempt", attempt)
    monkeypatch.setattr(build_module, "_robot", lambda spec: SimpleNamespace(mass=26.3))
    speeds = [0.1, 0.2, 0.3, 0.4, 0.5]
    chain = Chain(robot="vision60", robot_name="vision60", urdf_sha256="x", gait="walk", speeds=speeds,
                  todo=speeds, start=0.3, options=OPTIONS.as_dict(), solver={}, digest="d" * 16)
    messages = []
    solve_chain(chain, sink=messages.append)
    assert calls == [(0.3, "seed"), (0.4, 0.3), (0.4, "seed"), (0.2, 0.3), (0.5, 0.3), (0.1, 0.2), (0.1, "seed"),
                     (0.4, 0.5)]
    got = [(m["row"]["speed"], m["row"]["status"]) for m in messages]
    assert got == [(0.3, "ok"), (0.4, "failed"), (0.2, "ok"), (0.5, "ok"), (0.1, "failed"), (0.4, "ok")]
    last = {m["row"]["speed"]: m["row"] for m in messages}
    assert last[0.4]["warm_from"] == 0.5 and last[0.4]["attempts"] == 3 and last[0.4]["reason"] is None
    assert last[0.1]["reason"] == "from 0.2: Infeasible_Problem_Detected; seed: Infeasible_Problem_Detected"
    assert last[0.1]["attempts"] == 2 and messages[4]["gait"] is None
    assert all(m["gait"][:2] == b"PK" for m in messages if m["row"]["status"] == "ok")
    # a retry from the other neighbour that fails too replaces the row with all three outcomes
    calls.clear()
    messages.clear()
    def attempt_fails_at_03(gait_solver, speed, warm):
        calls.append((speed, "seed" if warm is None else warm.meta["speed"]))
        status = "Solve_Succeeded" if speed != 0.3 else "Maximum_Iterations_Exceeded"
        return SimpleNamespace(success=speed != 0.3, gait=example_gait(speed=speed), status=status), status, 0.5

    monkeypatch.setattr(build_module, "_attempt", attempt_fails_at_03)
    solve_chain(replace(chain, speeds=[0.2, 0.3, 0.4], todo=[0.2, 0.3, 0.4], start=0.2), sink=messages.append)
    got = [(m["row"]["speed"], m["row"]["status"], m["row"]["attempts"]) for m in messages]
    assert got == [(0.2, "ok", 1), (0.3, "failed", 2), (0.4, "ok", 1), (0.3, "failed", 3)]
    assert calls == [(0.2, "seed"), (0.3, 0.2), (0.3, "seed"), (0.4, 0.2), (0.3, 0.4)]
    assert messages[-1]["row"]["reason"] == "; ".join(f"{src}: Maximum_Iterations_Exceeded"
                                                      for src in ("from 0.2", "seed", "from 0.4"))

"""The same command gives the same gait: under other thread settings of the linear algebra and
the environment, other hash seeds, and with compiled or virtual-machine derivatives (issue 16).

Each solve runs in a fresh process, as a user's would (thread pools are set up when the
libraries load).  The problem is the reduced open-loop amble of test_compiled.py: its point
functions compile in seconds.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from quadhzd.opt import compiled

SCRIPT = """
import json, sys
import numpy as np
from quadhzd.model.robot import load_robot
from quadhzd.opt import ProblemOptions, SolverOptions, optimize
res = optimize(load_robot("vision60"), "amble", ProblemOptions(nodes=2, closed_loop=False, duration_range=None),
               SolverOptions(compile=sys.argv[1], threads=None if sys.argv[3] == "none" else int(sys.argv[3])))
g = res.gait
np.savez(sys.argv[2], q=g.q, u=g.u, dq=g.dq)
print(json.dumps({"iterations": res.stats[-1].iterations, "derivatives": res.stats[-1].derivatives,
                  "provenance": g.meta["provenance"]}))
"""


def _solve(tmp_path, name, compile_mode, env, threads="1"):
    out = tmp_path / f"{name}.npz"
    full = {**os.environ, **env}
    proc = subprocess.run([sys.executable, "-c", SCRIPT, compile_mode, str(out), threads], env=full,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    info = json.loads(proc.stdout.strip().splitlines()[-1])
    with np.load(out, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}, info


def test_the_same_gait_under_any_thread_setting_and_derivative_route(tmp_path):
    # two processes that differ in every setting at once (threads in the environment, hash seed:
    # no set or dict of names may order the NLP's variables or rows; derivative route); the
    # compiled libraries of this small problem go to the user's cache (seconds, once per machine)
    on = {"QUADHZD_COMPILE": "1"}
    runs = {
        "one thread everywhere, VM": _solve(tmp_path, "a", "never", {
            **on, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}),
    }
    route = "auto" if compiled.find_compiler() is not None else "never"
    runs[f"four threads in the environment, {route} derivatives"] = _solve(tmp_path, "b", route, {
        **on, "OMP_NUM_THREADS": "4", "OPENBLAS_NUM_THREADS": "4", "PYTHONHASHSEED": "1"})
    if route == "auto":
        assert "compiled C" in runs["four threads in the environment, auto derivatives"][1]["derivatives"]
    (ref, ref_info), *others = runs.values()
    for (arrays, info), name in zip(others, list(runs)[1:]):
        assert info["iterations"] == ref_info["iterations"], name
        for key in ("q", "dq", "u"):
            np.testing.assert_allclose(arrays[key], ref[key], rtol=0, atol=1e-8, err_msg=f"{name}: {key}")
    prov = ref_info["provenance"]
    assert prov["versions"]["casadi"] and prov["versions"]["pinocchio"] and prov["versions"]["numpy"]
    assert prov["ipopt_options"]["ipopt.linear_solver"] == "mumps" and prov["linear_algebra_threads"] == 1
    assert list(runs.values())[1][1]["provenance"]["environment"]["OMP_NUM_THREADS"] == "4"


def test_thread_settings_reach_the_blas_that_mumps_uses():
    """The thread count is set on the OpenBLAS copy MUMPS links (the wheel ships three copies of
    it under different names; setting another one changed nothing)."""
    from quadhzd.opt.solve import _solver_threads, _thread_pools

    pools = _thread_pools()
    if not pools:
        pytest.skip("no bundled OpenBLAS/OpenMP found")
    get, _ = pools[0]
    before = get()
    with _solver_threads(1):
        assert get() == 1
    assert get() == before
    maps = open("/proc/self/maps").read() if os.path.exists("/proc/self/maps") else ""
    copies = {line.split()[-1] for line in maps.splitlines() if "libcasadi-tp-openblas" in line}
    assert len(copies) <= 1, copies  # we did not load a second copy

"""The previous version's figures for the same benchmark, measured in the same run.

``previous_table(script, argv, rev)`` checks out ``rev`` into a temporary git worktree, runs
that version's copy of the benchmark script with the same arguments on that version's package
(``PYTHONPATH``), and returns what it printed; the worktree is removed afterwards.  The
default revision is the one in ``benchmarks/BASELINE`` (the last released state; update it at
each release).  Both tables then come from one machine under one load.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
# the shipped Vision 60 gait files, nominal and stabilized (the default of the gait benchmarks)
SHIPPED_GAITS = [str(HERE.parent / "gaits" / f"vision60_{g}{s}.npz")
                 for g in ("walk", "amble", "trot") for s in ("", "_stable")]


def default_revision() -> str:
    return (HERE / "BASELINE").read_text().split()[0]


def previous_table(script: str, argv: list, rev: str, adapt=None, this_script=False) -> str:
    """stdout of ``benchmarks/<script> argv`` at git revision ``rev`` (or a line saying why not).

    ``adapt(text, argv)``: the arguments for that version's script (its source ``text``), e.g.
    without a mode it does not have yet.  A version that runs baselines itself is told not to
    (``--baseline none``): one previous version per table.  ``this_script``: run today's copy
    of the script on that version's package instead (for a benchmark newer than ``rev`` that
    uses only the public API both have).
    """
    root = subprocess.run(["git", "-C", str(HERE), "rev-parse", "--show-toplevel"], capture_output=True,
                          text=True, check=True).stdout.strip()
    wt = Path(tempfile.mkdtemp(prefix="quadhzd-baseline-")) / "tree"
    add = subprocess.run(["git", "-C", root, "worktree", "add", "--detach", "-q", str(wt), rev],
                         capture_output=True, text=True)
    if add.returncode != 0:
        return f"(baseline {rev}: git worktree failed: {add.stderr.strip()})\n"
    try:
        path = HERE / script if this_script else wt / "benchmarks" / script
        if not path.exists():
            return f"(baseline {rev}: has no benchmarks/{script})\n"
        text = path.read_text()
        argv = [str(a) for a in (adapt(text, list(argv)) if adapt else argv)]
        if "baseline.add_argument" in text and "--baseline" not in argv:
            argv += ["--baseline", "none"]
        env = {**os.environ, "PYTHONPATH": str(wt / "src")}
        proc = subprocess.run([sys.executable, str(path), *argv], cwd=wt, env=env,
                              capture_output=True, text=True)
        if proc.returncode != 0:
            tail = proc.stderr.strip().splitlines()[-1:] or ["no message"]
            return f"(baseline {rev}: the benchmark failed: {tail[0]})\n"
        return proc.stdout
    finally:
        subprocess.run(["git", "-C", root, "worktree", "remove", "--force", str(wt)], capture_output=True)


def add_argument(parser):
    parser.add_argument("--baseline", default=None, metavar="REV",
                        help="also run this benchmark at git revision REV, in the same run (default: "
                             "benchmarks/BASELINE; 'none' skips it)")


def report(args, script, argv, adapt=None, this_script=False):
    """Print the previous version's table after ours (unless --baseline none)."""
    rev = args.baseline or default_revision()
    if rev == "none":
        return
    what = "this script on its package" if this_script else "same arguments"
    print(f"\nprevious version ({rev}), {what}, measured just after the table above:", flush=True)
    print(previous_table(script, argv, rev, adapt, this_script), end="", flush=True)

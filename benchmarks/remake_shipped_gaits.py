"""Re-make the shipped gaits from today's code and defaults, the one documented way:

    python benchmarks/remake_shipped_gaits.py [--gaits walk,amble,trot] [--law io|vc+ff]
        [--check-steps 20] [--out DIR] [--install]

For each gait: ``quadhzd optimize --gait G`` (the built-in seed and defaults, the main job's
command) into ``DIR/vision60_G.npz``, then ``quadhzd stabilize --law L`` of that file into
``DIR/vision60_G_stable.npz``.  The default law is ``io``, the shipped files' (gain scan, BMI,
region estimate) with ``--allow-worse``: MuJoCo measures them worse than their input, and each
stores that verdict.  ``--law vc+ff`` certifies the law that runs in MuJoCo instead (its fixed
point, the BMI when it misses the target, the nonlinear check over ``--check-steps`` half
cycles, the quick physics check), where a result that measures worse than its input is an
error; the Vision 60 amble needs ``--check-steps 40`` (its error oscillates while it shrinks,
rho 0.87) and the trot fails its check (docs/results.md).
Each file stores the verdict of its physics check (``Gait.controller.certificate["physics"]``).  Prints a
table (cost, iterations, the stabilizer's status, rho, epsilon, the physics check's scenarios
survived, wall times).

``--install`` then copies the files into ``gaits/`` (``src/quadhzd/data/gaits`` is a link to it,
so the package ships the same files).  DIR defaults to a new temporary folder; nothing under ``gaits/`` is written
without ``--install``.  ``tests/test_shipped_gaits.py`` (slow) checks that a fresh solve
reproduces the shipped nominal gaits.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = (ROOT / "gaits", ROOT / "src" / "quadhzd" / "data" / "gaits")


def _quadhzd(*argv):
    """(exit code, JSON stdout, wall s) of ``quadhzd ARGV --json`` (its log goes to stderr)."""
    t = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "quadhzd.cli", *map(str, argv), "--json"],
                          stdout=subprocess.PIPE, text=True)
    doc = json.loads(proc.stdout) if proc.stdout.strip() else {}
    return proc.returncode, doc, time.perf_counter() - t


def remake(gait, out, law="io", check_steps=20):
    nominal, stable = out / f"vision60_{gait}.npz", out / f"vision60_{gait}_stable.npz"
    code, opt, t_opt = _quadhzd("optimize", "--gait", gait, "-o", nominal, "--force")
    if code != 0:
        raise SystemExit(f"optimize --gait {gait} failed (exit {code})")
    extra = ["--allow-worse"] if law == "io" else []
    code, st, t_st = _quadhzd("stabilize", nominal, "-o", stable, "--force", "--law", law,
                              "--check-steps", check_steps, *extra)
    if code != 0:
        raise SystemExit(f"stabilize {nominal} failed (exit {code}, status {st.get('status')})")
    from quadhzd.io.gaitfile import Gait

    solve = Gait.load(nominal).solve
    opt = {"cost": float("nan") if solve.cost is None else solve.cost,
           "iterations": "?" if solve.iterations is None else solve.iterations}
    ph = st.get("physics") or {}
    quick = (f"{sum(ph['before'].values())} -> {sum(ph['after'].values())} of {len(ph['before'])}"
             + (" (worse)" if ph.get("worse") else "")) if ph.get("mode") == "quick" else "-"
    return [gait, f"{opt.get('cost', float('nan')):.4f}", str(opt.get("iterations", "?")),
            st["status"], f"{st['rho_before'] or float('nan'):.3f} -> {st['rho_after']:.3f}",
            "-" if st.get("epsilon") is None else f"{st['epsilon']:g}", quick, f"{t_opt:.0f}",
            f"{t_st:.0f}"], (nominal, stable)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--gaits", default="walk,amble,trot")
    ap.add_argument("--law", default="io", choices=["io", "vc+ff"])
    ap.add_argument("--check-steps", dest="check_steps", type=int, default=20,
                    help="half cycles of the nonlinear check (default 20; the amble under "
                         "vc+ff needs 40: its error oscillates while it shrinks)")
    ap.add_argument("--out", default=None)
    ap.add_argument("--install", action="store_true")
    args = ap.parse_args(argv)
    out = Path(args.out or tempfile.mkdtemp(prefix="quadhzd_shipped_"))
    out.mkdir(parents=True, exist_ok=True)
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; into {out}",
          flush=True)
    rows, files = [], []
    for g in args.gaits.split(","):
        row, made = remake(g.strip(), out, args.law, args.check_steps)
        rows.append(row)
        files += made
        print(" | ".join(row), flush=True)
    head = ["gait", "cost", "NLP it", "stabilize", "rho (file eps -> result)", "eps",
            "quick physics (input -> result)", "optimize [s]", "stabilize [s]"]
    print("\n| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(r) + " |")
    if args.install:
        folders = list(dict.fromkeys(d.resolve() for d in SHIPPED))  # the package's is a link
        for f in files:
            for d in folders:
                shutil.copyfile(f, d / f.name)
        print(f"installed {len(files)} files into " + " and ".join(str(d) for d in folders))


if __name__ == "__main__":
    main()

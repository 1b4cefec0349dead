"""Wall time of ``quadhzd stabilize`` per stage on the shipped gaits, this version against a
previous one, in the same session (issue 31 item 5: at most 60 s per gait on 2 cores).

Each run is ``python -m quadhzd.cli stabilize GAIT --validate none --json -o TMP`` in a fresh
process (the MuJoCo check left out, the command of the issue), once on this tree's package and
once on ``--base``'s, checked out into a temporary git worktree; the runs alternate (base,
this, base, this, ...) so both see the same load.  The table gives, per gait and stage, the
median over ``--repeat`` runs of the JSON's ``times`` (the gain scan includes the first
fixed point; "other" is the total minus the stages named), the load average (1 min) around the
runs, and whether the two versions certify the same: status, IO gain, spectral radius after,
eigenvalues, check-run verdicts, region estimate per direction.

    python benchmarks/bench_stabilize_time.py [GAIT.npz ...] [--repeat 3] [--base REV]
        [--workers N]

Default gaits: ``gaits/vision60_{walk,amble,trot}.npz``; default ``--base``: 6bbd01d, the
commit before the speed-ups of issue 31 item 5 (``--base none``: this version only).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("epsilon_scan", "orbit", "bmi", "check", "region")
BASE = "6bbd01d"


def _load():
    return os.getloadavg()[0]


def run_once(src: Path, gait: str, workers) -> dict:
    """One ``stabilize`` of ``gait`` on the package in ``src``: its JSON, with the load
    average before and after."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "quadhzd.cli", "stabilize", gait, "--validate", "none",
               "--json", "-o", str(Path(tmp) / "out.npz")]
        if workers is not None:
            cmd += ["--workers", str(workers)]
        load0 = _load()
        proc = subprocess.run(cmd, env={**os.environ, "PYTHONPATH": str(src)}, cwd=tmp,
                              capture_output=True, text=True)
        load1 = _load()
    if proc.returncode not in (0, 1) or not proc.stdout.strip():
        tail = (proc.stderr.strip().splitlines() or ["no message"])[-1]
        raise SystemExit(f"{src}: stabilize {gait} failed: {tail}")
    out = json.loads(proc.stdout)
    out["load"] = (load0, load1)
    return out


def stage_times(d: dict) -> dict:
    t = d["times"]
    row = {k: float(t.get(k, 0.0)) for k in STAGES}
    row["total"] = float(t["total"])
    row["other"] = row["total"] - sum(row[k] for k in STAGES)
    return row


def certified(d: dict) -> tuple:
    """What must not change: status, gain, radius after, eigenvalues, verdicts, region."""
    region = d.get("region") or {}
    return (d["status"], d["epsilon"], d["iterations"], d["rho_after"],
            tuple(map(tuple, d["eigenvalues"])), tuple(c["converged"] for c in d["checks"]),
            tuple(region.get("per_direction", ())), region.get("estimate"))


def _scan_difference(a: dict, b: dict):
    """The largest relative difference between the radii of two gain scans of the same gains
    (None if the gains differ)."""
    ea, eb = a["epsilon_scan"], b["epsilon_scan"]
    if [e for e, _ in ea] != [e for e, _ in eb]:
        return None
    return max((abs(ra - rb) / abs(ra) for (_, ra), (_, rb) in zip(ea, eb)), default=0.0)


def _worktree(rev: str) -> Path:
    wt = Path(tempfile.mkdtemp(prefix="quadhzd-base-")) / "tree"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(wt), rev],
                   check=True)
    return wt


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("gaits", nargs="*",
                    default=[str(ROOT / "gaits" / f"vision60_{g}.npz") for g in ("walk", "amble", "trot")])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--base", default=BASE, help="git revision to compare with ('none': skip)")
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args(argv)
    versions = {"this": ROOT / "src"}
    wt = None
    if args.base != "none":
        wt = _worktree(args.base)
        versions = {f"base {args.base}": wt / "src", **versions}
    print(f"machine: {os.cpu_count()} cores, load average {_load():.2f} at the start; "
          f"{args.repeat} runs per version and gait, alternating", flush=True)
    results: dict = {}
    try:
        for gait in args.gaits:
            for i in range(args.repeat):
                for name, src in versions.items():
                    d = run_once(src, str(Path(gait).resolve()), args.workers)
                    results.setdefault((gait, name), []).append(d)
                    print(f"{Path(gait).stem} {name} run {i + 1}: total {d['times']['total']:.1f} s "
                          f"(load {d['load'][0]:.1f} -> {d['load'][1]:.1f})", flush=True)
    finally:
        if wt is not None:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(wt)],
                           capture_output=True)
    cols = [*STAGES, "other", "total"]
    head = ["gait", "version", *[f"{c} [s]" for c in cols], "load (1 min)", "result"]
    print("\n| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    for gait in args.gaits:
        ref, ref_run = None, None
        for name in versions:
            runs = results[(gait, name)]
            med = {c: statistics.median(stage_times(d)[c] for d in runs) for c in cols}
            loads = [x for d in runs for x in d["load"]]
            cert = {certified(d) for d in runs}
            d0 = runs[0]
            region = (d0.get("region") or {}).get("estimate")
            res = (f"{d0['status']}, eps {d0['epsilon']:g}, rho {d0['rho_after']:.4f}, region "
                   + ("-" if region is None else f"{100 * region:g} %"))
            if len(cert) > 1:
                res += " (runs differ!)"
            if ref is not None:
                res += ", same as base" if cert == ref else ", DIFFERS from base"
                scan = _scan_difference(ref_run, d0)
                res += (f"; gain scan radii within {scan:.0e} (relative)" if scan is not None
                        else "; gain scan: other gains")
            ref, ref_run = ref or cert, d0
            print(f"| {Path(gait).stem} | {name} | " + " | ".join(f"{med[c]:.1f}" for c in cols)
                  + f" | {min(loads):.1f}-{max(loads):.1f} | {res} |")
    print(f"\nmedians of {args.repeat} runs; load average {_load():.2f} at the end; "
          "stabilize --validate none (no MuJoCo); the gain scan includes the first fixed point")


if __name__ == "__main__":
    main()

"""Build a gait library on Dask distributed: speed sweeps by continuation, resumable.

:func:`build` solves every (robot, gait, speed) of a sweep and files each solved gait in a
library folder (:mod:`.index`).  The work runs on a Dask cluster: by default a local one
(processes, one single-threaded worker per core); with ``scheduler="tcp://host:port"`` (or
``client=``) an existing cluster, e.g. one started by dask-jobqueue on SLURM or PBS.

Continuation: the speeds of one (robot, gait) are a *chain*, one Dask task.  It solves the start
speed (the gait preset's speed, or ``start``, rounded to the nearest speed of the sweep) from the
built-in seed, then the speeds outward from it, above and below, each warm started from its
solved neighbour on the start's side.  A speed whose warm start fails is retried from its other
solved neighbour and then from the seed; one that still fails is recorded with the outcome of
every attempt and does not stop the chain; after the pass, failed speeds whose outer neighbour
has been solved since are retried from it.  Chains of different gaits and robots run in
parallel.

Resumable and idempotent: an entry already in the folder's index under the same robot, URDF
hash, gait, speed and options digest (:func:`.index.entry_key`) is not solved again (solved
ones serve as warm starts of their neighbours).  The workers send every finished entry to the
client as soon as it is done (the gait file's bytes through a Dask queue: the workers need no
shared file system); the client writes the gait file atomically, then rewrites the index
atomically.  A crash loses at most the entries in flight.  An entry whose gait file has gone
is solved again.  One build writes a folder at a time (``DIR/.quadhzd-build.lock``; a lock
left by a dead process on the same host is taken over).
"""

from __future__ import annotations

import datetime
import math
import os
import socket
import tempfile
import time
import uuid
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..errors import OptionsError, QuadhzdError
from ..hybrid import GAITS, builtin_cycle, gait_defaults
from ..io.files import atomic_write
from ..io.gaitfile import Gait
from ..io.numbers import NumberError, parse_number, shown
from ..model.robot import load_robot
from ..opt import GaitSolver, ProblemOptions, SolverOptions
from .index import Index, entry_key, gait_file_name, gait_numbers, speed_key, speed_label

QUEUE_POLL = 0.2  # s between looks at the result queue
MAX_SPEEDS = 10001  # speeds of one sweep
MIN_SPEED_STEP = 1e-6  # m/s: the resolution of speed_key


# ----------------------------------------------------------------------------- the sweep
def parse_speeds(text) -> list:
    """Speeds [m/s] from ``"start:stop:step"`` (both ends included), ``"a,b,c"`` or ``"a"``;
    sorted, duplicates removed.  A bad range raises :class:`OptionsError` on ``speeds``."""
    text = str(text).strip()

    def number(s):
        try:
            return parse_number(s, 0.0)
        except NumberError as exc:
            if exc.syntax:
                raise OptionsError("speeds", f"speeds: expected a number, got {shown(s.strip())} in "
                                             f"{shown(text)} (START:STOP:STEP or S1,S2,...)") from None
            raise OptionsError("speeds", f"speeds: expected finite speeds >= 0 m/s, got {shown(s.strip())}") from None

    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise OptionsError("speeds", f"speeds: expected START:STOP:STEP, got {text!r}")
        a, b, h = (number(p) for p in parts)
        if h <= 0:
            raise OptionsError("speeds", f"speeds: the step must be > 0, got {parts[2].strip()!r}")
        if h < MIN_SPEED_STEP:  # speeds are keyed at 1e-6 m/s: a finer step makes duplicates
            raise OptionsError("speeds", f"speeds: the step must be >= {MIN_SPEED_STEP:g} m/s, got "
                                         f"{parts[2].strip()!r}")
        if a > b:
            raise OptionsError("speeds", f"speeds: START {a:g} is above STOP {b:g} in {text!r}")
        steps = (b - a) / h + 1e-9  # may be huge: compared before int()
        if not steps <= MAX_SPEEDS - 1:
            raise OptionsError("speeds", f"speeds: {steps + 1:.4g} speeds in {text!r}; at most {MAX_SPEEDS}")
        n = int(math.floor(steps))
        values = [a + k * h for k in range(n + 1)]
    else:
        values = [number(p) for p in text.split(",") if p.strip()]
        if not values:
            raise OptionsError("speeds", f"speeds: expected START:STOP:STEP or S1,S2,..., got {text!r}")
    return sorted({speed_key(v) for v in values})


def outward_order(speeds, start) -> list:
    """The speeds ordered by distance from ``start`` (start first; above before below at equal
    distance): each speed comes after its neighbour on the start's side."""
    i0 = min(range(len(speeds)), key=lambda i: (abs(speeds[i] - start), -speeds[i]))
    order, lo, hi = [speeds[i0]], i0 - 1, i0 + 1
    while lo >= 0 or hi < len(speeds):
        if hi < len(speeds):
            order.append(speeds[hi])
            hi += 1
        if lo >= 0:
            order.append(speeds[lo])
            lo -= 1
    return order


@dataclass
class Chain:
    """One Dask task: the speeds of one (robot, gait), solved outward from ``start``."""

    robot: str  # what load_robot takes (a built-in name or a URDF path)
    robot_name: str
    urdf_sha256: str
    gait: str
    speeds: list  # every speed of the sweep
    todo: list  # the speeds to solve
    start: float
    options: dict  # ProblemOptions.as_dict() without the speed
    solver: dict  # SolverOptions.as_dict()
    digest: str
    known: dict = field(default_factory=dict)  # speed -> gait file bytes of solved entries
    stabilize: dict | None = None  # keyword arguments of stabilize, or None
    continuation: bool = True  # False: every speed from the seed (no warm starts)


@dataclass
class Progress:
    """What :func:`build` reports after each entry: done of total this run (skipped entries are
    not counted), failures, elapsed time and the estimated time to go [s]."""

    done: int
    total: int
    failed: int
    skipped: int
    elapsed: float
    eta: float | None
    row: dict | None = None

    def line(self, width=24) -> str:
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(round(frac * width))
        eta = "--:--" if self.eta is None else _clock(self.eta)
        last = ""
        if self.row is not None:
            r = self.row
            last = f"  {r['gait']} {speed_label(r['speed'])} m/s {r['status']}"
        return (f"[{bar:<{width}}] {self.done}/{self.total} done, {self.failed} failed, "
                f"elapsed {_clock(self.elapsed)}, ETA {eta}{last}")


def _clock(seconds):
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


@dataclass
class BuildReport:
    directory: Path
    total: int  # entries of the sweep
    skipped: int  # already in the library
    solved: int  # solved in this run
    failed: int  # failed in this run
    lost: int  # never reported (a chain's task died): solved by the next run
    wall_time: float
    rows: list  # the rows written in this run
    errors: list  # chain-level failures (worker died, ...)
    workers: int

    @property
    def entries_per_minute(self):
        n = self.solved + self.failed
        return 60.0 * n / self.wall_time if self.wall_time > 0 and n else 0.0

    def as_dict(self):
        by_gait = {}
        for r in self.rows:
            g = by_gait.setdefault(f"{r['robot']}/{r['gait']}", {"ok": 0, "failed": 0, "solve_time": []})
            g["ok" if r["status"] == "ok" else "failed"] += 1
            if r["status"] == "ok":
                g["solve_time"].append(r["solve_time"])
        for g in by_gait.values():
            t = sorted(g.pop("solve_time"))
            g["median_solve_time"] = t[len(t) // 2] if t else None
        return {"directory": str(self.directory), "total": self.total, "skipped": self.skipped,
                "solved": self.solved, "failed": self.failed, "lost": self.lost,
                "wall_time": self.wall_time, "entries_per_minute": self.entries_per_minute,
                "workers": self.workers, "gaits": by_gait, "errors": self.errors,
                "failures": [{"robot": r["robot"], "gait": r["gait"], "speed": r["speed"],
                              "reason": r["reason"]} for r in self.rows if r["status"] != "ok"]}

    def lines(self):
        d = self.as_dict()
        out = [f"library      {self.directory}: {self.total} entries, {self.skipped} already there, "
               f"{self.solved} solved, {self.failed} failed" + (f", {self.lost} lost" if self.lost else ""),
               f"time         {self.wall_time:.1f} s on {self.workers} worker(s), "
               f"{self.entries_per_minute:.1f} entries/min"]
        for name, g in d["gaits"].items():
            med = "-" if g["median_solve_time"] is None else f"{g['median_solve_time']:.2f} s"
            out.append(f"  {name:<20} {g['ok']} ok, {g['failed']} failed, median solve {med}")
        for f in d["failures"]:
            out.append(f"failed       {f['robot']} {f['gait']} {speed_label(f['speed'])} m/s: {f['reason']}")
        for e in self.errors:
            out.append(f"error        {e}")
        return out


# ----------------------------------------------------------------------------- worker side
_ROBOTS: dict = {}


def _robot(spec):
    if spec not in _ROBOTS:
        _ROBOTS[spec] = load_robot(spec)
    return _ROBOTS[spec]


def gait_bytes(gait) -> bytes:
    """The gait file of ``gait`` as bytes (what :meth:`Gait.save` writes)."""
    with tempfile.TemporaryDirectory(prefix="quadhzd-lib-") as tmp:
        path = Path(tmp) / "g.npz"
        gait.save(path)
        return path.read_bytes()


def gait_from_bytes(data):
    with tempfile.TemporaryDirectory(prefix="quadhzd-lib-") as tmp:
        path = Path(tmp) / "g.npz"
        path.write_bytes(data)
        return Gait.load(path)


def _one_line(exc):
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}"


def _attempt(gait_solver, speed, warm):
    t0 = time.perf_counter()
    try:
        res = gait_solver.solve(speed, warm)
    except Exception as exc:  # a solve that raises is a failed attempt, not a dead chain
        return None, _one_line(exc), time.perf_counter() - t0
    return res, res.status, time.perf_counter() - t0


def _neighbours(solved, speeds, speed):
    """(the nearest solved speed below, above) ``speed`` in the sweep (None where none)."""
    below = [s for s in speeds if s < speed and s in solved]
    above = [s for s in speeds if s > speed and s in solved]
    return (below[-1] if below else None), (above[0] if above else None)


def _quiet_client_teardown():
    """In a worker: a build that is stopped (SIGTERM, Ctrl-C) closes the cluster while this
    worker's task still runs; its client's ``__del__`` then finds the event loop closed and
    prints a traceback at exit.  Drop that one message (every other one is printed)."""
    import sys

    before = sys.unraisablehook
    if getattr(before, "quadhzd", False):
        return

    def hook(unraisable):
        if isinstance(unraisable.exc_value, RuntimeError) and "IOLoop is closed" in str(unraisable.exc_value) \
                and "Client.__del__" in repr(unraisable.object):
            return
        before(unraisable)

    hook.quadhzd = True
    sys.unraisablehook = hook


def solve_chain(chain: Chain, queue_name: str | None = None, sink=None) -> list:
    """Solve a chain (runs on a Dask worker); every finished entry goes to the Dask queue
    ``queue_name`` (or to ``sink(message)``) as soon as it is done.  Returns the speeds done."""
    if sink is None:
        from distributed import Queue

        _quiet_client_teardown()
        queue = Queue(queue_name)
        sink = queue.put
    robot = _robot(chain.robot)
    options = ProblemOptions(**chain.options)
    solver = SolverOptions(**chain.solver)
    # one NLP and Ipopt instance for the whole chain: only the speed and the start change
    gait_solver = GaitSolver(robot, chain.gait, options, solver)
    solved = {s: gait_from_bytes(b) for s, b in chain.known.items()}
    todo = set(chain.todo)
    failed = {}
    worker = f"{socket.gethostname()}:{os.getpid()}"

    def run(speed, sources):
        attempts, total, reasons = 0, 0.0, []
        for src in sources:
            warm = None if src == "seed" else solved[src]
            attempts += 1
            res, status, wall = _attempt(gait_solver, speed, warm)
            total += wall
            label = "seed" if src == "seed" else f"from {speed_label(src)}"
            if res is not None and res.success:
                return res, src, attempts, total, reasons
            reasons.append(f"{label}: {status}")
        return None, None, attempts, total, reasons

    def sources_for(speed, retry=False):
        if not chain.continuation:
            return [] if retry else ["seed"]
        below, above = _neighbours(solved, chain.speeds, speed)
        inner, outer = (below, above) if speed >= chain.start else (above, below)
        order = [outer] if retry else [inner, outer, "seed"]
        return [s for i, s in enumerate(order) if s is not None and s not in order[:i]]

    def report(speed, res, src, attempts, total, reasons):
        row = {"robot": chain.robot_name, "urdf_sha256": chain.urdf_sha256, "gait": chain.gait,
               "speed": speed, "options_digest": chain.digest, "nodes": _nodes(options),
               "attempts": attempts, "total_time": total, "worker": worker,
               "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")}
        msg = {"row": row, "gait": None, "stable": None}
        if res is None:
            row.update(status="failed", reason="; ".join(reasons))
        else:
            library = {"options_digest": chain.digest, "warm_from": "seed" if src == "seed" else src}
            g = replace(res.gait, provenance=replace(res.gait.provenance, library=library))
            row.update(status="ok", reason=None, warm_from="seed" if src == "seed" else src,
                       file=gait_file_name(chain.robot_name, chain.gait, speed, chain.digest),
                       **gait_numbers(g, robot.mass))
            if chain.stabilize is not None:
                row.update(_stabilize(g, robot, chain, msg, speed))
            msg["gait"] = gait_bytes(g)
        sink(msg)

    order = [s for s in outward_order(chain.speeds, chain.start) if s in todo]
    for speed in order:
        sources = sources_for(speed)
        res, src, attempts, total, reasons = run(speed, sources)
        if res is None:
            failed[speed] = (attempts, total, reasons, set(sources))
        else:
            solved[speed] = res.gait
        report(speed, res, src, attempts, total, reasons)
    for speed in sorted(failed, key=lambda s: abs(s - chain.start)):  # the other neighbour, solved since
        a0, t0, r0, tried = failed[speed]
        sources = [s for s in sources_for(speed, retry=True) if s not in tried]
        if not sources:
            continue
        res, src, attempts, total, reasons = run(speed, sources)
        if res is not None:
            solved[speed] = res.gait
        report(speed, res, src, a0 + attempts, t0 + total, r0 + reasons)  # replaces the failed row
    return order


def _nodes(options):
    n = options.nodes
    return n if isinstance(n, int) else ",".join(map(str, n))


def _stabilize(gait, robot, chain, msg, speed):
    from ..stability.gait_stability import stabilize  # the stability layer (cvxpy): only with --stabilize

    try:
        # this already runs in one of the library's worker processes (one per core): its
        # check and region runs stay in it unless the caller asked for more
        rep = stabilize(gait, save=False, robot=robot, log=None,
                        **{"workers": 1, **chain.stabilize})
    except Exception as exc:
        return {"stability": f"error: {_one_line(exc)}"}
    out = {"stability": rep.status, "rho": float(rep.rho_after)}
    if rep.ok and rep.gait is not None:
        name = gait_file_name(chain.robot_name, chain.gait, speed, chain.digest)
        out["stable_file"] = name.removesuffix(".npz") + "_stable.npz"
        msg["stable"] = gait_bytes(rep.gait)
    return out


# ----------------------------------------------------------------------------- client side
def library_digest(options: ProblemOptions) -> str:
    """The options digest of a library: of the options without the speed."""
    return replace(options, speed=None).digest()


def _start_speed(gait, speeds, start):
    if start is None:
        start = gait_defaults(builtin_cycle(gait))[1]
    return min(speeds, key=lambda s: (abs(s - start), -s))


SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")  # inproc:// exists only inside one process


def check_scheduler(address):
    """``address`` of a Dask scheduler, ``[SCHEME://]HOST:PORT`` with a scheme of
    :data:`SCHEDULER_SCHEMES` (default tcp) and a port 1 to 65535; else an OptionsError naming
    ``scheduler`` (before any folder is made or any connection tried)."""
    expected = f"expected SCHEME://HOST:PORT (SCHEME one of {', '.join(SCHEDULER_SCHEMES)}), e.g. tcp://127.0.0.1:8786"
    if not isinstance(address, str) or not address.strip() or not address.isprintable():
        raise OptionsError("scheduler", f"scheduler: {address!r}: {expected}")
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme not in SCHEDULER_SCHEMES:
        raise OptionsError("scheduler", f"scheduler: {address!r}: unknown scheme {scheme!r}; {expected}")
    host, colon, port = rest.rpartition(":")
    if not colon or not host or "/" in host or not (port.isascii() and port.isdigit()) \
            or len(port) > 5 or not 0 < int(port) < 65536:
        raise OptionsError("scheduler", f"scheduler: {address!r}: no HOST:PORT with a port 1 to 65535; {expected}")
    return address


def _cluster(client, scheduler, workers, scratch=None):
    """(client, what to close afterwards, worker count).  A local cluster keeps its scratch
    files (dask's ``dask-scratch-space``, its locks) in ``scratch``, removed after the build."""
    from distributed import Client

    if client is not None:
        return client, [], len(client.scheduler_info().get("workers", {})) or 1
    if scheduler is not None:
        try:
            c = Client(check_scheduler(scheduler), timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise OptionsError("scheduler", f"scheduler: cannot reach {scheduler} ({_one_line(exc)})") from None
        except (ValueError, MemoryError) as exc:  # e.g. an HTTP server: a "frame" of exabytes
            raise OptionsError("scheduler", f"scheduler: {scheduler} does not answer as a Dask "
                                            f"scheduler ({type(exc).__name__})") from None
        return c, [c], len(c.scheduler_info().get("workers", {})) or 1
    import logging

    from distributed import LocalCluster

    n = workers or os.cpu_count() or 1
    import dask

    # the scheduler's and the workers' scratch space (the scheduler reads the configuration)
    with dask.config.set({"temporary-directory": scratch} if scratch else {}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                               worker_dashboard_address=":0", silence_logs=logging.ERROR,
                               local_directory=scratch)
    from .quiet import QuietShutdown  # loads distributed's plugin base, as Client does

    c = Client(cluster)
    c.register_plugin(QuietShutdown())
    return c, [c, cluster], n


def split_chain(chain) -> list:
    """A chain with speeds on both sides of its start as two tasks: the start and the speeds
    above it, and the speeds below it, started (from the seed) at the highest of them.  Lets
    one gait use two workers."""
    up = [s for s in chain.todo if s >= chain.start]
    down = [s for s in chain.todo if s < chain.start]
    if not chain.continuation or not up or not down:
        return [chain]
    return [replace(chain, todo=up), replace(chain, todo=down, start=max(down))]


def plan(directory, robots, gaits, speeds, options, solver, start=None, stabilize=None,
         retry_failed=False, continuation=True):
    """(index, chains, total, skipped): what :func:`build` would solve."""
    if not speeds:
        raise OptionsError("speeds", "speeds: no speeds to solve")
    for g in gaits:
        if g not in GAITS:
            raise OptionsError("gaits", f"gaits: unknown gait {g!r} (expected some of {', '.join(GAITS)})")
    if not robots or not gaits:
        raise OptionsError("gaits" if robots else "robots", "nothing to build: no gaits or robots")
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise OptionsError("directory", f"directory: {directory} is not a folder")
    index = Index.load(directory)
    digest = library_digest(options)
    base = {k: v for k, v in options.as_dict().items() if k != "speed"}
    chains, total, skipped = [], 0, 0
    for spec in robots:
        robot = load_robot(spec)
        for g in gaits:
            todo, known = [], {}
            for s in speeds:
                total += 1
                row = index.get(entry_key({"robot": robot.name, "urdf_sha256": robot.urdf_sha256,
                                           "gait": g, "speed": s, "options_digest": digest}))
                gone = row is not None and row["status"] == "ok" and not (directory / (row["file"] or "")).is_file()
                if row is None or gone or (retry_failed and row["status"] != "ok"):
                    todo.append(s)
                    continue
                skipped += 1
                if row["status"] == "ok" and row.get("file") and (directory / row["file"]).is_file():
                    known[s] = row["file"]
            if not todo:
                continue
            # solved entries next to a speed to solve warm start it: send their files along
            near = set()
            for s in todo:
                i = speeds.index(s)
                near.update(speeds[max(0, i - 1):i + 2])
            known = ({s: (directory / f).read_bytes() for s, f in known.items() if s in near}
                     if continuation else {})
            chain = Chain(robot=str(spec), robot_name=robot.name, urdf_sha256=robot.urdf_sha256,
                          gait=g, speeds=list(speeds), todo=todo, start=_start_speed(g, speeds, start),
                          options=base, solver=solver.as_dict(), digest=digest, known=known,
                          stabilize=stabilize, continuation=continuation)
            if continuation:
                chains.append(chain)
            else:  # every speed its own task
                chains += [replace(chain, todo=[s], start=s) for s in todo]
    return index, chains, total, skipped


LOCK_NAME = ".quadhzd-build.lock"


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _lock(directory):
    """Take ``DIR/.quadhzd-build.lock`` (one build writes a library at a time); a lock left by a
    dead process on this host is taken over."""
    path = Path(directory) / LOCK_NAME
    me = f"{socket.gethostname()}:{os.getpid()}"
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                owner = path.read_text().strip()
            except OSError:
                owner = ""
            host, _, pid = owner.rpartition(":")
            if host == socket.gethostname() and pid.isdigit() and not _alive(int(pid)):
                path.unlink(missing_ok=True)  # stale: its build died
                continue
            raise QuadhzdError(f"{directory}: another build ({owner or 'unknown'}) is writing this library; "
                               f"wait for it, or remove {path} if it is gone") from None
        with os.fdopen(fd, "w") as fh:
            fh.write(me)
        return path
    raise QuadhzdError(f"{directory}: cannot take the build lock {path}")


def build(directory, *, robots=("vision60",), gaits=("trot",), speeds, options=None, solver=None,
          start=None, stabilize=None, scheduler=None, workers=None, client=None, retry_failed=False,
          continuation=True, split=True, progress=None) -> BuildReport:
    """Solve the sweep ``robots`` x ``gaits`` x ``speeds`` into the library folder ``directory``.

    ``speeds``: a list of m/s or a :func:`parse_speeds` string.  ``options``
    (:class:`ProblemOptions`; its ``speed`` is ignored) and ``solver`` (:class:`SolverOptions`)
    apply to every entry.  ``start``: the speed each chain starts from (default: the gait
    preset's speed).  ``stabilize``: None, or the keyword arguments of
    :func:`quadhzd.stability.gait_stability.stabilize` (``{}`` for its defaults) to stabilize
    every solved entry (slow: minutes each).  The cluster: ``client`` (a
    ``distributed.Client``), else ``scheduler`` (an address), else a local cluster of
    ``workers`` processes (default: one per core).  ``retry_failed``: solve the entries that
    failed in an earlier build again (by default every entry in the index is skipped).
    ``continuation``: False solves every speed from the seed, each its own task (a baseline).
    ``split``: when there are fewer chains than workers, a chain with speeds on both sides of
    its start runs as two tasks (:func:`split_chain`).
    ``progress(Progress)`` is called once before the first entry and after every entry.

    The local cluster's workers are new processes (spawned): a script that calls this must
    guard its top level with ``if __name__ == "__main__":``.
    """
    t0 = time.perf_counter()
    options = options if options is not None else ProblemOptions()
    solver = solver if solver is not None else SolverOptions()
    if not isinstance(options, ProblemOptions) or not isinstance(solver, SolverOptions):
        raise TypeError("options and solver: expected ProblemOptions and SolverOptions")
    if isinstance(speeds, str):
        speeds = parse_speeds(speeds)
    speeds = sorted({speed_key(s) for s in speeds})
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise OptionsError("workers", f"workers: expected an integer >= 1, got {workers!r}")
    if stabilize is not None and not isinstance(stabilize, dict):
        raise OptionsError("stabilize", "stabilize: expected None or a dict of stabilize() arguments")
    if client is None and scheduler is not None:
        check_scheduler(scheduler)
    directory = Path(directory)
    index, chains, total, skipped = plan(directory, list(robots), list(gaits), speeds, options, solver,
                                         start, stabilize, retry_failed, continuation)
    todo = sum(len(c.todo) for c in chains)
    rows: dict[tuple, dict] = {}
    errors, state = [], {"failed": 0}

    def tell(row=None):
        if progress is None:
            return
        done = len(rows)
        elapsed = time.perf_counter() - t0
        eta = elapsed / done * (todo - done) if done else None
        progress(Progress(done, todo, state["failed"], skipped, elapsed, eta, row))

    if not chains:
        tell()
        return BuildReport(directory, total, skipped, 0, 0, 0, time.perf_counter() - t0, [], [], 0)
    made = not directory.exists()
    directory.mkdir(parents=True, exist_ok=True)
    lock = _lock(directory)
    scratch = None
    try:
        if client is None and scheduler is None:
            scratch = tempfile.TemporaryDirectory(prefix="quadhzd-dask-")
        client, closing, n_workers = _cluster(client, scheduler, workers,
                                              scratch.name if scratch is not None else None)
    except BaseException:
        if scratch is not None:
            scratch.cleanup()
        lock.unlink(missing_ok=True)
        if made:  # no cluster (e.g. the scheduler is unreachable): leave no empty folder either
            try:
                directory.rmdir()
            except OSError:
                pass
        raise
    if split and len(chains) < n_workers:
        chains = [part for c in chains for part in split_chain(c)]
    try:
        from distributed import Queue

        queue = Queue(f"quadhzd-library-{uuid.uuid4().hex}", client=client)
        tell()

        def receive(msg):
            row = msg["row"]
            key = entry_key(row)
            if msg["gait"] is not None:
                _write_bytes(directory / row["file"], msg["gait"])
            if msg.get("stable") is not None:
                _write_bytes(directory / row["stable_file"], msg["stable"])
            before = rows.get(key)
            if before is not None and before["status"] != "ok":
                state["failed"] -= 1
            if row["status"] != "ok":
                state["failed"] += 1
            rows[key] = row
            index.put(row)
            index.save()
            tell(row)

        futures = [client.submit(solve_chain, c, queue.name, pure=False,
                                 key=f"quadhzd-chain-{c.robot_name}-{c.gait}-{uuid.uuid4().hex[:8]}")
                   for c in chains]
        pending = set(futures)
        while True:
            for msg in _drain(queue):
                receive(msg)
            if not pending:
                break
            time.sleep(QUEUE_POLL)
            for f in [f for f in pending if f.done()]:
                pending.discard(f)
                if f.status == "error":
                    errors.append(f"{f.key}: {_one_line(f.exception())}")
        for msg in _drain(queue):
            receive(msg)
    finally:
        for c in closing:
            try:
                c.close()
            except Exception:  # closing a cluster that is going down anyway
                pass
        if scratch is not None:
            scratch.cleanup()
        lock.unlink(missing_ok=True)
    written = sorted(rows.values(), key=lambda r: (r["robot"], r["gait"], r["speed"]))
    failed = sum(r["status"] != "ok" for r in written)
    return BuildReport(directory, total, skipped, len(written) - failed, failed, todo - len(written),
                       time.perf_counter() - t0, written, errors, n_workers)


def _drain(queue):
    try:
        items = queue.get(batch=True)
    except Exception as exc:  # the scheduler went away
        raise QuadhzdError(f"scheduler: lost the result queue ({_one_line(exc)})") from None
    return items or []


def _write_bytes(path, data):
    atomic_write(path, lambda fh: fh.write(data))

"""Compiled C code for the per-point derivative functions, with a cache and a clean fallback.

The hot spots of every Ipopt iteration are the per-point Jacobian and Hessian functions of
:mod:`quadhzd.opt.structured`.  They are fixed for a (robot, domain, options) combination, not
for a node count, a speed or a friction coefficient, so they are compiled once per machine:
CasADi generates C, the system compiler builds a shared library (``-Og``: on these long
straight-line functions it runs as fast as ``-O1``/``-O2`` and compiles several times faster;
functions evaluated at one point per iteration, the impacts, get ``-O0``: :data:`QUICK_FLAGS`),
and the library is kept in a cache directory keyed by the function's content, CasADi's version
and the compiler flags.  Libraries are built in parallel, written to a temporary name and
renamed, so a crash or a concurrent run never leaves a broken library behind.

Where no compiler is found (``$CC`` if it is set, else ``cc``, ``gcc``, ``clang``), compilation fails or times out,
a library does not load, or a loaded library disagrees with CasADi's virtual machine at a test
point, the function stays on the virtual machine: the solve is the same, only slower.

A library is verified before it is loaded: its size and sha256 are recorded at build in a
sidecar file next to it (``NAME.so.sha256``, written atomically once the library is complete
and before the library is renamed into place), and a library whose sidecar is missing or
malformed, whose size or digest differs (a copy cut short, a full disk: loading such a file
kills the process with SIGBUS) or that does not load is removed, so that it is rebuilt, or
bypassed where it cannot be removed; the run goes on on the virtual machine for it.  A cache
folder that cannot be used (``$QUADHZD_CACHE`` naming a regular file, a folder that cannot be
written) means the virtual machine for whatever it lacks.  Each of these prints one warning
line (``quadhzd: warning: ...`` on stderr), once per process and cache folder.

A first solve does not wait for the compiler (``SolverOptions.compile="background"``, the
default): the libraries it lacks are compiled by one detached, low-priority process
(:func:`compile_in_background`) while it runs on CasADi's virtual machine, and the solves
that start after they are written use them.  The virtual machine computes the same
derivatives, so the iterates are the same, only slower (docs/performance.md has the times).
Each library being built has a claim file next to it, so concurrent runs do not build it twice.
``"auto"`` compiles first and waits (for long runs on a fresh cache).

Settings: ``SolverOptions.compile`` ("background" | "auto" | "never"), ``$QUADHZD_COMPILE=0``
(never), ``$QUADHZD_CACHE`` (the cache directory; default ``~/.cache/quadhzd``), ``$CC``.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import casadi as ca
import numpy as np

FLAGS = ("-Og", "-fPIC", "-shared")
# functions evaluated at one point per iteration (the impacts; an apex-only foot height) are built without
# optimization: several times faster to compile and slower to run, which is microseconds per solve
QUICK_FLAGS = ("-O0", "-fPIC", "-shared")
TIMEOUT = 600.0  # seconds per library
RECIPE = "structured-3"  # bump when structured.block_derivative_functions changes


def cache_dir() -> Path:
    env = os.environ.get("QUADHZD_CACHE")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "quadhzd"


def find_compiler() -> str | None:
    """Path of a C compiler ($CC if set, else cc, gcc or clang), or None."""
    names = [os.environ["CC"]] if os.environ.get("CC") else ["cc", "gcc", "clang"]
    for name in names:
        path = shutil.which(name.split()[0])
        if path:
            return path
    return None


def enabled(option="auto") -> bool:
    if option == "never" or os.environ.get("QUADHZD_COMPILE", "1").strip().lower() in ("0", "no", "never", "false"):
        return False
    return find_compiler() is not None


def _flags(quick):
    return QUICK_FLAGS if quick else FLAGS


def library_path(name: str, quick=False) -> Path:
    """Where the library of the function ``name`` lives in the cache.

    Function names carry the hash of their content (the point functions are named by the hash of
    their serialized graph, and their derivatives derive from the name); CasADi's version and
    the flags complete the key.
    """
    version = ca.__version__  # type: ignore[attr-defined]  # in CasADi, not in its stubs
    h = hashlib.sha256(f"{version} {' '.join(_flags(quick))} {RECIPE}".encode()).hexdigest()[:10]
    return cache_dir() / f"{name}_{h}.so"


# --------------------------------------------------------------------- verified libraries
SIDECAR = ".sha256"  # NAME.so.sha256: "<sha256 hex> <size in bytes>"
_warned: set[str] = set()  # cache folders this process has warned about (one warning line each)
_writable: dict[str, str | None] = {}  # cache folder -> None (usable) or why not, probed once per process


def _warn(directory, text):
    """One warning line on stderr, the first time something goes wrong with ``directory``."""
    key = str(directory)
    if key in _warned:
        return
    _warned.add(key)
    print(f"quadhzd: warning: {text}", file=sys.stderr, flush=True)


def sidecar_path(path: Path) -> Path:
    return path.with_name(path.name + SIDECAR)


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _write_sidecar(library: Path, target: Path):
    """Record the size and sha256 of the complete library file ``library`` for ``target``,
    atomically (a temporary file in the cache, then a rename)."""
    text = f"{_digest(library)} {library.stat().st_size}\n"
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=".sidecar-")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, sidecar_path(target))
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def damage(path: Path):
    """Why the library ``path`` must not be loaded (a string), or None when it is the file its
    sidecar describes.  Never maps the file: only reads it."""
    try:
        st = path.stat()
    except OSError as exc:
        return f"it cannot be read ({exc.strerror or exc})"
    if not stat.S_ISREG(st.st_mode):
        return "it is not a regular file"
    try:
        fields = sidecar_path(path).read_text(encoding="ascii", errors="strict").split()
    except FileNotFoundError:
        return f"it has no checksum file {sidecar_path(path).name}"
    except (OSError, UnicodeError) as exc:
        return f"its checksum file cannot be read ({getattr(exc, 'strerror', None) or exc})"
    if (len(fields) != 2 or len(fields[0]) != 64 or any(c not in "0123456789abcdef" for c in fields[0])
            or not fields[1].isdigit() or len(fields[1]) > 15):
        return "its checksum file is malformed"
    if st.st_size != int(fields[1]):
        return f"it holds {st.st_size} bytes, {fields[1]} were written"
    try:
        if _digest(path) != fields[0]:
            return "its sha256 differs from the one recorded when it was built"
    except OSError as exc:
        return f"it cannot be read ({exc.strerror or exc})"
    return None


def _discard(path: Path, why: str):
    """Warn (once) about the damaged library ``path`` and remove it with its sidecar so that it is
    rebuilt; where it cannot be removed it stays and is bypassed."""
    try:
        path.unlink(missing_ok=True)
        sidecar_path(path).unlink(missing_ok=True)
        fate = "it is removed and rebuilt"
    except OSError as exc:
        fate = f"it cannot be removed ({exc.strerror or exc}) and is bypassed"
    _warn(path.parent, f"the compiled library {path} is damaged ({why}): {fate}; this run uses "
          "CasADi's virtual machine for it (same results, slower)")


def _open(name: str, path: Path):
    """``ca.external`` of a verified library, or None (the library discarded, one warning)."""
    why = damage(path)
    if why is None:
        try:
            return ca.external(name, str(path))
        except RuntimeError as exc:
            text = str(exc).strip().splitlines()
            why = f"it does not load: {text[-1] if text else 'dlopen failed'}"
    _discard(path, why)
    return None


def writable_cache():
    """The cache folder (created if missing) when libraries can be written to it, else None
    after one warning line (a regular file, a folder that cannot be written)."""
    directory = cache_dir()
    key = str(directory)
    if key not in _writable:
        why = None
        try:
            directory.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            why = "it is not a folder"
        except OSError as exc:
            why = f"it cannot be created: {exc.strerror or exc}"
        if why is None:
            try:
                fd, probe = tempfile.mkstemp(dir=directory, prefix=".probe-")
                os.close(fd)
                os.unlink(probe)
            except OSError as exc:
                why = f"it cannot be written: {exc.strerror or exc}"
        _writable[key] = why
    if _writable[key] is not None:
        _warn(directory, f"the compiled-code cache {directory} (QUADHZD_CACHE) cannot be used "
              f"({_writable[key]}); CasADi's virtual machine is used instead (same results, slower)")
        return None
    return directory


def load(name: str, option="auto", quick=False):
    """The cached compiled function ``name``, or None (not built yet, disabled, damaged or
    unloadable: see the module docstring); ``quick``: the library built with
    :data:`QUICK_FLAGS`."""
    if not enabled(option):
        return None
    path = library_path(name, quick)
    try:
        path.lstat()
    except OSError:  # not built (or the cache is not a folder)
        return None
    return _open(name, path)


def _library(fun, compiler, quick=False):
    """Build (or find, verified) the shared library of one function; returns its path or
    raises."""
    path = library_path(fun.name(), quick)
    directory = path.parent
    if damage(path) is None:
        return path
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=directory, prefix=".build-") as tmp:
        src = Path(tmp) / f"{fun.name()}.c"
        cg = ca.CodeGenerator(src.name, {"with_header": False})
        cg.add(fun)
        src.write_text(cg.dump())
        out = Path(tmp) / "lib.so"
        proc = subprocess.run([compiler, *_flags(quick), str(src), "-o", str(out), "-lm"], capture_output=True,
                              check=False, text=True, timeout=TIMEOUT)
        if proc.returncode != 0:
            raise RuntimeError(proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "compiler failed")
        # the sidecar first: a library in place always has one (a later build of the same
        # function rewrites both)
        _write_sidecar(out, path)
        os.replace(out, path)  # atomic: another run sees the whole library or none
    return path


def _agrees(ext, fun, rng):
    args = [rng.uniform(0.2, 1.0, fun.sparsity_in(i).shape) for i in range(fun.n_in())]
    a, b = ext(*args), fun(*args)
    a = a if isinstance(a, (list, tuple)) else [a]
    b = b if isinstance(b, (list, tuple)) else [b]
    for x, y in zip(a, b):
        if x.sparsity() != y.sparsity():
            return False
        x, y = np.array(x.nz[:], float).ravel(), np.array(y.nz[:], float).ravel()
        if not np.allclose(x, y, rtol=1e-9, atol=1e-9 * (1 + np.abs(y).max(initial=0.0))):
            return False
    return True


def compile_functions(funs, option="auto", say=None, quick=()):
    """{name: compiled Function} for those of ``funs`` (CasADi SX Functions) that could be compiled
    (those named in ``quick`` with :data:`QUICK_FLAGS`).

    Each new library is checked against the virtual machine at a random point before it is used.
    Functions that cannot be compiled are left out (the caller keeps the virtual machine for
    them); ``say`` receives one line per noteworthy event (compiling, a fallback and why).
    """
    say = say or (lambda *_: None)
    funs = {f.name(): f for f in funs}
    if not funs or not enabled(option) or writable_cache() is None:
        return {}
    compiler = find_compiler()
    missing = [n for n in funs if not library_path(n, n in quick).exists()]
    if missing:
        say(f"quadhzd: compiling {len(missing)} point function(s) with {Path(compiler).name} "
            f"(once per machine and problem form; cached in {cache_dir()})")
    t0 = time.perf_counter()
    out = {}
    rng = np.random.default_rng(0)
    workers = max(1, min(len(funs), os.cpu_count() or 1))
    with ThreadPoolExecutor(max_workers=workers) as pool:
        jobs = {name: pool.submit(_library, f, compiler, name in quick) for name, f in funs.items()}
        for name, job in jobs.items():
            try:
                path = job.result()
                ext = _open(name, path)
                if ext is None:
                    raise RuntimeError(f"the library {path.name} is damaged")
                if not _agrees(ext, funs[name], rng):
                    path.unlink(missing_ok=True)
                    sidecar_path(path).unlink(missing_ok=True)
                    raise RuntimeError("the compiled function disagrees with CasADi's virtual machine")
                out[name] = ext
            except (RuntimeError, OSError, subprocess.SubprocessError) as exc:
                say(f"quadhzd: {name} stays on CasADi's virtual machine (compiling failed: {exc})")
    if missing:
        say(f"quadhzd: compiled in {time.perf_counter() - t0:.1f} s")
    return out


# ---------------------------------------------------------------------- background compilation
def _claim_path(name: str, quick=False) -> Path:
    path = library_path(name, quick)
    return path.with_name(path.name + ".claim")


def _claimed(name: str, quick=False) -> bool:
    """Another process is building this library now (a claim younger than the timeout)."""
    claim = _claim_path(name, quick)
    try:
        return time.time() - claim.stat().st_mtime < TIMEOUT
    except FileNotFoundError:
        return False


def _claim(name: str, quick=False) -> bool:
    """Claim the library ``name`` for this process (False: someone else builds it)."""
    claim = _claim_path(name, quick)
    if claim.exists() and not _claimed(name, quick):
        claim.unlink(missing_ok=True)  # stale: its builder died
    try:
        fd = os.open(claim, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        return False
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    return True


def pending(names, quick=()) -> list:
    """Those of the libraries ``names`` that are being built in the background now."""
    return [n for n in names if not library_path(n, n in quick).exists() and _claimed(n, n in quick)]


def compile_in_background(funs, option="background", say=None, quick=()):
    """Start one detached process that compiles the libraries of ``funs`` missing from the cache;
    returns the names it builds (none when compiling is off or every library exists or is
    being built).  The caller goes on with the virtual machine.

    The functions are handed over by CasADi's serialization, written by a thread of this
    process (``serialize`` releases the GIL; for the Vision 60 trot it takes 0.8 s that the
    solve no longer waits for), which then starts the process.  The thread is not a daemon: a
    script that ends first still hands its job over."""
    say = say or (lambda *_: None)
    if not enabled(option):
        return []
    todo = [f for f in funs if not library_path(f.name(), f.name() in quick).exists()]
    if not todo:
        return []
    directory = writable_cache()
    if directory is None:
        return []
    claimed = []
    try:
        for f in todo:
            if _claim(f.name(), f.name() in quick):
                claimed.append(f)
    except OSError as exc:  # the folder changed under us: stay on the virtual machine
        for f in claimed:
            _claim_path(f.name(), f.name() in quick).unlink(missing_ok=True)
        _warn(directory, f"the compiled-code cache {directory} cannot be used ({exc.strerror or exc}); "
              "CasADi's virtual machine is used instead (same results, slower)")
        return []
    todo = claimed
    if not todo:
        return []
    threading.Thread(target=_hand_over, args=(todo, directory, say, set(quick)), name="quadhzd-compile-job",
                     daemon=False).start()
    say(f"quadhzd: compiling {len(todo)} point function(s) in the background with "
        f"{Path(find_compiler()).name} (once per machine and problem form; cached in {directory}); "
        "this solve runs on CasADi's virtual machine, the next ones use the libraries")
    return [f.name() for f in todo]


# the background compiler's command line: python -c BACKGROUND_ENTRY JOB_FILE
BACKGROUND_ENTRY = ("import sys; from quadhzd.opt.compiled import _background_main; "
                    "sys.exit(_background_main(sys.argv[1]))")


def _hand_over(todo, directory, say, quick=frozenset()):
    """Write the job file of ``todo`` and start the background compiler on it (in a thread of
    :func:`compile_in_background`); on any failure the claims are released, so that a later
    solve compiles them, and the solve stays on the virtual machine."""
    job = None
    try:
        fd, job = tempfile.mkstemp(dir=directory, prefix=".job-", suffix=".casadi")
        with os.fdopen(fd, "w") as fh:
            for f in todo:  # one function per line (the text has no newlines), after its flags
                fh.write(("quick" if f.name() in quick else "full") + "\t" + f.serialize() + "\n")
        with open(directory / ".background.log", "a") as log:  # the child keeps its own copy
            subprocess.Popen([sys.executable, "-c", BACKGROUND_ENTRY, job], stdin=subprocess.DEVNULL,
                             stdout=log, stderr=log, start_new_session=True, close_fds=True)
    except Exception as exc:  # in a thread: whatever failed, the solve goes on on the VM
        for f in todo:
            _claim_path(f.name(), f.name() in quick).unlink(missing_ok=True)
        if job is not None:
            Path(job).unlink(missing_ok=True)
        say(f"quadhzd: could not start the background compiler ({exc}); staying on CasADi's "
            "virtual machine")


def _background_main(job: str) -> int:
    """The background compiler: build, check and cache the functions of a job file, then remove
    the job and the claims (its lines go to the cache's .background.log)."""
    try:
        os.nice(10)  # the solve that started us keeps its core
    except OSError:
        pass
    names, quick = [], set()
    try:
        funs = []
        with open(job) as fh:
            for line in fh:
                if line.strip():
                    kind, _, text = line.rstrip("\n").partition("\t")
                    if kind not in ("quick", "full"):  # a job of an older version: no flags
                        kind, text = "full", line.rstrip("\n")
                    funs.append(ca.Function.deserialize(text))
                    names.append(funs[-1].name())  # released in the end, even if a later line fails
                    if kind == "quick":
                        quick.add(funs[-1].name())
        t0 = time.perf_counter()
        done = compile_functions(funs, "auto", say=lambda text: print(text, flush=True), quick=quick)
        print(f"quadhzd background compile (pid {os.getpid()}): {len(done)} of {len(funs)} libraries "
              f"in {time.perf_counter() - t0:.1f} s", flush=True)
        return 0 if len(done) == len(funs) else 1
    finally:
        for n in names:
            _claim_path(n, n in quick).unlink(missing_ok=True)
        Path(job).unlink(missing_ok=True)


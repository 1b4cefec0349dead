"""Compiled C code for the per-point derivative functions, with a cache and a clean fallback.

The hot spots of every Ipopt iteration are the per-point Jacobian and Hessian functions of
:mod:`quadhzd.opt.structured`.  They are fixed for a (robot, domain, options) combination, not
for a node count, a speed or a friction coefficient, so they are compiled once per machine:
CasADi generates C, the system compiler builds a shared library (``-Og``: on these long
straight-line functions it runs as fast as ``-O1``/``-O2`` and compiles several times faster),
and the library is kept in a cache directory keyed by the function's content, CasADi's version
and the compiler flags.  Libraries are built in parallel, written to a temporary name and
renamed, so a crash or a concurrent run never leaves a broken library behind.

Where no compiler is found (``$CC`` if it is set, else ``cc``, ``gcc``, ``clang``), compilation fails or times out,
a library does not load, or a loaded library disagrees with CasADi's virtual machine at a test
point, the function stays on the virtual machine: the solve is the same, only slower.

Settings: ``SolverOptions.compile`` ("auto" | "never"), ``$QUADHZD_COMPILE=0`` (never),
``$QUADHZD_CACHE`` (the cache directory; default ``~/.cache/quadhzd``), ``$CC``.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import casadi as ca
import numpy as np

FLAGS = ("-Og", "-fPIC", "-shared")
TIMEOUT = 600.0  # seconds per library
RECIPE = "structured-1"  # bump when structured.block_derivative_functions changes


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


def library_path(name: str) -> Path:
    """Where the library of the function ``name`` lives in the cache.

    Function names carry the hash of their content (the point functions are named by the hash of
    their serialized graph, and their derivatives derive from the name); CasADi's version and
    the flags complete the key.
    """
    h = hashlib.sha256(f"{ca.__version__} {' '.join(FLAGS)} {RECIPE}".encode()).hexdigest()[:10]
    return cache_dir() / f"{name}_{h}.so"


def load(name: str, option="auto"):
    """The cached compiled function ``name``, or None (not built yet, disabled, unloadable)."""
    if not enabled(option):
        return None
    path = library_path(name)
    if not path.exists():
        return None
    try:
        return ca.external(name, str(path))
    except RuntimeError:
        return None


def _library(fun, compiler):
    """Build (or find) the shared library of one function; returns its path or raises."""
    path = library_path(fun.name())
    directory = path.parent
    if path.exists():
        return path
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=directory, prefix=".build-") as tmp:
        src = Path(tmp) / f"{fun.name()}.c"
        cg = ca.CodeGenerator(src.name, {"with_header": False})
        cg.add(fun)
        src.write_text(cg.dump())
        out = Path(tmp) / "lib.so"
        proc = subprocess.run([compiler, *FLAGS, str(src), "-o", str(out), "-lm"], capture_output=True, check=False,
                              text=True, timeout=TIMEOUT)
        if proc.returncode != 0:
            raise RuntimeError(proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "compiler failed")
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


def compile_functions(funs, option="auto", say=None):
    """{name: compiled Function} for those of ``funs`` (CasADi SX Functions) that could be compiled.

    Each new library is checked against the virtual machine at a random point before it is used.
    Functions that cannot be compiled are left out (the caller keeps the virtual machine for
    them); ``say`` receives one line per noteworthy event (compiling, a fallback and why).
    """
    say = say or (lambda *_: None)
    funs = {f.name(): f for f in funs}
    if not funs or not enabled(option):
        return {}
    compiler = find_compiler()
    missing = [n for n in funs if not library_path(n).exists()]
    if missing:
        say(f"quadhzd: compiling {len(missing)} point function(s) with {Path(compiler).name} "
            f"(once per machine and problem form; cached in {cache_dir()})")
    t0 = time.perf_counter()
    out = {}
    rng = np.random.default_rng(0)
    workers = max(1, min(len(funs), os.cpu_count() or 1))
    with ThreadPoolExecutor(max_workers=workers) as pool:
        jobs = {name: pool.submit(_library, f, compiler) for name, f in funs.items()}
        for name, job in jobs.items():
            try:
                path = job.result()
                ext = ca.external(name, str(path))
                if not _agrees(ext, funs[name], rng):
                    path.unlink(missing_ok=True)
                    raise RuntimeError("the compiled function disagrees with CasADi's virtual machine")
                out[name] = ext
            except (RuntimeError, OSError, subprocess.SubprocessError) as exc:
                say(f"quadhzd: {name} stays on CasADi's virtual machine (compiling failed: {exc})")
    if missing:
        say(f"quadhzd: compiled in {time.perf_counter() - t0:.1f} s")
    return out

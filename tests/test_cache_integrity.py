"""The compiled-code cache is verified before a library is loaded (opt/compiled.py, issue 30):
a truncated, altered, unchecked or unloadable library is removed and rebuilt (or bypassed) with
one warning line, and an unusable cache folder means the virtual machine with one warning, never
a crash.  Every load runs in a subprocess: a SIGBUS there cannot take pytest down.

The functions are two tiny ones (a 16 kB library each, 0.1 s to compile)."""

import os
import subprocess
import sys
import textwrap
import time

import pytest

from quadhzd.opt import compiled

from clicontract import snapshot

pytestmark = pytest.mark.skipif(compiled.find_compiler() is None, reason="no C compiler on this machine")

SCRIPT = textwrap.dedent("""
    import pathlib, sys
    import casadi as ca
    from quadhzd.opt import compiled

    mode = sys.argv[1]
    if "no-unlink" in sys.argv[2:]:  # a library that cannot be removed (a read-only folder as root)
        real = pathlib.Path.unlink
        def unlink(self, missing_ok=False):
            if self.suffix in (".so", ".sha256"):
                raise PermissionError(13, "Permission denied")
            return real(self, missing_ok)
        pathlib.Path.unlink = unlink
    x = ca.SX.sym("x", 2)
    funs = [ca.Function(f"cachetest_{k}_f", [x], [ca.sin(x) * k]) for k in (1, 2)]
    if mode == "build":
        done = compiled.compile_functions(funs, "auto")
        print("built", len(done))
    elif mode == "load":  # what a solve does: load what is cached, compile the rest
        got = [compiled.load(f.name()) for f in funs]
        print("loaded", sum(g is not None for g in got))
        done = compiled.compile_functions([f for f, g in zip(funs, got) if g is None], "auto",
                                          say=lambda text: print("said", text))
        print("compiled", len(done))
        for f, g in zip(funs, got):
            g = g or done.get(f.name(), f)
            assert abs(float(g([0.5, 1.0])[1]) - float(f([0.5, 1.0])[1])) < 1e-12
        print("values ok")
    elif mode == "background":
        got = [compiled.load(f.name(), "background") for f in funs]
        print("loaded", sum(g is not None for g in got))
        print("background", compiled.compile_in_background([f for f, g in zip(funs, got) if g is None]))
""")


def _run(mode, cache, *extra):
    env = dict(os.environ, QUADHZD_COMPILE="1", QUADHZD_CACHE=str(cache))
    env.pop("CC", None)
    return subprocess.run([sys.executable, "-c", SCRIPT, mode, *extra], capture_output=True, text=True,
                          env=env, timeout=120)


def _libraries(cache):
    return sorted(cache.glob("cachetest_*.so"))


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache-built")
    proc = _run("build", cache)
    assert proc.returncode == 0 and "built 2" in proc.stdout, proc.stdout + proc.stderr
    return cache


@pytest.fixture
def cache(built, tmp_path):
    import shutil

    copy = tmp_path / "cache"
    shutil.copytree(built, copy)
    return copy


def test_a_library_is_built_with_its_size_and_sha256(built):
    import hashlib

    libs = _libraries(built)
    assert len(libs) == 2
    for lib in libs:
        digest, size = compiled.sidecar_path(lib).read_text().split()
        assert int(size) == lib.stat().st_size and digest == hashlib.sha256(lib.read_bytes()).hexdigest()
        assert compiled.damage(lib) is None
    assert not list(built.glob(".sidecar-*")) and not list(built.glob(".probe-*"))


def _truncate(lib):
    os.truncate(lib, lib.stat().st_size // 2)


def _flip(lib):
    data = bytearray(lib.read_bytes())
    data[len(data) // 2] ^= 0xFF
    lib.write_bytes(bytes(data))


def _no_sidecar(lib):
    compiled.sidecar_path(lib).unlink()


def _bad_sidecar(lib):
    compiled.sidecar_path(lib).write_text("1" * 401 + " nonsense\n")


def _not_a_library(lib):  # recorded as built, but no shared object: dlopen refuses it
    lib.write_bytes(b"not an ELF file\n" * 64)
    compiled._write_sidecar(lib, lib)


DAMAGE = [
    ("truncated", _truncate, "bytes"),
    ("altered", _flip, "sha256 differs"),
    ("no sidecar", _no_sidecar, "no checksum file"),
    ("bad sidecar", _bad_sidecar, "checksum file is malformed"),
    ("not a library", _not_a_library, "does not load"),
]


@pytest.mark.parametrize("mode", ["load", "background"])
@pytest.mark.parametrize("name, spoil, reason", DAMAGE, ids=[d[0] for d in DAMAGE])
def test_a_damaged_library_is_rebuilt_with_one_warning(cache, name, spoil, reason, mode):
    for lib in _libraries(cache):  # both: still one warning
        spoil(lib)
    proc = _run(mode, cache)
    assert proc.returncode == 0, (proc.returncode, proc.stderr)  # SIGBUS: -7
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("quadhzd: warning: the compiled library ") and reason in lines[0], lines[0]
    assert "removed and rebuilt" in lines[0] and "virtual machine" in lines[0]
    assert "loaded 0" in proc.stdout, proc.stdout
    if mode == "load":
        assert "compiled 2" in proc.stdout and "values ok" in proc.stdout, proc.stdout
    else:
        assert "cachetest_1_f" in proc.stdout and "cachetest_2_f" in proc.stdout, proc.stdout
        deadline = time.monotonic() + 60  # the detached compiler rebuilds them
        while len(_libraries(cache)) < 2 or list(cache.glob("*.claim")):
            assert time.monotonic() < deadline, (cache / ".background.log").read_text()
            time.sleep(0.1)
    for lib in _libraries(cache):
        assert compiled.damage(lib) is None
    again = _run("load", cache)  # the rebuilt libraries load, silently
    assert again.returncode == 0 and again.stderr == "" and "loaded 2" in again.stdout, again


def test_a_damaged_library_that_cannot_be_removed_is_bypassed(cache):
    for lib in _libraries(cache):
        _truncate(lib)
    proc = _run("background", cache, "no-unlink")
    assert proc.returncode == 0, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot be removed" in lines[0] and "bypassed" in lines[0], proc.stderr
    assert "loaded 0" in proc.stdout and "background []" in proc.stdout, proc.stdout


def _regular_file(tmp_path):
    path = tmp_path / "cache-file"
    path.write_text("not a folder\n")
    return path, "not a folder"


def _read_only_folder(tmp_path):
    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(0o555)
    probe = folder / "probe"
    try:  # root writes into a mode 555 folder: take one that nobody can write to
        probe.write_text("")
        probe.unlink()
        return "/proc/self", "No such file"
    except OSError:
        return folder, "Permission denied"


@pytest.mark.parametrize("mode", ["load", "background"])
@pytest.mark.parametrize("make", [_regular_file, _read_only_folder], ids=["regular file", "read-only folder"])
def test_an_unusable_cache_means_the_virtual_machine_with_one_warning(tmp_path, make, mode):
    cache, reason = make(tmp_path)
    before = snapshot(tmp_path)
    proc = _run(mode, cache)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"quadhzd: warning: the compiled-code cache {cache} (QUADHZD_CACHE) cannot be used"), \
        lines[0]
    assert reason in lines[0] and "virtual machine" in lines[0], lines[0]
    assert "loaded 0" in proc.stdout
    assert ("compiled 0" in proc.stdout and "values ok" in proc.stdout) if mode == "load" else \
        "background []" in proc.stdout, proc.stdout
    assert snapshot(tmp_path) == before

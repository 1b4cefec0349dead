"""Property-based tests of issue 30's classes (docs/cli.md: Exit codes and guarantees), with hypothesis
and the derandomized profile of tests/test_properties.py:

1. Names: a random gait/robot/domain name (control characters, lone surrogates, ``*/``,
   trigraphs, quotes, backslashes) gives a C header that gcc compiles (``-std=c99 -trigraphs
   -Wall -Wextra -Werror``) and whose literals decode back to the names, and JSON and CSV
   exports that parse back to the same names.
2. Indexes: a random ``file`` cell of a library's ``index.csv`` (``..``, absolute paths, empty
   parts) gives ``library info`` / ``library interpolate`` exit 0 or one line with exit 2; a cell
   that leaves the folder is always refused, and no gait file outside the folder is ever read.
3. Caches: random byte damage of a compiled library (``.so``) or its sidecar never crashes a
   load (run in a subprocess): it exits 0 with the right values and at most one warning line.
"""

import csv
import json
import os
import shutil
import subprocess

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadhzd.io import gaitfile
from quadhzd.io.export import export_gait
from quadhzd.library import INDEX_NAME
from quadhzd.model.robot import load_robot
from quadhzd.opt import compiled
from test_cache_integrity import _libraries
from test_cache_integrity import _run as _run_cache
from test_export_names import GCC, HAS_GCC, _check_header, _hostile_gait
from test_library_index import _library
from test_properties import PROFILE

from clicontract import WALK, assert_one_line_error, run, snapshot

ROBOT = load_robot("vision60")

# ----------------------------------------------------------------------------------- names
PIECES = ["*/", "/*", "??/", "??=", "??'", "\n", "\r", "\t", "\0", "\x1b", "\\", '"', "'", "%s", "#",
          "\ud800", "\udfff", "\u00e4", "\u6b65", "\U0001f600", "\x7f", "\u2028"]
names = st.lists(st.one_of(st.sampled_from(PIECES), st.characters(codec=None, exclude_categories=()),
                           st.text(max_size=3)),
                 min_size=1, max_size=10).map("".join).filter(lambda s: 0 < len(s) <= 40)


@settings(PROFILE, max_examples=25)
@given(name=names)
def test_random_names_give_a_header_gcc_compiles_and_exports_that_read_back(tmp_path_factory, name):
    folder = tmp_path_factory.mktemp("names")
    source = _hostile_gait(folder, name)  # the name as gait, robot and (with 0, 1) domain names
    header = export_gait(source, folder / "out.h", fmt="c-header", robot=ROBOT)[0]
    _check_header(header, name, source)
    if HAS_GCC:
        res = subprocess.run([*GCC, "-Wno-unused-const-variable", "-c", "-x", "c", "out.h", "-o", "out.o"],
                             capture_output=True, text=True, cwd=folder, timeout=60)
        assert res.returncode == 0, res.stderr
    out_json = export_gait(source, folder / "out.json", fmt="json", robot=ROBOT)[0]
    doc = json.loads(out_json.read_bytes().decode("ascii"))
    assert (doc["source"]["gait"], doc["source"]["robot"]) == (name, name)
    assert [d["name"] for d in doc["domains"]] == [name + "0", name + "1"]
    out_csv = export_gait(source, folder / "out.csv", fmt="csv", robot=ROBOT)[0]
    with open(out_csv, encoding="utf-8", newline="") as fh:
        rows = list(csv.DictReader(fh))
    as_text = lambda s: s.encode("utf-8", "backslashreplace").decode("utf-8")  # noqa: E731
    scalars = {r["field"]: r["value"] for r in rows if r["domain"] == ""}
    assert (scalars["gait"], scalars["robot"]) == (as_text(name), as_text(name))
    assert [r["value"] for r in rows if r["field"] == "domain_name"] == [as_text(name + "0"), as_text(name + "1")]


# --------------------------------------------------------------------------------- indexes
PARTS = ["..", ".", "", "a.npz", "b.npz", "sub", "outside.npz", "lib", "x y", "\n", "~", "..."]


@st.composite
def file_cells(draw):
    """Path text for a ``file`` cell: relative parts (``..`` too), or absolute."""
    parts = draw(st.lists(st.sampled_from(PARTS), min_size=1, max_size=5))
    lead = draw(st.sampled_from(["", "", "/", "ABS/", "./"]))
    return lead + "/".join(parts)


LIB_COMMANDS = {
    "info": lambda: ["library", "info", "lib"],
    "interpolate": lambda: ["library", "interpolate", "lib", "--gait", "walk", "--speed", "0.25", "--no-direct",
                            "-o", "out.npz"],
}


@settings(PROFILE, max_examples=40)
@given(cell=file_cells(), command=st.sampled_from(sorted(LIB_COMMANDS)))
def test_random_index_file_cells_are_read_inside_the_folder_or_refused(tmp_path_factory, monkeypatch, cell,
                                                                       command):
    work = tmp_path_factory.mktemp("index")
    lib = _library(work / "lib")
    (lib / "sub").mkdir()
    shutil.copy(WALK, lib / "sub" / "b.npz")
    shutil.copy(WALK, work / "outside.npz")
    shutil.copy(WALK, work / "b.npz")
    cell = cell.replace("ABS/", str(work) + "/", 1)
    index = lib / INDEX_NAME
    with open(index, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        fields, rows = reader.fieldnames, list(reader)
    rows[1]["file"] = cell
    with open(index, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fields)
        writer.writeheader()
        writer.writerows(rows)
    before = snapshot(work)
    read, real_load = [], gaitfile.Gait.load.__func__

    def load(cls, path, *args, **kwargs):
        read.append(os.path.realpath(path))
        return real_load(cls, path, *args, **kwargs)

    with monkeypatch.context() as m:
        m.setattr(gaitfile.Gait, "load", classmethod(load))
        code, out, err = run(LIB_COMMANDS[command](), work)
    inside = os.path.realpath(lib) + os.sep
    assert all(p.startswith(inside) for p in read), (cell, read)
    resolved = os.path.normpath(os.path.join(lib, cell))
    assert code in (0, 2), (cell, code, err)
    if cell == "" or os.path.isabs(cell) or not resolved.startswith(inside):
        # a row that leaves the folder, or an empty ok row: the index's line and cell are named
        assert_one_line_error(code, err, INDEX_NAME, f"file {cell!r}")
    elif code == 2:  # inside, but not a gait file (a folder, a missing file): one line too
        assert_one_line_error(code, err)
    else:
        assert "Traceback" not in err
    after = snapshot(work)
    after.pop(str(work / "out.npz"), None)  # interpolate's output, when it worked
    assert after == before, cell


# ---------------------------------------------------------------------------------- caches
@pytest.fixture(scope="module")
def built_cache(tmp_path_factory):
    if compiled.find_compiler() is None:
        pytest.skip("no C compiler on this machine")
    cache = tmp_path_factory.mktemp("cache-built")
    proc = _run_cache("build", cache)
    assert proc.returncode == 0 and "built 2" in proc.stdout, proc.stdout + proc.stderr
    return cache


@st.composite
def cache_damage(draw):
    """(which file: library k or its sidecar, edits): flips, overwrites, cuts or appended bytes."""
    target = draw(st.tuples(st.sampled_from([0, 1]), st.sampled_from(["so", "sidecar"])))
    edits = draw(st.lists(st.tuples(st.sampled_from(["set", "cut", "append"]), st.floats(0, 1, exclude_max=True),
                                    st.integers(0, 255)), min_size=1, max_size=3))
    return target, edits


@settings(PROFILE, max_examples=8)
@given(damage=cache_damage())
def test_random_damage_of_the_compiled_cache_never_crashes_a_load(built_cache, tmp_path_factory, damage):
    (k, kind), edits = damage
    cache = tmp_path_factory.mktemp("cache") / "c"
    shutil.copytree(built_cache, cache)
    lib = _libraries(cache)[k]
    path = lib if kind == "so" else compiled.sidecar_path(lib)
    data = bytearray(path.read_bytes())
    for how, u, byte in edits:
        pos = int(u * len(data)) if data else 0
        if how == "set" and data:
            data[pos] = byte
        elif how == "cut":
            del data[pos:]
        elif how == "append":
            data += bytes([byte]) * 64
    path.write_bytes(bytes(data))
    proc = _run_cache("load", cache)
    assert proc.returncode == 0, (damage, proc.returncode, proc.stderr)  # a SIGBUS would be -7
    assert "Traceback" not in proc.stderr and "values ok" in proc.stdout, (damage, proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) <= 1, proc.stderr
    assert all(line.startswith("quadhzd: warning: the compiled library ") for line in lines), lines

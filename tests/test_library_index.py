"""Library folders are closed (issue 30): an ``index.csv`` row may only name a file inside its
folder, and ``library interpolate -o`` never writes over a file it reads.

The libraries here are made by hand (two copies of the shipped walk as entries at 0.2 and
0.3 m/s, no solve): every library command on an index row that escapes the folder exits 2 with
one line naming the index, the row and the cell, and leaves every file as it was.
"""

import os
import shutil

import pytest

from quadhzd.errors import LibraryIndexError
from quadhzd.io.gaitfile import Gait
from quadhzd.library import INDEX_NAME, Library
from quadhzd.library.index import Index

from clicontract import WALK, assert_one_line_error, run, snapshot


def _library(folder, files=("a.npz", "b.npz"), speeds=(0.2, 0.3), copy=True):
    """A library of the walk at ``speeds``, its rows naming ``files`` (copied there when
    ``copy`` and the name is a plain file name)."""
    folder.mkdir(parents=True, exist_ok=True)
    gait = Gait.load(WALK)
    idx = Index(folder)
    for name, speed in zip(files, speeds):
        if copy and name and os.sep not in name and name not in (".", ".."):
            shutil.copy(WALK, folder / name)
        idx.put({"robot": gait.robot, "urdf_sha256": gait.urdf_sha256, "gait": gait.gait,
                 "speed": speed, "status": "ok", "file": name or None,
                 "options_digest": "d" * 16})
    idx.save()
    return folder


def _escaping(tmp_path, case):
    """(library folder, the bad file cell, -o target) of a library whose 0.3 m/s row escapes."""
    lib = tmp_path / "work" / "lib"
    outside = tmp_path / "work" / "outside.npz"
    target = tmp_path / "F.npz"
    lib.mkdir(parents=True)
    for p in (outside, target):
        shutil.copy(WALK, p)
    cell = {"up": "../outside.npz", "up_to_output": "../../F.npz", "absolute": str(outside),
            "inner_up": "sub/../../outside.npz", "symlink": "link.npz", "symlinked_folder": "out/outside.npz",
            "the_folder": ".", "symlink_loop": "loop.npz", "empty": ""}[case]
    if case == "symlink":
        (lib / "link.npz").symlink_to(outside)
    if case == "symlink_loop":
        (lib / "loop.npz").symlink_to("loop.npz")
    if case == "symlinked_folder":
        (lib / "out").symlink_to(outside.parent)
    _library(lib, files=("a.npz", cell), copy=False)
    shutil.copy(WALK, lib / "a.npz")
    return lib, cell, target


CASES = ["up", "up_to_output", "absolute", "inner_up", "symlink", "symlinked_folder", "the_folder", "symlink_loop",
         "empty"]
COMMANDS = {
    "interpolate": lambda lib, target: ["library", "interpolate", lib, "--gait", "walk", "--speed", "0.25",
                                        "--no-direct", "-o", target],
    "info": lambda lib, target: ["library", "info", lib],
    "plot": lambda lib, target: ["library", "plot", lib, "-o", target.with_suffix(".png")],
    "build": lambda lib, target: ["library", "build", "--gaits", "walk", "--speeds", "0.2,0.3", "--nodes", "3",
                                  "-o", lib, "-q"],
}


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("case", CASES)
def test_an_index_row_outside_the_folder_is_refused(tmp_path, case, command):
    lib, cell, target = _escaping(tmp_path, case)
    before = snapshot(tmp_path)
    code, out, err = run(COMMANDS[command](lib, target), tmp_path)
    line = assert_one_line_error(code, err, str(lib / INDEX_NAME), "line 3", "(walk at 0.3 m/s)",
                                 f"file {cell!r}", f"expected a file inside {lib}")
    assert line.startswith("quadhzd: error: ")
    assert snapshot(tmp_path) == before  # every input unchanged, nothing written, no temporary file
    with pytest.raises(LibraryIndexError, match="expected a file inside"):
        Library(lib)


def test_rows_inside_the_folder_are_read(tmp_path):
    """A subfolder, a symlink within the folder and a failed row without a file are fine."""
    lib = tmp_path / "lib"
    (lib / "sub").mkdir(parents=True)
    shutil.copy(WALK, lib / "sub" / "a.npz")
    shutil.copy(WALK, lib / "real.npz")
    (lib / "b.npz").symlink_to("real.npz")
    _library(lib, files=("sub/a.npz", "b.npz"), copy=False)
    idx = Index.load(lib)
    idx.put({**idx.sorted_rows()[0], "speed": 0.4, "status": "failed", "file": None})
    idx.save()
    rows = Library(lib).entries("walk", status=None)
    assert [r["file"] for r in rows] == ["sub/a.npz", "b.npz", None]
    out = tmp_path / "out.npz"
    code, _, err = run(["library", "interpolate", lib, "--gait", "walk", "--speed", "0.25", "--no-direct",
                        "-o", out], tmp_path)
    assert code == 0, err
    assert Gait.load(out).meta["interpolated"]["sources"] == ["sub/a.npz", "b.npz"]


@pytest.mark.parametrize("target", ["index", "entry", "entry_in_subfolder", "symlink_to_entry", "hard_link_to_entry"])
def test_interpolate_never_writes_over_what_it_reads(tmp_path, target):
    lib = tmp_path / "lib"
    (lib / "sub").mkdir(parents=True)
    shutil.copy(WALK, lib / "sub" / "b.npz")
    _library(lib, files=("a.npz", "sub/b.npz"))
    out = {"index": lib / INDEX_NAME, "entry": lib / "a.npz", "entry_in_subfolder": lib / "sub" / "b.npz",
           "symlink_to_entry": tmp_path / "link.npz", "hard_link_to_entry": tmp_path / "hard.npz"}[target]
    if target == "symlink_to_entry":
        out.symlink_to(lib / "sub" / "b.npz")
    if target == "hard_link_to_entry":
        os.link(lib / "sub" / "b.npz", out)
    before = snapshot(tmp_path)
    code, _, err = run(["library", "interpolate", lib, "--gait", "walk", "--speed", "0.25", "--no-direct",
                        "-o", out], tmp_path)
    assert_one_line_error(code, err, "-o/--output", "input file")
    assert snapshot(tmp_path) == before

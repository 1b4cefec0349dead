"""``quadhzd export`` with hostile names (issue 30): whatever the gait, robot, domain and file
names hold, the C header is valid C99 (trigraphs on), nothing of a name escapes its string
literal, the literals decode back to the names, and the JSON and CSV carry them safely.

A name with a NUL, a lone surrogate or a ``/`` cannot be a file name: those cases name the
files with the name's ``/`` replaced and skip the file name when it still cannot be one.
"""

import csv
import dataclasses
import json
import os
import re
import shutil
import subprocess
import sys

import pytest

from quadhzd.hybrid import GaitCycle
from quadhzd.io.export import export_gait
from quadhzd.io.gaitfile import Gait
from quadhzd.model.robot import load_robot

from clicontract import WALK, assert_one_line_error, run, snapshot

HOSTILE = {
    "injection": "w*/ #error injected /*",
    "newline": "a\n#error injected\nb",
    "carriage_return": "a\rb",
    "trigraph_backslash": "D3??/",
    "trigraph_hash": "x??=define y",
    "comment_end": "*/",
    "quotes": "say \"hi\" 'x'",
    "backslash_at_end": "end\\",
    "nul": "x\0y",
    "non_ascii": "Gangart \u00e4 \u6b65\u6001",
    "lone_surrogate": "\ud800",
    "non_utf8_bytes": os.fsdecode(b"bad\xff\xfe"),
    "octal_lookalike": "\x01" + "23",
}
HAS_GCC = shutil.which("gcc") is not None
GCC = ["gcc", "-std=c99", "-trigraphs", "-Wall", "-Wextra", "-Werror"]


def _file_name(name, suffix):
    """A file name made of ``name`` (its ``/`` replaced), or None if it cannot be one."""
    stem = name.replace("/", "|")
    try:
        os.fsencode(stem)
    except UnicodeEncodeError:
        return None
    return None if "\0" in stem or stem in ("", ".", "..") else stem + suffix


def _decode(data):
    """The name of the bytes of a literal: UTF-8, lone surrogates as ``surrogatepass``, the
    bytes of a non-UTF-8 file name as ``surrogateescape``."""
    try:
        return data.decode("utf-8", "surrogatepass")
    except UnicodeDecodeError:
        return data.decode("utf-8", "surrogateescape")


_ESCAPES = {"n": 10, "t": 9, "r": 13, "a": 7, "b": 8, "f": 12, "v": 11, "\\": 92, '"': 34,
            "'": 39, "?": 63}


def _lex(text):
    """(code outside literals and comments, [literal bytes], [comment text]) of C source; a C99
    lexer for what a header holds (no character constants)."""
    code, literals, comments = [], [], []
    i = 0
    while i < len(text):
        if text.startswith("/*", i):
            end = text.index("*/", i + 2)
            comments.append(text[i + 2:end])
            code.append(" ")
            i = end + 2
        elif text[i] == '"':
            i += 1
            data = bytearray()
            while text[i] != '"':
                assert text[i] != "\n", "a line break inside a string literal"
                if text[i] == "\\":
                    m = re.match(r"[0-7]{1,3}", text[i + 1:])
                    if m:
                        data.append(int(m.group(), 8))
                        i += 1 + len(m.group())
                        continue
                    assert text[i + 1] in _ESCAPES, text[i:i + 2]
                    data.append(_ESCAPES[text[i + 1]])
                    i += 2
                else:
                    data += text[i].encode("ascii")
                    i += 1
            literals.append(bytes(data))
            code.append('""')
            i += 1
        else:
            code.append(text[i])
            i += 1
    return "".join(code), literals, comments


def _string_constants(text):
    """{name: bytes} of the header's ``static const char NAME[] = "..."`` and
    {name: [bytes]} of its ``static const char *const NAME[N] = {...}``."""
    scalars, arrays = {}, {}
    for line in text.splitlines():
        m = re.match(r"static const char (\w+)\[\] = (.*);$", line)
        if m:
            _, (value,), _ = _lex(m.group(2))
            scalars[m.group(1)] = value
        m = re.match(r"static const char \*const (\w+)\[\d+\] = \{(.*)\};$", line)
        if m:
            arrays[m.group(1)] = _lex(m.group(2))[1]
    return scalars, arrays


PRINT_C = r"""#include <stdio.h>
#include <string.h>
#include "%s"

static void hex(const char *s, size_t n)
{
    size_t i;
    for (i = 0; i < n; i++)
        printf("%%02x", (unsigned char)s[i]);
    printf("\n");
}

int main(void)
{
    int v;
    hex(qhzd_gait_name, sizeof qhzd_gait_name - 1);
    hex(qhzd_robot_name, sizeof qhzd_robot_name - 1);
    hex(qhzd_source_file, sizeof qhzd_source_file - 1);
    for (v = 0; v < QHZD_N_DOMAINS; v++)
        hex(qhzd_domain_names[v], strlen(qhzd_domain_names[v]));
    return 0;
}
"""


def _renamed_domains(gait, name):
    """``gait`` whose cycle's domains are named ``name`` + their index."""
    cyc = gait.cycle
    names = {d.name: f"{name}{v}" for v, d in enumerate(cyc.domains)}
    cycle = GaitCycle(cyc.name, tuple(dataclasses.replace(d, name=names[d.name]) for d in cyc.domains),
                      tuple(dataclasses.replace(e, source=names[e.source], target=names[e.target])
                            for e in cyc.edges), cyc.allow_flight)
    return dataclasses.replace(gait, cycle=cycle)


def _hostile_gait(folder, name):
    """The shipped walk with ``name`` as its gait and robot name and in its domain names,
    saved under a file name made of ``name`` (or ``gait.npz``)."""
    gait = _renamed_domains(dataclasses.replace(Gait.load(WALK), gait=name, robot=name), name)
    path = gait.save(folder / (_file_name(name, ".npz") or "gait.npz"))
    back = Gait.load(path)  # the names survive the gait file
    assert (back.gait, back.robot) == (name, name)
    assert [d.name for d in back.cycle.domains] == [name + "0", name + "1"]
    return path


def _check_header(header, name, source):
    """The header holds ``name`` only inside its literals, and they decode back to it."""
    text = header.read_bytes().decode("ascii")  # pure ASCII, whatever the names
    assert "??" not in text  # no trigraph anywhere
    code, _, comments = _lex(text)
    directives = [line.strip() for line in code.splitlines() if line.strip().startswith("#")]
    assert all(re.fullmatch(r"#(ifndef|define) QHZD_\w+( .*)?|#endif", d) for d in directives), directives
    assert "injected" not in code and "#" not in "".join(comments)
    assert all("*/" not in c and "\n" not in c for c in comments)
    scalars, arrays = _string_constants(text)
    assert _decode(scalars["qhzd_gait_name"]) == name
    assert _decode(scalars["qhzd_robot_name"]) == name
    assert _decode(scalars["qhzd_source_file"]) == source.name
    assert [_decode(b) for b in arrays["qhzd_domain_names"]] == [name + "0", name + "1"]
    assert len(arrays["qhzd_joint_names"]) == 12


def _compile_and_print(header):
    """The hex lines the C program of :data:`PRINT_C` prints (gcc -c, then linked and run)."""
    folder = header.parent
    shutil.copy(header, folder / "included.h")  # its own name may not be an #include's
    (folder / "print.c").write_text(PRINT_C % "included.h")
    res = subprocess.run([*GCC, "-c", "print.c", "-o", "print.o"], capture_output=True, text=True,
                         cwd=folder, timeout=60)
    assert res.returncode == 0, res.stderr
    res = subprocess.run(["gcc", "print.o", "-o", "print"], capture_output=True, text=True,
                         cwd=folder, timeout=60)
    assert res.returncode == 0, res.stderr
    res = subprocess.run([str(folder / "print")], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    return [bytes.fromhex(line) for line in res.stdout.splitlines()]


@pytest.mark.parametrize("name", HOSTILE.values(), ids=HOSTILE.keys())
def test_hostile_names_in_the_c_header(tmp_path, name):
    source = _hostile_gait(tmp_path, name)
    header = tmp_path / (_file_name(name, ".h") or "out.h")
    export_gait(source, header, fmt="c-header", robot=load_robot("vision60"))
    _check_header(header, name, source)
    if not HAS_GCC:
        pytest.skip("no gcc")
    # the header on its own, then included in a program that prints the names' bytes
    res = subprocess.run([*GCC, "-Wno-unused-const-variable", "-c", "-x", "c", header.name,
                          "-o", "alone.o"], capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert res.returncode == 0, res.stderr
    gait, robot, file, *domains = _compile_and_print(header)
    assert (_decode(gait), _decode(robot), _decode(file)) == (name, name, source.name)
    cut = lambda s: s.split("\0")[0]  # noqa: E731 (strlen stops at a NUL; sizeof does not)
    assert [_decode(d) for d in domains] == [cut(name + "0"), cut(name + "1")]


@pytest.mark.parametrize("name", HOSTILE.values(), ids=HOSTILE.keys())
def test_hostile_names_in_json_and_csv(tmp_path, name):
    source = _hostile_gait(tmp_path, name)
    robot = load_robot("vision60")
    out_json, _ = export_gait(source, tmp_path / "out.json", fmt="json", robot=robot)
    text = out_json.read_bytes().decode("ascii")  # \uXXXX escapes only
    doc = json.loads(text)
    assert (doc["source"]["gait"], doc["source"]["robot"], doc["source"]["file"]) == (name, name, source.name)
    assert [d["name"] for d in doc["domains"]] == [name + "0", name + "1"]
    out_csv, _ = export_gait(source, tmp_path / "out.csv", fmt="csv", robot=robot)
    with open(out_csv, encoding="utf-8", newline="") as fh:  # valid UTF-8
        rows = list(csv.DictReader(fh))
    as_text = lambda s: s.encode("utf-8", "backslashreplace").decode("utf-8")  # noqa: E731
    scalars = {r["field"]: r["value"] for r in rows if r["domain"] == ""}
    assert (scalars["gait"], scalars["robot"], scalars["source_file"]) == (
        as_text(name), as_text(name), as_text(source.name))
    assert [r["value"] for r in rows if r["field"] == "domain_name"] == [as_text(name + "0"),
                                                                        as_text(name + "1")]


def _quadhzd(*args, cwd):
    return subprocess.run([sys.executable, "-m", "quadhzd.cli", *args], capture_output=True,
                          cwd=cwd, timeout=300)


def test_export_command_on_hostile_names(tmp_path):
    """``quadhzd export`` in a subprocess: a gait of hostile gait and domain names, in a file
    of a hostile (and non-UTF-8) name, written under another; then a hostile robot name: exit
    2, one line, nothing written."""
    name = HOSTILE["injection"] + HOSTILE["newline"] + HOSTILE["trigraph_backslash"]
    gait = _renamed_domains(dataclasses.replace(Gait.load(WALK), gait=name), f"{name}??=\0\ud800")
    source = gait.save(tmp_path / (os.fsdecode(b"in\xff\n*.npz")))
    out = os.fsdecode(b"out\xfe \n??=.h")
    res = _quadhzd("export", os.fsencode(source.name), "--format", "c-header", "-o", os.fsencode(out),
                   cwd=tmp_path)
    assert res.returncode == 0 and res.stderr == b"", res.stderr
    header = tmp_path / out
    text = header.read_text(encoding="ascii")
    assert "#ifndef QHZD_OUT_______H\n" in text
    code, _, _ = _lex(text)
    assert "injected" not in code and "??" not in text
    scalars, arrays = _string_constants(text)
    assert _decode(scalars["qhzd_gait_name"]) == name
    assert _decode(scalars["qhzd_source_file"]) == source.name
    assert [_decode(b) for b in arrays["qhzd_domain_names"]] == [d.name for d in gait.cycle.domains]
    if HAS_GCC:
        assert len(_compile_and_print(header)) == 5

    gait = dataclasses.replace(gait, robot=HOSTILE["newline"])
    bad = gait.save(tmp_path / "bad_robot.npz")
    before = snapshot(tmp_path)
    code, _, err = run(["export", bad, "--format", "c-header", "-o", "bad.h"], tmp_path)
    assert_one_line_error(code, err, "bad_robot.npz", "not a built-in robot")
    assert snapshot(tmp_path) == before

"""Property-based tests of the CLI's contract (docs/cli.md: Exit codes and guarantees), with hypothesis.

1. Random corruptions of a shipped gait file, fed to every command: a corruption that always
   breaks the format is refused by each command with exit 2, one stderr line naming the file,
   no traceback, the input unchanged and nothing written; a random byte-level damage (which may
   leave a valid file) gives exit 0 or 2 under the cheap commands, with the same guarantees.
2. Random values of every numeric flag of every command: each is either refused with exit 2 and
   one line naming the flag, or the command reaches its work (stubbed) with nothing written yet;
   it reaches it exactly when the value is inside the documented range (the table below, an
   independent statement of the bounds).

The profile is fixed (derandomize=True): the same examples on every run and machine.
"""

import math
import shutil
import zipfile

import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from clicontract import WALK, WALK_STABLE, assert_one_line_error, raw, run, snapshot, stub_work, write_raw

PROFILE = settings(derandomize=True, deadline=None, database=None, print_blob=True,
                   suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

# commands that take a gait file, with cheap settings and the output flags that keep them apart
COMMANDS = {
    "info": ["info", "G"],
    "plot": ["plot", "G"],
    "animate": ["animate", "G", "-o", "a.gif", "--half-cycles", "1"],
    "simulate": ["simulate", "G", "--steps", "1"],
    "playback": ["playback", "G", "--seconds", "0.05"],
    "robustness": ["robustness", "G", "--seconds", "0.05", "--controller", "pd", "--scenarios", "nominal"],
    "analyze": ["analyze", "G"],
    "stabilize": ["stabilize", "G", "--no-region"],
    "export": ["export", "G"],
    "cycle": ["cycle", "show", "G"],
}
CHEAP = ("info", "export", "cycle")  # their work on a valid file takes milliseconds

NUMERIC = ("t", "q", "dq", "ddq", "u", "lam", "alpha")
STABLE_NUMERIC = ("H0", "x_star", "orbit_q", "orbit_t", "xi")


def _argv(command, path):
    return [str(path) if a == "G" else a for a in COMMANDS[command]]


@st.composite
def always_invalid(draw):
    """(description, fields -> fields or raw-bytes writer): corruptions no valid file survives."""
    kind = draw(st.sampled_from(["nonfinite", "stable_nonfinite", "epsilon", "shape", "dtype", "missing",
                                 "meta", "bomb", "truncate", "version"]))
    if kind in ("nonfinite", "stable_nonfinite"):
        field = draw(st.sampled_from(NUMERIC if kind == "nonfinite" else STABLE_NUMERIC))
        value = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
        u = draw(st.floats(0, 1, exclude_max=True))

        def mutate(f):
            arr = f[field].astype(float).copy()
            arr.flat[int(u * arr.size)] = value
            return dict(f, **{field: arr})
        return f"{field} {value}", kind == "stable_nonfinite", mutate
    if kind == "epsilon":
        value = draw(st.sampled_from([0.0, -1.0, -1e300, np.nan, np.inf, -np.inf]))
        return f"epsilon {value}", False, lambda f: dict(f, epsilon=np.array(value))
    if kind == "shape":
        field = draw(st.sampled_from(("q", "dq", "ddq", "u", "lam", "domain", "alpha")))
        # (alpha without its last column is a valid gait of a lower Bezier degree)
        how = draw(st.sampled_from(["row", "flat", "scalar"] + ([] if field == "alpha" else ["col"])))

        def reshape(f):
            a = f[field]
            new = {"row": a[:-1], "col": a[..., :-1] if a.ndim > 1 else a[:-1], "flat": a.ravel()[:-1],
                   "scalar": np.array(1.0)}[how]
            return dict(f, **{field: new})
        return f"{field} {how}", False, reshape
    if kind == "dtype":
        field = draw(st.sampled_from(NUMERIC + ("epsilon", "format_version")))
        return f"{field} str", False, lambda f: dict(f, **{field: np.array("1.0")})
    if kind == "missing":
        field = draw(st.sampled_from(("t", "q", "dq", "ddq", "u", "domain", "lam", "alpha", "epsilon",
                                      "meta_json", "robot", "gait", "format_version")))
        return f"no {field}", False, lambda f: {k: v for k, v in f.items() if k != field}
    if kind == "meta":
        text = draw(st.sampled_from(["[]", "[1, 2]", "3", "null", '"x"', "{", "{}", '{"q_names": NaN}',
                                     "[" * 50000]))
        return f"meta_json {text[:10]}", False, lambda f: dict(f, meta_json=np.array(text))
    if kind == "bomb":
        field = draw(st.sampled_from(("q", "t", "alpha", "junk")))
        rows = draw(st.integers(10**8, 10**15))
        return f"bomb {field} {rows}", False, ("bomb", field, rows)
    if kind == "truncate":
        u = draw(st.floats(0.0, 0.98))
        return f"truncate {u:.3f}", False, ("truncate", u)
    version = draw(st.sampled_from([0, 4, 99, -1]))  # none this reader knows (1-3)
    return f"format_version {version}", False, lambda f: dict(f, format_version=np.array(version))


def _write(path, stable, mutate):
    src = WALK_STABLE if stable else WALK
    if isinstance(mutate, tuple) and mutate[0] == "bomb":
        from clicontract import fake_npy_member

        _, field, rows = mutate
        fields = {k: v for k, v in raw(src).items() if k != field}
        return fake_npy_member(write_raw(path, fields), field, (rows, 18))
    if isinstance(mutate, tuple) and mutate[0] == "truncate":
        data = src.read_bytes()
        path.write_bytes(data[:int(mutate[1] * len(data))])
        return path
    return write_raw(path, mutate(raw(src)))


@settings(PROFILE, max_examples=250)
@given(case=always_invalid(), command=st.sampled_from(sorted(COMMANDS)))
def test_a_broken_gait_file_is_refused_by_every_command(tmp_path_factory, monkeypatch, case, command):
    what, stable, mutate = case
    work = tmp_path_factory.mktemp("broken")
    path = _write(work / "g.npz", stable, mutate)
    before = snapshot(work)
    with monkeypatch.context() as m:
        stub_work(m, work)
        code, out, err = run(_argv(command, "g.npz"), work)
    assert code != "reached", f"{command} accepted a file with {what}"
    assert_one_line_error(code, err, "g.npz")
    assert snapshot(work) == before, what
    assert path.exists()


@st.composite
def byte_damage(draw):
    """Flip, overwrite or delete a few random bytes of the archive."""
    n = WALK.stat().st_size
    edits = draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, 255), st.booleans()),
                          min_size=1, max_size=4))
    return edits


@settings(PROFILE, max_examples=100)
@given(edits=byte_damage(), command=st.sampled_from(CHEAP))
def test_random_byte_damage_never_crashes_a_cheap_command(tmp_path_factory, edits, command):
    work = tmp_path_factory.mktemp("bytes")
    data = bytearray(WALK.read_bytes())
    for pos, value, delete in sorted(edits, reverse=True):
        if pos >= len(data):  # an earlier edit deleted the last byte
            continue
        if delete:
            del data[pos]
        else:
            data[pos] = value
    (work / "g.npz").write_bytes(bytes(data))
    before = snapshot(work)
    code, out, err = run(_argv(command, "g.npz"), work)
    assert code in (0, 2), (code, err)
    if code == 2:
        assert_one_line_error(code, err, "g.npz")
        assert snapshot(work) == before
    else:
        assert "Traceback" not in err
    assert (work / "g.npz").read_bytes() == bytes(data)


def test_the_bomb_corruption_really_declares_a_huge_array(tmp_path):
    """The generator's bomb is what it claims: the header says 10^8 rows, the file is small."""
    path = _write(tmp_path / "b.npz", False, ("bomb", "q", 10**8))
    with zipfile.ZipFile(path) as zf:
        assert zf.getinfo("q.npy").file_size < 1000
    assert path.stat().st_size < 100_000


# ----------------------------------------------------------------------------- option values
# flag -> (kind, low, low_open, high, extra argv): the documented ranges (docs/cli.md, --help)
FLAGS = {
    "optimize": {"--speed": ("float", 0, False, 10, []), "--nodes": ("int", 2, False, 100, []),
                 "--mu": ("float", 0, True, 10, []), "--clearance": ("float", 0, True, 1, []),
                 "--max-iter": ("int", 0, False, 10**6, []), "--target": ("float", 0, True, 1, ["--stable"]),
                 "--stable-rounds": ("int", 0, False, 2, ["--stable"]),
                 "--max-tilt": ("float", 0, True, math.pi / 2, []),
                 "--min-normal-force": ("float", 0, False, 10, []),
                 "--strike-speed": ("float", 0, False, 10, [])},
    "simulate": {"--steps": ("int", 1, False, 10000, []), "--perturb": ("float", 0, False, 10, []),
                 "--seed": ("int", 0, False, 2**32 - 1, [])},
    "playback": {"--seconds": ("float", 0, True, 3600, []), "--kp": ("float", 0, False, 1e6, []),
                 "--kd": ("float", 0, False, 1e6, []), "--rate": ("float", 0, True, 1e5, [])},
    "robustness": {"--seconds": ("float", 0, True, 3600, []), "--workers": ("int", 1, False, 256, [])},
    "animate": {"--half-cycles": ("int", 1, False, 1000, []), "--fps": ("int", 1, False, 1000, [])},
    "analyze": {"--epsilon": ("float", 0, True, 1e6, [])},
    "stabilize": {"--target": ("float", 0, True, 1, []), "--max-iter": ("int", 0, False, 1000, []),
                  "--epsilon": ("float", 0, True, 1e6, []), "--check-steps": ("int", 1, False, 10000, []),
                  "--region-directions": ("int", 1, False, 10000, [])},
    "library build": {"--nodes": ("int", 2, False, 100, []), "--max-iter": ("int", 0, False, 10**6, []),
                      "--start": ("float", 0, False, 10, []), "--workers": ("int", 1, False, 10000, []),
                      "--target": ("float", 0, True, 1, ["--stabilize"])},
}
BASE = {"optimize": ["optimize", "--gait", "walk", "-q"], "simulate": ["simulate", "G"],
        "playback": ["playback", "G"], "robustness": ["robustness", "G"], "animate": ["animate", "G", "-o", "a.gif"],
        "analyze": ["analyze", "G"], "stabilize": ["stabilize", "G"],
        "library build": ["library", "build", "--speeds", "0.2"]}
PAIRS = [(c, f) for c, flags in FLAGS.items() for f in flags]


def _valid(kind, low, low_open, high, text):
    """Whether ``text`` is inside the documented range (parsed as argparse's int/float would)."""
    try:
        v = int(text) if kind == "int" else float(text)
    except ValueError:
        return False
    return math.isfinite(v) and (v > low if low_open else v >= low) and v <= high


values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-20, 20).map(repr),
    st.integers(-10**15, 10**15).map(str),
    st.integers(-5, 300).map(str),
    st.sampled_from(["", "abc", "1e309", "-0", "0x10", "nan", "NaN", "-inf", " 3", "1_000", "2.0", "1e-320",
                     "0.0", "1", "4294967296", "1e6", "1000001", "3600.0000001"]),
)


@settings(PROFILE, max_examples=500)
@given(pair=st.sampled_from(PAIRS), text=values)
def test_every_numeric_flag_is_refused_outside_its_range_and_accepted_inside(tmp_path_factory, monkeypatch,
                                                                            pair, text):
    command, flag = pair
    kind, low, low_open, high, extra = FLAGS[command][flag]
    work = tmp_path_factory.mktemp("flags")
    shutil.copy(WALK, work / "g.npz")
    argv = [("g.npz" if a == "G" else a) for a in BASE[command]] + extra + [f"{flag}={text}"]
    before = snapshot(work)
    with monkeypatch.context() as m:
        stub_work(m, work)  # the stub asserts that nothing was written before the work
        code, out, err = run(argv, work)
    event("in range" if _valid(kind, low, low_open, high, text) else "out of range")
    if _valid(kind, low, low_open, high, text):
        assert code == "reached", (argv, err)
    else:
        assert code != "reached", f"{argv}: accepted"
        assert_one_line_error(code, err, flag)
    assert snapshot(work) == before

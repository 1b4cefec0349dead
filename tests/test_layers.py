"""The import layers of the package, one folder each, bottom first:

    errors, _version, model  <-  hybrid <- sim <- io  <-  opt  <-  stability
        <-  viz, playback, library  <-  api <- quadhzd (the front door)  <-  cli

A module may import from its own package, from a package of a lower layer, or from a package
that comes earlier in its own layer (``io`` reads and writes the gait, which holds a cycle of
``hybrid`` and a controller run by ``sim``); the graph between packages, from the imports at
module level and inside functions alike, has no cycle.  Only ``model/`` touches Pinocchio; the
robot-free cores (``stability/core``, the section's reduction, the transcription, the Bezier
basis) import nothing from quadhzd; nothing below ``cli/`` imports it; ``viz/``, ``playback/``
and ``library/`` are leaves (only the public API, the front door, the CLI and the leaf's own
modules import them), and only the front door and the CLI import the public API (``api/``).

An import inside a function defers a heavy import (a third-party package the importing module
does not load yet: CasADi, Pinocchio, matplotlib, MuJoCo, cvxpy, dask, ...) or breaks a genuine
cycle (the imported module imports the importing one), and says which on its line or the line
above; in ``cli/``, the public API counts as heavy (:data:`STARTUP`: only the commands that call
it load it, and ``quadhzd --help`` stays fast).  ``from quadhzd import name`` of a lazy name of
the front door imports the module that defines it.
"""

import ast
import io
import shutil
import sys
import tokenize
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "quadhzd"
ROOT = "__init__"  # the top-level package (src/quadhzd/__init__.py): the front door

LAYERS = (  # bottom first, and inside a layer bottom first
    ("errors", "_version", "model"),  # Pinocchio + CasADi: the robot
    ("hybrid", "sim", "io"),  # the gait: domains and maps, the closed loop, its file
    ("opt",),  # the collocation NLP
    ("stability",),  # Poincare, BMI
    ("viz", "playback", "library"),  # the leaves: pictures, MuJoCo, gait libraries
    ("api", ROOT),  # the public API and the front door that re-exports it
    ("cli",),
)
RANK = {pkg: (layer, pos) for layer, pkgs in enumerate(LAYERS) for pos, pkg in enumerate(pkgs)}
FOLDERS = {p for pkgs in LAYERS for p in pkgs} - {"errors", "_version", ROOT}
TOP_LEVEL = {"errors", "_version"}  # the only modules outside a layer folder (besides __init__)
# upward imports still there, (importing module, imported module) -> why
KNOWN = {
    ("playback", ROOT): "quadhzd.playback is both the MuJoCo package and, called, the public function "
                        "quadhzd.api.playback (one name for both, issue 28 item 1); the class that makes "
                        "the package callable is the front door's and the package sets it on itself",
}
# cycles between packages still there, frozenset of packages -> why
KNOWN_CYCLES = {
    frozenset({"playback", "api", ROOT}): KNOWN[("playback", ROOT)],
}
PINOCCHIO = "model"
ROBOT_FREE = {"stability.core", "model.section", "model.bezier", "errors", "_version", "io.files",
              "opt.transcription", "opt.compiled"}
LEAVES = {"viz": {"api", ROOT, "cli"}, "playback": {"api", ROOT, "cli"}, "library": {"api", ROOT, "cli"},
          "api": {ROOT, "cli"}, "cli": set()}
# quadhzd modules that cli/ imports only inside the commands that call them, each with its
# measured cost (python -X importtime, once the parser is built): there, as heavy as a third-party
# package
STARTUP = {"api": "the public API (its option and result dataclasses): 50 ms more on `quadhzd --help` "
                  "and on the commands that do not call it (robots, export, info, library, animate)"}


# ------------------------------------------------------------------------------ the graph
def _modules(src=SRC):
    """(dotted name, syntax tree) of every module under ``src``; a package's ``__init__`` under
    the package's name, the top-level one as :data:`ROOT`."""
    for f in sorted(src.rglob("*.py")):
        parts = f.relative_to(src).with_suffix("").parts
        tree = ast.parse(f.read_text())
        tree.is_package = parts[-1] == "__init__"
        tree.source = f.read_text()
        yield (".".join(parts[:-1] if tree.is_package else parts) or ROOT), tree


def _package(mod):
    return mod.split(".")[0]


def _walk(tree):
    """(import statement, inside a function, under ``if TYPE_CHECKING``) of every import."""
    def visit(node, in_function, typing_only):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                yield child, in_function, typing_only
            yield from visit(child,
                             in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)),
                             typing_only or (isinstance(child, ast.If) and ast.unparse(child.test)
                                             in ("TYPE_CHECKING", "typing.TYPE_CHECKING")))
    yield from visit(tree, False, False)


def _lazy(trees):
    """name -> dotted module of the front door's lazy names (its ``_LAZY`` table): ``from
    quadhzd import load_robot`` loads ``model.robot``, not only the front door."""
    for node in getattr(trees.get(ROOT), "body", ()):
        if isinstance(node, ast.Assign) and [ast.unparse(t) for t in node.targets] == ["_LAZY"]:
            table = eval(compile(ast.Expression(node.value), "_LAZY", "eval"), {})  # literals only
            return {k: v.removeprefix("quadhzd.") for k, v in table.items()}
    return {}


def _targets(mod, tree, node, names, lazy=None):
    """What one import statement imports: quadhzd modules by dotted name (``from pkg import x``
    is the module ``pkg.x`` when there is one, else ``pkg``; the top-level package is
    :data:`ROOT`, a lazy name of it the module that defines the name, :func:`_lazy`) and
    third-party roots as ``("ext", root)``."""
    if isinstance(node, ast.Import):
        return [a.name.removeprefix("quadhzd").lstrip(".") or ROOT
                if a.name == "quadhzd" or a.name.startswith("quadhzd.") else ("ext", a.name.split(".")[0])
                for a in node.names]
    if node.level:
        pkg = [] if mod == ROOT else mod.split(".") if tree.is_package else mod.split(".")[:-1]
        base = ".".join(pkg[:len(pkg) - node.level + 1] + ([node.module] if node.module else []))
    elif node.module == "quadhzd" or node.module.startswith("quadhzd."):
        base = node.module.removeprefix("quadhzd").lstrip(".")
    else:
        return [("ext", node.module.split(".")[0])]
    out = []
    for a in node.names:
        sub = f"{base}.{a.name}" if base else a.name
        out.append(sub if sub in names else (lazy or {}).get(a.name, ROOT) if not base else base)
    return out


def _dynamic(mod, tree, names):
    """The modules the front door imports by name (its lazy re-exports, ``importlib``)."""
    if mod != ROOT:
        return set()
    return {n.value.removeprefix("quadhzd.") for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str)
            and n.value.removeprefix("quadhzd.") in names and n.value.startswith("quadhzd.")}


class Graph:
    """The imports of a source tree: every module's quadhzd imports (at module level and inside
    functions), the third-party roots it imports, and what it loads when imported."""

    def __init__(self, src=SRC):
        self.trees = dict(_modules(src))
        names = set(self.trees)
        lazy = {k: v for k, v in _lazy(self.trees).items() if v in names}
        self.ours, self.other = {}, {}
        self.loads, self.loads_ext = {}, {}  # at import time: quadhzd modules, third-party roots
        self.local = []  # (module, imported module, import statement) inside a function
        std = set(sys.stdlib_module_names) | {"__future__"}
        for mod, tree in self.trees.items():
            ours, other = _dynamic(mod, tree, names), set()
            loads = {ROOT, *(".".join(mod.split(".")[:k]) for k in range(1, mod.count(".") + 1))} - {mod}
            loads_ext = set()
            for node, in_function, typing_only in _walk(tree):
                for t in _targets(mod, tree, node, names, lazy):
                    if isinstance(t, tuple):
                        other.add(t[1])
                        if not in_function and not typing_only and t[1] not in std:
                            loads_ext.add(t[1])
                        continue
                    ours.add(t)
                    if in_function:
                        self.local.append((mod, t, node))
                    elif not typing_only:
                        loads |= {t, ROOT, *(".".join(t.split(".")[:k]) for k in range(1, t.count(".") + 1))}
            self.ours[mod], self.other[mod] = ours, other
            self.loads[mod], self.loads_ext[mod] = loads - {mod}, loads_ext

    def packages(self):
        """package -> the other packages its modules import."""
        graph = {_package(m): set() for m in self.trees}
        for mod, deps in self.ours.items():
            graph[_package(mod)] |= {_package(d) for d in deps} - {_package(mod)}
        return graph

    def closure(self, mod):
        """Every quadhzd module that importing ``mod`` loads (``mod`` and its packages included)."""
        seen, todo = set(), [mod]
        while todo:
            m = todo.pop()
            if m not in seen:
                seen.add(m)
                todo.extend(self.loads.get(m, ()))
        return seen

    def heavy(self, mod):
        """The third-party packages (numpy aside) that importing ``mod`` loads."""
        return set().union(*(self.loads_ext.get(m, set()) for m in self.closure(mod))) - {"numpy"}


def cycles(graph):
    """The strongly connected components of more than one node (Tarjan), as frozensets."""
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(frozenset(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def cycle_problems(graph, known=KNOWN_CYCLES):
    """One line per cycle between packages that is not in ``known`` and per ``known`` cycle
    that is gone."""
    found = set(cycles(graph))
    return ([f"import cycle between packages {sorted(c)}: " + ", ".join(
                f"{a} -> {b}" for a in sorted(c) for b in sorted(graph[a] & c)) for c in found - set(known)]
            + [f"no longer a cycle, drop from KNOWN_CYCLES: {sorted(c)}" for c in set(known) - found])


def upward_imports(graph_of_modules):
    """(module, imported module) pairs going up: to a higher layer, or to a later package of the
    same layer."""
    up = set()
    for mod, deps in graph_of_modules.items():
        for dep in deps:
            a, b = RANK.get(_package(mod)), RANK.get(_package(dep))
            if a is not None and b is not None and _package(dep) != _package(mod) and b > a:
                up.add((mod, dep))
    return up


def _comment_lines(source):
    """Line numbers holding a ``#`` comment that says something (not only noqa / type: ignore)."""
    lines = set()
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            text = tok.string.lstrip("#").strip()
            if text and not text.startswith(("noqa", "type:")):
                lines.add(tok.start[0])
    return lines


def _prefixed(mod, names):
    """The longest entry of ``names`` that is ``mod`` or a package above it (or None)."""
    parts = mod.split(".")
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in names:
            return ".".join(parts[:k])
    return None


@pytest.fixture(scope="module")
def graph():
    return Graph()


# ------------------------------------------------------------------------------ the tests
def test_every_module_lives_in_a_layer_folder(graph):
    stray = [m for m, t in graph.trees.items()
             if "." not in m and not t.is_package and m not in TOP_LEVEL and m != ROOT]
    assert not stray, f"move these modules into a layer folder {sorted(FOLDERS)}: {stray}"


def test_every_package_has_a_layer(graph):
    missing = sorted({_package(m) for m in graph.trees} - set(RANK))
    assert not missing, f"give these packages a place in LAYERS: {missing}"


def test_imports_go_down_the_layers(graph):
    up = {(m, d) for m, d in upward_imports(graph.ours) if RANK[_package(d)][0] > RANK[_package(m)][0]}
    assert up - set(KNOWN) == set(), f"upward imports: {sorted(up - set(KNOWN))}"
    assert set(KNOWN) - up == set(), f"no longer there, drop from KNOWN: {sorted(set(KNOWN) - up)}"


def test_no_upward_imports_inside_a_layer(graph):
    up = {(m, d) for m, d in upward_imports(graph.ours) if RANK[_package(d)][0] == RANK[_package(m)][0]}
    assert not up, f"imports of a later package of the same layer (reorder LAYERS or move the code): {sorted(up)}"


def test_no_import_cycles_between_packages(graph):
    problems = cycle_problems(graph.packages())
    assert not problems, "\n".join(problems)


def _tree(root, files):
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


def test_the_cycle_check_fails_on_an_injected_cycle(tmp_path):
    """Two packages of a synthetic tree: ``a`` imports ``b`` at module level; once ``b`` imports
    ``a`` inside a function, the checker reports the cycle (and only then)."""
    files = {"__init__.py": "", "a/__init__.py": "", "b/__init__.py": "",
             "a/x.py": "from ..b.y import f\n", "b/y.py": "def f():\n    return 1\n"}
    clean = Graph(_tree(tmp_path / "clean", files))
    assert clean.packages() == {ROOT: set(), "a": {"b"}, "b": set()}
    assert cycle_problems(clean.packages(), known={}) == []
    files["b/y.py"] = "def f():\n    from ..a import x  # a cycle\n\n    return x\n"
    cyclic = Graph(_tree(tmp_path / "cyclic", files))
    assert cycles(cyclic.packages()) == [frozenset({"a", "b"})]
    assert cycle_problems(cyclic.packages(), known={}) == ["import cycle between packages ['a', 'b']: a -> b, b -> a"]


def test_the_layer_checks_fail_on_a_cycle_injected_into_the_package(tmp_path):
    """The package itself with one import added inside a function of ``hybrid/`` (which ``opt/``
    imports): a cycle through ``hybrid`` and ``opt`` and an upward import; the real tree has
    neither (the tests above)."""
    copy = tmp_path / "quadhzd"
    shutil.copytree(SRC, copy, ignore=shutil.ignore_patterns("data", "__pycache__"))
    with open(copy / "hybrid" / "maps.py", "a") as f:
        f.write("\n\ndef _injected():\n    from ..opt import problem  # the injected cycle\n\n    return problem\n")
    injected = Graph(copy)
    problems = cycle_problems(injected.packages())
    # the packages on a path from opt back to hybrid join the cycle: opt -> io -> sim -> hybrid
    assert problems == ["import cycle between packages ['hybrid', 'io', 'opt', 'sim']: hybrid -> opt, "
                        "io -> hybrid, io -> sim, opt -> hybrid, opt -> io, sim -> hybrid"], problems
    assert ("hybrid.maps", "opt.problem") in upward_imports(injected.ours)


def missing_reasons(graph):
    """module -> its imports of quadhzd modules inside functions without a comment on their line or
    the line above."""
    out = {}
    for mod, _, node in graph.local:
        if not {node.lineno, node.lineno - 1} & _comment_lines(graph.trees[mod].source):
            out.setdefault(mod, set()).add(f"{mod}:{node.lineno} {ast.unparse(node)}")
    return out


def needless_local_imports(graph):
    """module -> its imports of quadhzd modules inside functions that neither defer a heavy import
    (the imported module loads no third-party package the importing one does not, nor, in
    ``cli/``, a module of :data:`STARTUP` it does not) nor break a cycle (the imported module
    does not load the importing one): they belong at the top."""
    out = {}
    for mod, dep, node in graph.local:
        startup = set(STARTUP) & graph.closure(dep) - graph.closure(mod) if _package(mod) == "cli" else set()
        if not graph.heavy(dep) - graph.heavy(mod) and not startup and mod not in graph.closure(dep):
            out.setdefault(mod, set()).add(f"{mod}:{node.lineno} {ast.unparse(node)}")
    return out


def test_imports_inside_functions_give_their_reason(graph):
    """Every import of a quadhzd module inside a function says why on its line or the line above."""
    missing = sorted(x for lines in missing_reasons(graph).values() for x in lines)
    assert not missing, "say why these imports are inside a function:\n" + "\n".join(missing)


def test_imports_inside_functions_defer_a_heavy_import_or_break_a_cycle(graph):
    """An import of a quadhzd module inside a function is there because the imported module loads
    a third-party package the importing one does not, or because it loads the importing module (at
    the top, the import would be a cycle)."""
    needless = sorted(x for lines in needless_local_imports(graph).values() for x in lines)
    assert not needless, "move these imports to the top of their module:\n" + "\n".join(needless)


def test_the_reason_checks_fail_on_a_needless_local_import(tmp_path):
    """In a synthetic tree, an import inside a function of a light module without a comment is
    reported by both checks; one of a module that loads CasADi, with its comment, by neither; one
    that breaks a cycle (the imported module imports the importing one) is not needless."""
    g = Graph(_tree(tmp_path / "pkg", {
        "__init__.py": "", "a/__init__.py": "", "b/__init__.py": "",
        "b/light.py": "X = 1\n", "b/heavy.py": "import casadi\n", "b/back.py": "from ..a import x\n",
        "a/x.py": "def f():\n    from ..b import light\n\n    return light\n\n\n"
                  "def g():\n    from ..b import heavy  # CasADi: only when g runs\n\n    return heavy\n\n\n"
                  "def h():\n    # b.back imports this module\n    from ..b import back\n\n    return back\n"}))
    assert {(m, d) for m, d, _ in g.local} == {("a.x", "b.light"), ("a.x", "b.heavy"), ("a.x", "b.back")}
    assert missing_reasons(g) == {"a.x": {"a.x:2 from ..b import light"}}
    assert needless_local_imports(g) == {"a.x": {"a.x:2 from ..b import light"}}


def test_the_reason_checks_see_lazy_names_and_the_cli_start_up(tmp_path):
    """``from quadhzd import name`` of a lazy name of the front door imports the module that
    defines it (here one that loads CasADi); the public API inside a command of ``cli/`` is not
    needless (:data:`STARTUP`), inside a function of another package it is."""
    g = Graph(_tree(tmp_path / "pkg", {
        "__init__.py": '_LAZY = {"load": "quadhzd.m.heavy", **{n: "quadhzd.api" for n in ("run",)}}\n',
        "m/__init__.py": "", "m/heavy.py": "import casadi\n", "api/__init__.py": "X = 1\n",
        "cli/__init__.py": "", "b/__init__.py": "",
        "cli/x.py": "def f():\n    from .. import load  # CasADi\n\n    return load\n\n\n"
                    "def g():\n    from .. import api  # the public API\n\n    return api\n",
        "b/y.py": "def g():\n    from .. import api  # the public API\n\n    return api\n"}))
    assert {(m, d) for m, d, _ in g.local} == {("cli.x", "m.heavy"), ("cli.x", "api"), ("b.y", "api")}
    assert needless_local_imports(g) == {"b.y": {"b.y:2 from .. import api"}}


def test_only_the_model_layer_imports_pinocchio(graph):
    users = {mod for mod in graph.trees if "pinocchio" in graph.other[mod]}
    assert users and all(_prefixed(m, {PINOCCHIO}) for m in users), sorted(users)


def test_robot_free_cores_import_nothing_from_quadhzd(graph):
    for mod in graph.trees:
        if _prefixed(mod, ROBOT_FREE):
            assert not graph.ours[mod], f"{mod} imports {sorted(graph.ours[mod])}"


def test_apps_and_cli_are_leaves(graph):
    importers = {name: set() for name in LEAVES}
    for mod, deps in graph.ours.items():
        for dep in deps:
            leaf, own = _prefixed(dep, LEAVES), _prefixed(mod, LEAVES)
            if leaf is not None and leaf != own:
                importers[leaf].add(_package(mod))
    for name, allowed in LEAVES.items():
        assert importers[name] <= allowed, f"{name} is imported by {sorted(importers[name] - allowed)}"

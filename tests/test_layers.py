"""The import layers of the package, one folder each: model <- hybrid, sim <- opt <- stability
<- viz, playback, library <- api <- cli.

A module may import from its own layer or below.  Only ``model/`` touches Pinocchio; the
robot-free cores (``stability/core``, the section's reduction, the transcription, the Bezier
basis) import nothing from quadhzd; nothing below ``cli/`` imports it; ``viz/``,
``playback/`` and ``library/`` are leaves (only the public API, the CLI, and playback's own
modules import them), and only the CLI imports the public API (``api/``).
"""

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "quadhzd"

LAYER = {  # package (or module) -> layer; the longest matching prefix decides
    "errors": 0, "io": 0, "io.files": 0, "model": 0,
    "hybrid": 1, "sim": 1, "io.gaitfile": 1, "io.export": 1,
    "opt": 2,
    "stability": 3,
    "viz": 4, "playback": 4, "library": 4,
    "api": 5,
    "cli": 6,
}
FOLDERS = {"model", "hybrid", "sim", "opt", "stability", "io", "viz", "playback", "library", "api", "cli"}
TOP_LEVEL = {"errors"}  # the only modules outside a layer folder (besides __init__)
KNOWN = set()  # upward imports still there: none
PINOCCHIO = "model"
ROBOT_FREE = {"stability.core", "model.section", "model.bezier", "errors", "io.files",
              "opt.transcription", "opt.compiled"}
LEAVES = {"viz": {"api", "cli"}, "playback": {"api", "cli"}, "library": {"api", "cli"}, "api": {"cli"},
          "cli": set()}

def _modules():
    """(dotted name, syntax tree) of every module; a package's ``__init__`` under the package's
    name (the top-level ``quadhzd/__init__`` is left out: it only re-exports lazily, and holds the
    class that makes the playback package callable)."""
    for f in sorted(SRC.rglob("*.py")):
        parts = f.relative_to(SRC).with_suffix("").parts
        if parts == ("__init__",):
            continue
        tree = ast.parse(f.read_text())
        tree.is_package = parts[-1] == "__init__"
        yield ".".join(parts[:-1] if tree.is_package else parts), tree


def _imports(mod, tree):
    """(quadhzd modules, third-party roots) imported anywhere in the module (also locally)."""
    pkg = mod.split(".") if getattr(tree, "is_package", False) else mod.split(".")[:-1]
    ours, other = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg[:len(pkg) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
                if node.module is None:  # from . import x
                    ours.update(".".join(base + [a.name]) for a in node.names)
                elif name:
                    ours.add(name)
            elif node.module:
                (ours if node.module.startswith("quadhzd.") else other).add(
                    node.module.removeprefix("quadhzd.") if node.module.startswith("quadhzd.")
                    else node.module.split(".")[0])
        elif isinstance(node, ast.Import):
            other.update(a.name.split(".")[0] for a in node.names)
    return ours, other


def _prefixed(mod, names):
    """The longest entry of ``names`` that is ``mod`` or a package above it (or None)."""
    parts = mod.split(".")
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in names:
            return ".".join(parts[:k])
    return None


def _layer(mod):
    key = _prefixed(mod, LAYER)
    return None if key is None else LAYER[key]


def test_every_module_lives_in_a_layer_folder():
    stray = [m for m, t in _modules() if "." not in m and not t.is_package and m not in TOP_LEVEL]
    assert not stray, f"move these modules into a layer folder {sorted(FOLDERS)}: {stray}"


def test_every_module_has_a_layer():
    missing = [m for m, _ in _modules() if _layer(m) is None]
    assert not missing, f"give these modules a layer in LAYER: {missing}"


def test_imports_go_down_the_layers():
    up = set()
    for mod, tree in _modules():
        ours, _ = _imports(mod, tree)
        for dep in ours:
            if _layer(dep) is not None and _layer(dep) > _layer(mod):
                up.add((mod, dep))
    assert up - KNOWN == set(), f"upward imports: {sorted(up - KNOWN)}"
    assert KNOWN - up == set(), f"no longer there, drop from KNOWN: {sorted(KNOWN - up)}"


def test_only_the_model_layer_imports_pinocchio():
    users = {mod for mod, tree in _modules() if "pinocchio" in _imports(mod, tree)[1]}
    assert users and all(_prefixed(m, {PINOCCHIO}) for m in users), sorted(users)


def test_robot_free_cores_import_nothing_from_quadhzd():
    for mod, tree in _modules():
        if _prefixed(mod, ROBOT_FREE):
            ours = _imports(mod, tree)[0]
            assert not ours, f"{mod} imports {sorted(ours)}"


def test_apps_and_cli_are_leaves():
    importers = {name: set() for name in LEAVES}
    for mod, tree in _modules():
        for dep in _imports(mod, tree)[0]:
            leaf, own = _prefixed(dep, LEAVES), _prefixed(mod, LEAVES)
            if leaf is not None and leaf != own:
                importers[leaf].add(mod.split(".")[0])
    for name, allowed in LEAVES.items():
        assert importers[name] <= allowed, f"{name} is imported by {sorted(importers[name] - allowed)}"

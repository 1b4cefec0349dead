"""The import layers of the package: model <- hybrid <- opt <- stability <- apps <- cli.

A module may import from its own layer or below.  Only the model layer touches Pinocchio; the
robot-free cores (the BMI, the hybrid-flow solver, the section's reduction, the transcription)
import nothing from quadhzd; the apps (MuJoCo playback, the robustness suite, pictures) and the
CLI are leaves.  KNOWN lists the upward imports that are still there, so that a new one fails
this test and an old one, once removed, has to leave the list.
"""

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "quadhzd"

LAYER = {  # module -> layer (0 model, 1 hybrid, 2 opt, 3 stability, 4 apps, 5 cli)
    "errors": 0, "fileio": 0, "bezier": 0, "symbolic": 0, "relabel": 0, "robot": 0,
    "contact": 0, "section": 0,
    "hybrid": 1, "gaitfile": 1, "control": 1, "sim": 1, "runs": 1,
    "opt": 2,
    "stability": 3,
    "playback": 4, "robustness": 4, "plots": 4, "animate": 4,
    "cli": 5, "cli_stability": 5,
}
KNOWN = {
    ("runs", "stability.gait_stability"),  # simulate FILE starts from the Poincare fixed point
    ("stability.gait_stability", "plots"),  # analyze/stabilize draw their phase portraits
}
PINOCCHIO = {"robot", "relabel"}
ROBOT_FREE = {"section", "bezier", "errors", "fileio", "stability.bmi", "stability.hybrid_flow",
              "opt.transcription", "opt.compiled"}
LEAVES = {"playback": {"robustness", "cli"}, "robustness": {"cli"}, "animate": {"cli"},
          "cli": set(), "cli_stability": {"cli"}}


def _modules():
    for f in sorted(SRC.rglob("*.py")):
        mod = ".".join(f.relative_to(SRC).with_suffix("").parts)
        if mod.endswith("__init__"):
            continue
        yield mod, ast.parse(f.read_text())


def _imports(mod, tree):
    """(quadhzd modules, third-party roots) imported anywhere in the module (also locally)."""
    pkg = mod.split(".")[:-1]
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


def _layer(mod):
    return LAYER.get(mod, LAYER.get(mod.split(".")[0]))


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
    assert users == PINOCCHIO


def test_robot_free_cores_import_nothing_from_quadhzd():
    for mod, tree in _modules():
        if mod in ROBOT_FREE:
            ours = _imports(mod, tree)[0]
            assert not ours, f"{mod} imports {sorted(ours)}"


def test_apps_and_cli_are_leaves():
    importers = {name: set() for name in LEAVES}
    for mod, tree in _modules():
        for dep in _imports(mod, tree)[0]:
            if dep in importers and dep != mod:
                importers[dep].add(mod)
    for name, allowed in LEAVES.items():
        assert importers[name] <= allowed, f"{name} is imported by {sorted(importers[name] - allowed)}"

"""Types (issue 28, item 6): the public API is typed, the package says so (``py.typed``), and mypy
passes over the modules ``[tool.mypy]`` names, run as ``.ci/run`` and the README run it
(``python -m mypy`` in the checkout, its settings from ``pyproject.toml``).
"""

import importlib.util
import inspect
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import quadhzd
import quadhzd.api

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
needs_mypy = pytest.mark.skipif(importlib.util.find_spec("mypy") is None,
                                reason="mypy is not installed (it is in the dev extra: pip install -e '.[dev]')")


def _mypy(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "mypy", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


@needs_mypy
def test_mypy_passes_as_ci_runs_it():
    res = _mypy()
    assert res.returncode == 0, res.stdout[-5000:] + res.stderr[-2000:]
    assert "Success: no issues found" in res.stdout


def test_mypy_checks_the_public_modules_and_ci_runs_it():
    files = PYPROJECT["tool"]["mypy"]["files"]
    assert {"src/quadhzd/__init__.py", "src/quadhzd/api"} <= set(files)
    assert all((ROOT / f).exists() for f in files), files
    command = (ROOT / ".ci" / "run").read_text().splitlines()[-1]
    assert "python -m ruff check" in command and "python -m pytest" in command
    assert command.index("python -m ruff") < command.index("&& python -m mypy &&") < command.index("python -m pytest")
    assert any(dep.startswith("mypy>=") and ",<" in dep
               for dep in PYPROJECT["project"]["optional-dependencies"]["dev"])


@needs_mypy
def test_mypy_reports_a_misuse_of_the_public_api(tmp_path):
    """With the same settings, a program that uses a result of the public API wrongly fails: the
    hints reach a user's code (and the check is not silenced by its settings)."""
    bad = tmp_path / "notebook.py"
    bad.write_text("import quadhzd\n\n"
                   "result = quadhzd.optimize('walk')\n"
                   "count: int = result.gait\n"
                   "quadhzd.simulate(result.gait, options=3.5)\n")
    res = _mypy("--config-file", str(ROOT / "pyproject.toml"), str(bad))
    assert res.returncode == 1, res.stdout + res.stderr
    out = res.stdout
    assert 'notebook.py:4: error: Incompatible types in assignment (expression has type "Gait"' in out, out
    assert "notebook.py:5: error: Argument \"options\" to \"simulate\"" in out, out


def test_the_front_door_shows_its_lazy_names_to_type_checkers():
    """``quadhzd``'s names load on first use (``_LAZY``); ``__all__`` spells them out, and each is
    imported under ``TYPE_CHECKING`` so that a checker sees its type instead of ``__getattr__``'s
    Any."""
    import ast

    assert set(quadhzd.__all__) == {"__version__", "QuadhzdError", "playback", *quadhzd._LAZY}
    tree = ast.parse(Path(quadhzd.__file__).read_text())
    block = next(n for n in tree.body if isinstance(n, ast.If) and ast.unparse(n.test) == "TYPE_CHECKING")
    typed = {a.asname or a.name for n in ast.walk(block) if isinstance(n, ast.ImportFrom) for a in n.names}
    assert set(quadhzd._LAZY) <= typed, sorted(set(quadhzd._LAZY) - typed)
    for name in quadhzd._LAZY:  # from the module that defines it (or re-exports it)
        node = next(n for n in ast.walk(block) if isinstance(n, ast.ImportFrom)
                    and name in {a.name for a in n.names})
        assert f"quadhzd.{node.module}".startswith(quadhzd._LAZY[name]), (name, node.module)


def _public_callables():
    """(name, callable) of every public function and method (properties too) of the names the
    package and its public API export."""
    seen = {}
    for module in (quadhzd, quadhzd.api):
        for name in module.__all__:
            obj = getattr(module, name)
            if inspect.isclass(obj):
                if issubclass(obj, BaseException):
                    continue
                seen[name] = obj
                for attr, value in vars(obj).items():
                    if attr.startswith("_") and attr not in ("__init__", "__call__"):
                        continue
                    func = value.__func__ if isinstance(value, (classmethod, staticmethod)) else value
                    func = func.fget if isinstance(func, property) else func
                    if inspect.isfunction(func):
                        seen[f"{name}.{attr}"] = func
            elif callable(obj):
                seen[name] = obj
    return seen


def test_the_public_api_is_annotated():
    """Every parameter and every return of the public functions and methods has a type hint."""
    missing = []
    for name, obj in sorted(_public_callables().items()):
        try:
            sig = inspect.signature(obj)
        except (TypeError, ValueError):
            continue
        params = [p for p, v in sig.parameters.items()
                  if v.annotation is inspect.Parameter.empty and p not in ("self", "cls")]
        if params:
            missing.append(f"{name}: parameters {params}")
        if sig.return_annotation is inspect.Signature.empty and not inspect.isclass(obj):
            missing.append(f"{name}: return")
    assert len(_public_callables()) > 60
    assert not missing, "\n".join(missing)


def test_the_package_ships_py_typed():
    assert (Path(quadhzd.__file__).parent / "py.typed").is_file()
    assert "py.typed" in PYPROJECT["tool"]["setuptools"]["package-data"]["quadhzd"]

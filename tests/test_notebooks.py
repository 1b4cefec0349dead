"""The notebooks in examples/ run top to bottom in a real Jupyter kernel (nbclient + ipykernel)
at their small settings (QUADHZD_NOTEBOOK_SMALL=1), write files only into a temporary folder,
and are committed with their outputs stripped."""

import os
from pathlib import Path

import nbclient
import nbformat
import pytest

EXAMPLES = Path(__file__).parents[1] / "examples"
NOTEBOOKS = sorted(EXAMPLES.glob("*.ipynb"))
NAMES = ["01_paper_walkthrough.ipynb", "02_stability.ipynb", "03_other_robots_and_libraries.ipynb"]
CELL_TIMEOUT = 300  # s: one cell at the small settings takes well under a minute


def test_the_three_notebooks_are_there():
    assert [p.name for p in NOTEBOOKS] == NAMES


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_committed_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and any(c.cell_type == "markdown" for c in nb.cells)
    for cell in code:
        assert cell.outputs == [], cell.source[:80]
        assert cell.execution_count is None, cell.source[:80]
        assert "execution" not in cell.metadata, cell.source[:80]  # nbclient's timings


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_at_small_settings(path, tmp_path):
    nb = nbformat.read(path, as_version=4)
    cwd, tmp = tmp_path / "cwd", tmp_path / "tmp"
    cwd.mkdir()
    tmp.mkdir()
    before = sorted(p.name for p in EXAMPLES.iterdir())
    # the kernel's environment: the small settings, and temporary files under tmp_path
    env = dict(os.environ, QUADHZD_NOTEBOOK_SMALL="1", TMPDIR=str(tmp), MPLBACKEND="Agg")
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name="python3",
                                     resources={"metadata": {"path": str(cwd)}})
    client.execute(env=env)  # a failing cell raises CellExecutionError, naming the cell
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if o.output_type == "error"]
    assert not errors
    assert list(cwd.iterdir()) == []  # nothing written where the notebook runs
    assert sorted(p.name for p in EXAMPLES.iterdir()) == before
    assert any(tmp.iterdir())  # its files went to the temporary folder

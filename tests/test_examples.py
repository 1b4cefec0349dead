"""Every example runs headless, with small settings (examples are tests)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = sorted((Path(__file__).parents[1] / "examples").glob("*.py"))


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_example_runs_headless(path, tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg", QUADHZD_EXAMPLE_OUT=str(tmp_path), QUADHZD_EXAMPLE_SECONDS="1.0")
    res = subprocess.run([sys.executable, str(path)], capture_output=True, text=True, env=env, cwd=tmp_path,
                         timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    assert "Traceback" not in res.stderr

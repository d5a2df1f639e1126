"""The scripts in examples/ run (on the reduced model), so none can rot."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.mark.parametrize("script, outputs", [      # make test runs one, make test-all all
    pytest.param("isolator_design_space.py", ["isolator_design_space.png"],
                 marks=pytest.mark.slow),
    ("case1_vs_case4.py", ["case1_vs_case4_slab_displacement.png"]),
    pytest.param("stiffness_sweep.py", ["stiffness_sweep.csv", "stiffness_sweep.png"],
                 marks=pytest.mark.slow),
])
def test_example_runs(script, outputs, tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    res = subprocess.run([sys.executable, str(EXAMPLES / script), "--reduced", "--out", str(tmp_path)],
                         capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-4000:]
    for name in outputs:
        assert (tmp_path / name).stat().st_size > 200, name

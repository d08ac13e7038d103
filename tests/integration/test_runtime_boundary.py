"""The run-time world stays out of CasADi: loading a built library and simulating import
only numpy and ctypes (CasADi is for building and for the IPOPT start configuration)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

CODE = """
import sys
from nullimpact import load_model
from nullimpact.experiment.run import run_scenario
from nullimpact.description.scenario import Scenario
from nullimpact.reports.summary import run_summary
load_model()
res = run_scenario(Scenario(q0="paper"))
assert run_summary(res)["status"] == "ok" and res.episodes
print("casadi" in sys.modules)
"""


def test_simulating_with_a_built_library_does_not_import_casadi(model):
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[2])
    assert out.stdout.strip() == "False"

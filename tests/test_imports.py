"""`urdfcal fit` imports only what it uses: no torch, matplotlib, scipy.stats, rosbags …"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SAMPLES = Path(__file__).resolve().parents[1] / "sample_robots"
#: Modules that `fit` without --plot must not import (their import costs 0.1-2 s).
HEAVY = ("torch", "pytorch_kinematics", "matplotlib", "scipy.stats", "rosbags", "xacro", "yaml")
#: Imported by yourdfpy itself (``import trimesh``, whose collision module tries fcl): a
#: cost that every yourdfpy user pays, so only a new import from urdfcal's side is an error.
YOURDFPY_OWN = ("trimesh", "fcl")


def _modules(code: str) -> set[str]:
    run = subprocess.run(
        [sys.executable, "-c", code + "\nimport sys, json; print(json.dumps(sorted(sys.modules)))"],
        capture_output=True,
        text=True,
        check=True,
    )
    return set(json.loads(run.stdout.splitlines()[-1]))


@pytest.mark.slow
def test_fit_imports_no_heavy_module(tmp_path):
    args = [
        "fit",
        str(SAMPLES / "puma560.urdf"),
        str(SAMPLES / "puma560.csv"),
        "-o",
        str(tmp_path / "out.urdf"),
        "--report",
        str(tmp_path / "report.json"),
        "--quiet",
    ]
    fit = _modules(f"from urdfcal.cli import main\nassert main({args!r}) == 0")
    assert (tmp_path / "out.urdf").exists()
    assert "urdfcal.identify.least_squares" in fit  # the fit really ran in that process
    assert sorted(m for m in HEAVY if m in fit) == []
    baseline = _modules("import yourdfpy, scipy.optimize")
    assert sorted(m for m in YOURDFPY_OWN if m in fit and m not in baseline) == []
    assert "torch" not in baseline and "scipy.stats" not in baseline

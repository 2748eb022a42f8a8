"""`report.pivot_tables` and scripts/ablation_table.py: a row per variant, a column per flock
size, each value from its own cell."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

from flock_mj.evaluation.cells import Cell
from flock_mj.evaluation.report import pivot_tables

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "ablation_table.py"


def _cell(policy: str, k: int, success: float, steer: float) -> Cell:
    return Cell(policy=policy, num_uavs=k, protocol="I", episodes=200, success_rate=success,
                success_ci=(0.9, 1.0), crash_rate=0.0, collision_rate=0.01 * k,
                mean_arrival_time=150.0 + k, mean_nn_distance=20.0, cohesion=1.0,
                mean_return=1.0, seeds=(1_000_000, 1_000_199), arrival_rate=1.0,
                steer_change=steer, speed_change=0.0)


CELLS = [_cell("a", 3, 1.0, 0.1), _cell("a", 50, 0.725, 0.2), _cell("b", 3, 0.5, 0.3)]


def test_each_value_lands_in_its_row_and_column() -> None:
    text = pivot_tables(CELLS, [("first", "b"), ("second", "a")], ["success", "steer"])
    lines = text.splitlines()
    assert "| | K = 3 | K = 50 |" in lines
    assert "| first | 50.0% | - |" in lines  # b has no K = 50 cell
    assert "| second | 100.0% | 72.5% |" in lines
    assert "| second | 0.100 | 0.200 |" in lines
    assert lines.index("| first | 50.0% | - |") < lines.index("| second | 100.0% | 72.5% |")


def test_a_policy_without_cells_or_an_unknown_metric_is_refused() -> None:
    with pytest.raises(KeyError, match="no cell of policy 'c'"):
        pivot_tables(CELLS, [("x", "c")])
    with pytest.raises(KeyError):
        pivot_tables(CELLS, [("x", "a")], ["bogus"])


def test_the_script_writes_the_tables_and_refuses_a_bad_row(tmp_path: Path) -> None:
    cells = tmp_path / "cells.json"
    cells.write_text(json.dumps([dataclasses.asdict(c) for c in CELLS]))
    out = tmp_path / "t.md"
    run = subprocess.run([sys.executable, str(SCRIPT), "--cells", str(cells), "--row",
                          "K <= 50=a", "--metrics", "collision", "--out", str(out)],
                         capture_output=True, text=True, check=True)
    assert "written" in run.stdout
    assert "| K <= 50 | 3.0% | 50.0% |" in out.read_text().splitlines()
    bad = subprocess.run([sys.executable, str(SCRIPT), "--cells", str(cells), "--row", "x=zz",
                          "--out", str(out)], capture_output=True, text=True)
    assert bad.returncode != 0 and "no cell of policy 'zz'" in bad.stderr

"""A tiny study writes a table whose numbers match its JSON, and resumes without recomputing."""

from __future__ import annotations

import json

from flock_mj.evaluation.study import cell_path, run_study


def test_tiny_study_table_matches_json_and_resumes(tmp_path):
    out = tmp_path / "study"
    cells = run_study(out, controllers=["greedy", "random"], sizes=[2, 3], episodes=3,
                      task_name="navigate_open", workers=1, progress=False)
    assert len(cells) == 4
    data = json.loads((out / "study.json").read_text())
    table = (out / "study.md").read_text().strip().splitlines()[2:]
    assert len(table) == len(data) == 4
    for row, cell in zip(table, data, strict=True):
        cols = [c.strip() for c in row.strip("|").split("|")]
        assert cols[0] == cell["policy"] and int(cols[2]) == cell["num_uavs"]
        assert cols[4].startswith(f"{100 * cell['success_rate']:.1f}%")
        assert cols[5] == f"{100 * cell['crash_rate']:.1f}%"
        assert cols[9] == f"{cell['cohesion']:.2f}"
    greedy = next(c for c in data if c["policy"] == "greedy" and c["num_uavs"] == 3)
    # An open world has no buildings: every crash there is a UAV-UAV collision.
    assert greedy["crash_rate"] == greedy["collision_rate"]
    assert (out / "success_vs_size.png").stat().st_size > 5000
    # Resume: a saved cell is reused, not recomputed (its file is left untouched).
    stamp = cell_path(out, "greedy", 2).stat().st_mtime_ns
    again = run_study(out, controllers=["greedy"], sizes=[2], episodes=3,
                      task_name="navigate_open", workers=1, progress=False)
    assert cell_path(out, "greedy", 2).stat().st_mtime_ns == stamp
    assert again[0] == next(c for c in cells if c.policy == "greedy" and c.num_uavs == 2)

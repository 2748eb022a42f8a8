"""Reproduced defect of the study, fixed: two policy specs ("d/a/p.pt", "d/a_p.pt") shared one
cell file, and the table showed the first policy twice."""

from __future__ import annotations

import dataclasses
import json
import shutil

from flock_mj.evaluation.cells import Cell
from flock_mj.evaluation.study import cell_name, cell_path, load_cell, run_study, save_cell
from flock_mj.policies import SHIPPED

SEED_START = 5_000


def test_specs_that_used_to_share_a_name_get_their_own_cells(tmp_path):
    (tmp_path / "d" / "a").mkdir(parents=True)
    first, second = tmp_path / "d" / "a" / "p.pt", tmp_path / "d" / "a_p.pt"
    shutil.copy(SHIPPED["protocol1"], first)
    shutil.copy(SHIPPED["protocol2"], second)
    specs = [str(first), str(second)]
    assert cell_path(tmp_path, specs[0], 3) != cell_path(tmp_path, specs[1], 3)
    out = tmp_path / "study"
    cells = run_study(out, controllers=specs, sizes=[2], episodes=1, task_name="navigate_open",
                      seed_start=SEED_START, workers=1, progress=False)
    assert [c.policy for c in cells] == specs
    assert [c.protocol for c in cells] == ["I", "II"]  # each its own policy's evaluation
    for spec in specs:
        assert json.loads(cell_path(out, spec, 2).read_text())["policy"] == spec
    table = (out / "study.md").read_text().strip().splitlines()[2:]
    assert [row.strip("|").split("|")[0].strip() for row in table] == specs
    # Resumed, each spec reuses its own cell.
    again = run_study(out, controllers=specs[::-1], sizes=[2], episodes=1,
                      task_name="navigate_open", seed_start=SEED_START, workers=1,
                      progress=False)
    assert again == cells[::-1]


def _cell(policy: str, k: int = 3) -> Cell:
    return Cell(policy=policy, num_uavs=k, protocol="I", episodes=1, success_rate=1.0,
                success_ci=(0.2, 1.0), crash_rate=0.0, collision_rate=0.0,
                mean_arrival_time=100.0, mean_nn_distance=20.0, cohesion=1.0,
                mean_return=1.0, seeds=(SEED_START,), arrival_rate=1.0, steer_change=0.0,
                speed_change=0.0)


def test_a_cell_is_reused_only_for_the_spec_it_holds(tmp_path):
    (tmp_path / "cells").mkdir()
    save_cell(tmp_path, _cell("greedy"), 1.0)
    path = cell_path(tmp_path, "greedy", 3)
    assert load_cell(path, 1, SEED_START, policy="greedy") == _cell("greedy")
    assert load_cell(path, 1, SEED_START, policy="random") is None  # another spec's file
    # A file under a name its spec does not have (the old naming of "d/a/p.pt") is recomputed.
    legacy = tmp_path / "cells" / "d_a_p_pt_K3.json"
    data = dataclasses.asdict(_cell("greedy")) | {"fingerprint": "scripted"}
    legacy.write_text(json.dumps(data))
    assert load_cell(legacy, 1, SEED_START) is None
    assert load_cell(legacy, 1, SEED_START, policy="greedy") is None


def test_cell_names_keep_plain_specs_and_hash_the_rest():
    # The shipped study's cells (docs/results/study/cells) keep their names.
    for spec in ("protocol1", "swarm_v1_safe", "classic_scaled", "greedy", "random"):
        assert cell_name(spec) == spec
    names = {cell_name(s) for s in ("d/a/p.pt", "d/a_p.pt", "d_a_p_pt", "d.a.p.pt", "D/a/p.pt")}
    assert len(names) == 5
    assert cell_name("runs/seed_1/policy.pt").startswith("runs_seed_1_policy_pt-")
    assert len(cell_name("x/" * 200 + "p.pt")) <= 48 + 13

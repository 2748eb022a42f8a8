"""BenchMARL's own experiment runner trains MAPPO, IPPO and MASAC on flock_mj's task, and the
exported actor flies through `load_policy` with BenchMARL's deterministic action.

BenchMARL pins torchrl < 0.12, so these tests run in its own environment: scripts/test.sh runs
this file again with `.venv-benchmarl` (scripts/setup_benchmarl.sh) after the main suite.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest

pytest.importorskip("benchmarl", reason="BenchMARL lives in its own venv (torchrl < 0.12): "
                    "bash scripts/setup_benchmarl.sh; scripts/test.sh runs this file there")

import torch
from tensordict import TensorDict

import flock_mj
from flock_mj.adapters import benchmarl as fb
from flock_mj.errors import ConfigError

SMALL = {"on_policy_collected_frames_per_batch": 200, "on_policy_n_envs_per_worker": 4,
         "on_policy_minibatch_size": 100, "on_policy_n_minibatch_iters": 2,
         "off_policy_collected_frames_per_batch": 200, "off_policy_n_envs_per_worker": 4,
         "off_policy_n_optimizer_steps": 4, "off_policy_train_batch_size": 32,
         "off_policy_init_random_frames": 0, "off_policy_memory_size": 1000}
"""Batches small enough for a test (BenchMARL's defaults collect 6,000 frames a batch)."""


def _config(algorithm: str, batches: int = 2, **kw) -> fb.BenchMARLConfig:
    return fb.BenchMARLConfig(algorithm, budget=200 * batches / fb.FLOCKING_DDPG_FRAMES,
                              time_limit=40, seed=3, experiment=SMALL, **kw)


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["mappo", "ippo", "masac"])
def test_benchmarl_trains_and_the_exported_actor_flies_its_deterministic_action(
        algorithm, tmp_path) -> None:
    path = fb.train(_config(algorithm), tmp_path, report=lambda _: None)
    with (tmp_path / "log.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["frames"]) for r in rows] == [200, 400]
    policy = flock_mj.load_policy(str(path))
    assert policy.task_kwargs["protocol"] == "I"

    # BenchMARL's own policy, reloaded from its last checkpoint, in deterministic mode.
    experiment = fb.Experiment.reload_from_file(str(fb.latest_checkpoint(tmp_path / "benchmarl")))
    actor = experiment.group_policies[fb.GROUP]
    env = flock_mj.load("navigate", {**policy.task_kwargs, "num_uavs": 3, "random": 11})
    obs = env.reset().observation
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = TensorDict({(fb.GROUP, "observation"): torch.as_tensor(obs["state"])[None]},
                        batch_size=[1])
        theirs = actor(td).get((fb.GROUP, "action"))[0].double().numpy()
    ours = policy(obs)
    # float32 (BenchMARL) against float64 (flock_mj) arithmetic on a 3-layer net of 300 and
    # 400 units: relative rounding of about 1e-7 per sum, through tanh (slope <= 1) and the
    # bound (<= 1): 1e-5 leaves a margin of about 100x.
    np.testing.assert_allclose(ours, theirs, atol=1e-5)
    assert np.abs(ours).max() > 1e-3  # a real action, not zeros


@pytest.mark.slow
def test_two_seeded_runs_are_identical(tmp_path) -> None:
    a = fb.train(_config("mappo", 1), tmp_path / "a", report=lambda _: None)
    b = fb.train(_config("mappo", 1), tmp_path / "b", report=lambda _: None)
    load = torch.load
    assert torch.equal(load(a, weights_only=True)["actor"], load(b, weights_only=True)["actor"])


@pytest.mark.slow
def test_an_interrupted_run_resumes_from_its_last_checkpoint(tmp_path) -> None:
    fb.train(_config("mappo", 2, checkpoint_batches=1), tmp_path, report=lambda _: None)
    with pytest.raises(ConfigError, match="--resume"):
        fb.train(_config("mappo", 2), tmp_path, report=lambda _: None)
    # The run "was interrupted" after 2 batches: continue it to 3.
    fb.train(_config("mappo", 3, checkpoint_batches=1), tmp_path, resume=True,
             report=lambda _: None)
    with (tmp_path / "log.csv").open() as f:
        frames = [int(r["frames"]) for r in csv.DictReader(f)]
    assert frames[-1] == 600


def test_bad_configs_are_refused_before_training(tmp_path) -> None:
    with pytest.raises(ConfigError, match="allowed"):
        fb.BenchMARLConfig("maddpgx")
    with pytest.raises(ConfigError, match="budget"):
        fb.BenchMARLConfig("mappo", budget=0)
    with pytest.raises(ConfigError, match="no_such_field"):
        fb.BenchMARLConfig("mappo", experiment={"no_such_field": 1})
    with pytest.raises(ConfigError, match="no BenchMARL checkpoint"):
        fb.train(_config("mappo"), tmp_path, resume=True)


def test_the_docs_benchmarl_snippet_runs(tmp_path) -> None:
    """The ```python benchmarl block of docs/adapters.md (the main suite's snippet test runs
    only plain ```python blocks, in the main environment)."""
    import re
    import subprocess
    import sys
    from pathlib import Path

    page = (Path(__file__).resolve().parents[1] / "docs" / "adapters.md").read_text()
    blocks = re.findall(r"^```python benchmarl[ \t]*\n(.*?)^```[ \t]*$", page, flags=re.M | re.S)
    assert len(blocks) == 1
    run = subprocess.run([sys.executable, "-c", blocks[0]], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.strip().splitlines()[-1] == "400"

"""TorchRL environment over the vector env: B flocks as one `EnvBase` of batch size (B,), with
one agent group "uav" of K agents, as VMAS's TorchRL environments are laid out.

    env = FlockTorchRLEnv("navigate", num_envs=8, task_kwargs={"num_uavs": 5}, seed=0)
    td = env.rollout(100)           # td["next", "uav", "reward"]: (8, 100, 5, 1)

Keys, with B environments and K UAVs:
- ("uav", "observation"): (B, K, 17) float32, each UAV's state (`env.task.state_fields`); with
  `num_neighbours = k` also ("uav", "neighbours") (B, K, k, 5) and ("uav", "neighbour_mask")
  (B, K, k).
- ("uav", "active"): (B, K, 1) bool, the UAVs still flying (arrived or crashed ones are frozen).
- "state": (B, K * 17) float32, every UAV's state, for centralised critics.
- ("uav", "action"): (B, K, 2) float64, steering (rad) and throttle, within the action spec.
- ("uav", "reward"): (B, K, 1) float64, each UAV's reward (2)-(5).
- "done", "terminated", "truncated": (B, 1) bool, per flock. A flock terminates when no UAV is
  active and is truncated at the time limit. Per-UAV done keys are left out on purpose: TorchRL
  resets whatever is done, and one UAV of a flock cannot be reset; the `active` mask says which
  UAVs still count (as VMAS's environments do with their per-flock dones).
Environment b flies the cities `flock_mj.load(task_name, {..., "random": seed + b})` draws, as
`flock_mj.load_vector` does. Needs `pip install 'flock_mj[torchrl]'`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from flock_mj.adapters import missing_extra
from flock_mj.env.vector import FlockVectorEnv, VectorTimeStep
from flock_mj.errors import ConfigError

try:
    import torch
    from tensordict import TensorDict, TensorDictBase
    from torchrl.data import Bounded, Categorical, Composite, Unbounded
    from torchrl.envs import EnvBase
except ImportError as e:
    raise missing_extra("torchrl", __name__) from e

GROUP = "uav"
"""The agent group's key."""


class FlockTorchRLEnv(EnvBase):
    """B flocks of one flock_mj task as a batched TorchRL environment (see the module)."""

    def __init__(self, task_name: str = "navigate", num_envs: int = 1,
                 task_kwargs: Mapping[str, Any] | None = None,
                 environment_kwargs: Mapping[str, Any] | None = None, seed: int = 0,
                 threads: int = 1, device: str | torch.device = "cpu"):
        """Args:
            task_name, task_kwargs, environment_kwargs: as for `flock_mj.load`; the seed comes
                from `seed`, not task_kwargs["random"].
            num_envs: B >= 1 flocks.
            seed: environment b draws the cities of seed + b (`set_seed` starts over).
            threads: stepping threads of the vector environment.

        Raises:
            ConfigError (a ValueError): "random" in task_kwargs, or what `load_vector` rejects.
        """
        if task_kwargs and "random" in task_kwargs:
            raise ConfigError("task_kwargs['random'] is not used by FlockTorchRLEnv; pass "
                              "seed=... (environment b uses seed + b)")
        args = (task_name, num_envs, dict(task_kwargs or {}), environment_kwargs, threads)
        venv = _vector(args, seed)
        super().__init__(device=device, batch_size=torch.Size([venv.num_envs]))
        self._args = args
        self.venv = venv
        """The wrapped `FlockVectorEnv` (its `envs[b].task` and `.physics` have the read-outs)."""
        self._make_specs()

    # -- specs -------------------------------------------------------------------------------
    def _make_specs(self) -> None:
        b, k = self.venv.num_envs, self.venv.num_uavs
        config, spec = self.venv.config, self.venv.action_spec()
        s = config.state_size
        agent_obs: dict[str, Any] = {
            "observation": Bounded(-1.0, 1.0, (b, k, s), dtype=torch.float32),
            "active": Categorical(2, (b, k, 1), dtype=torch.bool),
        }
        if config.num_neighbours:
            n = config.num_neighbours
            width = self.venv.observation_spec()["neighbours"].shape[-1]
            agent_obs["neighbours"] = Bounded(-1.0, 1.0, (b, k, n, width), dtype=torch.float32)
            agent_obs["neighbour_mask"] = Bounded(0.0, 1.0, (b, k, n), dtype=torch.float32)
        self.observation_spec = Composite(
            {GROUP: Composite(agent_obs, shape=(b, k)),
             "state": Bounded(-1.0, 1.0, (b, k * s), dtype=torch.float32)}, shape=(b,))
        low = torch.as_tensor(np.broadcast_to(spec.minimum, (b, k, 2)).copy())
        high = torch.as_tensor(np.broadcast_to(spec.maximum, (b, k, 2)).copy())
        self.action_spec = Composite(
            {GROUP: Composite({"action": Bounded(low, high, (b, k, 2), dtype=torch.float64)},
                              shape=(b, k))}, shape=(b,))
        self.reward_spec = Composite(
            {GROUP: Composite({"reward": Unbounded((b, k, 1), dtype=torch.float64)},
                              shape=(b, k))}, shape=(b,))
        self.done_spec = Composite(
            {key: Categorical(2, (b, 1), dtype=torch.bool)
             for key in ("done", "terminated", "truncated")}, shape=(b,))

    # -- EnvBase -----------------------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None:
            self.venv.reset()
        else:
            for i in torch.nonzero(mask.reshape(-1)).reshape(-1).tolist():
                self.venv.restart(i)
        false = torch.zeros((self.venv.num_envs, 1), dtype=torch.bool)
        return self._observation_td(self.venv.observation()).update(
            {"done": false, "terminated": false.clone(), "truncated": false.clone()})

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get((GROUP, "action")).detach().cpu().numpy()
        ts: VectorTimeStep = self.venv.step(action)
        assert ts.reward is not None and ts.discount is not None
        last = torch.as_tensor(ts.last()).reshape(-1, 1)
        terminated = last & torch.as_tensor(ts.discount == 0.0).reshape(-1, 1)
        out = self._observation_td(ts.observation)
        out.set((GROUP, "reward"), torch.as_tensor(ts.reward).unsqueeze(-1))
        return out.update({"done": last, "terminated": terminated,
                           "truncated": last & ~terminated})

    def _set_seed(self, seed: int | None) -> None:
        """Starts over with the cities of `seed` (environment b: seed + b)."""
        self.venv.close()
        self.venv = _vector(self._args, int(seed or 0))

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.venv.close()
        super().close(raise_if_closed=raise_if_closed)

    # -- helpers -----------------------------------------------------------------------------
    def _observation_td(self, obs: Mapping[str, np.ndarray]) -> TensorDictBase:
        b, k = self.venv.num_envs, self.venv.num_uavs
        agent = {"observation": torch.as_tensor(obs["state"]),
                 "active": torch.as_tensor(obs["active"] > 0.5).unsqueeze(-1)}
        if "neighbours" in obs:
            agent["neighbours"] = torch.as_tensor(obs["neighbours"])
            agent["neighbour_mask"] = torch.as_tensor(obs["neighbour_mask"])
        return TensorDict({GROUP: TensorDict(agent, batch_size=(b, k)),
                           "state": torch.as_tensor(obs["state"]).reshape(b, -1)},
                          batch_size=(b,), device=self.device)


def _vector(args: tuple[Any, ...], seed: int) -> FlockVectorEnv:
    task_name, num_envs, kwargs, environment_kwargs, threads = args
    return FlockVectorEnv(task_name, num_envs, {**kwargs, "random": seed}, environment_kwargs,
                          threads)

"""Named training configurations: `flock-mj train --preset swarm` (flags refine a preset)."""

from __future__ import annotations

from typing import Any

LOITER_FREE_REWARD: dict[str, Any] = {"mutual_shape": "peaked", "mutual_amplitude": 1.0,
                                      "arrival_reward": 100.0, "crash_reward": -100.0}
"""The loitering-free reward (the swarm and Table 2 presets): eq. (3) pays at most 2 x 1 per
step (two Protocol I slots) against the step penalty of 3, so every step spent in formation
still costs at least 1 and arriving always beats loitering, whatever the flock size (eq. (3)
never sees more than two neighbours).
The default reward (amplitude 3) pays up to 6, so hovering for 500 steps out-earns arriving:
trained with it, some seeds never learn to arrive (the issue tracker's seed 2 of Protocol I)."""

MIXED_SIZES = (3, 5, 7)
"""The flock sizes of Table 2, which the table2_mixed presets draw each episode's K from."""


def _table2(protocol: str) -> dict[str, Any]:
    """The paper's protocol for `protocol`: the default TrainConfig (1000 episodes with 3 UAVs,
    the paper's MLP and 17-number state) with the loitering-free reward, the one change from
    the configuration of the earlier shipped policies. Protocol II ships with it; Protocol I
    ships with `_table2_mixed`, as one of five seeds of this one fell to 34.5 % at K = 7
    (docs/results/seeds_p1_k3.md). `flock_sizes` (3,) draws K = 3 every episode through the
    flock-size generator, as the runs behind the tables did (the default () takes
    task.num_uavs = 3 without a draw, a different random stream)."""
    return {"episodes": 1000, "flock_sizes": (3,),
            "task": {"protocol": protocol, "reward": LOITER_FREE_REWARD}}


def _table2_mixed(protocol: str) -> dict[str, Any]:
    """`_table2` with episodes drawing K from Table 2's sizes (Protocol I only: its one
    Protocol II run, stopped at episode 97, had not yet arrived once), so that 5 and 7 are no longer
    unseen (the paper trains with 3 only): the shipped Protocol I configuration, every one of
    its five seeds at 93 % or more at K = 7 (docs/results/seeds_p1_mixed.md). The replay grows
    with the mean flock size (5 against 3), so it still holds the same number of steps."""
    return {**_table2(protocol), "flock_sizes": MIXED_SIZES, "agent": {"replay_size": 50_000}}


PRESETS: dict[str, dict[str, Any]] = {
    "swarm": {
        "episodes": 700,
        "flock_sizes": (3, 5, 7, 10, 20),
        "task": {"protocol": "I", "num_neighbours": 6, "neighbour_radius": 100.0,
                 "reward": LOITER_FREE_REWARD},
        "agent": {"architecture": "deepsets", "hidden": (256, 256), "embed_size": 64,
                  "replay_size": 100_000, "learning_starts": 5_000},
    },
    "swarm_shielded": {
        "episodes": 700,
        "flock_sizes": (3, 5, 7, 10, 20, 50),
        "shield": "barrier",
        "task": {"protocol": "I", "num_neighbours": 6, "neighbour_radius": 100.0,
                 "reward": LOITER_FREE_REWARD},
        "agent": {"architecture": "deepsets", "hidden": (256, 256), "embed_size": 64,
                  "replay_size": 200_000, "learning_starts": 5_000, "smoothness": 1.0},
    },
    "table2_p1": _table2("I"),
    "table2_p2": _table2("II"),
    "table2_mixed_p1": _table2_mixed("I"),
}
"""Preset name -> nested TrainConfig values. No preset is the default TrainConfig (the
configuration of the earlier shipped policies, kept for the ablation tables)."""


def preset(name: str | None) -> dict[str, Any]:
    """The values of preset `name` ({} for None).

    Raises:
        ConfigError: unknown name (the message lists the presets).
    """
    from flock_mj.errors import ConfigError

    if name is None:
        return {}
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; allowed: {sorted(PRESETS)}")
    return PRESETS[name]


def merged(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """`override` on top of `base`, nested mappings merged key by key."""
    out = dict(base)
    for key, value in override.items():
        out[key] = merged(out[key], value) if isinstance(value, dict) and isinstance(
            out.get(key), dict) else value
    return out

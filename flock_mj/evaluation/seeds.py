"""Statistics across training seeds: per-seed Table 2 cells, mean, interquartile mean and a
bootstrap 95% interval per cell, and the rule that picks the seed to ship (and ships it).

Training the seeds is `agent.runs`; evaluating their policies is `study.evaluate_runs`.

The aggregates follow Agarwal et al. 2021 (rliable): the interquartile mean (IQM) is the mean of
the middle 50% of seeds (`scipy.stats.trim_mean(x, 0.25)`, as rliable computes it; with fewer
than 4 seeds nothing is trimmed and it equals the mean), and the intervals are percentile
bootstrap intervals over seeds (`scipy.stats.bootstrap`; rliable is not a dependency).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import stats

from flock_mj.agent.files import copy_atomic, write_atomic
from flock_mj.errors import ConfigError
from flock_mj.evaluation.cells import Cell

if TYPE_CHECKING:
    from flock_mj.agent.config import TrainConfig

SHIP_SIZE = 7
"""The flock size whose success decides which seed is shipped."""
SEED_METRICS = ("success_rate", "crash_rate")
"""Cell fields aggregated across seeds."""
LOWER_IS_BETTER = frozenset({"crash_rate", "collision_rate"})
"""Metrics whose worst seed is the one with the highest value."""
RESAMPLES = 10_000
"""Bootstrap resamples per interval."""


@dataclasses.dataclass(frozen=True)
class Aggregate:
    """One metric of one (K, protocol) cell across seeds."""

    num_uavs: int
    protocol: str
    metric: str
    values: dict[int, float]
    """Seed -> value."""
    mean: float
    iqm: float
    """Interquartile mean: mean of the middle 50% of seeds (rliable's IQM)."""
    mean_ci: tuple[float, float]
    """Percentile bootstrap 95% interval of the mean across seeds (NaN for one seed)."""
    iqm_ci: tuple[float, float]
    """Percentile bootstrap 95% interval of the IQM across seeds (NaN for one seed)."""
    worst_seed: int
    """The seed with the lowest value (the highest for `LOWER_IS_BETTER` metrics); on ties the
    smallest seed number."""


def iqm(values: Sequence[float]) -> float:
    """Interquartile mean: `trim_mean(values, 0.25)`, cutting int(n / 4) values off each end."""
    return float(stats.trim_mean(np.asarray(values, dtype=float), 0.25))


def bootstrap_ci(values: Sequence[float], statistic: Callable[..., Any] = np.mean,
                 confidence: float = 0.95, resamples: int = RESAMPLES, seed: int = 0
                 ) -> tuple[float, float]:
    """Percentile bootstrap interval of `statistic` over `values` (one value per seed).

    Args:
        statistic: vectorised, called as `statistic(sample, axis=-1)`.
        seed: seeds the resampling, so the same values always give the same interval.

    Returns:
        (low, high); (nan, nan) for fewer than two values, where no interval exists.
    """
    x = np.asarray(values, dtype=float)
    if x.size < 2:
        return (math.nan, math.nan)
    result = stats.bootstrap((x,), statistic, n_resamples=resamples, confidence_level=confidence,
                             method="percentile", random_state=np.random.default_rng(seed))
    ci = result.confidence_interval
    return (float(ci.low), float(ci.high))


def _trimmed(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.asarray(stats.trim_mean(x, 0.25, axis=axis))


def aggregate(values: Mapping[int, float], num_uavs: int, protocol: str, metric: str,
              seed: int = 0) -> Aggregate:
    """Mean, IQM and their bootstrap 95% intervals of `values` (seed -> value)."""
    if not values:
        raise ConfigError(f"no seeds to aggregate for {metric} at K={num_uavs}")
    x = list(values.values())
    sign = -1.0 if metric in LOWER_IS_BETTER else 1.0
    worst = min(values, key=lambda s: (sign * values[s], s))
    return Aggregate(num_uavs, protocol, metric, dict(values), float(np.mean(x)), iqm(x),
                     bootstrap_ci(x, np.mean, seed=seed), bootstrap_ci(x, _trimmed, seed=seed),
                     worst)


def shipped_seed(success: Mapping[int, float]) -> int:
    """The seed to ship: the median seed by K = 7 success on held-out cities, not the best.

    Seeds are ranked by (success, seed number) and the one at rank (n - 1) // 2 is chosen: the
    median for an odd number of seeds, the lower of the two middle ones for an even number; on
    ties the smaller seed number ranks lower. Shipping the median seed makes the shipped policy
    typical of its configuration rather than its luckiest run.

    Args:
        success: seed -> success rate at K = 7 (`SHIP_SIZE`).
    """
    if not success:
        raise ConfigError("shipped_seed needs at least one seed")
    ranked = sorted(success, key=lambda s: (success[s], s))
    return ranked[(len(ranked) - 1) // 2]


def seed_aggregates(cells: Mapping[int, Sequence[Cell]], seed: int = 0) -> list[Aggregate]:
    """Aggregates of every metric in `SEED_METRICS` for each (K, protocol) that all seeds share.

    Raises:
        ConfigError: the seeds were not evaluated on the same cells (same K, protocol, episodes
            and cities).
    """
    keyed = {s: {(c.num_uavs, c.protocol): c for c in cs} for s, cs in cells.items()}
    first = next(iter(keyed.values()))
    for s, by_key in keyed.items():
        if set(by_key) != set(first) or any(
                (c.episodes, c.seeds) != (first[k].episodes, first[k].seeds)
                for k, c in by_key.items()):
            raise ConfigError(f"seed {s} was evaluated on other cells than seed "
                              f"{next(iter(keyed))}; evaluate every seed the same way")
    return [aggregate({s: float(getattr(keyed[s][key], metric)) for s in keyed}, key[0], key[1],
                      metric, seed)
            for metric in SEED_METRICS for key in first]


def ship_choice(cells: Mapping[int, Sequence[Cell]]) -> int:
    """`shipped_seed` applied to evaluated cells: the median seed by K = 7 success."""
    success = {s: c.success_rate for s, cs in cells.items() for c in cs
               if c.num_uavs == SHIP_SIZE}
    if set(success) != set(cells):
        raise ConfigError(f"every seed needs a K={SHIP_SIZE} cell to choose the shipped seed; "
                          f"missing for seeds {sorted(set(cells) - set(success))}")
    return shipped_seed(success)


def percent(x: float) -> str:
    """A rate as the tables print it: "97.5%", "-" for NaN (no interval)."""
    return "-" if math.isnan(x) else f"{100 * x:.1f}%"


def seed_markdown(aggs: Sequence[Aggregate], shipped: int | None = None) -> str:
    """One Markdown table per metric: K, protocol, each seed, mean, IQM, 95% intervals, worst.
    """
    out = []
    for metric in dict.fromkeys(a.metric for a in aggs):
        rows = [a for a in aggs if a.metric == metric]
        seeds = list(rows[0].values)
        names = [f"seed {s}" + (" (median)" if s == shipped else "") for s in seeds]
        head = ["K", "protocol", *names, "mean [95% CI]", "IQM [95% CI]", "worst seed"]
        lines = [f"**{metric}** across {len(seeds)} seeds", "",
                 "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for a in rows:
            cols = [str(a.num_uavs), a.protocol, *(percent(a.values[s]) for s in seeds),
                    f"{percent(a.mean)} [{percent(a.mean_ci[0])}, {percent(a.mean_ci[1])}]",
                    f"{percent(a.iqm)} [{percent(a.iqm_ci[0])}, {percent(a.iqm_ci[1])}]",
                    f"{a.worst_seed} ({percent(a.values[a.worst_seed])})"]
            lines.append("| " + " | ".join(cols) + " |")
        out.append("\n".join(lines) + "\n")
    return "\n".join(out)


def write_seed_report(cells: Mapping[int, Sequence[Cell]], stem: str | Path, title: str = "",
                      extra: Mapping[str, Any] | None = None) -> tuple[Path, Path]:
    """Writes `stem`.md (the across-seed tables) and `stem`.json (per-seed cells, aggregates,
    shipped seed and `extra`), atomically; returns their paths."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    aggs = seed_aggregates(cells)
    shipped = ship_choice(cells) if all(
        any(c.num_uavs == SHIP_SIZE for c in cs) for cs in cells.values()) else None
    md, js = stem.with_suffix(".md"), stem.with_suffix(".json")
    write_atomic(md, (f"## {title}\n\n" if title else "") + seed_markdown(aggs, shipped))
    record = {"seeds": list(cells), "shipped_seed": shipped,
              "ship_rule": f"median seed by K={SHIP_SIZE} success (lower median if even)",
              "per_seed": {str(s): [dataclasses.asdict(c) for c in cs] for s, cs in cells.items()},
              "aggregates": [dataclasses.asdict(a) | {"values": {str(s): v for s, v in
                                                                  a.values.items()}}
                             for a in aggs],
              **(extra or {})}
    write_atomic(js, json.dumps(record, indent=1))
    return md, js


def ship(configs: Sequence[TrainConfig], cells: Mapping[int, Sequence[Cell]],
         dest: str | Path) -> int:
    """Copies the policy of `ship_choice(cells)` (the median seed by K = 7 success) to `dest`,
    atomically; returns that seed."""
    seed = ship_choice(cells)
    (source,) = [Path(c.run_dir) / "policy.pt" for c in configs if c.seed == seed]
    copy_atomic(source, dest)
    return seed

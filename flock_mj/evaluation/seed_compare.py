"""Two sets of training seeds compared, cell by cell: did a change to training move the learning
result, or is the gap between their across-seed tables what seeds alone give?

Each (K, protocol, metric) cell gets the difference of the two groups' means across seeds
(B - A), a percentile bootstrap 95 % interval of that difference (each group's seeds resampled
apart, `scipy.stats.bootstrap`; a zero-width interval means the resamples saw no spread, not
certainty) and the two-sided p-value of a permutation test of it
(`scipy.stats.permutation_test`, the seeds' group labels shuffled; exact, every arrangement
counted, while there are at most `PERMUTATIONS` of them). Two-sided is scipy's convention:
twice the smaller tail, at most 1 (with unequal group sizes this can differ from counting
|difference|). The smallest p an exact test can give is 2 / C(n_a + n_b, n_a): 0.33 for 2
against 2 seeds, 0.1 for 3 against 3. One value per seed, as in `evaluation.seeds`: a seed is
the unit, not an episode.

The groups are read from the JSON files `evaluation.seeds.write_seed_report` writes (what
`scripts/train_seeds.py` leaves); several files make one group, their seeds pooled.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from flock_mj.errors import ConfigError
from flock_mj.evaluation.seeds import RESAMPLES, SEED_METRICS, percent

PERMUTATIONS = 200_000
"""Arrangements of the group labels counted at most; up to this many the test is exact
(10 seeds against 10: 184,756), beyond it that many are drawn from a seeded generator."""

Key = tuple[int, str, str]
"""(K, protocol, metric)."""


@dataclasses.dataclass(frozen=True)
class Difference:
    """One metric of one (K, protocol) cell: group B against group A."""

    num_uavs: int
    protocol: str
    metric: str
    a: tuple[float, ...]
    """Group A's value per seed."""
    b: tuple[float, ...]
    mean_a: float
    mean_b: float
    difference: float
    """mean_b - mean_a."""
    difference_ci: tuple[float, float]
    """Percentile bootstrap 95 % interval of the difference, each group resampled apart."""
    p_value: float
    """Two-sided permutation test of the difference of means (twice the smaller tail, at most
    1; exact up to `PERMUTATIONS` arrangements)."""
    exact: bool
    """Whether `p_value` counted every arrangement of the labels."""


def _mean_gap(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.asarray(np.mean(y, axis=axis) - np.mean(x, axis=axis))


def arrangements(n_a: int, n_b: int) -> int:
    """How many ways the labels of n_a + n_b seeds split into groups of n_a and n_b."""
    return math.comb(n_a + n_b, n_a)


def compare(a: Sequence[float], b: Sequence[float], num_uavs: int, protocol: str, metric: str,
            seed: int = 0) -> Difference:
    """Group B's seeds against group A's on one cell.

    Args:
        a, b: one value per seed, at least two in each group; rates (`SEED_METRICS`) in [0, 1].
        seed: seeds the bootstrap (and the permutations where the test is not exact), so the
            same values always give the same interval and p-value.

    Raises:
        ConfigError: a group is not a flat list of at least two seeds' values, a value is
            not finite, or a rate is outside [0, 1].
    """
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    cell = f"{metric} at K={num_uavs}, protocol {protocol}"
    for name, v in (("A", x), ("B", y)):
        if v.ndim != 1 or v.size < 2:
            raise ConfigError(f"group {name} holds values of shape {v.shape} for {cell}; allowed: "
                              "one value per seed, at least 2 seeds per group")
        if not np.isfinite(v).all():
            raise ConfigError(f"group {name}'s {cell} is not finite: {v.tolist()}")
        if metric in SEED_METRICS and ((v < 0.0) | (v > 1.0)).any():
            raise ConfigError(f"group {name}'s {cell} has values {v.tolist()}; allowed: rates "
                              "in [0, 1] (not percent)")
    boot = stats.bootstrap((x, y), _mean_gap, n_resamples=RESAMPLES, method="percentile",
                           random_state=np.random.default_rng(seed))
    test = stats.permutation_test((x, y), _mean_gap, permutation_type="independent",
                                  alternative="two-sided", n_resamples=PERMUTATIONS,
                                  vectorized=True, random_state=np.random.default_rng(seed))
    # scipy counts every arrangement when they fit in n_resamples: read what it did.
    exact = test.null_distribution.size == arrangements(x.size, y.size)
    ci = boot.confidence_interval
    return Difference(num_uavs, protocol, metric, tuple(x.tolist()), tuple(y.tolist()),
                      float(x.mean()), float(y.mean()), float(y.mean() - x.mean()),
                      (float(ci.low), float(ci.high)), float(test.pvalue), exact)


def seed_values(paths: Sequence[str | Path]) -> dict[Key, list[float]]:
    """Per-seed values of every (K, protocol, metric) cell in seed-table JSON files, pooled
    over the files in order (each seed once: a seed in two files would count twice).

    Raises:
        ConfigError: a file cannot be read or is not a seed table, the files hold different
            cells, or a seed number appears in two of them.
    """
    pooled: dict[Key, dict[str, float]] = {}
    owner: dict[str, str | Path] = {}
    for i, path in enumerate(paths):
        try:
            text = Path(path).read_text()
        except OSError as e:
            raise ConfigError(f"cannot read {path}: {e}") from e
        try:
            record = json.loads(text)
            cells = {(int(g["num_uavs"]), str(g["protocol"]), str(g["metric"])):
                     {str(s): float(v) for s, v in g["values"].items()}
                     for g in record["aggregates"]}
        except (json.JSONDecodeError, KeyError, TypeError, AttributeError, ValueError) as e:
            raise ConfigError(f"{path} is not a seed table written by scripts/train_seeds.py "
                              f"or scripts/seed_table.py: {type(e).__name__}: {e}") from e
        if i and set(cells) != set(pooled):
            raise ConfigError(f"{path} holds other cells than {paths[0]}: "
                              f"{sorted(set(cells) ^ set(pooled))}")
        seeds = {s for values in cells.values() for s in values}
        repeated = sorted(seeds & set(owner))
        if repeated:
            raise ConfigError(f"seed(s) {repeated} of {path} are also in {owner[repeated[0]]}; "
                              "each seed may count once per group")
        owner.update(dict.fromkeys(seeds, path))
        for key, values in cells.items():
            pooled.setdefault(key, {}).update(values)
    return {key: list(values.values()) for key, values in pooled.items()}


def compare_groups(a: Mapping[Key, Sequence[float]], b: Mapping[Key, Sequence[float]],
                   metrics: Sequence[str] = SEED_METRICS) -> list[Difference]:
    """`compare` on every cell of `metrics` that both groups hold, by metric then K.

    Raises:
        ConfigError: no cell is shared.
    """
    keys = sorted((k for k in a if k in b and k[2] in metrics),
                  key=lambda k: (list(metrics).index(k[2]), k[0], k[1]))
    if not keys:
        raise ConfigError(f"the two groups share no cell of {list(metrics)}: "
                          f"A has {sorted(a)}, B has {sorted(b)}")
    return [compare(a[k], b[k], k[0], k[1], k[2]) for k in keys]


def _points(x: float) -> str:
    return f"{100 * x:+.1f}"


def comparison_markdown(diffs: Sequence[Difference], name_a: str = "A", name_b: str = "B") -> str:
    """One Markdown table per metric: K, protocol, each group's seeds and mean, the difference
    in percentage points with its interval, the permutation p-value."""
    out = []
    for metric in dict.fromkeys(d.metric for d in diffs):
        rows = [d for d in diffs if d.metric == metric]
        head = ["K", "protocol", f"{name_a}: seeds, mean", f"{name_b}: seeds, mean",
                f"{name_b} - {name_a} (points) [95% CI]", "p (permutation, two-sided)"]
        lines = [f"**{metric}**, {name_b} against {name_a}", "",
                 "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for d in rows:
            p = f"{d.p_value:.3f}" + ("" if d.exact else f" ({PERMUTATIONS:,} drawn)")
            lines.append("| " + " | ".join([
                str(d.num_uavs), d.protocol, f"{len(d.a)}, {percent(d.mean_a)}",
                f"{len(d.b)}, {percent(d.mean_b)}",
                f"{_points(d.difference)} [{_points(d.difference_ci[0])}, "
                f"{_points(d.difference_ci[1])}]", p]) + " |")
        out.append("\n".join(lines) + "\n")
    return "\n".join(out)


def comparison_record(diffs: Sequence[Difference], extra: Mapping[str, Any] | None = None
                      ) -> dict[str, Any]:
    """The JSON form of `compare_groups`' result."""
    return {"differences": [dataclasses.asdict(d) for d in diffs], **(extra or {})}

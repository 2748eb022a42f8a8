"""Size-aware classic flocking: Olfati-Saber's controller with gains picked by the flock size K.

The gains of `ClassicConfig` were tuned at K = 3, 5, 7 only (see `flock_mj.baselines.classic`).
`ScaledClassicFlocking` keeps them up to K = 7 and switches, piecewise constant in K, to gains
tuned at K = 10, 20 and 50 (`SCALED_GAINS`), so that the classic baseline is tuned as fairly at
scale as it is at K <= 7.

Tuning (scripts/tune_classic.py; task "navigate", default city; settings chosen on seeds
100-119, checked on 120-139; the evaluation seeds 200-249 and 1_000_000 on were never used;
about 4 minutes of CPU in all). Each cell: success rate / UAVs crashed per episode (buildings
and UAVs) / UAVs collided with another UAV per episode; r = sensing_radius, d =
desired_distance, every other gain the default.

    seeds 100-119                  K = 10            K = 20            K = 50
    defaults (r 80, d 20)          1.00 0.00 0.00    0.50 1.25 0.30    0.25 10.70 4.30
    r 40                           1.00 0.00 0.00    0.90 0.35 0.30    0.65  1.85 1.00
    d 30                           1.00 0.00 0.00    0.50 1.05 0.10    0.10  6.60 1.30
    phi_b 60                       0.85 0.20 0.00    0.40 2.25 0.50    0.25 11.40 3.20
    c1_alpha 0.1                   0.90 0.20 0.20    0.60 1.20 1.20    0.30  5.60 5.10
    c1_beta 10                     0.75 0.70 0.70    0.40 2.60 2.60    0.15 11.30 11.30
    cruise_speed 6                 0.90 0.20 0.20    0.45 1.45 1.00    0.25 12.35 5.45
    epsilon 100                    0.60 0.85 0.20    0.55 1.45 0.10    0.25  8.05 2.10
    r 30                           0.95 0.10 0.10    0.95 0.10 0.10    0.65  1.55 1.10
    r 50                           1.00 0.00 0.00    0.65 0.65 0.40    0.45  2.95 1.50
    r 40, d 25                     1.00 0.00 0.00    0.85 0.25 0.15    0.50  1.60 0.40
    r 40, c1_alpha 0.6             0.95 0.10 0.10    0.80 0.50 0.20    0.40  3.10 0.90
    r 40, c2_alpha 1               0.90 0.15 0.10    0.70 0.60 0.30    0.25  3.60 1.40
    r 40, c1_beta 1.5              0.60 0.60 0.00    0.25 1.45 0.00    0.05  6.20 0.80
    r 40, phi_b 40                 0.90 0.15 0.10    0.80 0.45 0.20    0.60  2.45 0.70
    r 40, epsilon 10               1.00 0.00 0.00    0.80 0.40 0.30    0.65  1.80 1.50
    r 25                                             0.90 0.40 0.40    0.70  1.30 1.00
    r 35                                             0.95 0.10 0.10    0.60  1.60 1.00
    r 30, phi_b 40                                   0.80 0.50 0.30    0.65  2.00 0.80
    r 30, d 25                                       0.95 0.05 0.00    0.70  1.20 0.80
    r 30, epsilon 10                                 0.90 0.30 0.30    0.75  1.55 1.50
    r 30, cruise_speed 6                             0.90 0.25 0.20    0.70  1.20 1.00
    r 30, c2_alpha 0.25                              0.90 0.20 0.20    0.70  2.20 1.90
    r 30, c1_alpha 0.6                               0.75 0.50 0.10    0.55  2.00 0.70
    seeds 120-139
    defaults                       0.90 0.20 0.20    0.45 1.75 0.80    0.25  9.30 4.15
    r 40                           1.00 0.00 0.00    0.90 0.15 0.10    0.80  0.90 0.60
    r 30                           1.00 0.00 0.00    1.00 0.00 0.00    0.75  0.80 0.60
    r 30, d 25                     1.00 0.00 0.00    0.90 0.10 0.00    0.75  0.80 0.30

The sensing radius is what matters: with r = 80 m a UAV at the edge of a large flock is pulled
in by every flockmate it sees, the flock packs (most crashes come in a burst where it squeezes
between buildings, far from the target) and UAVs are pushed into walls and one another; a
shorter radius lets the flock part around buildings, at the price of cohesion (0.87-0.91
at r = 80, 0.70-0.74 at the chosen gains, 50 m proximity graph). The chosen rows, on all of
seeds 100-139 (40 per size), against the defaults:

    seeds 100-139                  K = 10            K = 20            K = 50
    defaults                       0.95 0.10 0.10    0.47 1.50 0.55    0.25 10.00 4.22
    classic_scaled                 1.00 0.00 0.00    0.97 0.05 0.05    0.72  1.00 0.55

K = 10: r = 40 (tied with the defaults at 1.00 on seeds 100-119; 1.00 against 0.90 on
120-139). K = 20: r = 30 (0.95 on 100-119, tied with r 35 and r 30 d 25; best on 120-139).
K = 50: r = 30, d = 25 (co-best on both halves, fewest crashes and collisions). 20 seeds give
a standard error near 0.1 on a rate of 0.7, so settings within about 0.15 of each other are
not told apart. Commands:

    nice -n 5 .venv/bin/python scripts/tune_classic.py --sizes 10 20 50 --seeds 100 120 \
        --settings "" sensing_radius=40 desired_distance=30 phi_b=60 c1_alpha=0.1 \
        c1_beta=10 cruise_speed=6 epsilon=100
    nice -n 5 .venv/bin/python scripts/tune_classic.py --sizes 10 20 50 --seeds 100 120 \
        --settings sensing_radius=30 sensing_radius=50 sensing_radius=40,desired_distance=25 \
        sensing_radius=40,c1_alpha=0.6 sensing_radius=40,c2_alpha=1 \
        sensing_radius=40,c1_beta=1.5 sensing_radius=40,phi_b=40 sensing_radius=40,epsilon=10
    nice -n 5 .venv/bin/python scripts/tune_classic.py --sizes 20 50 --seeds 100 120 \
        --settings sensing_radius=25 sensing_radius=35 sensing_radius=30,phi_b=40 \
        sensing_radius=30,desired_distance=25 sensing_radius=30,epsilon=10 \
        sensing_radius=30,cruise_speed=6 sensing_radius=30,c2_alpha=0.25 \
        sensing_radius=30,c1_alpha=0.6
    nice -n 5 .venv/bin/python scripts/tune_classic.py --sizes 10 20 50 --seeds 120 140 \
        --settings "" sensing_radius=40 sensing_radius=30 sensing_radius=30,desired_distance=25
    nice -n 5 .venv/bin/python scripts/tune_classic.py --sizes 10 20 50 --seeds 100 140 \
        --settings ""                      # the defaults row
    nice -n 5 .venv/bin/python scripts/tune_classic.py --sizes 10 20 50 --seeds 100 140 \
        --start scaled --settings ""       # the classic_scaled row
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from flock_mj.baselines.classic import ClassicConfig, ClassicFlocking
from flock_mj.config import check_int, field_names
from flock_mj.errors import ConfigError

SCALED_GAINS: tuple[tuple[int, Mapping[str, float]], ...] = (
    (8, {"sensing_radius": 40.0}),
    (15, {"sensing_radius": 30.0}),
    (32, {"sensing_radius": 30.0, "desired_distance": 25.0}),
)
"""(smallest K, gains) rows in increasing K: a flock of K UAVs flies with the `ClassicConfig`
defaults overridden by the gains of the last row whose smallest K is <= K, and with the
defaults alone below the first row (K <= 7). The rows were tuned at K = 10, 20, 50; the
thresholds sit near the geometric means of neighbouring tuned sizes (7 and 10, 10 and 20,
20 and 50)."""


def scaled_config(num_uavs: int,
                  table: tuple[tuple[int, Mapping[str, float]], ...] = SCALED_GAINS
                  ) -> ClassicConfig:
    """The gains `ScaledClassicFlocking` uses for a flock of `num_uavs` UAVs.

    Args:
        num_uavs: K >= 1.
        table: (smallest K, gains) rows in increasing K, as `SCALED_GAINS`.

    Raises:
        ConfigError: K < 1, rows out of order, or a gain `ClassicConfig` lacks or rejects.
    """
    check_int("ScaledClassicFlocking", "num_uavs", num_uavs, 1)
    starts = [start for start, _ in table]
    if starts != sorted(set(starts)):
        raise ConfigError(f"scaled gain table rows must have increasing smallest K; got {starts}")
    gains: Mapping[str, float] = {}
    for start, row in table:
        if num_uavs >= start:
            gains = row
    unknown = sorted(set(gains) - set(field_names(ClassicConfig)))
    if unknown:
        raise ConfigError(f"unknown ClassicConfig gain(s) {unknown}; allowed: "
                          f"{field_names(ClassicConfig)}")
    return dataclasses.replace(ClassicConfig(), **gains)


class ScaledClassicFlocking:
    """`ClassicFlocking` with the gains of `scaled_config(K)`, K read off each observation.

    Args:
        table: (smallest K, gains) rows, as `SCALED_GAINS` (the default).

    Raises:
        ConfigError: a bad table (checked on the first flock of each size).
    """

    def __init__(self, table: tuple[tuple[int, Mapping[str, float]], ...] = SCALED_GAINS):
        self.table = table
        self._by_size: dict[int, ClassicFlocking] = {}

    def controller(self, num_uavs: int) -> ClassicFlocking:
        """The `ClassicFlocking` that flies a flock of `num_uavs` UAVs (built once per K)."""
        if num_uavs not in self._by_size:
            self._by_size[num_uavs] = ClassicFlocking(scaled_config(num_uavs, self.table))
        return self._by_size[num_uavs]

    def __call__(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """(K, 2) steering (rad) and throttle (m/s) from one observation of the flock."""
        return self.controller(len(obs["position"]))(obs)

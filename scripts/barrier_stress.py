"""Collision counts with and without the barrier filter over random adversarial starts: the
scenarios of tests/test_barrier.py, with more seeds (about 3 min on 2 cores). Prints the table of
docs/safety_filter.md.

    .venv/bin/python scripts/barrier_stress.py
"""

import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
import test_barrier as tb

from flock_mj.baselines.controllers import RandomController
from flock_mj.safety.barrier import BarrierFilter

UAV = tb.UAV
tot: dict[str, list[float]] = {}


def add(name, raw, filt, runs):
    r = tot.setdefault(name, [0, 0, 0, 0])
    r[0] += raw[0]
    r[1] += raw[1]
    r[2] += filt[0] + filt[1]
    r[3] += runs



t0 = time.time()
rng = np.random.default_rng(123)
for _ in range(40):  # head-on pairs at 10 m/s
    d, off = rng.uniform(93.5, 300.0), rng.uniform(-5.0, 5.0)
    pos = np.array([[300.0, 400.0], [300.0 + d, 400.0 + off]])
    args = (pos, np.array([0.0, math.pi]), np.array([10.0, 10.0]))
    raw = tb.fly(tb.open_world(2), tb.at_nearest_uav, *args)
    filt = tb.fly(tb.open_world(2), BarrierFilter(tb.at_nearest_uav, UAV), *args)
    add("head-on pairs (2 UAVs)", raw[:2], filt[:2], 1)
print("pairs done", time.time() - t0, flush=True)
for k in (20, 50):
    for seed in range(100, 104):
        centre = np.array([400.0, 400.0])
        start = tb.crowd(np.random.default_rng(seed), k, centre, 150.0 + 2 * k)
        for adv in (tb.at_point(centre), tb.at_nearest_uav):
            raw = tb.fly(tb.open_world(k), adv, *start)
            filt = tb.fly(tb.open_world(k), BarrierFilter(adv, UAV), *start)
            add(f"crowds of {k} converging", raw[:2], filt[:2], 1)
    print("crowd", k, "done", time.time() - t0, flush=True)
for seed in range(100, 110):
    make = tb.city_world(20, seed)
    tall, side = tb.tall_buildings(make)
    start = tb.aimed_at_buildings(np.random.default_rng(seed), tall, 20, side)
    adv = tb.at_nearest_building(tall)
    raw = tb.fly(make, adv, *start)
    filt = tb.fly(make, BarrierFilter(adv, UAV), *start)
    add("20 UAVs aimed at buildings", raw[:2], filt[:2], 1)
    rnd = RandomController(seed=seed)
    raw = tb.fly(make, RandomController(seed=seed), *start)
    filt = tb.fly(make, BarrierFilter(rnd, UAV), *start)
    add("20 UAVs at random in a city", raw[:2], filt[:2], 1)
print("cities done", time.time() - t0, flush=True)
for name, (wall, uav, filt, runs) in tot.items():
    print(f"{name:32s} runs {runs:3d}  unfiltered: {wall} UAVs into buildings, {uav} into "
          f"UAVs;  filtered: {filt} crashed")

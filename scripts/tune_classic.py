"""Grid search over ClassicFlocking gains on "navigate": success, crashes, collisions, cohesion.

    nice -n 10 .venv/bin/python scripts/tune_classic.py --sizes 3 5 7 --seeds 100 140 \
        --grid c1_beta=0.5,1,2 c1_gamma=1,2

Every setting is the default `ClassicConfig` with the grid's values put in; each line prints
the setting and, per flock size, the success rate, the crashed and collided UAVs per episode,
and the mean cohesion. Keep seeds 200-249 and 1_000_000 on for evaluation.
"""

from __future__ import annotations

import argparse
import itertools
import math
import time

import numpy as np

import flock_mj
from flock_mj.evaluation.rollout import run_episode


def parse_grid(items: list[str]) -> dict[str, list[float]]:
    """["c1_beta=0.5,1", ...] -> {"c1_beta": [0.5, 1.0], ...}."""
    grid: dict[str, list[float]] = {}
    for item in items:
        name, _, values = item.partition("=")
        if not values:
            raise SystemExit(f"bad --grid item {item!r}; expected name=v1,v2,...")
        grid[name] = [float(v) for v in values.split(",")]
    return grid


def evaluate(gains: dict[str, float], num_uavs: int, seeds: range, task: str) -> dict[str, float]:
    """Mean episode metrics of ClassicFlocking(**gains) over `seeds`."""
    policy = flock_mj.load_policy("classic", **gains)
    results = [run_episode(flock_mj.load(task, {"num_uavs": num_uavs, "random": s}), policy, s)[0]
               for s in seeds]
    cohesion = [r.cohesion for r in results if not math.isnan(r.cohesion)]
    return {"success": float(np.mean([r.success for r in results])),
            "crashed": float(np.mean([r.crashed for r in results])),
            "collided": float(np.mean([r.collided for r in results])),
            "cohesion": float(np.mean(cohesion)) if cohesion else math.nan,
            "steps": float(np.mean([r.steps for r in results]))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="navigate")
    parser.add_argument("--sizes", type=int, nargs="+", default=[3])
    parser.add_argument("--seeds", type=int, nargs=2, default=[100, 140], metavar=("FIRST", "END"))
    parser.add_argument("--grid", nargs="*", default=[], help="name=v1,v2,... (ClassicConfig)")
    args = parser.parse_args()
    grid = parse_grid(args.grid)
    seeds = range(*args.seeds)
    start = time.perf_counter()
    for values in itertools.product(*grid.values()):
        gains = dict(zip(grid, values, strict=True))
        parts = [" ".join(f"{k}={v:g}" for k, v in gains.items()) or "defaults"]
        for k in args.sizes:
            m = evaluate(gains, k, seeds, args.task)
            parts.append(f"K={k}: success {m['success']:.2f} crashed {m['crashed']:.2f} "
                         f"collided {m['collided']:.2f} cohesion {m['cohesion']:.2f} "
                         f"steps {m['steps']:.0f}")
        print(" | ".join(parts), flush=True)
    print(f"{len(seeds)} seeds per size, {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()

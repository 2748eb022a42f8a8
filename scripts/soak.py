"""Soak test: many episodes in one process, printing resident memory every 1,000 episodes.

    python scripts/soak.py [--episodes 10000] [--num-uavs 7] [--policy greedy]

Growth after warm-up (from the first report to the last) must stay under 5%; the script exits
non-zero if it does not.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time

import flock_mj
from flock_mj.evaluation.rollout import run_episode


def rss_mib() -> float:
    """Resident set size now, MiB (from /proc; ru_maxrss would give the peak)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10_000)
    parser.add_argument("--num-uavs", type=int, default=7)
    parser.add_argument("--policy", default="greedy")
    parser.add_argument("--every", type=int, default=1_000)
    args = parser.parse_args()
    env = flock_mj.load("navigate", {"num_uavs": args.num_uavs, "random": 0})
    policy = flock_mj.load_policy(args.policy)
    reports = []
    t0 = time.perf_counter()
    for episode in range(1, args.episodes + 1):
        run_episode(env, policy, seed=episode)
        if episode % args.every == 0:
            reports.append(rss_mib())
            print(f"episode {episode:>6}: RSS {reports[-1]:.1f} MiB, "
                  f"{time.perf_counter() - t0:.0f} s", flush=True)
    if len(reports) >= 2:
        growth = reports[-1] / reports[0] - 1
        print(f"growth after warm-up: {100 * growth:+.2f}% (limit 5%)")
        sys.exit(0 if growth < 0.05 else 1)


if __name__ == "__main__":
    main()

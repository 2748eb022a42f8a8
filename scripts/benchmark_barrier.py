"""Time one barrier-filter call with the compiled building certificate against its numpy
reference, side by side on the same observations (a flock flying random actions in a city):

    .venv/bin/python scripts/benchmark_barrier.py --sizes 3 20 50
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import flock_mj
from flock_mj.env.uav import UavConfig
from flock_mj.safety import certificate
from flock_mj.safety.barrier import BarrierFilter


def _reference(ranges: np.ndarray, directions: np.ndarray, lengths: np.ndarray,
               geometry: certificate.Geometry) -> np.ndarray:
    """`certificate.certified` computed by its numpy reference."""
    return certificate.certified_reference(ranges, directions, lengths, geometry)[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", type=int, default=[3, 20, 50])
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    compiled = certificate.certified
    print("| K | compiled (ms/call) | numpy reference (ms/call) | ratio |\n|---|---|---|---|")
    for k in args.sizes:
        env = flock_mj.load("navigate", {"num_uavs": k, "num_neighbours": 6, "random": 1})
        shield = BarrierFilter(None, UavConfig(), neighbour_radius=100.0)
        rng = np.random.default_rng(0)
        ts, calls = env.reset(), []
        for _ in range(args.steps):
            if ts.last():
                ts = env.reset()
            nominal = rng.uniform(-1, 1, (k, 2)) * np.array([np.pi / 4, 1.0])
            calls.append((ts.observation, nominal))
            ts = env.step(shield.filter(ts.observation, nominal))
        times = {}
        for name, fn in (("compiled", compiled), ("reference", _reference)):
            certificate.certified = fn  # barrier.py calls it through the module
            shield.filter(*calls[0])  # compile / warm up
            t0 = time.perf_counter()
            for _ in range(args.repeats):
                for obs, nominal in calls:
                    shield.filter(obs, nominal)
            times[name] = (time.perf_counter() - t0) / (args.repeats * len(calls)) * 1e3
        certificate.certified = compiled
        print(f"| {k} | {times['compiled']:.2f} | {times['reference']:.2f} | "
              f"{times['reference'] / times['compiled']:.1f}x |")


if __name__ == "__main__":
    main()

"""The barrier filter's cost per call, side by side on the same observations (a random flock
flying through the filter in a city, one episode of up to `--steps` steps per size):

- `BarrierFilter.filter`: compiled (`safety.barrier_kernel`, the building certificate inside);
- `filter_reference`: its numpy statement, calling the compiled certificate (as the filter
  did until 2026-12-25, when the certificate itself also became faster, so this column is
  faster than that filter was);
- `filter_reference` with the certificate's numpy statement as well (the filter as first
  written).

Each is timed for the neighbour slots (training's shield) and for every flockmate in range
(`load_policy`'s shielded policies), interleaved round by round. The script counts the calls
on which the compiled filter decides as each numpy statement does (the same operations, so
all of them for the first; the numpy certificate may differ at a rounding tie,
`tests/test_certificate.py`).

    .venv/bin/python scripts/benchmark_barrier.py --sizes 3 20 50
"""

from __future__ import annotations

import argparse
import functools
from collections.abc import Callable
from typing import Any

import numpy as np
from benchmarks import interleaved

import flock_mj
from flock_mj.env.uav import UavConfig
from flock_mj.policy_api import Observation
from flock_mj.safety import certificate
from flock_mj.safety.barrier import BarrierFilter, Decision

Calls = list[tuple[Observation, np.ndarray]]
SOURCES: dict[str, dict[str, Any]] = {
    "slots": {"neighbour_radius": 100.0},
    "every flockmate": {"neighbour_source": "position"},
}


class NumpyCertificate(BarrierFilter):
    """The filter with the building certificate's numpy statement."""

    def certified(self, ranges: np.ndarray, directions: np.ndarray, lengths: np.ndarray
                  ) -> np.ndarray:
        return certificate.certified_reference(ranges, directions, lengths,
                                               self.certificate_geometry)[0]


def flight(k: int, steps: int, shield: BarrierFilter) -> Calls:
    """The filter's calls over one episode of a random flock flying through `shield`."""
    env = flock_mj.load("navigate", {"num_uavs": k, "num_neighbours": 6, "random": 1})
    rng = np.random.default_rng(0)
    ts = env.reset()
    calls: Calls = []
    for _ in range(steps):
        if ts.last():
            break
        nominal = rng.uniform(-1, 1, (k, 2)) * np.array([np.pi / 4, 1.0])
        obs = {key: np.array(value) for key, value in ts.observation.items()}
        calls.append((obs, nominal))
        ts = env.step(shield.filter(obs, nominal))
    return calls


def every_call(decide: Callable[[Observation, np.ndarray], Decision], calls: Calls) -> None:
    """`decide` on each recorded call (what one timed round runs)."""
    for obs, nominal in calls:
        decide(obs, nominal)


def same(a: Decision, b: Decision) -> bool:
    """Whether two decisions agree in every field, bit for bit."""
    return all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", type=int, default=[3, 20, 50])
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    print(f"ms per call, median of {args.rounds} interleaved rounds\n\n"
          "| K | flockmates | calls | compiled | numpy, compiled certificate | all numpy | "
          "same decisions |\n|---|---|---|---|---|---|---|")
    for k in args.sizes:
        for source, kwargs in SOURCES.items():
            shield = BarrierFilter(None, UavConfig(), **kwargs)
            slow = NumpyCertificate(None, UavConfig(), **kwargs)
            calls = flight(k, args.steps, shield)
            fns = {"compiled": shield.decide, "numpy": shield.filter_reference,
                   "all numpy": slow.filter_reference}
            t = interleaved({name: functools.partial(every_call, fn, calls)
                             for name, fn in fns.items()}, 1, args.rounds)
            ms = {name: t[name] / len(calls) * 1e3 for name in fns}
            agree = sum(same(shield.decide(o, n), shield.filter_reference(o, n))
                        for o, n in calls)
            agree_all = sum(same(shield.decide(o, n), slow.filter_reference(o, n))
                            for o, n in calls)
            print(f"| {k} | {source} | {len(calls)} | {ms['compiled']:.3f} | "
                  f"{ms['numpy']:.3f} ({ms['numpy'] / ms['compiled']:.1f}x) | "
                  f"{ms['all numpy']:.3f} ({ms['all numpy'] / ms['compiled']:.1f}x) | "
                  f"{agree} / {agree_all} of {len(calls)} |")


if __name__ == "__main__":
    main()

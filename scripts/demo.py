"""Fly the shipped Protocol I policy with 7 UAVs through a fresh city: MP4, recording and Fig. 2."""

from __future__ import annotations

import argparse

from flock_mj.viz.gl import select_backend


def main() -> None:
    from flock_mj.viz.demo import DEMO_SEED

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--policy", default="protocol1")
    parser.add_argument("--num-uavs", type=int, default=7)
    parser.add_argument("--seed", type=int, default=DEMO_SEED, help="picks the city")
    parser.add_argument("--out", default="out/demo")
    parser.add_argument("--rays", action="store_true", help="draw rangefinder rays")
    args = parser.parse_args()
    backend = select_backend()  # may re-execute this script with another MUJOCO_GL
    print(f"rendering with MUJOCO_GL={backend}")
    from flock_mj.viz.demo import run_demo

    run_demo(args.out, args.policy, args.num_uavs, args.seed, rays=args.rays)


if __name__ == "__main__":
    main()

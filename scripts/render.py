"""Render one episode of a policy to MP4 (top and/or follow view), optionally saving its recording.

    python scripts/render.py --policy protocol1 --num-uavs 7 --seed 0 --out out/video.mp4
    python scripts/render.py --policy greedy --camera top --rays --record out/episode.npz
"""

from __future__ import annotations

import argparse

from flock_mj.viz.gl import select_backend


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="protocol1",
                        help="greedy, random, classic, protocol1, protocol2 or a checkpoint path")
    parser.add_argument("--task", default="navigate", help="navigate or navigate_open")
    parser.add_argument("--num-uavs", type=int, default=7)
    parser.add_argument("--protocol", choices=["I", "II"], default=None,
                        help="default: the policy's training protocol (I for scripted ones)")
    parser.add_argument("--seed", type=int, default=0, help="picks the city")
    parser.add_argument("--camera", choices=["both", "top", "follow"], default="both")
    parser.add_argument("--width", type=int, default=640, help="pixels of each view")
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--fps", type=float, default=10.0)
    parser.add_argument("--max-steps", type=int, default=None)
    parser.add_argument("--rays", action="store_true", help="draw rangefinder rays")
    parser.add_argument("--no-trail", action="store_true")
    parser.add_argument("--no-caption", action="store_true",
                        help="no step / outcome / policy caption on the frames")
    parser.add_argument("--out", default="out/video.mp4")
    parser.add_argument("--record", default=None, help="also save the Recording (.npz) here")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args()
    backend = select_backend()  # may re-execute this script with another MUJOCO_GL

    from flock_mj.evaluation.runner import policy_env
    from flock_mj.policies import load_policy
    from flock_mj.viz.rendering import render_episode

    env = policy_env(args.policy, args.task, args.num_uavs, args.protocol, args.seed)
    result, recording = render_episode(
        env, load_policy(args.policy), args.out, camera=args.camera, width=args.width,
        height=args.height, fps=args.fps, max_steps=args.max_steps, show_rays=args.rays,
        trail=not args.no_trail, progress=not args.quiet, seed=args.seed,
        label=None if args.no_caption else args.policy)
    if args.record:
        recording.save(args.record)
    print(f"{args.out} ({backend}): {result.steps} steps, {result.arrived}/{result.num_uavs} "
          f"arrived, {result.crashed} crashed, success={result.success}"
          + (f"; recording {args.record}" if args.record else ""))


if __name__ == "__main__":
    main()

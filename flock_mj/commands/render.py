"""Render one episode of a policy to MP4 (top and/or follow view), optionally saving its
recording (.npz, for `scripts/plot_figures.py`).

    flock-mj render --policy protocol1 --num-uavs 7 --seed 0 --out out/video.mp4
    flock-mj render --policy greedy --camera top --rays --record out/episode.npz
    flock-mj render --policy swarm --num-uavs 50 --seed 1000000 --out out/swarm50.mp4
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from flock_mj.commands.common import (
    POLICY_NAMES,
    PROTOCOL_NAMES,
    TASK_NAMES,
    check_out_files,
    command_parser,
)
from flock_mj.errors import ConfigError
from flock_mj.viz.gl import select_backend

CAMERAS = ("both", "top", "follow")


def build_parser() -> argparse.ArgumentParser:
    parser = command_parser("render", __doc__)
    parser.add_argument("--policy", default="protocol1",
                        help=f"a controller name ({', '.join(POLICY_NAMES)}) or a policy file "
                             "(.pt, .onnx)")
    parser.add_argument("--task-name", default="navigate", choices=TASK_NAMES,
                        help="the registered task")
    parser.add_argument("--num-uavs", type=int, default=7, help="flock size")
    parser.add_argument("--protocol", choices=PROTOCOL_NAMES, default=None,
                        help="observation protocol; default: the policy's training protocol "
                             "(I for scripted ones)")
    parser.add_argument("--seed", type=int, default=0, help="picks the city")
    parser.add_argument("--camera", choices=CAMERAS, default="both", help="the view(s)")
    parser.add_argument("--width", type=int, default=640, help="pixels of each view")
    parser.add_argument("--height", type=int, default=480, help="pixels of each view")
    parser.add_argument("--fps", type=float, default=10.0, help="frames per second")
    parser.add_argument("--max-steps", type=int, default=None,
                        help="stop after this many steps (default: the time limit)")
    parser.add_argument("--rays", action="store_true", help="draw rangefinder rays")
    parser.add_argument("--no-trail", action="store_true", help="no trail behind each UAV")
    parser.add_argument("--no-caption", action="store_true",
                        help="no step / outcome / policy caption on the frames")
    parser.add_argument("--out", default="out/video.mp4", help="the MP4 to write")
    parser.add_argument("--record", default=None, help="also save the Recording (.npz) here")
    parser.add_argument("--frame", type=int, default=None, metavar="STEP",
                        help="also save the frame after step STEP (0: the reset) as a PNG")
    parser.add_argument("--frame-out", default=None, metavar="PNG",
                        help="where --frame goes (default: OUT with .png)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    check_out_files([args.out], "--out")
    if args.record:
        check_out_files([args.record], "--record")
    frame_out = args.frame_out or str(Path(args.out).with_suffix(".png"))
    if args.frame is not None:
        if args.frame < 0 or (args.max_steps is not None and args.frame > args.max_steps):
            limit = f"0 to --max-steps ({args.max_steps})" if args.max_steps is not None \
                else ">= 0 (at most the episode's last step)"
            raise ConfigError(f"--frame {args.frame}: allowed {limit}")
        check_out_files([frame_out], "--frame-out")
    backend = select_backend()  # may re-execute this process with another MUJOCO_GL

    from flock_mj.evaluation.jobs import policy_env
    from flock_mj.policies import load_policy
    from flock_mj.viz.rendering import render_episode

    env = policy_env(args.policy, args.task_name, args.num_uavs, args.protocol, args.seed)
    result, recording = render_episode(
        env, load_policy(args.policy), args.out, camera=args.camera, width=args.width,
        height=args.height, fps=args.fps, max_steps=args.max_steps, show_rays=args.rays,
        trail=not args.no_trail, progress=not args.quiet, seed=args.seed,
        label=None if args.no_caption else args.policy)
    if args.record:
        recording.save(args.record)
    if args.frame is not None:
        from flock_mj.viz.rendering import save_frame

        print(f"frame {args.frame}: {save_frame(args.out, args.frame, frame_out)}")
    print(f"{args.out} ({backend}): {result.steps} steps, {result.arrived}/{result.num_uavs} "
          f"arrived, {result.crashed} crashed, success={result.success}"
          + (f"; recording {args.record}" if args.record else ""))
    return 0

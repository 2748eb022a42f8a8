"""Benchmarks env.step and the vector env against MuJoCo's bare sensing call, and reset.

    python scripts/benchmark_env.py [--sizes 3 7 20 50] [--steps 2000] [--policy greedy]
        [--num-envs 64] [--only {all,step,floor,stages,reset}] [--resets 200] [--vmas]

For each K it loads the default "navigate" city and times, interleaved in rounds: `env.step`
(actions computed outside the timed call; resets at episode ends are not timed), the sensing a
step does (`physics.sense()`: `mj_kinematics` and the ray kernel of `flock_mj.env.rays`, one
`mj_multiRay` per UAV), and MuJoCo's rangefinder sensors on the same compiled model
(`mj_kinematics + mj_sensorPos`, the definition of the distances). step/sense is env.step over
the sensing it uses; rays/sensors the kernel's speed-up over the sensors.
Then `load_vector` with `--num-envs` environments on two threads, random actions, resets
included (an environment whose episode ended restarts inside the timed step).

--vmas adds VMAS's `navigation` scenario (`pip install -e ".[bench]"`) in the same run: 256
batched environments of K agents on the CPU, random actions, an episode limit of 100 steps with
every finished environment reset inside the timed loop (`reset()` when all finished at once,
`reset_at(i)` otherwise), its torch on this process's threads; it prints VMAS's UAV-steps/s
beside the vector env's and their ratio.

The floor table (`--only floor` prints it alone): the vector env of `--num-envs` flocks on one
thread, greedy actions, stepped with every flock running (a flock whose episode ended is
restarted with `restart(b)` before the timed call, so restarts are left out), against the
sensing kernel that step runs (`rays.sense_steps` over the same flocks, one compiled call, with
time steps of 0 so that d.time stays as it is), called back to back: µs per flock-step of each
and their ratio, the vector env's distance from its sensing floor. Each K runs
`8 * --steps / --num-envs` vector steps (250 at the defaults), in `--rounds` rounds.

The stages table (`--only stages` prints it alone): the same vector env, its flocks stepped
stage by stage with the functions its step runs, each timed apart: the flight kernel
(`kernels.advance_batch`), the rays (`rays.sense_steps`), the settle kernel
(`kernels.settle_batch`; the step runs the three flock by flock in `kernels.step_batch`), and
the rest of `step` (`step(actions, active=none)`, a call that steps no flock: the action check,
the step types, the observation), in µs per flock-step. A flock with no UAV flying is
restarted outside the timing; one past its episode's step limit flies on.

The reset table (`--only reset` prints it alone): median µs of `env.reset()` and of a vector
environment's `restart(b)` (8 environments, cycling b) over `--resets` calls each, interleaved
in rounds; of which the sensing at the start pose (`physics.sense()` once more right after
each reset, the MuJoCo work a reset cannot avoid) and drawing the city
(`generate_city` alone).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Mapping

import dm_env
import mujoco
import numpy as np
from numba.typed import List

import flock_mj
from flock_mj.baselines.controllers import GreedyController, RandomController
from flock_mj.env import kernels, rays
from flock_mj.env.mjcf import STATIC_FRAMES
from flock_mj.env.suite import FlockEnvironment
from flock_mj.env.vector import FlockVectorEnv
from flock_mj.env.world import generate_city

Policy = Callable[[Mapping[str, np.ndarray]], np.ndarray]


def time_steps(env: FlockEnvironment, policy: Policy, ts: dm_env.TimeStep, n: int
               ) -> tuple[float, dm_env.TimeStep]:
    """Seconds spent inside `n` env.step calls; resets at episode ends are left out."""
    total = 0.0
    for _ in range(n):
        if ts.last():
            ts = env.reset()
        action = policy(ts.observation)
        t0 = time.perf_counter()
        ts = env.step(action)
        total += time.perf_counter() - t0
    return total, ts


def time_rays(env: FlockEnvironment, n: int) -> float:
    """Seconds for `n` of the step's own sensing calls (`physics.sense`)."""
    sense = env.physics.sense
    t0 = time.perf_counter()
    for _ in range(n):
        sense()
    return time.perf_counter() - t0


def time_sensing(env: FlockEnvironment, n: int) -> float:
    """Seconds for `n` bare MuJoCo sensor calls on the environment's current model."""
    m, d = env.physics.model.ptr, env.physics.data.ptr
    kinematics, sensor_pos = mujoco.mj_kinematics, mujoco.mj_sensorPos
    t0 = time.perf_counter()
    for _ in range(n):
        kinematics(m, d)
        sensor_pos(m, d)
    return time.perf_counter() - t0


def benchmark(num_uavs: int, steps: int, rounds: int, policy_name: str, seed: int
              ) -> dict[str, float]:
    env = flock_mj.load("navigate", {"random": seed, "num_uavs": num_uavs})
    uav = env.task.config.uav
    policy: Policy = (GreedyController(max_steer=uav.max_steer, max_throttle=uav.max_throttle)
                      if policy_name == "greedy" else RandomController(seed, uav.max_steer,
                                                                       uav.max_throttle))
    reset_s = []
    for _ in range(5):
        t0 = time.perf_counter()
        ts = env.reset()
        reset_s.append(time.perf_counter() - t0)
    _, ts = time_steps(env, policy, ts, 50)  # warm-up: numba, caches
    time_sensing(env, 50)
    time_rays(env, 50)
    step_s = sense_s = rays_s = 0.0
    per_round = max(steps // rounds, 1)
    for _ in range(rounds):  # interleaved, so that load changes hit all alike
        dt, ts = time_steps(env, policy, ts, per_round)
        step_s += dt
        sense_s += time_sensing(env, per_round)
        rays_s += time_rays(env, per_round)
    n = per_round * rounds
    return {
        "K": num_uavs,
        "buildings_in_rays": len(env.physics.tall_buildings()),
        "step_us": 1e6 * step_s / n,
        "sense_us": 1e6 * sense_s / n,
        "rays_us": 1e6 * rays_s / n,
        "step_kups": num_uavs * n / step_s / 1e3,
        "ratio": step_s / rays_s,
        "speedup": sense_s / rays_s,
        "reset_ms": 1e3 * float(np.median(reset_s)),
    }


def benchmark_reset(num_uavs: int, resets: int, seed: int, task: str = "navigate"
                    ) -> dict[str, float]:
    """Median µs per `env.reset()`, per vector `restart(b)`, of the start-pose sensing and of
    `generate_city`, over `resets` calls each; each round times a run of each in turn."""
    env = flock_mj.load(task, {"random": seed, "num_uavs": num_uavs})
    venv = flock_mj.load_vector(task, 8, {"random": seed + 1000, "num_uavs": num_uavs},
                                threads=1)
    venv.reset()
    config = env.task.config
    random = np.random.RandomState(seed + 2000)
    sense, clock = env.physics.sense, time.perf_counter
    times: dict[str, list[float]] = {"reset": [], "restart": [], "sensing": [], "city": []}
    per_round = max(resets // 10, 1)
    for r in range(11):  # round 0 warms up (numba, caches) and is dropped
        keep = r > 0
        for _ in range(per_round):
            t0 = clock()
            env.reset()
            t1 = clock()
            sense()
            t2 = clock()
            if keep:
                times["reset"].append(t1 - t0)
                times["sensing"].append(t2 - t1)
        for i in range(per_round):
            t0 = clock()
            venv.restart(i % venv.num_envs)
            t1 = clock()
            if keep:
                times["restart"].append(t1 - t0)
        for _ in range(per_round):
            t0 = clock()
            generate_city(config.world, num_uavs, config.arrival_radius, random)
            t1 = clock()
            if keep:
                times["city"].append(t1 - t0)
    venv.close()
    return {key: 1e6 * float(np.median(v)) for key, v in times.items()}


def benchmark_vector(num_uavs: int, num_envs: int, steps: int, seed: int) -> float:
    """Thousand UAV-steps/s of the vector environment, random actions, resets included."""
    venv = flock_mj.load_vector("navigate", num_envs, {"random": seed, "num_uavs": num_uavs})
    uav = venv.config.uav
    rng = np.random.default_rng(seed)
    scale = np.array([uav.max_steer, uav.max_throttle])
    actions = rng.uniform(-1.0, 1.0, (64, num_envs, num_uavs, 2)) * scale
    venv.reset()
    for i in range(20):  # warm-up: numba, threads
        venv.step(actions[i % 64])
    n = max(steps * 4 // num_envs, 20)
    t0 = time.perf_counter()
    for i in range(n):
        venv.step(actions[i % 64])
    elapsed = time.perf_counter() - t0
    venv.close()
    return num_uavs * num_envs * n / elapsed / 1e3


def benchmark_floor(num_uavs: int, num_envs: int, steps: int, rounds: int, seed: int
                    ) -> dict[str, float] | None:
    """µs per flock-step of the vector env (one thread, greedy actions, restarts left
    out) and of the sensing kernel it runs on the same flocks, interleaved in rounds; None where the
    flocks sense with MuJoCo's sensors (no ray kernel here)."""
    venv = flock_mj.load_vector("navigate", num_envs, {"random": seed, "num_uavs": num_uavs},
                                threads=1)
    arguments = [env.physics.ray_arguments for env in venv.envs]
    if any(a is None for a in arguments):
        venv.close()
        return None
    ray_arguments, flocks = List(arguments), np.arange(num_envs, dtype=np.int64)
    no_time = np.zeros(num_envs)  # d.time + 0.0 is d.time: the kernel's work, no state change
    uav = venv.config.uav
    greedy = GreedyController(max_steer=uav.max_steer, max_throttle=uav.max_throttle)
    clock = time.perf_counter
    ts = venv.reset()

    def steps_timed(n: int) -> float:
        nonlocal ts
        total = 0.0
        for _ in range(n):
            ended = np.flatnonzero(ts.last())
            for b in ended.tolist():
                venv.restart(b)
            actions = _greedy_actions(greedy, venv.observation() if len(ended)
                                      else ts.observation)
            t0 = clock()
            ts = venv.step(actions)
            total += clock() - t0
        return total

    def sensing_timed(n: int) -> float:
        t0 = clock()
        for _ in range(n):
            rays.sense_steps(ray_arguments, no_time, flocks)
        return clock() - t0

    steps_timed(20)  # warm-up: numba, caches
    sensing_timed(20)
    per_round = max(steps // num_envs // rounds, 2)
    times = np.zeros(4)  # step, sensing; then both with every frame recomputed
    # as shipped first in even rounds, every frame first in odd ones
    orders = ((True, False), (False, True)) if STATIC_FRAMES else ((True,),)
    for r in range(rounds):
        for shipped in orders[r % len(orders)]:
            _static_frames(venv, shipped)
            at = slice(0, 2) if shipped else slice(2, 4)
            times[at] += steps_timed(per_round), sensing_timed(per_round)
    venv.close()
    us = 1e6 * times / (per_round * rounds * num_envs)
    return {"step_us": us[0], "sensing_us": us[1], "ratio": us[0] / us[1],
            "all_step_us": us[2], "all_sensing_us": us[3]}


def _static_frames(venv: FlockVectorEnv, on: bool) -> None:
    """Sets MuJoCo's sleep flag in every flock's model: on, as shipped, a step's kinematics
    leave the static frames as they are (`mjcf.STATIC_FRAMES`); off, they recompute every
    frame, as before the flag was set. Nothing to set where MuJoCo has no such flag."""
    if not STATIC_FRAMES:
        return
    bit = int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    for env in venv.envs:
        opt = env.physics.model.ptr.opt
        opt.enableflags = opt.enableflags | bit if on else opt.enableflags & ~bit


def _greedy_actions(greedy: GreedyController, obs: Mapping[str, np.ndarray]) -> np.ndarray:
    """(B, K, 2) greedy actions for a vector env's (B, ...) observation."""
    return np.stack([greedy({key: v[b] for key, v in obs.items()})
                     for b in range(len(obs["state"]))])


STAGES = ("flight", "rays", "settle", "rest")


def benchmark_stages(num_uavs: int, num_envs: int, steps: int, rounds: int, seed: int
                     ) -> dict[str, float] | None:
    """µs per flock-step of each stage of the vector env's step, timed apart on the same
    flocks (see the module docstring); None where the flocks sense with MuJoCo's sensors."""
    venv = flock_mj.load_vector("navigate", num_envs, {"random": seed, "num_uavs": num_uavs},
                                threads=1)
    physics = [env.physics for env in venv.envs]
    if any(p.ray_arguments is None for p in physics):
        venv.close()
        return None
    flights = List([p.kernel_buffers for p in physics])
    buffers = List([env.task.kernel_buffers for env in venv.envs])
    ray_arguments = List([p.ray_arguments for p in physics])
    timesteps = np.array([p.model.opt.timestep for p in physics])
    flight_params = physics[0].kernel_params
    sense_params, reward_params = venv.envs[0].task.kernel_params
    flocks, everyone = np.arange(num_envs, dtype=np.int64), np.ones(num_envs, bool)
    uav = venv.config.uav
    greedy = GreedyController(max_steer=uav.max_steer, max_throttle=uav.max_throttle)
    clock = time.perf_counter
    venv.reset()
    walls = targets = List()

    def stages_timed(n: int) -> np.ndarray:
        nonlocal walls, targets
        total = np.zeros(len(STAGES))
        for _ in range(n):
            ended = np.flatnonzero(~venv.observation()["active"].any(axis=1))
            for b in ended.tolist():
                venv.restart(b)
            if len(ended) or not len(walls):  # a restart drew a new city
                walls = List([p.episode.walls for p in physics])
                targets = List([p.episode.target for p in physics])
            actions = _greedy_actions(greedy, venv.observation())
            t0 = clock()
            kernels.advance_batch(flights, actions, walls, targets, everyone, flight_params)
            t1 = clock()
            rays.sense_steps(ray_arguments, timesteps, flocks)
            t2 = clock()
            kernels.settle_batch(flights, targets, buffers, everyone, sense_params,
                                 reward_params)
            t3 = clock()
            venv.step(actions, active=~everyone)
            total += np.diff([t0, t1, t2, t3, clock()])
        return total

    stages_timed(20)  # warm-up: numba, caches
    per_round = max(steps // num_envs // rounds, 2)
    total = np.sum([stages_timed(per_round) for _ in range(rounds)], axis=0)
    venv.close()
    us = 1e6 * total / (per_round * rounds * num_envs)
    return dict(zip(STAGES, us.tolist(), strict=True))


def benchmark_vmas(num_agents: int, num_envs: int, steps: int, seed: int) -> float:
    """Thousand agent-steps/s of VMAS's `navigation` scenario (see the module docstring)."""
    try:
        import torch
        import vmas
    except ImportError as e:
        raise SystemExit(f"--vmas needs VMAS: pip install -e \".[bench]\" ({e})") from e
    env = vmas.make_env("navigation", num_envs=num_envs, device="cpu", continuous_actions=True,
                        max_steps=100, seed=seed, n_agents=num_agents)
    env.reset()
    actions = [env.get_random_actions() for _ in range(16)]

    def step(i: int) -> None:
        _, _, dones, _ = env.step(actions[i % 16])
        if bool(dones.all()):
            env.reset()
        else:
            for b in torch.nonzero(dones).flatten().tolist():
                env.reset_at(b)

    for i in range(20):  # warm-up
        step(i)
    n = max(steps * 4 // num_envs, 100)  # at least one episode limit inside the timed loop
    t0 = time.perf_counter()
    for i in range(n):
        step(i)
    elapsed = time.perf_counter() - t0
    return num_agents * num_envs * n / elapsed / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[3, 7, 20, 50],
                        help="flock sizes K")
    parser.add_argument("--steps", type=int, default=2000, help="timed steps per K")
    parser.add_argument("--rounds", type=int, default=10, help="interleaving rounds per K")
    parser.add_argument("--policy", choices=["greedy", "random"], default="greedy")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--num-envs", type=int, default=64, help="vector environments")
    parser.add_argument("--only", choices=["all", "step", "floor", "stages", "reset"],
                        default="all", help="print only the step, floor, stages or reset table")
    parser.add_argument("--resets", type=int, default=200, help="timed resets per K")
    parser.add_argument("--vmas", action="store_true",
                        help="also time VMAS's navigation scenario (256 envs) at each K")
    parser.add_argument("--vmas-envs", type=int, default=256, help="VMAS batch size")
    args = parser.parse_args()
    if args.only in ("all", "step"):
        print(f"navigate city, {args.steps} timed steps per K, policy={args.policy}; kUps: "
              "thousand UAV-steps/s; tall N: buildings the rays test (last city)")
        header = (f"{'K':>4} {'tall N':>7} {'env.step µs':>12} {'rays µs':>8} "
                  f"{'sensors µs':>11} {'rays/sensors':>13} {'env.step kUps':>14} "
                  f"{'step/sense':>11} "
                  f"{'reset ms':>9} {'vector kUps':>12}"
                  + (f" {'VMAS kUps':>10} {'vector/VMAS':>12}" if args.vmas else ""))
        print(header)
        print("-" * len(header))
        for k in args.sizes:
            r = benchmark(k, args.steps, args.rounds, args.policy, args.seed)
            vector = benchmark_vector(k, args.num_envs, args.steps, args.seed)
            line = (f"{r['K']:>4} {r['buildings_in_rays']:>7} {r['step_us']:>12.1f} "
                    f"{r['rays_us']:>8.1f} {r['sense_us']:>11.1f} {r['speedup']:>12.2f}x "
                    f"{r['step_kups']:>14.1f} {r['ratio']:>11.2f} {r['reset_ms']:>9.1f} "
                    f"{vector:>12.1f}")
            if args.vmas:
                theirs = benchmark_vmas(k, args.vmas_envs, args.steps, args.seed)
                line += f" {theirs:>10.1f} {vector / theirs:>11.2f}x"
            print(line, flush=True)
    if args.only in ("all", "floor"):
        print(f"\nvector env of {args.num_envs} flocks on one thread against the sensing "
              "kernel its step runs (same flocks, back to back), greedy actions, restarts left "
              "out; µs per flock-step")
        if STATIC_FRAMES:
            print("every frame: the same, interleaved (each first in every other round), with "
                  "MuJoCo's sleep flag off, so that the kinematics recompute the static "
                  "buildings' frames too (before mjcf.STATIC_FRAMES); gain: that step over the "
                  "step as shipped")
        header = (f"{'K':>4} {'vector step µs':>15} {'its sensing µs':>15} {'step/sensing':>13}"
                  + (f" {'every frame: step µs':>21} {'sensing µs':>11} {'gain':>6}"
                     if STATIC_FRAMES else ""))
        print(header)
        print("-" * len(header))
        for k in args.sizes:
            f = benchmark_floor(k, args.num_envs, args.steps * 8, args.rounds, args.seed)
            if f is None:
                print(f"{k:>4} (no ray kernel here: the flocks sense with MuJoCo's sensors)")
                continue
            line = f"{k:>4} {f['step_us']:>15.2f} {f['sensing_us']:>15.2f} {f['ratio']:>12.2f}x"
            if STATIC_FRAMES:
                line += (f" {f['all_step_us']:>21.2f} {f['all_sensing_us']:>11.2f}"
                         f" {f['all_step_us'] / f['step_us']:>5.2f}x")
            print(line, flush=True)
    if args.only in ("all", "stages"):
        print(f"\nthe same vector env ({args.num_envs} flocks, one thread, greedy actions) "
              "stepped stage by stage, each timed apart; µs per flock-step")
        header = (f"{'K':>4}" + "".join(f" {name + ' µs':>10}" for name in STAGES)
                  + f" {'sum µs':>8} {'sum/rays':>9}")
        print(header)
        print("-" * len(header))
        for k in args.sizes:
            st = benchmark_stages(k, args.num_envs, args.steps * 8, args.rounds, args.seed)
            if st is None:
                print(f"{k:>4} (no ray kernel here: the flocks sense with MuJoCo's sensors)")
                continue
            total = sum(st.values())
            print(f"{k:>4}" + "".join(f" {st[name]:>10.2f}" for name in STAGES)
                  + f" {total:>8.2f} {total / st['rays']:>8.2f}x", flush=True)
    if args.only in ("all", "reset"):
        print(f"\nnavigate city, resets: medians of {args.resets} calls per K; sensing and city "
              "are parts of a reset, timed apart")
        header = (f"{'K':>4} {'env.reset µs':>13} {'restart(b) µs':>14} {'sensing µs':>11} "
                  f"{'city µs':>8}")
        print(header)
        print("-" * len(header))
        for k in args.sizes:
            r = benchmark_reset(k, args.resets, args.seed)
            print(f"{k:>4} {r['reset']:>13.0f} {r['restart']:>14.0f} {r['sensing']:>11.0f} "
                  f"{r['city']:>8.0f}")

if __name__ == "__main__":
    main()

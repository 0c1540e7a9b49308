"""Speed of the latch-box twin: env steps per second at 20 Hz control, with and without rendering 3 cameras.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_sim.py [--task coffee_cup] [--steps 200] [--runs 3]

Only ``env.step`` is timed (physics, sensing, detectors, rendering); the scripted expert drives the arm so
the contacts are those of a real episode. Prints the median over ``--runs`` and the real-time factor
(simulated seconds per wall second; one step = 50 ms). Targets on the 2-core dev machine: >= 10x real
time without rendering, >= 1x with 3 cameras at the default 96 x 128.
"""

from __future__ import annotations

import argparse
import statistics
import time

from lerobot_torl.envs.expert import Imperfection, ScriptedExpert
from lerobot_torl.envs.latchbox_env import LatchBoxEnv

CONTROL_DT = 0.05


def steps_per_second(task: str, render: bool, steps: int, seed: int, image_size: tuple[int, int]) -> float:
    env = LatchBoxEnv(
        task,
        obs_type="pixels_agent_pos" if render else "agent_pos",
        image_size=image_size,
        include_environment_state=True,
    )
    expert = ScriptedExpert(task, Imperfection.none())
    obs, _ = env.reset(seed=seed)
    expert.reset(seed)
    if render:
        env.step(expert.act(obs))  # the first render creates the GL context; not part of the rate
    elapsed, done_steps = 0.0, 0
    while done_steps < steps:
        action = expert.act(obs)
        start = time.perf_counter()
        obs, _, terminated, truncated, _ = env.step(action)
        elapsed += time.perf_counter() - start
        done_steps += 1
        if terminated or truncated:
            obs, _ = env.reset(seed=seed + done_steps)
            expert.reset(seed + done_steps)
    env.close()
    return done_steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--task", default="coffee_cup", choices=["coffee_cup", "latch", "egg", "full_task"])
    parser.add_argument(
        "--steps", type=int, default=200, help="env steps per run (default 200 = 10 s simulated)"
    )
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--image-size", type=int, nargs=2, default=[96, 128], metavar=("H", "W"))
    args = parser.parse_args()
    for render in (False, True):
        rates = [
            steps_per_second(args.task, render, args.steps, seed, tuple(args.image_size))
            for seed in range(args.runs)
        ]
        rate = statistics.median(rates)
        label = f"3 cameras {args.image_size[0]}x{args.image_size[1]}" if render else "no rendering"
        print(
            f"{args.task} {label:>22}: {rate:7.1f} steps/s  real-time factor {rate * CONTROL_DT:5.2f}x  "
            f"(runs: {', '.join(f'{r:.1f}' for r in rates)})"
        )


if __name__ == "__main__":
    main()

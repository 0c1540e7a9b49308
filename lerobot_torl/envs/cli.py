"""``torl-sim``: record demonstrations on the latch-box twin, render camera views, check the expert.

  torl-sim record --task coffee_cup --episodes 20 --out data/sim_cup [--image-size 96 128] [--taxels]
  torl-sim render --task latch --out docs/images
  torl-sim expert --task egg --episodes 10

``record`` writes a LeRobot v3 dataset in the project schema (lerobot_torl.data.schema): three cameras,
state, 12-D wrench (optionally taxels), absolute actions, control source = human (a demonstration),
ground-truth stage labels, reward 1 on the success step. Only successful episodes are kept unless
``--keep-failures``. Exit codes: 0 ok, 1 failed (e.g. not enough successful episodes), 2 bad arguments.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from lerobot_torl.envs.ids import SIM_ROBOT_TYPE
from lerobot_torl.envs.tasks import TASKS

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def _make_env(
    task: str, image_size, taxels: bool, realism: bool, pixels: bool = True, randomize: bool = True
):
    from lerobot_torl.envs.latchbox_env import LatchBoxEnv

    return LatchBoxEnv(
        task,
        obs_type="pixels_agent_pos" if pixels else "agent_pos",
        image_size=tuple(image_size),
        include_tactile=taxels,
        include_environment_state=True,
        sensor_realism=realism,
        randomize=randomize,
    )


def run_episode(env, expert, seed: int, on_step=None) -> dict:
    """Roll the expert out once; ``on_step(obs, action, info_before, reward, done)`` sees every step."""
    from lerobot_torl.envs.latchbox_env import EPISODE_STEPS

    obs, info = env.reset(seed=seed)
    expert.reset(seed)
    for _ in range(EPISODE_STEPS[env.task_name]):
        action = expert.act(obs)
        next_obs, reward, terminated, truncated, next_info = env.step(action)
        done = terminated or truncated
        if on_step is not None:
            on_step(obs, action, info, reward, done)
        obs, info = next_obs, next_info
        if done:
            break
    return info


def cmd_record(args) -> int:
    from tqdm import tqdm

    from lerobot_torl.data import schema
    from lerobot_torl.data.io import DatasetWriter
    from lerobot_torl.envs.expert import Imperfection, ScriptedExpert

    options = schema.SchemaOptions(
        image_shape=(args.image_size[0], args.image_size[1], 3),
        use_videos=not args.no_videos,
        include_taxels=args.taxels,
    )
    env = _make_env(
        args.task, args.image_size, args.taxels, realism=not args.no_realism, randomize=not args.no_randomize
    )
    expert = ScriptedExpert(args.task, Imperfection.none() if args.clean_expert else Imperfection())
    repo_id = args.repo_id or f"local/latchbox_{args.task}"
    saved, attempts, failures = 0, 0, {}
    progress = tqdm(total=args.episodes, desc=f"record {args.task}", unit="ep")
    with DatasetWriter(
        args.out, repo_id, options, robot_type=SIM_ROBOT_TYPE, overwrite=args.overwrite
    ) as writer:
        while saved < args.episodes and attempts < args.max_attempts:
            seed = args.seed + attempts
            attempts += 1

            def on_step(obs, action, info, reward, done):
                frame = schema.Frame(
                    state=obs["agent_pos"],
                    wrench=obs["wrench"],
                    action=action,
                    images=dict(obs["pixels"]),
                    taxels=dict(obs["tactile"]) if args.taxels else None,
                    is_intervention=True,
                    stage=info["stage"],
                    reward=reward,
                    done=done,
                )
                writer.add_frame(frame, task=env.task_description)

            final = run_episode(env, expert, seed, on_step)
            if final["is_success"] or args.keep_failures:
                writer.save_episode()
                saved += 1
                progress.update(1)
            else:
                writer.discard_episode()
                failures[final["failure"] or "timeout"] = failures.get(final["failure"] or "timeout", 0) + 1
            progress.set_postfix(attempts=attempts, failed=sum(failures.values()))
        progress.close()
        if saved < args.episodes:
            raise SystemExit(
                f"torl-sim record: only {saved}/{args.episodes} successful episodes in {attempts} attempts "
                f"(failures: {failures}); nothing was written to {args.out}"
            )
    env.close()
    print(f"wrote {saved} episodes to {args.out} ({attempts} attempts, failures: {failures or 'none'})")
    if args.push:
        from dataset_tools.push import push  # the project's dataset card + upload

        files = push(Path(args.out), repo_id)
        print(f"pushed {len(files)} file(s) to https://huggingface.co/datasets/{repo_id}")
    return EXIT_OK


def cmd_render(args) -> int:
    from PIL import Image

    from lerobot_torl.envs.expert import Imperfection, ScriptedExpert
    from lerobot_torl.envs.latchbox_env import LatchBoxEnv
    from lerobot_torl.envs.model import CAMERAS

    env = LatchBoxEnv(args.task, image_size=tuple(args.image_size), include_environment_state=True)
    expert = ScriptedExpert(args.task, Imperfection.none())
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    obs, info = env.reset(seed=args.seed)
    expert.reset(args.seed)
    for _ in range(args.step):  # advance into the task so the pictures show contact
        obs, _, terminated, _, info = env.step(expert.act(obs))
        if terminated:
            break
    for camera in CAMERAS:
        path = out / f"{args.task}_{camera}.png"
        Image.fromarray(env._render_camera(camera, tuple(args.image_size))).save(path)
        print(path)
    env.close()
    return EXIT_OK


def cmd_expert(args) -> int:
    from tqdm import tqdm

    from lerobot_torl.envs.expert import Imperfection, ScriptedExpert

    env = _make_env(args.task, (96, 128), False, realism=True, pixels=False)
    expert = ScriptedExpert(args.task, Imperfection.none() if args.clean_expert else Imperfection())
    results = []
    for k in tqdm(range(args.episodes), desc=f"expert {args.task}", unit="ep"):
        info = run_episode(env, expert, args.seed + k)
        results.append(info)
        tqdm.write(
            f"seed {args.seed + k}: {'success' if info['is_success'] else info['failure'] or 'timeout'} "
            f"(max fingertip force {info['max_fingertip_force']:.1f} N)"
        )
    rate = np.mean([r["is_success"] for r in results])
    print(f"{args.task}: success {rate:.0%} over {args.episodes} seeds")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="torl-sim", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "record", help="record scripted demonstrations as a LeRobot v3 dataset in the project schema"
    )
    p.add_argument("--task", required=True, choices=TASKS)
    p.add_argument("--episodes", type=int, required=True, help="number of (successful) episodes to write")
    p.add_argument("--out", required=True, help="dataset directory (written atomically)")
    p.add_argument(
        "--image-size",
        type=int,
        nargs=2,
        default=[96, 128],
        metavar=("H", "W"),
        help="camera resolution (default 96 128)",
    )
    p.add_argument("--taxels", action="store_true", help="also store the 2 x (8, 6, 3) taxel arrays")
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the first episode; episode k uses seed + k (default 0)"
    )
    p.add_argument("--repo-id", default=None, help="dataset repo id (default local/latchbox_<task>)")
    p.add_argument("--no-videos", action="store_true", help="store PNG frames instead of MP4 videos")
    p.add_argument(
        "--no-realism", action="store_true", help="clean fingertip signals (no noise, drift, quantisation)"
    )
    p.add_argument(
        "--no-randomize",
        action="store_true",
        help="nominal scene: start poses and physics at their nominal values (lerobot-eval's "
        "--env.randomize=false, tasks.Randomization); the learnability ladder's R0 rung "
        "(docs/reference.md)",
    )
    p.add_argument(
        "--clean-expert", action="store_true", help="perfect expert (default: imperfect, teleoperation-like)"
    )
    p.add_argument("--keep-failures", action="store_true", help="also keep episodes that did not succeed")
    p.add_argument(
        "--max-attempts", type=int, default=None, help="episodes to try at most (default 2 x --episodes + 5)"
    )
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    p.add_argument(
        "--push", action="store_true", help="push to the Hugging Face Hub as --repo-id after writing"
    )
    p.set_defaults(func=cmd_record)

    p = sub.add_parser("render", help="save one picture per camera of a task (the expert a few steps in)")
    p.add_argument("--task", required=True, choices=TASKS)
    p.add_argument("--out", required=True, help="directory for <task>_<camera>.png")
    p.add_argument("--image-size", type=int, nargs=2, default=[240, 320], metavar=("H", "W"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--step", type=int, default=60, help="expert steps before the pictures (default 60)")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("expert", help="run the scripted expert (no rendering) and print its success rate")
    p.add_argument("--task", required=True, choices=TASKS)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--clean-expert", action="store_true")
    p.set_defaults(func=cmd_expert)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "record":
        if args.push and not args.repo_id:
            parser.error("--push needs --repo-id (e.g. your-name/latchbox_demos)")
        if args.episodes < 1:
            parser.error(f"--episodes must be >= 1, got {args.episodes}")
        if args.max_attempts is None:
            args.max_attempts = 2 * args.episodes + 5
    if getattr(args, "image_size", None) is not None and min(args.image_size) < 16:
        parser.error(f"--image-size must be at least 16 x 16, got {args.image_size}")
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())

"""Does touch matter in the twin? The force-servoing expert against its open-loop oracle, scene by scene.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_touch.py [--episodes 20] [--tasks coffee_cup latch egg]

For each subtask and each seed (the same scenes for every row, randomised as the recorder's), it rolls out
  expert   ScriptedExpert(task, Imperfection.none()): force-servoed grip, rim-contact retry, click detection
  oracle   ScriptedExpert(task, Imperfection.none(), force_feedback=False): the same plan with nominal grip
           widths and press depth, blind to the fingertips; it still sees the object poses (what vision could)
  default  ScriptedExpert(task, Imperfection()): the imperfect expert the recorder uses
and prints success k/N per row, the scenes the expert wins and the oracle loses (touch decided them) and the
oracle's failure names. Only the feedback differs between the first two rows (no imperfection noise in
either), so every such scene is one where vision would not have been enough.

Seeds: ``--seed`` + k, default 5000 + k (k < 1000): clear of the seeds demonstrations are recorded with
(0-4999) and of the held-out scoring seeds (>= 1,000,000, configs/eval_protocol.yaml).
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

from lerobot_torl.envs.cli import run_episode
from lerobot_torl.envs.expert import Imperfection, ScriptedExpert
from lerobot_torl.envs.latchbox_env import LatchBoxEnv

SUBTASKS = ("coffee_cup", "latch", "egg")
FIRST_SEED = 5000


def outcome(info: dict) -> str:
    return "success" if info["is_success"] else info["failure"] or "timeout"


def measure(task: str, seeds: list[int]) -> dict[str, list[str]]:
    env = LatchBoxEnv(
        task, obs_type="agent_pos", include_environment_state=True
    )  # realism + randomisation on
    experts = {
        "expert": ScriptedExpert(task, Imperfection.none()),
        "oracle": ScriptedExpert(task, Imperfection.none(), force_feedback=False),
        "default": ScriptedExpert(task, Imperfection()),
    }
    results = {
        name: [outcome(run_episode(env, expert, seed)) for seed in seeds] for name, expert in experts.items()
    }
    env.close()
    return results


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--episodes", type=int, default=20, help="seeds per subtask (default 20)")
    parser.add_argument("--tasks", nargs="+", default=list(SUBTASKS), choices=SUBTASKS)
    parser.add_argument("--seed", type=int, default=FIRST_SEED, help=f"first seed (default {FIRST_SEED})")
    args = parser.parse_args()
    seeds = [args.seed + k for k in range(args.episodes)]
    n = len(seeds)
    rows = []
    for task in args.tasks:
        start = time.perf_counter()
        r = measure(task, seeds)
        decided = [s for s, e, o in zip(seeds, r["expert"], r["oracle"]) if e == "success" and o != "success"]
        failures = Counter(o for o in r["oracle"] if o != "success")
        default_failures = Counter(o for o in r["default"] if o != "success")
        rows.append(
            (
                task,
                sum(o == "success" for o in r["expert"]),
                sum(o == "success" for o in r["oracle"]),
                len(decided),
                sum(o == "success" for o in r["default"]),
                failures,
                default_failures,
            )
        )
        print(f"{task}: {time.perf_counter() - start:.0f} s; touch-decided seeds {decided}", flush=True)
        for s, e, o, d in zip(seeds, r["expert"], r["oracle"], r["default"]):
            print(f"  seed {s}: expert {e}, oracle {o}, default {d}")
    print(f"\nseeds {seeds[0]}-{seeds[-1]}, sensor realism and randomisation on")
    print(
        "| subtask | expert (force servo) | oracle (open loop) | expert wins, oracle fails | default expert | "
        "oracle failures | default expert failures |"
    )
    print("|---|---|---|---|---|---|---|")
    for task, expert, oracle, decided, default, failures, default_failures in rows:
        names = ", ".join(f"{name} x{count}" for name, count in failures.most_common()) or "-"
        default_names = ", ".join(f"{name} x{count}" for name, count in default_failures.most_common()) or "-"
        print(
            f"| {task} | {expert}/{n} | {oracle}/{n} | {decided}/{n} | {default}/{n} | {names} | {default_names} |"
        )


if __name__ == "__main__":
    main()

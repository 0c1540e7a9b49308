"""How precise must a policy be? The clean expert's actions on the nominal scene, replayed open loop with errors.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_tolerance.py [--tasks coffee_cup latch egg] [--draws 6]

For each subtask: the clean scripted expert runs once on the nominal scene (``randomize=False``, seed 1000, the
learnability ladder's R0 scene) and its 7-D absolute targets are recorded; they replay to success. Then the
same targets are replayed with (a) a constant offset on one joint for the whole episode, both signs, and (b) an
independent random offset on every arm joint per 50-step chunk (N(0, sd) rad, ``--draws`` episodes per sd), the
shape of a chunked policy whose every chunk is off by a little. The printed table says how large a per-chunk
joint error each subtask still tolerates, i.e. the accuracy a learned policy's chunks need on the nominal scene
(docs/reference.md, learnability ladder). Sim only, no torch.
"""

from __future__ import annotations

import argparse

import numpy as np

from lerobot_torl.envs.expert import Imperfection, ScriptedExpert
from lerobot_torl.envs.ids import EPISODE_STEPS
from lerobot_torl.envs.latchbox_env import LatchBoxEnv

NOMINAL_SEED = 1000
CHUNK = 50
CONSTANT_OFFSETS = (0.01, 0.02, 0.04)  # rad
CHUNK_OFFSET_SDS = (0.005, 0.01, 0.02, 0.04)  # rad


def expert_actions(env: LatchBoxEnv, task: str) -> np.ndarray:
    expert = ScriptedExpert(task, Imperfection.none(), seed=0)
    obs, _ = env.reset(seed=NOMINAL_SEED)
    actions = []
    for _ in range(EPISODE_STEPS[task]):
        action = expert.act(obs)
        actions.append(action)
        obs, _, terminated, _, info = env.step(action)
        if terminated:
            break
    if not info["is_success"]:
        raise RuntimeError(f"the clean expert failed {task} on the nominal scene ({info['failure']})")
    return np.asarray(actions)


def replay(env: LatchBoxEnv, task: str, actions: np.ndarray) -> str | None:
    """Failure name, or None on success; after the recorded steps the last target is held until the time limit."""
    env.reset(seed=NOMINAL_SEED)
    for t in range(EPISODE_STEPS[task]):
        _, _, terminated, _, info = env.step(actions[min(t, len(actions) - 1)])
        if terminated:
            break
    return None if info["is_success"] else (info["failure"] or "timeout")


def measure(task: str, draws: int, seed: int) -> dict:
    env = LatchBoxEnv(task, obs_type="agent_pos", include_environment_state=True, randomize=False)
    actions = expert_actions(env, task)
    rng = np.random.default_rng(seed)
    row = {"steps": len(actions), "plain": replay(env, task, actions), "constant": {}, "chunk": {}}
    for joint in range(3):
        for offset in CONSTANT_OFFSETS:
            results = [replay(env, task, actions + np.eye(7)[joint] * sign * offset) for sign in (1, -1)]
            row["constant"][(joint, offset)] = results
    for sd in CHUNK_OFFSET_SDS:
        results = []
        for _ in range(draws):
            offsets = np.zeros_like(actions)
            for start in range(0, len(actions), CHUNK):
                offsets[start : start + CHUNK, :6] = rng.normal(0.0, sd, 6)
            results.append(replay(env, task, actions + offsets))
        row["chunk"][sd] = results
    env.close()
    return row


def _cell(results: list) -> str:
    ok = sum(r is None for r in results)
    failures = sorted({r for r in results if r is not None})
    return f"{ok}/{len(results)}" + (f" ({', '.join(failures)})" if failures else "")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--tasks", nargs="+", default=["coffee_cup", "latch", "egg"])
    parser.add_argument("--draws", type=int, default=6, help="episodes per per-chunk offset sd")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rows = {task: measure(task, args.draws, args.seed) for task in args.tasks}
    print("Constant offset on one joint for the whole episode (successes of +d and -d):\n")
    header = [f"j{j + 1} +-{d}" for j in range(3) for d in CONSTANT_OFFSETS]
    print("| task | expert steps | replay | " + " | ".join(header) + " |")
    print("|" + "---|" * (3 + len(header)))
    for task, row in rows.items():
        cells = [_cell(row["constant"][(j, d)]) for j in range(3) for d in CONSTANT_OFFSETS]
        plain = "ok" if row["plain"] is None else row["plain"]
        print(f"| {task} | {row['steps']} | {plain} | " + " | ".join(cells) + " |")
    print(
        f"\nIndependent N(0, sd) offset on every arm joint per {CHUNK}-step chunk ({args.draws} episodes per sd):\n"
    )
    print("| task | " + " | ".join(f"sd {sd} rad" for sd in CHUNK_OFFSET_SDS) + " |")
    print("|" + "---|" * (1 + len(CHUNK_OFFSET_SDS)))
    for task, row in rows.items():
        print(f"| {task} | " + " | ".join(_cell(row["chunk"][sd]) for sd in CHUNK_OFFSET_SDS) + " |")


if __name__ == "__main__":
    main()

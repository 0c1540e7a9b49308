"""Does the learned egg grip feel the hidden jaw? Per held-out trial: the jaw stiffness the seed drew against the
peak pad normal force the policy reached (torl-eval protocol's ``max_normal_force``).

    python docs/results/ladder/grip_vs_jaw.py docs/results/ladder/R1dart64_egg_K50_n0.json ... > grip_vs_jaw.txt

A grip that closes until the pads read a force (the scripted expert: 3 N) does not track the stiffness; a grip
that closes to a width squeezes in proportion to it.
"""

import json
import sys
from pathlib import Path

import numpy as np

from lerobot_torl.envs.cli import run_episode
from lerobot_torl.envs.expert import Imperfection, ScriptedExpert
from lerobot_torl.envs.latchbox_env import LatchBoxEnv


def ranks(x: np.ndarray) -> np.ndarray:
    return np.argsort(np.argsort(x))


def expert_trials(env: LatchBoxEnv, seeds: list[int]) -> list[dict]:
    """The clean scripted expert on the same scenes, in the protocol's per-trial layout."""
    expert = ScriptedExpert("egg", Imperfection.none())
    trials = []
    for seed in seeds:
        info = run_episode(env, expert, seed)
        trials.append(
            {
                "seed": seed,
                "success": bool(info["is_success"]),
                "max_normal_force": info["max_fingertip_force"],
            }
        )
    return trials


def main(paths: list[str]) -> None:
    env = LatchBoxEnv(task="egg", obs_type="agent_pos", include_environment_state=True)
    runs = {path: json.loads(Path(path).read_text())["tasks"]["egg"]["per_trial"] for path in paths}
    stiffness = {}
    for seed in sorted({t["seed"] for trials in runs.values() for t in trials}):
        env.reset(seed=seed)  # the protocol's reset: same seed, same scene and jaw
        stiffness[seed] = env.physics.params.jaw_stiffness
    runs["clean scripted expert"] = expert_trials(env, sorted(stiffness))
    for path, trials in runs.items():
        k = np.array([stiffness[t["seed"]] for t in trials])
        force = np.array([t["max_normal_force"] for t in trials])
        softer = k < np.median(k)
        print(
            f"{path}: pearson(jaw stiffness, peak pad force) {np.corrcoef(k, force)[0, 1]:.2f}, "
            f"spearman {np.corrcoef(ranks(k), ranks(force))[0, 1]:.2f}; median peak force softer half "
            f"{np.median(force[softer]):.1f} N, stiffer half {np.median(force[~softer]):.1f} N; "
            f"successes softer / stiffer half {sum(t['success'] for t, s in zip(trials, softer) if s)} / "
            f"{sum(t['success'] for t, s in zip(trials, softer) if not s)}"
        )


if __name__ == "__main__":
    main(sys.argv[1:])

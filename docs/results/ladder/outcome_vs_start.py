"""Does a policy's success depend on where the object starts? Per scored protocol trial (``torl-eval protocol`` JSON):
the object's start offset from its nominal place in that trial's scene (the env reset with the trial's seed, as the
protocol does) against the trial's outcome.

    python docs/results/ladder/outcome_vs_start.py RESULT.json [RESULT.json ...] > outcome_vs_start.txt

A policy that localises the object succeeds as often far from the nominal place as near it; one that plays an
average approach succeeds near it only. The cup holder does not move (only the objects' start is randomised,
+-15 mm in x and y), so a cup grasped off its centre is carried off the holder by the same offset.
"""

import json
import sys
from pathlib import Path

import numpy as np

from lerobot_torl.envs.latchbox_env import ENV_STATE_NAMES, LatchBoxEnv
from lerobot_torl.envs.model import SceneLayout

NOMINAL = {"egg": SceneLayout().egg_start, "coffee_cup": SceneLayout().cup_start}
OBJECT = {"egg": "egg", "coffee_cup": "cup"}
BINS_MM = (0.0, 7.5, 12.5, np.inf)  # distance of the start from the nominal place


def start_offsets(task: str, seeds: list[int]) -> dict[int, np.ndarray]:
    env = LatchBoxEnv(task, obs_type="agent_pos", include_environment_state=True)
    names = list(ENV_STATE_NAMES)
    ix, iy = names.index(f"{OBJECT[task]}.x"), names.index(f"{OBJECT[task]}.y")
    offsets = {}
    for seed in seeds:
        observation, _ = env.reset(seed=seed)
        state = observation["environment_state"]
        offsets[seed] = 1000 * (np.array([state[ix], state[iy]]) - np.array(NOMINAL[task][:2]))
    env.close()
    return offsets


def report(path: Path) -> None:
    for task, result in json.loads(path.read_text())["tasks"].items():
        trials = result["per_trial"]
        offsets = start_offsets(task, [t["seed"] for t in trials])
        distance = np.array([np.hypot(*offsets[t["seed"]]) for t in trials])
        success = np.array([bool(t["success"]) for t in trials])
        cells = []
        for low, high in zip(BINS_MM[:-1], BINS_MM[1:]):
            inside = (distance >= low) & (distance < high)
            cells.append(f"{low:g}-{high:g} mm: {success[inside].sum()}/{inside.sum()}")
        mean_ok = distance[success].mean() if success.any() else float("nan")
        print(
            f"{path.stem} ({task}): {success.sum()}/{len(trials)}; by start distance {', '.join(cells)}; "
            f"mean distance successes {mean_ok:.1f} mm, failures {distance[~success].mean():.1f} mm"
        )


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        report(Path(arg))

"""Does a cup policy lift the cup off the holder's rim after catching it?

    python docs/results/ladder/rim_retry.py NAME=CHECKPOINT ... [--seed 1000000] [--trials 10]

Rolls each checkpoint out on the protocol's first held-out cup seeds (48x64 frames, as scored) and, per trial, finds
each rim catch: the step a cup-holder contact begins while the cup's bottom is above the rim top less 4 mm (the
judge's rim_hangup condition, lerobot_torl/envs/tasks.py). The demonstrated answer to a catch (the expert with
`torl-sim record --cup_place_error`) is to lift and re-aim, so the line per trial gives how far the cup's bottom rose
within the next 20 steps (the judge calls rim_hangup after 20 steps on the rim); a summary line per checkpoint
counts the catches followed by a rise of more than 5 mm. Each line also counts the descents to the holder (the cup's
bottom crossing down through 15 mm above the rim top: the expert's one retry makes two) and where the bottom ended.
"""

from __future__ import annotations

import argparse

import numpy as np

from lerobot_torl.envs.ids import EPISODE_STEPS
from lerobot_torl.envs.latchbox_env import LatchBoxEnv
from lerobot_torl.envs.tasks import TASK_DESCRIPTIONS
from lerobot_torl.eval.actors import LeRobotPolicyActor
from lerobot_torl.eval.protocol import run_trial

TASK = "coffee_cup"
RESPONSE_STEPS = 20  # the judge's rim_hangup patience, 2 x SETTLE_STEPS
LIFT_M = 0.005
RIM_BAND_M = 0.004  # the judge's band above the rim top less this
DESCENT_M = 0.015  # a descent: the bottom crossing down through this height above the rim top


def rim_catches(in_contact: np.ndarray, bottom_z: np.ndarray, rim_top: float) -> list[int]:
    """Steps at which a cup-holder contact with the cup's bottom in the rim band begins."""
    on_rim = in_contact & (bottom_z > rim_top - RIM_BAND_M)
    return [k for k in range(len(on_rim)) if on_rim[k] and (k == 0 or not on_rim[k - 1])]


def trace_checkpoint(name: str, path: str, seeds: range) -> None:
    actor = LeRobotPolicyActor(path, TASK_DESCRIPTIONS[TASK])
    env = LatchBoxEnv(TASK, obs_type="pixels_agent_pos", image_size=(48, 64))
    catches = lifted = 0
    try:
        for seed in seeds:
            contact, bottom_z = [], []

            def on_step(step, action, observation, info, contact=contact, bottom_z=bottom_z):
                physics = env.physics
                contact.append(physics.force_between("cup", "cup_holder") > 0.05)
                bottom_z.append(physics.site_pos("cup_bottom")[2])

            result = run_trial(env, actor, TASK, seed, EPISODE_STEPS[TASK], on_step)
            rim_top = env.physics.site_pos("cup_holder_seat")[2] + env.physics.layout.cup_holder_depth
            z = np.array(bottom_z)
            starts = rim_catches(np.array(contact), z, rim_top)
            rises = [float(z[k : k + RESPONSE_STEPS].max() - z[k]) * 1000 for k in starts]
            above = z > rim_top + DESCENT_M
            descents = int(np.sum(above[:-1] & ~above[1:]))
            catches += len(starts)
            lifted += sum(rise > LIFT_M * 1000 for rise in rises)
            outcome = "success" if result.success else (result.failure or "timeout")
            print(
                f"{name} seed {seed}: {outcome} after {result.steps} steps; rim catches at {starts}; "
                f"bottom rise within {RESPONSE_STEPS} steps (mm) {[round(r, 1) for r in rises]}; "
                f"{descents} descents, bottom ends {(z[-1] - rim_top) * 1000:+.0f} mm from the rim top"
            )
    finally:
        env.close()
    print(f"{name}: {catches} rim catches, {lifted} followed by a lift of more than {LIFT_M * 1000:.0f} mm")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("checkpoints", nargs="+", help="NAME=PATH of a pretrained_model directory")
    parser.add_argument("--seed", type=int, default=1_000_000, help="first held-out cup seed")
    parser.add_argument("--trials", type=int, default=10)
    args = parser.parse_args()
    for spec in args.checkpoints:
        name, _, path = spec.partition("=")
        if not path:
            parser.error(f"checkpoint {spec!r}: expected NAME=PATH")
        trace_checkpoint(name, path, range(args.seed, args.seed + args.trials))


if __name__ == "__main__":
    main()

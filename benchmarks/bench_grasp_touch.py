"""Does touch tell where the cup sits in the grasp? The fingertip wrench against the in-hand offset, carry by carry.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_grasp_touch.py [--episodes 32] [--grasp_offset 0.012]

The clean expert grasps the cup up to ``--grasp_offset`` off its centre (``Imperfection.cup_grasp_offset``, what
``torl-sim record --cup_grasp_offset`` demonstrates) and carries it to the holder. Per episode, over the carried
steps (cup >= 20 mm above its start height): the median in-hand offset (cup - tool centre point, xy; privileged,
what the holder's 2-4 mm clearance asks the carry to correct) and the median of each of the 12 wrench channels
the policy reads. Printed: each channel's correlation with the offset, and a leave-one-out linear readout of the
offset from the four pad torques (tx, ty of both pads) against the offset's own spread. A readout error well below
that spread means the twin's touch carries what the carry needs (docs/sim.md "Does touch matter?").

Seeds: ``--seed`` + k, default 2000 + k, the recorder's (demonstration) seeds, clear of the held-out ones.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from lerobot_torl.data.schema import WRENCH_NAMES
from lerobot_torl.envs.expert import Imperfection, ScriptedExpert
from lerobot_torl.envs.latchbox_env import LatchBoxEnv

CARRIED_ABOVE_START = 0.02  # m of cup height above its start that counts as carried
TORQUE_CHANNELS = ("left.tx", "left.ty", "right.tx", "right.ty")


def carried_grasps(seeds, grasp_offset: float) -> tuple[np.ndarray, np.ndarray]:
    """(in-hand offsets (N, 2) m, wrench (N, 12)): per-episode medians over the carried steps."""
    env = LatchBoxEnv("coffee_cup", obs_type="agent_pos", include_environment_state=True)
    expert = ScriptedExpert("coffee_cup", replace(Imperfection.none(), cup_grasp_offset=grasp_offset))
    offsets, wrenches = [], []
    try:
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            expert.reset(seed)
            start_height = env.physics.body_pos("cup")[2]
            in_hand, wrench = [], []
            terminated = truncated = False
            while not (terminated or truncated):
                obs, _, terminated, truncated, _ = env.step(expert.act(obs))
                cup = env.physics.body_pos("cup")
                if cup[2] > start_height + CARRIED_ABOVE_START:
                    in_hand.append(cup[:2] - env.physics.tcp_pos[:2])
                    wrench.append(obs["wrench"])
            if len(in_hand) >= 5:
                offsets.append(np.median(in_hand, axis=0))
                wrenches.append(np.median(wrench, axis=0))
    finally:
        env.close()
    return np.array(offsets), np.array(wrenches)


def leave_one_out_readout_error(features: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Per target column, the sd of the error of a least-squares line fitted without the episode it predicts."""
    design = np.c_[features, np.ones(len(features))]
    errors = []
    for k in range(len(design)):
        others = np.arange(len(design)) != k
        coef, *_ = np.linalg.lstsq(design[others], targets[others], rcond=None)
        errors.append(design[k] @ coef - targets[k])
    return np.array(errors).std(axis=0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=32)
    parser.add_argument("--grasp_offset", type=float, default=0.012, help="m, Imperfection.cup_grasp_offset")
    parser.add_argument("--seed", type=int, default=2000)
    args = parser.parse_args()
    start = time.perf_counter()
    offsets, wrenches = carried_grasps(range(args.seed, args.seed + args.episodes), args.grasp_offset)
    print(
        f"coffee_cup, clean expert, grasp offset up to {1e3 * args.grasp_offset:.0f} mm: {len(offsets)} of "
        f"{args.episodes} episodes carried ({time.perf_counter() - start:.0f} s)"
    )
    print(
        f"in-hand offset (cup - tool) sd x {1e3 * offsets[:, 0].std():.1f} mm, y {1e3 * offsets[:, 1].std():.1f} mm\n"
    )
    print("| wrench channel | median while carried, mean (sd) | corr. with offset x | corr. with offset y |")
    print("|---|---|---|---|")
    for i, name in enumerate(WRENCH_NAMES):
        corr = [np.corrcoef(wrenches[:, i], offsets[:, k])[0, 1] for k in (0, 1)]
        print(
            f"| {name} | {wrenches[:, i].mean():+.3f} ({wrenches[:, i].std():.3f}) | {corr[0]:+.2f} | {corr[1]:+.2f} |"
        )
    torques = wrenches[:, [WRENCH_NAMES.index(n) for n in TORQUE_CHANNELS]]
    error = leave_one_out_readout_error(torques, offsets)
    print(
        f"\nleave-one-out linear readout of the offset from {', '.join(TORQUE_CHANNELS)}: error sd "
        f"x {1e3 * error[0]:.1f} mm, y {1e3 * error[1]:.1f} mm (the offset's own sd "
        f"{1e3 * offsets[:, 0].std():.1f}, {1e3 * offsets[:, 1].std():.1f})"
    )


if __name__ == "__main__":
    main()

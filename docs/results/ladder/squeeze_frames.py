"""How much of a training set is the squeeze, where the fingertip force should decide the gripper?

    python docs/results/ladder/squeeze_frames.py data/egg_r1dart > squeeze_frames.txt

Per demonstration: the frames where the gripper is still closing while a pad touches (normal force > 0.3 N),
and the frames from the first touch until both pads read 2.5 N. The scripted expert closes until both pads read
its target force, so these are the frames whose action depends on the wrench; every other frame's action is
decided by what the cameras and the joint state show.
"""

import sys
from pathlib import Path

import numpy as np

from lerobot_torl.data import schema
from lerobot_torl.data.io import load_columns
from lerobot_torl.data.wrench import SQUEEZE_CLOSING_M, squeeze_frames_of_table
from lerobot_torl.policies.torl_reference.configuration_torl_reference import TorlReferenceConfig

TOUCH_N = 0.3
SQUEEZED_N = 2.5


def main(root: str) -> None:
    cols = load_columns(root, ["episode_index", schema.ACTION, schema.WRENCH])
    episode, gripper = cols["episode_index"], cols[schema.ACTION][:, schema.GRIPPER_INDEX]
    pads = cols[schema.WRENCH][:, list(schema.PAD_NORMAL_INDICES)]
    same_episode = np.r_[False, episode[1:] == episode[:-1]]
    closing = same_episode & np.r_[False, gripper[1:] < gripper[:-1] - 1e-5]
    squeeze = closing & (pads.max(1) > TOUCH_N)
    per_episode = np.bincount(episode[squeeze], minlength=episode.max() + 1)
    touch_to_squeezed = []
    for e in np.unique(episode):
        rows = np.flatnonzero(episode == e)
        touched, squeezed = rows[pads[rows].max(1) > TOUCH_N], rows[pads[rows].min(1) >= SQUEEZED_N]
        if len(touched) and len(squeezed):
            touch_to_squeezed.append(squeezed[0] - touched[0])
    print(f"{Path(root).name}: {len(episode)} frames, {len(np.unique(episode))} demonstrations")
    print(
        f"gripper closing while a pad reads > {TOUCH_N} N: {squeeze.sum()} frames "
        f"({100 * squeeze.mean():.1f} % of all), median {np.median(per_episode):.0f} per demonstration"
    )
    print(f"gripper closing at all: {closing.sum()} frames ({100 * closing.mean():.1f} %)")
    print(
        f"a pad reads > {TOUCH_N} N (grasped or touching): {100 * (pads.max(1) > TOUCH_N).mean():.1f} % of frames"
    )
    config = TorlReferenceConfig(backbone="small", tokenizer="torl_offline")
    weighted = squeeze_frames_of_table(
        episode, gripper, pads.max(1), config.n_action_steps, config.contact_force_threshold
    )
    print(
        f"squeeze frames as --policy.squeeze_loss_weight weighs them (pad > {config.contact_force_threshold} N, "
        f"command closing > {1e3 * SQUEEZE_CLOSING_M:.1f} mm over the next {config.n_action_steps} steps): "
        f"{weighted.sum()} frames ({100 * weighted.mean():.1f} %)"
    )
    p10, p50, p90 = np.percentile(touch_to_squeezed, [10, 50, 90])
    print(
        f"frames from the first touch until both pads read {SQUEEZED_N} N: median {p50:.0f} "
        f"(p10 {p10:.0f}, p90 {p90:.0f}) at 20 fps, over {len(touch_to_squeezed)} demonstrations"
    )


if __name__ == "__main__":
    main(sys.argv[1])

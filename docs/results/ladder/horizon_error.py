"""How well a checkpoint's chunk fits, step by step along the horizon (horizon_error.txt).

For 64 random frames of a dataset (the same picks as `torl-eval open-loop`): per horizon step h, the median over
frames of |a_h - demo a_h| (mean over joints 1-6, rad) and the motion ratio sum(p . d) / sum(d . d), where
p = a_h - s and d = demo a_h - s (1: the chunk moves as far as the demonstration, below 1: it falls short).
torl_reference chunks are sampled from zero noise (the protocol's inference_noise_scale 0); ACT's chunk is its
deterministic output (latent 0).

With --swap_images each frame's camera images are replaced by those of another of the 64 frames (the next pick,
mostly another episode and phase) while state and wrench stay the frame's own: how much of the chunk the
images decide (an error that barely rises means the policy hardly looks).

    python docs/results/ladder/horizon_error.py [--swap_images] DATASET_ROOT LABEL=KIND:CHECKPOINT ...   (KIND: torl | act)
"""

import sys
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

from lerobot_torl.eval.open_loop import pick_frames

HORIZON_STEPS = (0, 4, 9, 19, 29, 49)


def act_predictor(checkpoint):
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.factory import make_pre_post_processors

    policy = ACTPolicy.from_pretrained(checkpoint).eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=checkpoint)

    def predict(item):
        batch = {k: (v.unsqueeze(0) if isinstance(v, torch.Tensor) else [v]) for k, v in item.items()}
        with torch.no_grad():
            return post(policy.predict_action_chunk(pre(batch))).numpy()[0]

    return policy.config, predict


def torl_predictor(checkpoint, root):
    from lerobot_torl.eval.open_loop import _load, _preprocessed

    actor, _ = _load(checkpoint, root, "cpu")
    policy = actor.policy
    zero = torch.zeros((1, policy.config.chunk_size, policy.config.max_action_dim))

    def predict(item):
        with torch.no_grad():
            return policy.reference_query(_preprocessed(actor, item), noise=zero).actions_absolute.numpy()[0]

    return policy.config, predict


def horizon_rows(root, config, predict, swap_images=False):
    meta = LeRobotDatasetMetadata("local/horizon", root=root)
    dataset = LeRobotDataset(
        "local/horizon", root=root, delta_timestamps=resolve_delta_timestamps(config, meta)
    )
    picks = pick_frames(np.arange(len(dataset)), 64, seed=0)
    dot, norm, errors = 0.0, 0.0, []
    for index, other in zip(picks, np.roll(picks, 1), strict=True):
        item = dataset[int(index)]
        if swap_images:
            donor = dataset[int(other)]
            item.update({k: v for k, v in donor.items() if k.startswith("observation.images.")})
        demo, valid = item["action"].numpy(), ~item["action_is_pad"].numpy()
        state = item["observation.state"].numpy().reshape(-1)
        chunk = predict(item)
        moved, demo_moved = (chunk - state)[:, :6], (demo - state)[:, :6]
        dot = dot + np.where(valid, (moved * demo_moved).sum(1), 0.0)
        norm = norm + np.where(valid, (demo_moved * demo_moved).sum(1), 0.0)
        errors.append(np.where(valid[:, None], np.abs(chunk - demo)[:, :6], np.nan))
    error = np.nanmedian(np.stack(errors), axis=0).mean(axis=1)
    return [(error[h], dot[h] / norm[h]) for h in HORIZON_STEPS]


def main(*args):
    swap_images = "--swap_images" in args
    root, *specs = [a for a in args if a != "--swap_images"]
    root = Path(root)
    swapped = ", images swapped with another frame's" if swap_images else ""
    print(
        f"{root.name}: 64 frames{swapped}; per step h, median |a_h - demo a_h| (rad, mean j1-6) / motion ratio\n"
    )
    print("| checkpoint | " + " | ".join(f"h = {h}" for h in HORIZON_STEPS) + " |")
    print("|---" * (len(HORIZON_STEPS) + 1) + "|")
    for spec in specs:
        label, rest = spec.split("=", 1)
        kind, checkpoint = rest.split(":", 1)
        config, predict = act_predictor(checkpoint) if kind == "act" else torl_predictor(checkpoint, root)
        cells = [f"{e:.4f} / {r:.2f}" for e, r in horizon_rows(root, config, predict, swap_images)]
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main(*sys.argv[1:])

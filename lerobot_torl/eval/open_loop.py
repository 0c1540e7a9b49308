"""Open-loop check of a ``torl_reference`` checkpoint on its training frames (``torl-eval open-loop``).

A cheap signal before spending time on rollouts: on dataset frames, how far is the policy's first action
(and its first ``n_action_steps``) from the demonstrated one, compared with the demonstrator's own command
minus state gap (how far each command leads the robot)? A policy whose error is not well below that gap
cannot replay its demonstrations in closed loop. The spread across flow-matching noise draws shows how much
of the error is sampling noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

JOINTS = ("j1", "j2", "j3", "j4", "j5", "j6", "gripper")


@dataclass
class OpenLoopReport:
    frames: int
    draws: int
    first_error: np.ndarray  # (7,) median over frames of |a_0 - demo a_0|, mean over draws
    chunk_error: np.ndarray  # (7,) median over frames of the mean |a_k - demo a_k| over the executed steps
    spread: np.ndarray  # (7,) median over frames of the std of a_0 across draws
    expert_gap: np.ndarray  # (7,) median over frames of |demo a_0 - state|

    def table(self) -> str:
        lines = [
            f"open-loop error on {self.frames} training frames, {self.draws} noise draws each "
            "(medians over frames; joints in rad, gripper in m)",
            "",
            "| | " + " | ".join(JOINTS) + " |",
            "|---" * (len(JOINTS) + 1) + "|",
        ]
        for name, row in (
            ("first action error", self.first_error),
            ("executed-chunk error", self.chunk_error),
            ("spread across draws", self.spread),
            ("expert command - state", self.expert_gap),
        ):
            lines.append(f"| {name} | " + " | ".join(f"{v:.4f}" for v in row) + " |")
        return "\n".join(lines)


def open_loop_report(
    policy_path: str | Path,
    dataset_root: str | Path,
    frames: int = 64,
    draws: int = 4,
    seed: int = 0,
    device: str = "cpu",
) -> OpenLoopReport:
    import torch
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

    from lerobot_torl.data import schema
    from lerobot_torl.data.processor_steps import register_training_dataset
    from lerobot_torl.eval.actors import LeRobotPolicyActor

    actor = LeRobotPolicyActor(policy_path, task_description="", device=device, name="open-loop")
    policy = actor.policy
    root = Path(dataset_root)
    meta = LeRobotDatasetMetadata("local/open_loop", root=root)
    register_training_dataset(root, meta.fps)  # the wrench windows of these frames come from this dataset
    dataset = LeRobotDataset(
        "local/open_loop", root=root, delta_timestamps=resolve_delta_timestamps(policy.config, meta)
    )
    rng = np.random.default_rng(seed)
    picks = rng.choice(len(dataset), size=min(frames, len(dataset)), replace=False)
    steps = policy.config.n_action_steps
    first, chunk, spread, gap = [], [], [], []
    generator = torch.Generator().manual_seed(seed)
    for index in picks:
        item = dataset[int(index)]
        batch = {k: (v.unsqueeze(0) if isinstance(v, torch.Tensor) else [v]) for k, v in item.items()}
        batch = actor.preprocessor(batch)
        demo = item["action"].numpy()  # (H, 7) absolute targets
        valid = ~item["action_is_pad"].numpy()
        state = item[schema.STATE].numpy().reshape(-1)
        # All draws in one query: the frame repeated along the batch, one noise per row (one prefix pass).
        repeated = {
            k: (v.repeat_interleave(draws, 0) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()
        }
        noise = torch.randn(
            (draws, policy.config.chunk_size, policy.config.max_action_dim), generator=generator
        )
        samples = (
            policy.reference_query(repeated, noise=noise.to(device)).actions_absolute.cpu().numpy()
        )  # (draws, H, 7)
        executed = valid[:steps]
        first.append(np.abs(samples[:, 0] - demo[0]).mean(0))
        chunk.append(np.abs(samples[:, :steps][:, executed] - demo[:steps][executed]).mean((0, 1)))
        spread.append(samples[:, 0].std(0))
        gap.append(np.abs(demo[0] - state))
    med = lambda rows: np.median(np.stack(rows), axis=0)  # noqa: E731
    return OpenLoopReport(len(picks), draws, med(first), med(chunk), med(spread), med(gap))

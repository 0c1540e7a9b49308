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

from lerobot_torl.config_errors import check_choice

JOINTS = ("j1", "j2", "j3", "j4", "j5", "j6", "gripper")


def _per_joint_table(title: str, rows: list[tuple[str, np.ndarray]], digits: int) -> str:
    """A markdown table, one row per (name, (7,) values), joints as columns, under a one-line title."""
    lines = [title, "", "| | " + " | ".join(JOINTS) + " |", "|---" * (len(JOINTS) + 1) + "|"]
    for name, row in rows:
        lines.append(f"| {name} | " + " | ".join(f"{v:.{digits}f}" for v in row) + " |")
    return "\n".join(lines)


# Which training frames the reports are measured on (torl-eval open-loop --frame_set), as their titles name them.
FRAME_SETS = {
    "all": "",
    "contact": "in contact",  # a fingertip's normal force above the policy's contact_force_threshold
    "squeeze": "at a squeeze (a pad touches, the gripper command still closing)",  # data.wrench.squeeze_frames
}


def _frames_title(frames: int, frame_set: str) -> str:
    return " ".join(filter(None, (f"{frames} training frames", FRAME_SETS[frame_set])))


@dataclass
class OpenLoopReport:
    frames: int
    draws: int
    first_error: np.ndarray  # (7,) median over frames of |a_0 - demo a_0|, mean over draws
    chunk_error: np.ndarray  # (7,) median over frames of the mean |a_k - demo a_k| over the executed steps
    spread: np.ndarray  # (7,) median over frames of the std of a_0 across draws
    expert_gap: np.ndarray  # (7,) median over frames of |demo a_0 - state|
    frame_set: str = "all"  # a key of FRAME_SETS

    def table(self) -> str:
        return _per_joint_table(
            f"open-loop error on {_frames_title(self.frames, self.frame_set)}, {self.draws} noise draws each "
            "(medians over frames; joints in rad, gripper in m)",
            [
                ("first action error", self.first_error),
                ("executed-chunk error", self.chunk_error),
                ("spread across draws", self.spread),
                ("expert command - state", self.expert_gap),
            ],
            digits=4,
        )


@dataclass
class WrenchEffectReport:
    frames: int
    steps: int
    wrench_effect: np.ndarray  # (7,) median over contact frames of the mean |chunk(w) - chunk(free air)|
    noise_effect: np.ndarray  # (7,) the same between two noise draws with the frame's own wrench
    demo_motion: np.ndarray  # (7,) median over contact frames of the mean |demo a_k - state|
    frame_set: str = "contact"  # a key of FRAME_SETS

    def table(self) -> str:
        return _per_joint_table(
            f"wrench effect on {_frames_title(self.frames, self.frame_set)}, first {self.steps} steps of the chunk "
            "(medians over frames; joints in rad, gripper in m)",
            [
                ("frame's wrench vs free-air wrench", self.wrench_effect),
                ("one noise draw vs another", self.noise_effect),
                ("demonstrated motion (a_k - state)", self.demo_motion),
            ],
            digits=5,
        )


def _load(policy_path: str | Path, dataset_root: str | Path, device: str):
    """(actor, dataset): the checkpoint as deployed and its training frames with the policy's action chunks."""
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

    from lerobot_torl.data.processor_steps import register_training_dataset
    from lerobot_torl.eval.actors import LeRobotPolicyActor

    actor = LeRobotPolicyActor(policy_path, task_description="", device=device, name="open-loop")
    root = Path(dataset_root)
    meta = LeRobotDatasetMetadata("local/open_loop", root=root)
    register_training_dataset(root, meta.fps)  # the wrench windows of these frames come from this dataset
    dataset = LeRobotDataset(
        "local/open_loop", root=root, delta_timestamps=resolve_delta_timestamps(actor.policy.config, meta)
    )
    return actor, dataset


def _frame_candidates(policy, dataset, dataset_root: str | Path, frame_set: str) -> np.ndarray:
    """Indices of the training frames in ``frame_set`` (a key of ``FRAME_SETS``)."""
    from lerobot_torl.data import schema
    from lerobot_torl.data.io import load_columns
    from lerobot_torl.data.wrench import squeeze_frames_of_table

    check_choice("--frame_set", frame_set, list(FRAME_SETS))
    if frame_set == "all":
        return np.arange(len(dataset))
    # raw N / N·m and m, one row per frame, sorted by index
    table = load_columns(dataset_root, ["episode_index", schema.ACTION, schema.WRENCH])
    pad_force = table[schema.WRENCH][:, list(schema.PAD_NORMAL_INDICES)].max(1)
    threshold = policy.config.contact_force_threshold
    chosen = pad_force > threshold
    if frame_set == "squeeze":
        gripper = table[schema.ACTION][:, schema.GRIPPER_INDEX]
        chosen = squeeze_frames_of_table(
            table["episode_index"], gripper, pad_force, policy.config.n_action_steps, threshold
        )
    if not chosen.any():
        raise ValueError(
            f"{dataset_root}: no training frame is {FRAME_SETS[frame_set]} "
            f"(--frame_set={frame_set}, contact threshold {threshold} N)"
        )
    return table["index"][chosen]


def pick_frames(candidates: np.ndarray, frames: int, seed: int) -> np.ndarray:
    """``frames`` distinct frame indices drawn from ``candidates`` (all of them if fewer), the same for the same seed."""
    return np.random.default_rng(seed).choice(candidates, size=min(frames, len(candidates)), replace=False)


def _preprocessed(actor, item: dict, copies: int = 1) -> dict:
    """One dataset frame through the policy's preprocessor, repeated ``copies`` times along the batch."""
    import torch

    batch = {k: (v.unsqueeze(0) if isinstance(v, torch.Tensor) else [v]) for k, v in item.items()}
    batch = actor.preprocessor(batch)
    return {
        k: (v.repeat_interleave(copies, 0) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()
    }


def open_loop_report(
    policy_path: str | Path,
    dataset_root: str | Path,
    frames: int = 64,
    draws: int = 4,
    seed: int = 0,
    device: str = "cpu",
    frame_set: str = "all",
) -> OpenLoopReport:
    import torch

    from lerobot_torl.data import schema

    actor, dataset = _load(policy_path, dataset_root, device)
    policy = actor.policy
    candidates = _frame_candidates(policy, dataset, dataset_root, frame_set)
    picks = pick_frames(candidates, frames, seed)
    steps = policy.config.n_action_steps
    first, chunk, spread, gap = [], [], [], []
    generator = torch.Generator().manual_seed(seed)
    for index in picks:
        item = dataset[int(index)]
        demo = item["action"].numpy()  # (H, 7) absolute targets
        valid = ~item["action_is_pad"].numpy()
        state = item[schema.STATE].numpy().reshape(-1)
        # All draws in one query: the frame repeated along the batch, one noise per row (one prefix pass).
        repeated = _preprocessed(actor, item, draws)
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
    return OpenLoopReport(
        len(picks), draws, med(first), med(chunk), med(spread), med(gap), frame_set=frame_set
    )


def wrench_effect_report(
    policy_path: str | Path,
    dataset_root: str | Path,
    frames: int = 64,
    seed: int = 0,
    device: str = "cpu",
    frame_set: str = "contact",
) -> WrenchEffectReport:
    """How far the frame's wrench moves the chunk, against the noise draw and the demonstration.

    On training frames where a fingertip is in contact (normal force above the policy's
    ``contact_force_threshold``; ``frame_set="squeeze"``: only those where the demonstrated gripper command is
    still closing, ``lerobot_torl.data.wrench.squeeze_frames``; "all" means "contact" here), the chunk with the
    frame's own wrench window is compared with the chunk for the same image, prompt and noise but the wrench of
    the episode's first frame (the sensor in free air) and a flat history. A wrench path the policy uses moves the
    chunk by a share of the demonstrated motion; one it ignores moves it by far less than a change of noise draw
    does.
    """
    import torch

    from lerobot_torl.data import schema
    from lerobot_torl.data.processor_steps import WRENCH_HISTORY

    frame_set = "contact" if frame_set == "all" else frame_set
    actor, dataset = _load(policy_path, dataset_root, device)
    policy = actor.policy
    if not policy.config.uses_wrench:
        raise ValueError(f"{policy_path}: fusion={policy.config.fusion} reads no wrench")
    candidates = _frame_candidates(policy, dataset, dataset_root, frame_set)
    picks = pick_frames(candidates, frames, seed)
    episode_start = np.asarray(dataset.meta.episodes["dataset_from_index"])
    steps = policy.config.n_action_steps
    shape = (2, policy.config.chunk_size, policy.config.max_action_dim)  # own-wrench draw 0 and 1
    generator = torch.Generator().manual_seed(seed)
    wrench_effect, noise_effect, motion = [], [], []
    for index in picks:
        item = dataset[int(index)]
        state = item[schema.STATE].numpy().reshape(-1)
        demo = item["action"].numpy()[:steps]
        own = _preprocessed(actor, item, 2)
        free_air = dict(own)
        start = int(episode_start[int(item["episode_index"])])
        free_air[schema.WRENCH] = _preprocessed(actor, dataset[start], 2)[schema.WRENCH]
        if WRENCH_HISTORY in own:  # the centred history of a constant signal
            free_air[WRENCH_HISTORY] = torch.zeros_like(own[WRENCH_HISTORY])
        noise = torch.randn(shape, generator=generator).to(device)
        with_own = policy.reference_query(own, noise=noise).actions_absolute.cpu().numpy()[:, :steps]
        with_free = policy.reference_query(free_air, noise=noise).actions_absolute.cpu().numpy()[:, :steps]
        wrench_effect.append(np.abs(with_own[0] - with_free[0]).mean(0))
        noise_effect.append(np.abs(with_own[0] - with_own[1]).mean(0))
        motion.append(np.abs(demo - state).mean(0))
    med = lambda rows: np.median(np.stack(rows), axis=0)  # noqa: E731
    return WrenchEffectReport(
        len(picks), steps, med(wrench_effect), med(noise_effect), med(motion), frame_set=frame_set
    )

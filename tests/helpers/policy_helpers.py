"""Helpers for the torl_reference tests: tiny `small` backbone policies built through LeRobot's own factory
(make_policy + make_pre_post_processors, the lerobot-train path) on the shared synthetic dataset."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import torch

VENV_BIN = Path(sys.executable).parent
REPO_ID = "local/synthetic"

# Small enough for a 2-core CPU: 32 px images (4x4 patches of 8 px per camera), 10-step horizon, 3 Euler steps.
SMALL = {
    "backbone": "small",
    "tokenizer": "torl_offline",
    "device": "cpu",
    "chunk_size": 10,
    "n_action_steps": 5,
    "image_resolution": (32, 32),
    "num_inference_steps": 3,
}
SMALL_CLI = [
    "--policy.type=torl_reference",
    "--policy.backbone=small",
    "--policy.tokenizer=torl_offline",
    "--policy.device=cpu",
    "--policy.push_to_hub=false",
    "--policy.chunk_size=10",
    "--policy.n_action_steps=5",
    "--policy.image_resolution=[32,32]",
    "--policy.num_inference_steps=3",
]


def build_small(dataset_root: Path, **overrides):
    """(policy, preprocessor, postprocessor, dataset_meta) exactly as lerobot-train builds them."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    from lerobot_torl.policies.torl_reference.configuration_torl_reference import TorlReferenceConfig

    meta = LeRobotDatasetMetadata(REPO_ID, root=dataset_root)
    cfg = TorlReferenceConfig(**{**SMALL, **overrides})
    policy = make_policy(cfg, ds_meta=meta)
    pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    return policy, pre, post, meta


def training_batch(dataset_root: Path, policy, indices=(0, 7, 29, 45)):
    """A raw collated batch of dataset frames with the policy's delta timestamps (action chunks)."""
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

    meta = LeRobotDatasetMetadata(REPO_ID, root=dataset_root)
    dataset = LeRobotDataset(
        REPO_ID, root=dataset_root, delta_timestamps=resolve_delta_timestamps(policy.config, meta)
    )
    items = [dataset[i] for i in indices]
    return torch.utils.data.default_collate(items)


def run_cli(args: list[str], cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = dict(os.environ, HF_HUB_OFFLINE="1", WANDB_MODE="disabled", TOKENIZERS_PARALLELISM="false")
    result = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    if result.returncode != 0:
        raise AssertionError(
            f"{' '.join(map(str, args))} failed ({result.returncode}):\n{result.stdout[-4000:]}\n"
            f"{result.stderr[-6000:]}"
        )
    return result

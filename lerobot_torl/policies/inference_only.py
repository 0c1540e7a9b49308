"""Shared pieces of policies that are run, never trained by ``lerobot-train`` (the scripted expert, the
deployable ``torl`` combination): no temporal windows, no optimiser, processors that only batch and move."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lerobot.configs import PreTrainedConfig
from lerobot.optim.optimizers import AdamWConfig


@dataclass
class InferenceOnlyConfig(PreTrainedConfig):
    """Base of configs whose policy has nothing to learn (register the concrete subclass)."""

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(lr=0.0)

    def get_scheduler_preset(self) -> None:
        return None


def make_passthrough_pre_post_processors(device: str | None):
    """Rename (lerobot-eval overrides it) -> batch -> device; postprocessor back to CPU. Nothing normalised."""
    from lerobot.processor import (
        AddBatchDimensionProcessorStep,
        DeviceProcessorStep,
        PolicyAction,
        PolicyProcessorPipeline,
        RenameObservationsProcessorStep,
    )
    from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action
    from lerobot.utils.constants import POLICY_POSTPROCESSOR_DEFAULT_NAME, POLICY_PREPROCESSOR_DEFAULT_NAME

    preprocessor = PolicyProcessorPipeline[dict[str, Any], dict[str, Any]](
        steps=[
            RenameObservationsProcessorStep(rename_map={}),
            AddBatchDimensionProcessorStep(),
            DeviceProcessorStep(device=device or "cpu"),
        ],
        name=POLICY_PREPROCESSOR_DEFAULT_NAME,
    )
    postprocessor = PolicyProcessorPipeline[PolicyAction, PolicyAction](
        steps=[DeviceProcessorStep(device="cpu")],
        name=POLICY_POSTPROCESSOR_DEFAULT_NAME,
        to_transition=policy_action_to_transition,
        to_output=transition_to_policy_action,
    )
    return preprocessor, postprocessor


def save_inference_only_policy(policy, directory) -> Path:
    """Write ``policy`` (config + weights) and its pass-through processors: a ``--policy.path`` directory."""

    directory = Path(directory)
    policy.save_pretrained(directory)
    preprocessor, postprocessor = make_passthrough_pre_post_processors(policy.config.device)
    preprocessor.save_pretrained(directory)
    postprocessor.save_pretrained(directory)
    return directory

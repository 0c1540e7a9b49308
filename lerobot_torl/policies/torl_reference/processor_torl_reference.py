"""Pre/post-processors of ``torl_reference``: pi0.5's pipeline plus the project's wrench windows.

Preprocessor: rename -> batch dim -> ``torl_wrench_windows`` (training: centred history + future residuals
looked up by ``index``; inference: pass-through) -> normalise (images identity, state/action QUANTILES,
wrench MEAN_STD) -> pi0.5 state-in-prompt -> tokenizer -> device.
Postprocessor: unnormalise actions -> cpu. Actions leave the policy absolute (delta chunks are internal).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import torch
from lerobot.policies.pi05.processor_pi05 import Pi05PrepareStateTokenizerProcessorStep
from lerobot.processor import (
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStep,
    ProcessorStepRegistry,
    TokenizerProcessorStep,
    make_default_policy_processor_steps,
    make_policy_processor_pipelines,
)

from lerobot_torl.data.processor_steps import WrenchWindowsProcessorStep, wrench_std_from_stats

if (
    TYPE_CHECKING
):  # annotation only: lerobot_torl.registry may import this while the config module initialises
    from .configuration_torl_reference import TorlReferenceConfig

logger = logging.getLogger(__name__)

OFFLINE_TOKENIZER = "torl_offline"


def resolve_tokenizer_name(name: str) -> str:
    if name == OFFLINE_TOKENIZER:
        from .backbone import OFFLINE_TOKENIZER_DIR

        return str(OFFLINE_TOKENIZER_DIR)
    return name


@ProcessorStepRegistry.register(name="torl_tokenizer_processor")
@dataclass
class TorlTokenizerProcessorStep(TokenizerProcessorStep):
    """LeRobot's tokenizer step; ``tokenizer_name="torl_offline"`` means the tokenizer shipped in this package.

    The symbolic name (not an install path) is what gets saved, so a checkpoint loads on any machine. A
    missing PaliGemma tokenizer is an error that names the flag, never a silent switch to another one.
    """

    def __post_init__(self):
        if self.tokenizer is None and self.tokenizer_name is not None:
            from transformers import AutoTokenizer

            try:
                self.tokenizer = AutoTokenizer.from_pretrained(resolve_tokenizer_name(self.tokenizer_name))
            except Exception as exc:  # noqa: BLE001 - re-raised with the remedy
                raise RuntimeError(
                    f"could not load tokenizer '{self.tokenizer_name}' ({type(exc).__name__}: {exc}). The PaliGemma "
                    "tokenizer is gated: log in and cache it, or train with --policy.tokenizer=torl_offline "
                    "(small backbone) to use the tokenizer shipped with lerobot_torl"
                ) from exc
            logger.info("torl_reference tokenizer: %s (vocab %d)", self.tokenizer_name, len(self.tokenizer))
            self._loaded_by_name = True
        super().__post_init__()

    def _tokenize_text(self, text: str | list[str]) -> dict[str, torch.Tensor]:
        """LeRobot's tokenisation, but a prompt longer than ``max_length`` is an error instead of a truncation.

        pi0.5's prompt ends with the binned robot state: truncating it drops the state, so different states
        give identical tokens and the policy acts blind to its own joints.
        """
        texts = [text] if isinstance(text, str) else list(text)
        lengths = [len(ids) for ids in self.input_tokenizer(texts)["input_ids"]]
        longest = max(range(len(texts)), key=lengths.__getitem__, default=None)
        if longest is not None and lengths[longest] > self.max_length:
            raise ValueError(
                f"the prompt {texts[longest]!r} is {lengths[longest]} tokens but --policy.tokenizer_max_length="
                f"{self.max_length}: pi0.5 would cut off its end (the robot state). Train with "
                f"--policy.tokenizer_max_length>={lengths[longest]} (or leave it unset for the tokenizer's default)"
            )
        return super()._tokenize_text(text)

    def get_config(self) -> dict[str, Any]:
        config = super().get_config()
        if getattr(self, "_loaded_by_name", False):
            config["tokenizer_name"] = self.tokenizer_name
        return config


def check_dataset_fps(fps: float, config: TorlReferenceConfig) -> None:
    if abs(float(fps) - config.control_fps) > 1e-6:
        raise ValueError(
            f"dataset fps {fps} != --policy.control_fps={config.control_fps}; the deployment "
            "wrench history would not match the training one"
        )


def make_torl_reference_pre_post_processors(
    config: TorlReferenceConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
    dataset_meta: Any | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    steps = make_default_policy_processor_steps(config, dataset_stats)
    input_steps: list[ProcessorStep] = [steps.rename_observations, steps.add_batch_dim]
    if config.uses_wrench:
        # lerobot-train passes dataset_meta only to reward models; make_policy leaves it on the config. The
        # policy itself registers that dataset as the wrench windows' source (it also sees it when the processors
        # come from a checkpoint's JSON and this factory never runs).
        dataset_meta = (
            dataset_meta if dataset_meta is not None else getattr(config, "_runtime_dataset_meta", None)
        )
        if dataset_meta is not None:
            check_dataset_fps(dataset_meta.fps, config)
        input_steps.append(
            WrenchWindowsProcessorStep(
                wrench_std=wrench_std_from_stats(dataset_stats),
                fps=config.control_fps,
                history_len=config.wrench_history_len,
                history_window_s=config.wrench_history_window_s,
                future_horizon=config.chunk_size,
            )
        )
    input_steps += [
        # NormalizerProcessorStep must precede the state tokenizer: pi0.5 bins the state over [-1, 1].
        steps.normalize,
        Pi05PrepareStateTokenizerProcessorStep(max_state_dim=config.max_state_dim),
        TorlTokenizerProcessorStep(
            tokenizer_name=config.tokenizer_name,
            max_length=config.tokenizer_max_length,
            padding_side="right",
            padding="max_length",
        ),
        steps.to_device,
    ]
    output_steps: list[ProcessorStep] = [steps.unnormalize, steps.to_cpu]
    return make_policy_processor_pipelines(input_steps=input_steps, output_steps=output_steps)

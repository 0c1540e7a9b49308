"""Config of ``torl_scripted``: the sim twin's scripted expert behind LeRobot's policy interface.

It needs the privileged ``observation.environment_state`` (``--env.include_environment_state=true``); it
is a test and baseline tool for the twin, not something to deploy on the robot.
"""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig
from lerobot.utils.constants import OBS_ENV_STATE

from lerobot_torl.config_errors import ConfigError
from lerobot_torl.policies.inference_only import InferenceOnlyConfig

TASKS = ("coffee_cup", "latch", "egg", "full_task")


@PreTrainedConfig.register_subclass("torl_scripted")
@dataclass
class TorlScriptedConfig(InferenceOnlyConfig):
    """Scripted latch-box expert. Nothing to train; ``seed`` makes its imperfection reproducible."""

    task: str = "coffee_cup"  # which plan to run: coffee_cup | latch | egg | full_task
    imperfect: bool = False  # add teleoperation-like noise/timing/force errors (ScriptedExpert Imperfection)
    seed: int = 0  # seed of the first episode's imperfection; each reset() uses the next one
    device: str | None = "cpu"
    push_to_hub: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.task not in TASKS:
            raise ConfigError(f"--policy.task={self.task!r}; expected one of {list(TASKS)}")

    def validate_features(self) -> None:
        if self.input_features and OBS_ENV_STATE not in self.input_features:
            raise ValueError(
                f"torl_scripted needs '{OBS_ENV_STATE}' in its inputs; run the env with "
                "--env.include_environment_state=true"
            )

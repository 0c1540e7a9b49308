"""The latch-box twin's scene settings, one set of names for every CLI that builds the twin.

``LatchBoxTwinFields`` is a mixin dataclass: LeRobot's ``EnvConfig`` for the twin
(``configuration_latchbox.TorlLatchBoxEnv``, what ``lerobot-eval --env.type=torl_latchbox`` builds) and
``torl-online``'s ``--env.type=torl_latchbox`` (``lerobot_torl.rl.online.cli.LatchboxEnvConfig``) both take
their fields from it, so ``--env.observation_height=48`` or ``--env.randomize=false`` means the same in both.
No lerobot, torch or mujoco import: draccus' error type only.
"""

from __future__ import annotations

from dataclasses import dataclass

from lerobot_torl.config_errors import ConfigError, check_range
from lerobot_torl.envs.ids import TASK_IDS


@dataclass
class LatchBoxTwinFields:
    """The twin's task, episode length, camera image size and realism switches (``--env.*``)."""

    task: str | None = "coffee_cup"  # coffee_cup | latch | egg | full_task
    episode_length: int | None = None  # control steps; None = the task's default (400, full_task 1200)
    observation_height: int = 96  # camera image height in pixels (>= 16)
    observation_width: int = 128  # camera image width in pixels (>= 16)
    sensor_realism: bool = True  # fingertip noise, drift, quantisation, 100 Hz sampling
    randomize: bool = True  # start poses and physics parameters from the episode seed

    def check_twin_fields(self) -> None:
        """ConfigError naming the ``--env.*`` flag of the first bad value (called by each ``__post_init__``)."""
        if self.task not in TASK_IDS:
            raise ConfigError(
                f"--env.task={self.task!r} is not a latch-box task; expected one of {list(TASK_IDS)}"
            )
        check_range("--env.episode_length", self.episode_length, low=1, allow_none=True)
        check_range("--env.observation_height", self.observation_height, low=16)
        check_range("--env.observation_width", self.observation_width, low=16)

"""LeRobot ``EnvConfig`` for the latch-box twin: ``--env.type=torl_latchbox --env.task=coffee_cup|latch|egg|full_task``.

Imports lerobot, so it is only imported by LeRobot's plugin loader (via ``lerobot_torl.registry``) or by code
that already uses lerobot; the env itself (``lerobot_torl.envs``) stays lerobot-free. Features map the raw
gym keys onto the dataset schema: ``observation.images.{global,wrist,fisheye}``, ``observation.state``,
``observation.wrench`` (and ``observation.environment_state`` for privileged scripted policies).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from lerobot_torl.config_errors import ConfigError, check_range
from lerobot_torl.data import schema
from lerobot_torl.envs.ids import EPISODE_STEPS, TASK_IDS, gym_id

ENV_TYPE = "torl_latchbox"
_ENV_STATE_DIM = 31  # len(lerobot_torl.envs.latchbox_env.ENV_STATE_NAMES); kept literal to stay import-light


@EnvConfig.register_subclass(ENV_TYPE)
@dataclass
class TorlLatchBoxEnv(EnvConfig):
    """The MuJoCo latch-box twin of the Piper + Pika rig (20 Hz, absolute joint/gripper targets)."""

    task: str | None = "coffee_cup"  # coffee_cup | latch | egg | full_task
    fps: int = schema.FPS
    episode_length: int | None = None  # control steps; None = the task's default (400, full_task 1200)
    observation_height: int = 96
    observation_width: int = 128
    # Privileged object poses as `observation.environment_state`: for scripted policies only (torl_scripted).
    include_environment_state: bool = False
    sensor_realism: bool = True  # fingertip noise, drift, quantisation, 100 Hz sampling
    randomize: bool = True  # start poses and physics parameters from the episode seed
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.task not in TASK_IDS:
            raise ConfigError(
                f"--env.task={self.task!r} is not a latch-box task; expected one of {list(TASK_IDS)}"
            )
        if self.fps != schema.FPS:
            raise ConfigError(f"--env.fps must be {schema.FPS} (the twin's control rate), got {self.fps}")
        check_range("--env.episode_length", self.episode_length, low=1, allow_none=True)
        check_range("--env.observation_height", self.observation_height, low=16)
        check_range("--env.observation_width", self.observation_width, low=16)
        image_shape = (self.observation_height, self.observation_width, 3)
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(schema.ACTION_DIM,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(schema.STATE_DIM,)),
            "wrench": PolicyFeature(type=FeatureType.STATE, shape=(schema.WRENCH_DIM,)),
            **{
                f"pixels/{cam}": PolicyFeature(type=FeatureType.VISUAL, shape=image_shape)
                for cam in schema.CAMERAS
            },
        }
        self.features_map = {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            "wrench": schema.WRENCH,
            **{f"pixels/{cam}": f"{OBS_IMAGES}.{cam}" for cam in schema.CAMERAS},
        }
        if self.include_environment_state:
            self.features["environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=(_ENV_STATE_DIM,))
            self.features_map["environment_state"] = OBS_ENV_STATE

    @property
    def package_name(self) -> str:
        return "lerobot_torl.envs"  # importing it registers the gym ids

    @property
    def gym_id(self) -> str:
        return gym_id(self.task)

    @property
    def gym_kwargs(self) -> dict:
        return {
            "obs_type": "pixels_agent_pos",
            "image_size": (self.observation_height, self.observation_width),
            "include_environment_state": self.include_environment_state,
            "sensor_realism": self.sensor_realism,
            "randomize": self.randomize,
            "render_mode": "rgb_array",
            "max_episode_steps": self.episode_length or EPISODE_STEPS[self.task],
        }

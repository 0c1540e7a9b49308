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

from lerobot_torl.config_errors import ConfigError
from lerobot_torl.data import schema
from lerobot_torl.envs.ids import EPISODE_STEPS, gym_id
from lerobot_torl.envs.twin_config import LatchBoxTwinFields

ENV_TYPE = "torl_latchbox"
_ENV_STATE_DIM = 31  # len(lerobot_torl.envs.latchbox_env.ENV_STATE_NAMES); kept literal to stay import-light


@EnvConfig.register_subclass(ENV_TYPE)
@dataclass
class TorlLatchBoxEnv(LatchBoxTwinFields, EnvConfig):
    """The MuJoCo latch-box twin of the Piper + Pika rig (20 Hz, absolute joint/gripper targets).

    task, episode_length, observation_height/width, sensor_realism and randomize come from
    ``LatchBoxTwinFields`` (the names and defaults ``torl-online --env.type=torl_latchbox`` takes too)."""

    fps: int = schema.FPS
    # Privileged object poses as `observation.environment_state`: for scripted policies only (torl_scripted).
    include_environment_state: bool = False
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.check_twin_fields()
        if self.fps != schema.FPS:
            raise ConfigError(f"--env.fps must be {schema.FPS} (the twin's control rate), got {self.fps}")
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

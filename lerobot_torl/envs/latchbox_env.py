"""Gymnasium wrapper of the latch-box twin, with the real robot's observation and action layout.

Observation (``obs_type="pixels_agent_pos"``): ``pixels`` {global, wrist, fisheye} uint8 HWC, ``agent_pos``
(7,) = joint_1..joint_6 [rad] + gripper opening [m] (schema.STATE_NAMES), ``wrench`` (12,) = left then right
pad [fx fy fz tx ty tz] (schema.WRENCH_NAMES). Optional: ``tactile`` {left, right} (8, 6, 3) and the
privileged ``environment_state`` (ENV_STATE_NAMES; for scripted policies only). Action: 7 absolute targets
in the state's units, executed at 20 Hz. Renderers are created on first use so the env can be built in a
forkserver worker (gymnasium AsyncVectorEnv).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from lerobot_torl.data import schema
from lerobot_torl.envs.ids import EPISODE_STEPS  # noqa: F401 - re-exported for callers
from lerobot_torl.envs.ik import PiperKinematics, grasp_rotation
from lerobot_torl.envs.model import CAMERAS, GRIPPER_MAX_OPENING, SceneLayout, arm_joint_limits
from lerobot_torl.envs.physics import LatchBoxPhysics
from lerobot_torl.envs.sensing import SensorRealism
from lerobot_torl.envs.tasks import TASKS, LatchBoxTask, Randomization

OBS_TYPES = ("pixels_agent_pos", "agent_pos")
ENV_STATE_NAMES = (
    "cup.x",
    "cup.y",
    "cup.z",
    "cup.qw",
    "cup.qx",
    "cup.qy",
    "cup.qz",
    "cup_holder.x",
    "cup_holder.y",
    "cup_holder.z",
    "latch.angle",
    "latch_bar.x",
    "latch_bar.y",
    "latch_bar.z",
    "latch_hinge.x",
    "latch_hinge.y",
    "latch_hinge.z",
    "egg.x",
    "egg.y",
    "egg.z",
    "egg.qw",
    "egg.qx",
    "egg.qy",
    "egg.qz",
    "egg_holder.x",
    "egg_holder.y",
    "egg_holder.z",
    "egg_cradle.x",
    "egg_cradle.y",
    "egg_cradle.z",
    "active_subtask",
)
READY_TCP = np.array([0.26, 0.0, 0.16])  # start pose of the tool centre point, above the middle of the table
READY_OPENING = 0.07


def ready_pose() -> np.ndarray:
    kin = PiperKinematics()
    q, err = kin.solve(
        READY_TCP, grasp_rotation(0.0), np.array([0.0, 1.57, -1.3485, 0.0, 0.0, 0.0]), iterations=200
    )
    if err > 1e-3:
        raise RuntimeError(f"ready pose unreachable (error {err:.4f} m)")
    return q


class LatchBoxEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": schema.FPS}

    def __init__(
        self,
        task: str = "coffee_cup",
        obs_type: str = "pixels_agent_pos",
        image_size: tuple[int, int] = (96, 128),
        cameras: tuple[str, ...] = CAMERAS,
        include_tactile: bool = False,
        include_environment_state: bool = False,
        sensor_realism: bool | SensorRealism = True,
        randomize: bool | Randomization = True,
        terminate_on_failure: bool = True,
        render_mode: str | None = "rgb_array",
        render_size: tuple[int, int] = (240, 320),
    ) -> None:
        if task not in TASKS:
            raise ValueError(f"task={task!r} is not a latch-box task; expected one of {list(TASKS)}")
        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type={obs_type!r}; expected one of {list(OBS_TYPES)}")
        unknown = [c for c in cameras if c not in CAMERAS]
        if unknown:
            raise ValueError(f"cameras {unknown} do not exist; the rig has {list(CAMERAS)}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}; only 'rgb_array' is supported")
        realism = (
            sensor_realism
            if isinstance(sensor_realism, SensorRealism)
            else SensorRealism(enabled=bool(sensor_realism))
        )
        rand = randomize if isinstance(randomize, Randomization) else Randomization(enabled=bool(randomize))
        self.task_name = task
        self.obs_type = obs_type
        self.image_size = tuple(int(v) for v in image_size)
        self.cameras = tuple(cameras)
        self.include_tactile = include_tactile
        self.include_environment_state = include_environment_state
        self.terminate_on_failure = terminate_on_failure
        self.render_mode = render_mode
        self.render_size = tuple(int(v) for v in render_size)
        self.physics = LatchBoxPhysics(
            SceneLayout(),
            realism,
            image_size=(
                max(self.image_size[0], self.render_size[0]),
                max(self.image_size[1], self.render_size[1]),
            ),
        )
        self.task_logic = LatchBoxTask(task, rand)
        self.task = task  # LeRobot reads env.task / env.task_description
        self.task_description = self.task_logic.description
        self._ready_q = ready_pose()
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}

        limits = arm_joint_limits()
        low = np.r_[limits[:, 0], 0.0].astype(np.float32)
        high = np.r_[limits[:, 1], GRIPPER_MAX_OPENING].astype(np.float32)
        self.action_space = gym.spaces.Box(low, high, dtype=np.float32)
        spaces: dict[str, gym.Space] = {
            "agent_pos": gym.spaces.Box(low, high, dtype=np.float32),
            "wrench": gym.spaces.Box(-np.inf, np.inf, (schema.WRENCH_DIM,), np.float32),
        }
        if obs_type == "pixels_agent_pos":
            spaces["pixels"] = gym.spaces.Dict(
                {cam: gym.spaces.Box(0, 255, (*self.image_size, 3), np.uint8) for cam in self.cameras}
            )
        if include_tactile:
            spaces["tactile"] = gym.spaces.Dict(
                {pad: gym.spaces.Box(-np.inf, np.inf, schema.TAXEL_SHAPE, np.float32) for pad in schema.PADS}
            )
        if include_environment_state:
            spaces["environment_state"] = gym.spaces.Box(-np.inf, np.inf, (len(ENV_STATE_NAMES),), np.float32)
        self.observation_space = gym.spaces.Dict(spaces)
        self._last_action = np.r_[self._ready_q, READY_OPENING]
        self._last_status = None

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        physics = self.physics
        physics.reset(self._ready_q, READY_OPENING, self.np_random)
        self.task_logic.reset(physics, self.np_random)
        physics.settle()
        self._last_action = np.r_[self._ready_q, READY_OPENING].astype(np.float32)
        self._steps = 0
        status = self.task_logic.evaluate(physics, self._last_action)
        self._last_status = status
        return self._observation(), self._info(status)

    def step(self, action):
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (schema.ACTION_DIM,):
            raise ValueError(
                f"action must have {schema.ACTION_DIM} values {list(schema.ACTION_NAMES)}, got {action.shape}"
            )
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action contains non-finite values: {action}")
        action = np.clip(action, self.action_space.low, self.action_space.high)
        self.physics.step(action)
        self._last_action = action.astype(np.float32)
        self._steps += 1
        status = self.task_logic.evaluate(self.physics, action)
        self._last_status = status
        terminated = bool(status.is_success or (status.failure is not None and self.terminate_on_failure))
        reward = 1.0 if status.is_success else 0.0
        return self._observation(), reward, terminated, False, self._info(status)

    def render(self):
        return self._render_camera("global", self.render_size)

    def close(self):
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()

    # ------------------------------------------------------------------ helpers
    def _info(self, status) -> dict[str, Any]:
        active = self.task_logic.active_subtask
        return {
            "is_success": bool(status.is_success),
            "failure": status.failure,
            "stage": int(status.stage),
            "stage_name": schema.DEFAULT_STAGE_LABELS[status.stage],
            "contact_window": bool(status.contact_window),
            "max_fingertip_force": float(self.task_logic.max_fingertip_force),
            "subtask": active.name if active is not None else "done",
        }

    def state(self) -> np.ndarray:
        return np.r_[self.physics.arm_q, self.physics.gripper_opening].astype(np.float32)

    def environment_state(self) -> np.ndarray:
        p = self.physics
        d = p.data
        values = np.r_[
            d.qpos[p.cup_qpos : p.cup_qpos + 7],
            p.site_pos("cup_holder_seat"),
            p.latch_angle,
            p.site_pos("latch_bar_center"),
            d.body("latch").xpos,
            d.qpos[p.egg_qpos : p.egg_qpos + 7],
            p.site_pos("egg_holder_seat"),
            p.site_pos("egg_cradle_seat"),
            float(self.task_logic.active),
        ]
        return values.astype(np.float32)

    def _observation(self) -> dict[str, Any]:
        stream = self.physics.stream
        obs: dict[str, Any] = {"agent_pos": self.state(), "wrench": stream.wrench.astype(np.float32)}
        if self.obs_type == "pixels_agent_pos":
            obs["pixels"] = {cam: self._render_camera(cam, self.image_size) for cam in self.cameras}
        if self.include_tactile:
            obs["tactile"] = {pad: stream.taxels[k].astype(np.float32) for k, pad in enumerate(schema.PADS)}
        if self.include_environment_state:
            obs["environment_state"] = self.environment_state()
        return obs

    def _render_camera(self, camera: str, size: tuple[int, int]) -> np.ndarray:
        renderer = self._renderers.get(size)
        if renderer is None:
            renderer = mujoco.Renderer(self.physics.model, height=size[0], width=size[1])
            self._renderers[size] = renderer
        renderer.update_scene(self.physics.data, camera=camera)
        return renderer.render().copy()

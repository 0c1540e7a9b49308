import numpy as np
import pytest

from lerobot_torl.envs.ik import PiperKinematics, grasp_rotation
from lerobot_torl.envs.latchbox_env import LatchBoxEnv


@pytest.fixture
def make_env():
    """Factory of state-only envs (no rendering) with the privileged object poses."""
    envs = []

    def factory(task: str, **kwargs) -> LatchBoxEnv:
        kwargs.setdefault("obs_type", "agent_pos")
        kwargs.setdefault("include_environment_state", True)
        env = LatchBoxEnv(task, **kwargs)
        envs.append(env)
        return env

    yield factory
    for env in envs:
        env.close()


@pytest.fixture(scope="session")
def kinematics() -> PiperKinematics:
    return PiperKinematics()


@pytest.fixture
def put_tool_at(kinematics):
    """Teleport the arm so the tool centre point is at ``position`` (constructed states); returns q."""

    def put(env: LatchBoxEnv, position, yaw: float, opening: float) -> np.ndarray:
        physics = env.physics
        q, err = kinematics.solve(
            np.asarray(position, float), grasp_rotation(yaw), physics.arm_q, iterations=300
        )
        assert err < 1e-3, f"test pose unreachable ({err:.4f} m)"
        physics.data.qpos[physics.arm_qpos] = q
        physics.data.qvel[:] = 0
        physics.data.qpos[physics.finger_qpos] = opening / 2
        physics.data.ctrl[:6] = q
        physics.data.ctrl[6] = opening
        physics.settle()
        return q

    return put

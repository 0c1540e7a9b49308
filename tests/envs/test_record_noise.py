"""torl-sim record --execution_noise: the env executes the expert's target plus a held random offset, the dataset
records the expert's own target (DART-style corrective demonstrations)."""

import numpy as np

from lerobot_torl.envs.cli import (
    RecordConfig,
    RecordEnvConfig,
    SimDatasetConfig,
    execution_noise,
    run_episode,
)


class _CountingEnv:
    task_name = "latch"

    def __init__(self):
        self.executed = []

    def reset(self, seed):
        return {"t": 0}, {}

    def step(self, action):
        self.executed.append(np.asarray(action).copy())
        done = len(self.executed) == 25
        return {"t": len(self.executed)}, 0.0, done, False, {}


class _ConstantExpert:
    def reset(self, seed):
        pass

    def act(self, obs):
        return np.full(7, 0.5, dtype=np.float32)


def _record(noise: float, seed: int = 3):
    cfg = RecordConfig(
        env=RecordEnvConfig(task="latch"),
        dataset=SimDatasetConfig(root="unused", num_episodes=1),
        execution_noise=noise,
        execution_noise_steps=10,
    )
    env, labels = _CountingEnv(), []
    run_episode(
        env, _ConstantExpert(), seed, lambda obs, a, *_: labels.append(a.copy()), execution_noise(cfg, seed)
    )
    return np.stack(env.executed), np.stack(labels)


def test_the_env_executes_a_held_offset_and_the_dataset_keeps_the_experts_target():
    executed, labels = _record(0.01)
    np.testing.assert_array_equal(labels, np.full((25, 7), 0.5, dtype=np.float32))  # what the dataset records
    offset = executed - labels
    assert np.all(offset[:, 6] == 0.0)  # the gripper is never perturbed
    for start in (0, 10, 20):  # one offset per 10-step block, a new one at each block
        block = offset[start : start + 10, :6]
        np.testing.assert_array_equal(block, np.broadcast_to(block[0], block.shape))
    assert not np.allclose(offset[0, :6], offset[10, :6]) and np.abs(offset[:, :6]).max() > 1e-3
    again, _ = _record(0.01)
    np.testing.assert_array_equal(again, executed)  # the episode seed fixes the perturbation
    other, _ = _record(0.01, seed=4)
    assert not np.allclose(other, executed)


def test_no_execution_noise_executes_the_experts_target():
    executed, labels = _record(0.0)
    np.testing.assert_array_equal(executed, labels)

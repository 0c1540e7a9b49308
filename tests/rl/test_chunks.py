import numpy as np
import pytest

from lerobot_torl.rl.refiner.chunks import count_takeovers, label_chunks

K = 10


def human_steps(n_human_per_chunk):
    """(N, K) flags with the first n steps of each chunk human... placed at the chunk end like a takeover."""
    flags = np.zeros((len(n_human_per_chunk), K))
    for i, n in enumerate(n_human_per_chunk):
        if n:
            flags[i, K - n :] = 1.0
    return flags


def test_chunk_reward_and_bootstrap_discount_hand_computed():
    gamma = 0.9
    reward = np.zeros((2, K))
    reward[0, 0] = 1.0
    reward[0, 3] = 2.0  # R_0 = 1 + 0.9^3 * 2 = 2.458
    reward[1, 9] = 1.0  # R_1 = 0.9^9 = 0.387420489
    labels = label_chunks(np.zeros((2, K)), reward, np.zeros((2, K), bool), gamma=gamma, rho_int=0.5)
    np.testing.assert_allclose(labels.reward, [2.458, 0.387420489], rtol=1e-6)
    np.testing.assert_allclose(labels.discount, [0.9**10, 0.9**10], rtol=1e-6)
    assert not labels.done.any()


def test_short_final_chunk_counts_only_executed_steps():
    gamma = 0.5
    valid = np.ones((2, K), bool)
    valid[1, 4:] = False  # the window ended after 4 steps
    reward = np.zeros((2, K))
    reward[1, 3] = 1.0
    reward[1, 5] = 100.0  # not executed: must be ignored
    terminated = np.zeros((2, K), bool)
    terminated[1, 3] = True
    labels = label_chunks(np.zeros((2, K)), reward, terminated, valid, gamma=gamma, rho_int=0.5)
    np.testing.assert_allclose(labels.reward, [0.0, 0.125])
    np.testing.assert_allclose(labels.discount, [0.5**10, 0.5**4])
    np.testing.assert_array_equal(labels.done, [False, True])


def test_boundary_detection_at_rho_int():
    # human steps per chunk: 0, 4 (rho 0.4), 5 (rho 0.5 = rho_int -> intervention-dominated), 10, 0, 4, 0
    flags = human_steps([0, 4, 5, 10, 0, 4, 0])
    labels = label_chunks(flags, np.zeros_like(flags), np.zeros(flags.shape, bool), gamma=0.99, rho_int=0.5)
    np.testing.assert_allclose(labels.rho, [0.0, 0.4, 0.5, 1.0, 0.0, 0.4, 0.0])
    np.testing.assert_array_equal(
        labels.intervention_dominated, [False, False, True, True, False, False, False]
    )
    # only chunk 1 is policy-dominated and followed by an intervention-dominated chunk
    np.testing.assert_array_equal(labels.boundary, [False, True, False, False, False, False, False])


def test_rho_int_threshold_is_respected():
    flags = human_steps([0, 4])
    at_half = label_chunks(flags, np.zeros_like(flags), np.zeros(flags.shape, bool), gamma=0.99, rho_int=0.5)
    at_04 = label_chunks(flags, np.zeros_like(flags), np.zeros(flags.shape, bool), gamma=0.99, rho_int=0.4)
    assert not at_half.boundary[0] and at_04.boundary[0]


def test_last_chunk_is_never_a_boundary_and_shapes_are_checked():
    labels = label_chunks(human_steps([0]), np.zeros((1, K)), np.zeros((1, K), bool), gamma=0.99, rho_int=0.5)
    assert not labels.boundary[0]
    with pytest.raises(ValueError, match="step_reward"):
        label_chunks(np.zeros((2, K)), np.zeros((2, K - 1)), np.zeros((2, K), bool), gamma=0.99, rho_int=0.5)
    with pytest.raises(ValueError, match="rho_int"):
        label_chunks(np.zeros((2, K)), np.zeros((2, K)), np.zeros((2, K), bool), gamma=0.99, rho_int=0.0)


def test_count_takeovers():
    assert count_takeovers([0, 1, 1, 0, 0, 1, 0]) == 2
    assert count_takeovers([1, 1, 0]) == 1
    assert count_takeovers([0, 0]) == 0

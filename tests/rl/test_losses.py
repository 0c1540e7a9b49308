import copy

import numpy as np
import pytest
import torch

from lerobot_torl.rl.refiner import losses
from lerobot_torl.rl.refiner.networks import Critics, ema_update

from .conftest import small_refiner


def test_q_task_target_hand_computed():
    reward = torch.tensor([1.0, 0.5, 0.0])
    discount = torch.tensor([0.9, 0.9, 0.9])
    done = torch.tensor([False, True, False])
    next_q = torch.tensor([2.0, 10.0, -1.0])
    y = losses.td_target(reward, discount, done, next_q)
    torch.testing.assert_close(y, torch.tensor([1.0 + 0.9 * 2.0, 0.5, -0.9]))


def test_q_ic_target_boundary_is_minus_c_int_without_bootstrap():
    reward = torch.tensor([0.0, 0.2, 0.0])
    discount = torch.full((3,), 0.9)
    done = torch.zeros(3, dtype=torch.bool)
    next_q = torch.tensor([5.0, 5.0, 5.0])  # a large human-segment value must not leak into the boundary
    boundary = torch.tensor([True, False, False])
    failure = torch.zeros(3, dtype=torch.bool)
    y = losses.q_ic_target(reward, discount, done, next_q, boundary, failure, c_int=1.0)
    torch.testing.assert_close(y, torch.tensor([-1.0, 0.2 + 4.5, 4.5]))


def test_q_ic_targets_order_success_clean_boundary_failure():
    """One policy chunk of each kind, labelled from per-step records by label_chunks as the replay does.

    Hand-computed (gamma 0.99, K 10, c_int 1): success at step 5 -> 0.99^4 = 0.96059601; a clean chunk
    bootstrapping onto the lowest value a censored return can take (-c_int) -> -0.99^10 = -0.90438208;
    a boundary -> -1 whatever the human segment is worth; a failure at step 7 -> -1 (R = 0 would be above
    the boundary: the ordering a fast self-inflicted failure must not win).
    """
    from lerobot_torl.rl.refiner.chunks import label_chunks

    gamma, c_int, k = 0.99, 1.0, 10
    # rows: success | clean, then a policy chunk | boundary, then the human's chunk | failure
    human = np.zeros((5, k))
    human[3] = 1.0
    reward = np.zeros((5, k))
    reward[0, 4] = 1.0
    terminated = np.zeros((5, k), bool)
    terminated[0, 4] = terminated[4, 6] = True
    valid = np.ones((5, k), bool)
    valid[0, 5:] = valid[4, 7:] = False
    episodes = [slice(0, 1), slice(1, 2), slice(2, 4), slice(4, 5)]
    parts = [
        label_chunks(human[e], reward[e], terminated[e], valid[e], gamma=gamma, rho_int=0.5) for e in episodes
    ]
    cat = lambda name: torch.as_tensor(np.concatenate([getattr(lab, name) for lab in parts]))  # noqa: E731
    next_q = torch.tensor([7.0, -c_int, 5.0, 5.0, 7.0])  # success/failure are done: their 7.0 must not count
    y = losses.q_ic_target(
        cat("reward"), cat("discount"), cat("done"), next_q, cat("boundary"), cat("failure"), c_int
    )
    success, clean, boundary, failure = y[0].item(), y[1].item(), y[2].item(), y[4].item()
    assert success == pytest.approx(0.99**4) and clean == pytest.approx(-(0.99**10))
    assert boundary == -c_int and failure == -c_int
    assert success > clean > boundary >= failure
    # the labels behind it: only the terminal chunk without reward is a failure
    assert cat("failure").tolist() == [False, False, False, False, True]
    assert cat("boundary").tolist() == [False, False, True, False, False]


def test_q_ic_loss_excludes_intervention_dominated_chunks():
    q = torch.tensor([[1.0, 3.0, 100.0], [1.0, 3.0, -100.0]])  # (2, B)
    y = torch.tensor([0.0, 1.0, 0.0])
    dominated = torch.tensor([False, False, True])
    # per chunk: sum over pair of squared errors: [2*1, 2*4] -> mean over the 2 kept chunks = 5
    torch.testing.assert_close(losses.q_ic_loss(q, y, dominated), torch.tensor(5.0))
    q_changed = q.clone()
    q_changed[:, 2] = 0.0
    torch.testing.assert_close(losses.q_ic_loss(q_changed, y, dominated), torch.tensor(5.0))


def test_q_task_loss_is_mean_over_batch_sum_over_pair():
    q = torch.tensor([[1.0, 2.0], [0.0, 0.0]])
    y = torch.tensor([0.0, 0.0])
    torch.testing.assert_close(losses.q_task_loss(q, y), torch.tensor((1.0 + 4.0) / 2 + 0.0))


def test_ic_hinge_active_exactly_when_actor_below_reference():
    actor = torch.tensor([-0.5, 0.2, 0.3, -1.0])
    ref = torch.tensor([0.0, 0.2, 0.1, -0.9])
    hinge = losses.ic_hinge(actor, ref)
    torch.testing.assert_close(hinge, torch.tensor([0.5, 0.0, 0.0, 0.1]))
    np.testing.assert_array_equal(losses.hinge_active(actor, ref).numpy(), [True, False, False, True])
    assert torch.equal(hinge > 0, losses.hinge_active(actor, ref))
    # gradient flows only into the actor's value, and only where active
    actor_param = actor.clone().requires_grad_(True)
    losses.ic_hinge(actor_param, ref).sum().backward()
    torch.testing.assert_close(actor_param.grad, torch.tensor([-1.0, 0.0, 0.0, -1.0]))


def test_behaviour_target_uses_human_action_only_on_intervention_chunks():
    a_data = torch.ones(2, 3, 7)
    a_ref = torch.zeros(2, 3, 7)
    dominated = torch.tensor([True, False])
    a_bar = losses.behaviour_target(a_data, a_ref, dominated, reference_only=False)
    assert torch.equal(a_bar[0], a_data[0]) and torch.equal(a_bar[1], a_ref[1])
    assert torch.equal(losses.behaviour_target(a_data, a_ref, dominated, reference_only=True), a_ref)


def test_bc_term_masks_unexecuted_steps():
    a_phi = torch.zeros(1, 4, 2)
    a_bar = torch.tensor([[[1.0, 1.0], [3.0, 3.0], [50.0, 50.0], [50.0, 50.0]]])
    valid = torch.tensor([[True, True, False, False]])
    torch.testing.assert_close(losses.bc_term(a_phi, a_bar, valid), torch.tensor([(1 + 1 + 9 + 9) / 4.0]))


def test_actor_loss_terms_hand_computed():
    q_task = torch.tensor([[2.0, -1.0], [1.0, -3.0]])  # min pair -> [1, -3]; -mean/mean|.| = 1/2
    a_phi = torch.zeros(2, 1, 1)
    a_bar = torch.ones(2, 1, 1)
    valid = torch.ones(2, 1, dtype=torch.bool)
    q_ic_actor = torch.tensor([[0.0, 1.0], [0.0, 1.0]])
    q_ic_ref = torch.tensor([[0.5, 0.0], [0.5, 0.0]])  # hinge [0.5, 0] -> mean 0.25
    loss, stats = losses.actor_loss(
        q_task, a_phi, a_bar, valid, beta=2.0, lambda_ic=4.0, q_ic_actor=q_ic_actor, q_ic_ref=q_ic_ref
    )
    assert stats["q_task_term"].item() == pytest.approx(0.5)
    assert stats["ic_hinge"].item() == pytest.approx(0.25)
    assert stats["bc_term"].item() == pytest.approx(1.0)
    assert stats["hinge_active_fraction"].item() == pytest.approx(0.5)
    assert loss.item() == pytest.approx(0.5 + 4.0 * 0.25 + 2.0 * 1.0)


def test_ema_update_hand_computed():
    source = Critics(small_refiner())
    target = copy.deepcopy(source)
    with torch.no_grad():
        for p in target.parameters():
            p.fill_(1.0)
        for p in source.parameters():
            p.fill_(3.0)
    ema_update(target, source, tau=0.25)
    for p in target.parameters():
        torch.testing.assert_close(p, torch.full_like(p, 1.5))  # 0.75 * 1 + 0.25 * 3

"""The batched critic ensemble computes exactly what four separate MLPs would."""

import torch
from torch import nn

from lerobot_torl.rl.refiner.networks import Critics

from .conftest import small_refiner


def per_member_q(
    critics: Critics, features: torch.Tensor, chunk_n: torch.Tensor, member: int
) -> torch.Tensor:
    """One member as a plain MLP: Linear -> LayerNorm(affine) -> SiLU per hidden layer, then Linear."""
    x = torch.cat([features, chunk_n.flatten(1)], dim=-1)
    for layer, norm in zip(critics.layers, critics.norms):
        x = x @ layer.weight[member] + layer.bias[member, 0]
        x = nn.functional.layer_norm(x, x.shape[-1:], norm.weight[member, 0], norm.bias[member, 0])
        x = nn.functional.silu(x)
    return (x @ critics.out.weight[member] + critics.out.bias[member, 0]).squeeze(-1)


def batch(critics: Critics, n: int = 5):
    torch.manual_seed(1)
    features = torch.randn(n, critics.encoder.out_dim)
    chunk = torch.randn(n, critics.cfg.dims.chunk, critics.cfg.dims.action)
    return features, chunk


def test_batched_ensemble_equals_per_member_mlps():
    torch.manual_seed(0)
    critics = Critics(small_refiner())
    with torch.no_grad():  # non-trivial LayerNorm affine parameters
        for norm in critics.norms:
            norm.weight.normal_()
            norm.bias.normal_()
    features, chunk = batch(critics)
    q = critics.heads(features, chunk)
    for i, name in enumerate(critics.heads_names):
        for j in range(2):
            torch.testing.assert_close(q[name][j], per_member_q(critics, features, chunk, 2 * i + j))


def test_projected_features_and_head_subsets_match_the_full_pass():
    torch.manual_seed(0)
    critics = Critics(small_refiner())
    features, chunk = batch(critics)
    full = critics.heads(features, chunk)
    projected = critics.project_features(features)
    torch.testing.assert_close(critics.heads(features, chunk, projected=projected)["q_task"], full["q_task"])
    only_ic = critics.heads(features, chunk, ("q_ic",), projected=projected)
    assert set(only_ic) == {"q_ic"}
    torch.testing.assert_close(only_ic["q_ic"], full["q_ic"])
    torch.testing.assert_close(critics.heads(features, chunk, ("q_task",))["q_task"], full["q_task"])


def test_frozen_heads_pass_the_same_chunk_gradient_and_none_to_the_critic():
    torch.manual_seed(0)
    critics = Critics(small_refiner())
    features, chunk = batch(critics)
    chunk_a = chunk.clone().requires_grad_(True)
    q = critics.heads(features, chunk_a)
    (q["q_task"].min(dim=0).values.sum() + q["q_ic"].min(dim=0).values.sum()).backward()
    critics.zero_grad(set_to_none=True)
    chunk_b = chunk.clone().requires_grad_(True)
    q = critics.heads(features, chunk_b, frozen=True, projected=critics.project_features(features).detach())
    (q["q_task"].min(dim=0).values.sum() + q["q_ic"].min(dim=0).values.sum()).backward()
    torch.testing.assert_close(chunk_b.grad, chunk_a.grad)
    assert all(p.grad is None for p in critics.parameters())

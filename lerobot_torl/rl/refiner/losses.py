"""Stage II losses, each in one place and named as in the TORL-VLA paper's Stage II (appendix A.3.3): q_task, q_ic, ic_hinge, bc_term.

All chunks are in the normalised space of ``ContextNormalizer``. Shapes: B batch; critic outputs are
(2, B) double-Q pairs, reduced with ``min`` wherever the method says min_i.
"""

from __future__ import annotations

import torch


def td_target(
    reward: torch.Tensor, discount: torch.Tensor, done: torch.Tensor, next_q_min: torch.Tensor
) -> torch.Tensor:
    """y = R + gamma^n (1 - d) * min_i Qbar^i(c', pi(c')), with gamma^n precomputed per chunk."""
    return reward + discount * (1.0 - done.float()) * next_q_min


def q_task_loss(q_task: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Q_task regresses every transition (policy and human chunks alike) onto the TD target."""
    return ((q_task - target.detach().unsqueeze(0)) ** 2).mean(dim=1).sum()


def q_ic_target(
    reward: torch.Tensor,
    discount: torch.Tensor,
    done: torch.Tensor,
    next_q_ic_min: torch.Tensor,
    boundary: torch.Tensor,
    failure: torch.Tensor,
    c_int: float,
) -> torch.Tensor:
    """The intervention-censored return y_ic of a policy-dominated chunk:

    * boundary (the human takes over next): y_ic = -c_int, no bootstrap into the human segment;
    * failure (the episode ends in a stage failure the human did not prevent): y_ic = -c_int too
      [decision, docs/online.md]: with y_ic = R = 0 there, Q_ic would rank a fast self-inflicted failure
      above being corrected;
    * otherwise the ordinary backup y_ic = R + gamma^n (1 - d) min_i Qbar_ic^i(c', pi(c')).
    """
    backup = td_target(reward, discount, done, next_q_ic_min)
    censored = boundary | failure
    return torch.where(censored, torch.full_like(backup, -c_int), backup)


def q_ic_loss(q_ic: torch.Tensor, target: torch.Tensor, intervention_dominated: torch.Tensor) -> torch.Tensor:
    """Intervention-dominated chunks are excluded: Q_ic only models the policy's own return."""
    mask = (~intervention_dominated).float()
    per_chunk = ((q_ic - target.detach().unsqueeze(0)) ** 2).sum(dim=0)
    return (per_chunk * mask).sum() / mask.sum().clamp_min(1.0)


def ic_hinge(q_ic_actor_min: torch.Tensor, q_ic_ref_min: torch.Tensor) -> torch.Tensor:
    """max(0, min_i Q_ic(c, A_ref) - min_i Q_ic(c, A_phi)) per context: pushes the actor to at least
    the reference's intervention-censored value; zero once it is there."""
    return torch.relu(q_ic_ref_min.detach() - q_ic_actor_min)


def hinge_active(q_ic_actor_min: torch.Tensor, q_ic_ref_min: torch.Tensor) -> torch.Tensor:
    """A context is IC-hinge-active when min_i Q_ic(c, A_phi) < min_i Q_ic(c, A_ref)."""
    return q_ic_actor_min < q_ic_ref_min


def bc_term(a_phi: torch.Tensor, a_bar: torch.Tensor, step_valid: torch.Tensor) -> torch.Tensor:
    """||A_phi - A_bar||^2 per context, averaged over executed steps and action dims."""
    valid = step_valid.float().unsqueeze(-1)
    sq = ((a_phi - a_bar.detach()) ** 2 * valid).sum(dim=(1, 2))
    return sq / (valid.sum(dim=(1, 2)) * a_phi.shape[-1]).clamp_min(1.0)


def behaviour_target(
    a_data: torch.Tensor, a_ref: torch.Tensor, intervention_dominated: torch.Tensor, reference_only: bool
) -> torch.Tensor:
    """A_bar: the human action on intervention-dominated chunks, A_ref otherwise (RLT: always A_ref)."""
    if reference_only:
        return a_ref
    return torch.where(intervention_dominated[:, None, None], a_data, a_ref)


def actor_loss(
    q_task_actor: torch.Tensor,
    a_phi: torch.Tensor,
    a_bar: torch.Tensor,
    step_valid: torch.Tensor,
    *,
    beta: float,
    lambda_ic: float,
    q_ic_actor: torch.Tensor | None = None,
    q_ic_ref: torch.Tensor | None = None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """L = -min Q_task(c, A_phi) / mean|Q| + lambda_ic * ic_hinge + beta * bc_term (TD3+BC-style scale)."""
    q_min = q_task_actor.min(dim=0).values
    q_task_term = -q_min.mean() / q_min.abs().mean().detach().clamp_min(1e-6)
    bc = bc_term(a_phi, a_bar, step_valid).mean()
    loss = q_task_term + beta * bc
    stats = {"q_task_term": q_task_term.detach(), "bc_term": bc.detach()}
    if q_ic_actor is not None:
        ic_actor_min = q_ic_actor.min(dim=0).values
        ic_ref_min = q_ic_ref.min(dim=0).values
        hinge = ic_hinge(ic_actor_min, ic_ref_min).mean()
        loss = loss + lambda_ic * hinge
        stats["ic_hinge"] = hinge.detach()
        stats["hinge_active_fraction"] = hinge_active(ic_actor_min, ic_ref_min).float().mean()
    return loss, stats

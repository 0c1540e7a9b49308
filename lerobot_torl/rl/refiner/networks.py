"""Refiner networks: the actor over the context groups and the Q_task / Q_ic double-Q critics.

Both embed each context group separately (Linear + LayerNorm + SiLU), concatenate, and run an MLP of the
configured depth. The four critic heads (Q_task pair, Q_ic pair) share one context encoder and run as one
batched ensemble, so a learner step costs one encoder pass per context instead of four.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from lerobot_torl.rl.config import RefinerConfig

WRENCH_GROUPS = ("wrench", "wrench_history", "w_ref")


def context_group_dims(cfg: RefinerConfig) -> dict[str, int]:
    """Flattened input width of every context group the variant uses (RLT / w/o wrench drop the wrench cues)."""
    d = cfg.dims
    groups = {
        "z_vla": d.z_vla,
        "proprio": d.proprio,
        "a_ref": d.chunk * d.action,
        "wrench": d.wrench,
        "wrench_history": d.history * d.wrench,
        "w_ref": d.chunk * d.wrench,
    }
    if not cfg.use_wrench_context:
        groups = {k: v for k, v in groups.items() if k not in WRENCH_GROUPS}
    return groups


class GroupEncoder(nn.Module):
    def __init__(self, group_dims: dict[str, int], embed_dim: int):
        super().__init__()
        self.names = tuple(group_dims)
        self.embed = nn.ModuleDict(
            {
                name: nn.Sequential(nn.Linear(width, embed_dim), nn.LayerNorm(embed_dim), nn.SiLU())
                for name, width in group_dims.items()
            }
        )
        self.out_dim = embed_dim * len(group_dims)

    def forward(self, groups: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.cat([self.embed[name](groups[name]) for name in self.names], dim=-1)


def mlp(in_dim: int, hidden_dim: int, layers: int, out_dim: int) -> nn.Sequential:
    modules: list[nn.Module] = []
    width = in_dim
    for _ in range(layers):
        modules += [nn.Linear(width, hidden_dim), nn.SiLU()]
        width = hidden_dim
    modules.append(nn.Linear(width, out_dim))
    return nn.Sequential(*modules)


class Actor(nn.Module):
    """c_t -> A_phi, the normalised K x 7 chunk itself (not a residual on A_ref) [paper]."""

    def __init__(self, cfg: RefinerConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = GroupEncoder(context_group_dims(cfg), cfg.group_embed_dim)
        self.head = mlp(
            self.encoder.out_dim, cfg.hidden_dim, cfg.actor_layers, cfg.dims.chunk * cfg.dims.action
        )

    def forward(self, groups: dict[str, torch.Tensor]) -> torch.Tensor:
        p = self.cfg.actor_reference_dropout
        if self.training and p > 0.0:
            # RLT reference dropout: without A_ref the actor must use the rest of the context.
            keep = (torch.rand(groups["a_ref"].shape[0], 1, device=groups["a_ref"].device) >= p).float()
            groups = {**groups, "a_ref": groups["a_ref"] * keep}
        out = self.head(self.encoder(groups))
        # Soft bound (identity near 0): keeps A_phi where the critics have data, so bootstrapping through
        # pi(c') cannot chase the critics' extrapolation to ever larger chunks.
        bound = self.cfg.actor_output_bound
        out = bound * torch.tanh(out / bound)
        return out.view(-1, self.cfg.dims.chunk, self.cfg.dims.action)


class EnsembleLinear(nn.Module):
    """``members`` independent Linear layers run as one batched matmul: (E, B, in) -> (E, B, out)."""

    def __init__(self, members: int, in_dim: int, out_dim: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(members, in_dim, out_dim))
        self.bias = nn.Parameter(torch.empty(members, 1, out_dim))
        bound = 1.0 / math.sqrt(in_dim)
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor, members: slice = slice(None), frozen: bool = False) -> torch.Tensor:
        weight, bias = _member_params(self, members, frozen)
        return torch.baddbmm(bias, x, weight)


class EnsembleLayerNorm(nn.Module):
    def __init__(self, members: int, width: int):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(members, 1, width))
        self.bias = nn.Parameter(torch.zeros(members, 1, width))

    def forward(self, x: torch.Tensor, members: slice = slice(None), frozen: bool = False) -> torch.Tensor:
        weight, bias = _member_params(self, members, frozen)
        return torch.addcmul(bias, nn.functional.layer_norm(x, x.shape[-1:]), weight)


def _member_params(module: nn.Module, members: slice, frozen: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """The ensemble members' (weight, bias); ``frozen`` detaches them so gradients reach only the input."""
    weight, bias = module.weight, module.bias
    if members != slice(None):  # a sliced parameter costs a full-size zero-filled gradient in backward
        weight, bias = weight[members], bias[members]
    return (weight.detach(), bias.detach()) if frozen else (weight, bias)


class Critics(nn.Module):
    """Q_task pair and (if the variant has it) Q_ic pair on a shared context encoder.

    ``forward`` returns a dict ``{"q_task": (2, B), "q_ic": (2, B)}``; report values as the min over a pair.
    The first head layer sees [features, chunk]; its weight is split by rows into a context half and a chunk
    half, so callers scoring several chunks on the same contexts can project the features once
    (``project_features``) and pass the result to ``heads``.
    """

    def __init__(self, cfg: RefinerConfig):
        super().__init__()
        self.cfg = cfg
        self.heads_names = ("q_task", "q_ic") if cfg.use_ic_critic else ("q_task",)
        members = 2 * len(self.heads_names)
        self.encoder = GroupEncoder(context_group_dims(cfg), cfg.group_embed_dim)
        in_dim = self.encoder.out_dim + cfg.dims.chunk * cfg.dims.action
        widths = [in_dim] + [cfg.hidden_dim] * cfg.critic_layers
        self.layers = nn.ModuleList(EnsembleLinear(members, a, b) for a, b in zip(widths[:-1], widths[1:]))
        # LayerNorm in every hidden layer bounds how far Q can extrapolate off the data (as in RLPD).
        self.norms = nn.ModuleList(EnsembleLayerNorm(members, b) for b in widths[1:])
        self.out = EnsembleLinear(members, widths[-1], 1)
        self.members = members

    def encode(self, groups: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.encoder(groups)

    def project_features(self, features: torch.Tensor) -> torch.Tensor:
        """Context half of the first head layer plus its bias, for every member: (E, B, hidden)."""
        first = self.layers[0]
        return torch.baddbmm(
            first.bias, features.expand(self.members, -1, -1), first.weight[:, : features.shape[-1]]
        )

    def heads(
        self,
        features: torch.Tensor,
        chunk_n: torch.Tensor,
        names: tuple[str, ...] | None = None,
        *,
        frozen: bool = False,
        projected: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Q of ``chunk_n`` (B, K, 7) on contexts with ``features``, for the heads ``names`` (default all).

        frozen: the critic weights enter detached (the actor's view: gradient reaches only ``chunk_n``).
        projected: ``project_features(features)`` computed once and shared between calls.
        """
        names = self.heads_names if names is None else names
        first = self.heads_names.index(names[0])
        if names != self.heads_names[first : first + len(names)]:
            raise ValueError(f"heads {names} must be a contiguous run of {self.heads_names}")
        n = 2 * len(names)
        members = slice(None) if n == self.members else slice(2 * first, 2 * first + n)
        if projected is None:
            x = self.layers[0](
                torch.cat([features, chunk_n.flatten(1)], dim=-1).expand(n, -1, -1), members, frozen
            )
        else:
            weight = self.layers[0].weight[members, features.shape[-1] :]
            weight = weight.detach() if frozen else weight
            x = torch.baddbmm(projected[members], chunk_n.flatten(1).expand(n, -1, -1), weight)
        x = nn.functional.silu(self.norms[0](x, members, frozen))
        for layer, norm in zip(self.layers[1:], self.norms[1:]):
            x = nn.functional.silu(norm(layer(x, members, frozen), members, frozen))
        q = self.out(x, members, frozen).squeeze(-1)  # (members, B)
        return {name: q[2 * i : 2 * i + 2] for i, name in enumerate(names)}

    def forward(self, groups: dict[str, torch.Tensor], chunk_n: torch.Tensor) -> dict[str, torch.Tensor]:
        return self.heads(self.encode(groups), chunk_n)


@torch.no_grad()
def ema_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """target <- (1 - tau) * target + tau * source, every parameter in one foreach call."""
    torch._foreach_lerp_(list(target.parameters()), list(source.parameters()), tau)

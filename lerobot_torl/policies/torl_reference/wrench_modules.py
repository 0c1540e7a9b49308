"""The wrench modules of paper App. A.3 (steps 1-4; docs/reference.md "Architecture"), one class each, named after the paper's symbols.

Shapes: B batch, N prefix length, d_vl VLM width, d_ae action-expert width, H horizon, J history length.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


class WrenchHistoryEncoder(nn.Module):
    """Step 1: lightweight MLP over the (J x 12) wrench window -> one token z_tac (B, 1, d_vl)."""

    def __init__(self, num_samples: int, wrench_dim: int, hidden: int, d_vl: int):
        super().__init__()
        self.num_samples = num_samples
        self.net = nn.Sequential(
            nn.Linear(num_samples * wrench_dim, hidden),
            nn.GELU(),
            nn.Linear(hidden, hidden),
            nn.GELU(),
            nn.Linear(hidden, d_vl),
        )

    def forward(self, window: Tensor) -> Tensor:
        if window.shape[1] != self.num_samples:
            raise ValueError(
                f"wrench window has {window.shape[1]} samples, encoder expects {self.num_samples}"
            )
        return self.net(window.flatten(1)).unsqueeze(1)


class LateFusionBlock(nn.Module):
    """Step 2: one pre-norm transformer block over [P_t; z_tac] with the prefix padding mask -> H_t."""

    def __init__(self, d_vl: int, num_heads: int, mlp_ratio: int = 2):
        super().__init__()
        self.norm_attn = nn.LayerNorm(d_vl)
        self.attn = nn.MultiheadAttention(d_vl, num_heads, batch_first=True)
        self.norm_mlp = nn.LayerNorm(d_vl)
        self.mlp = nn.Sequential(
            nn.Linear(d_vl, mlp_ratio * d_vl), nn.GELU(), nn.Linear(mlp_ratio * d_vl, d_vl)
        )

    def forward(self, tokens: Tensor, valid: Tensor) -> Tensor:
        x = self.norm_attn(tokens)
        attended, _ = self.attn(x, x, x, key_padding_mask=~valid, need_weights=False)
        tokens = tokens + attended
        return tokens + self.mlp(self.norm_mlp(tokens))


class ExpertMLP(nn.Module):
    def __init__(self, d: int, ratio: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(d, ratio * d), nn.GELU(), nn.Linear(ratio * d, d))

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)


class SoftMoE(nn.Module):
    """Step 3: rho_t = softmax(R_tac(H_t)); F_t = sum_m rho_{t,m} * E_m(H_t), per token.

    ``top_k`` < M gives ForceVLA-style sparse routing: only the k largest gates are kept (not renormalised,
    so the router still gets a gradient). Every expert is evaluated densely, so no parameter goes unused in a
    step (DDP without ``find_unused_parameters``); at M=4 this costs the same as the dense soft routing.
    """

    def __init__(self, d: int, num_experts: int, ratio: int, top_k: int | None = None):
        super().__init__()
        self.router = nn.Linear(d, num_experts)
        self.experts = nn.ModuleList(ExpertMLP(d, ratio) for _ in range(num_experts))
        self.top_k = top_k

    def routing(self, h: Tensor) -> Tensor:
        rho = torch.softmax(self.router(h), dim=-1)
        if self.top_k is not None and self.top_k < rho.shape[-1]:
            kept = torch.topk(rho, self.top_k, dim=-1).indices
            rho = rho * torch.zeros_like(rho).scatter_(-1, kept, 1.0)
        return rho

    def forward(self, h: Tensor) -> Tensor:
        rho = self.routing(h)  # (B, N, M)
        outputs = torch.stack([expert(h) for expert in self.experts], dim=-1)  # (B, N, d, M)
        return (outputs * rho.unsqueeze(-2)).sum(-1)


class HorizonProjection(nn.Module):
    """Pi_tac: H learned queries cross-attend over F_t (prefix mask applied), then project to d_ae.

    The output projection starts at zero, so a freshly added wrench path leaves the backbone's velocity
    untouched (with pi0.5 weights the step-0 model is exactly pi0.5); it still receives a gradient at step 0.
    """

    def __init__(self, d_vl: int, d_ae: int, horizon: int, num_heads: int):
        super().__init__()
        self.queries = nn.Parameter(torch.randn(horizon, d_vl) * d_vl**-0.5)
        self.norm = nn.LayerNorm(d_vl)
        self.attn = nn.MultiheadAttention(d_vl, num_heads, batch_first=True)
        self.out = nn.Linear(d_vl, d_ae)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, features: Tensor, valid: Tensor) -> Tensor:
        kv = self.norm(features)
        queries = self.queries.unsqueeze(0).expand(features.shape[0], -1, -1)
        attended, _ = self.attn(queries, kv, kv, key_padding_mask=~valid, need_weights=False)
        return self.out(attended)


class TokenToHorizon(nn.Module):
    """P^H_tac: project z_tac to d_ae and add learned horizon embeddings -> (B, H, d_ae).

    ``zero_init``: start at exactly zero (used where no alpha gate does it, TA-VLA), like ``HorizonProjection``.
    """

    def __init__(self, d_vl: int, d_ae: int, horizon: int, zero_init: bool = False):
        super().__init__()
        self.proj = nn.Linear(d_vl, d_ae)
        self.horizon_embed = nn.Parameter(
            torch.zeros(horizon, d_ae) if zero_init else torch.randn(horizon, d_ae) * 0.02
        )
        if zero_init:
            nn.init.zeros_(self.proj.weight)
            nn.init.zeros_(self.proj.bias)

    def forward(self, z_tac: Tensor) -> Tensor:
        return self.proj(z_tac) + self.horizon_embed.unsqueeze(0)


class WrenchGuidance(nn.Module):
    """Steps 1-4 for one fusion variant: wrench window + prefix states -> guidance G_t (B, H, d_ae).

    ``torl``:     G = Pi_tac(MoE(Fusion([P; z_tac]))) + alpha * P^H_tac(z_tac)   (alpha init 0)
    ``forcevla``: G = Pi_tac(sparse top-k MoE(Fusion([P; z_tac]))) with z_tac from the current wrench
    ``ta_vla``:   G = P^H_tac(z_tac), the history token injected on the action-expert side
    Ablations (torl): no history (z_tac from w_t), no MoE (one dense expert), no bypass (drop alpha term).
    """

    def __init__(self, config, d_vl: int, d_ae: int):
        super().__init__()
        self.config = config
        num_samples = config.wrench_history_len if config.history_token_effective else 1
        self.encoder = WrenchHistoryEncoder(
            num_samples, config.wrench_dim, config.wrench_encoder_hidden, d_vl
        )
        self.fusion = self.moe = self.horizon = self.bypass = None
        self.alpha = None
        if config.late_fusion_effective:
            self.fusion = LateFusionBlock(d_vl, config.fusion_num_heads)
            if config.moe_effective:
                top_k = config.forcevla_top_k if config.fusion == "forcevla" else None
                self.moe = SoftMoE(d_vl, config.num_experts, config.expert_mlp_ratio, top_k)
            else:
                self.moe = ExpertMLP(d_vl, config.expert_mlp_ratio)
            self.horizon = HorizonProjection(d_vl, d_ae, config.chunk_size, config.horizon_num_heads)
        if config.fusion == "ta_vla" or config.bypass_effective:
            self.bypass = TokenToHorizon(d_vl, d_ae, config.chunk_size, zero_init=not config.bypass_effective)
        if config.bypass_effective:
            self.alpha = nn.Parameter(torch.zeros(()))

    def wrench_token(self, window: Tensor) -> Tensor:
        return self.encoder(window)

    def forward(self, prefix: Tensor, prefix_valid: Tensor, window: Tensor) -> tuple[Tensor, Tensor]:
        """Returns (G_t (B, H, d_ae), z_tac (B, 1, d_vl))."""
        z_tac = self.encoder(window.to(prefix.dtype))
        guidance = None
        if self.fusion is not None:
            tokens = torch.cat([prefix, z_tac], dim=1)
            valid = torch.cat([prefix_valid, torch.ones_like(prefix_valid[:, :1])], dim=1)
            fused = self.moe(self.fusion(tokens, valid))
            guidance = self.horizon(fused, valid)
        if self.bypass is not None:
            bypass = self.bypass(z_tac)
            if self.alpha is not None:
                bypass = self.alpha * bypass
            guidance = bypass if guidance is None else guidance + bypass
        return guidance, z_tac

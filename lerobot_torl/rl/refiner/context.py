"""The actor context c_t (paper App. A.3, docs/online.md) and its normalisation.

``ReferenceQuery`` is the whole interface to the frozen reference policy: whatever produces one per
K-step query (the TORL reference policy, a scripted reference in the sim, a test) can drive Stage II.
Arrays are numpy, unbatched, in physical units; normalisation happens here, in one place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from lerobot_torl.rl.config import ContextDims

CONTEXT_FIELDS = ("z_vla", "proprio", "wrench", "wrench_history", "a_ref", "w_ref")


def context_shapes(dims: ContextDims) -> dict[str, tuple[int, ...]]:
    return {
        "z_vla": (dims.z_vla,),
        "proprio": (dims.proprio,),
        "wrench": (dims.wrench,),
        "wrench_history": (dims.history, dims.wrench),
        "a_ref": (dims.chunk, dims.action),
        "w_ref": (dims.chunk, dims.wrench),
    }


@dataclass
class ReferenceQuery:
    """What one query of the frozen reference gives Stage II.

    z_vla: (D,) compact VLA token. proprio: (7,) q_t at query time (rad, m). a_ref: (K, 7) first K steps of
    the reference chunk, absolute joint targets. w_ref: (K, 12) predicted wrench, absolute (residuals
    already added back to w_t). wrench: (12,) current measured w_t. wrench_history: (J, 12) measured
    samples oldest first, raw (the last one is w_t; the refiner centres them itself). a_plan (H, 7) and
    w_plan (H, 12): the reference's whole chunk (H >= K) and its predicted wrench, when the reference predicts
    them; not part of the context, only what a base route that runs the reference's chunk for longer than K
    steps takes its A_ref and W_ref from (``BasePlan``).
    """

    z_vla: np.ndarray
    proprio: np.ndarray
    a_ref: np.ndarray
    w_ref: np.ndarray
    wrench: np.ndarray
    wrench_history: np.ndarray
    a_plan: np.ndarray | None = None
    w_plan: np.ndarray | None = None

    def validated(self, dims: ContextDims) -> "ReferenceQuery":
        """Float32 copies with the shapes of ``dims``; a wrong shape or a NaN names the field."""
        out = {}
        for name, shape in context_shapes(dims).items():
            value = np.asarray(getattr(self, name), dtype=np.float32)
            if value.shape != shape:
                raise ValueError(f"ReferenceQuery.{name} has shape {value.shape}, expected {shape}")
            if not np.isfinite(value).all():
                raise ValueError(f"ReferenceQuery.{name} contains NaN or inf")
            out[name] = value
        plans = {}
        for name, width in (("a_plan", dims.action), ("w_plan", dims.wrench)):
            plan = getattr(self, name)
            if plan is not None:
                plan = np.asarray(plan, dtype=np.float32)
                if plan.ndim != 2 or plan.shape[0] < dims.chunk or plan.shape[1] != width:
                    raise ValueError(
                        f"ReferenceQuery.{name} has shape {plan.shape}, expected (H >= {dims.chunk}, {width})"
                    )
                if not np.isfinite(plan).all():
                    raise ValueError(f"ReferenceQuery.{name} contains NaN or inf")
            plans[name] = plan
        return ReferenceQuery(**out, **plans)

    def as_dict(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in CONTEXT_FIELDS}


class ContextNormalizer(torch.nn.Module):
    """Maps physical-unit contexts and chunks to the normalised space the refiner works in.

    Chunks become deltas from q_t (the paper's delta-chunk command) divided by a per-joint scale; wrench
    cues (w_ref, history) become residuals from w_t divided by a per-axis scale; z_vla and q_t are
    standardised. Statistics are fitted once on the warmup replay and then frozen (saved in checkpoints).
    """

    def __init__(self, dims: ContextDims):
        super().__init__()
        self.dims = dims
        self.register_buffer("z_mean", torch.zeros(dims.z_vla))
        self.register_buffer("z_std", torch.ones(dims.z_vla))
        self.register_buffer("proprio_mean", torch.zeros(dims.proprio))
        self.register_buffer("proprio_std", torch.ones(dims.proprio))
        self.register_buffer("wrench_mean", torch.zeros(dims.wrench))
        self.register_buffer("wrench_std", torch.ones(dims.wrench))
        self.register_buffer("delta_std", torch.ones(dims.action))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))

    @torch.no_grad()
    def fit(self, arrays: dict[str, np.ndarray], eps: float = 1e-3) -> None:
        """Fit on replay arrays (z_vla, proprio, wrench, a_ref, a_data, each batched on axis 0)."""
        if len(arrays["proprio"]) < 2:
            raise ValueError("need at least 2 chunks in replay to fit the context normaliser")

        def std(x):
            return torch.as_tensor(np.maximum(np.asarray(x).std(axis=0), eps), dtype=torch.float32)

        def mean(x):
            return torch.as_tensor(np.asarray(x).mean(axis=0), dtype=torch.float32)

        self.z_mean.copy_(mean(arrays["z_vla"]))
        self.z_std.copy_(std(arrays["z_vla"]))
        self.proprio_mean.copy_(mean(arrays["proprio"]))
        self.proprio_std.copy_(std(arrays["proprio"]))
        self.wrench_mean.copy_(mean(arrays["wrench"]))
        self.wrench_std.copy_(std(arrays["wrench"]))
        q = arrays["proprio"][:, None, :]
        deltas = np.concatenate([arrays["a_ref"] - q, arrays["a_data"] - q], axis=0).reshape(
            -1, self.dims.action
        )
        self.delta_std.copy_(std(deltas))
        self.fitted.fill_(True)

    def normalize_chunk(self, chunk: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:
        """(B, K, 7) absolute targets -> (B, K, 7) normalised deltas from q_t."""
        return (chunk - proprio[:, None, :]) / self.delta_std

    def denormalize_chunk(self, chunk_n: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:
        return chunk_n * self.delta_std + proprio[:, None, :]

    def context_groups(self, ctx: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Batched physical context -> normalised, flattened groups keyed like ``CONTEXT_FIELDS``."""
        w_t = ctx["wrench"]
        return {
            "z_vla": (ctx["z_vla"] - self.z_mean) / self.z_std,
            "proprio": (ctx["proprio"] - self.proprio_mean) / self.proprio_std,
            "wrench": (w_t - self.wrench_mean) / self.wrench_std,
            "wrench_history": ((ctx["wrench_history"] - w_t[:, None, :]) / self.wrench_std).flatten(1),
            "a_ref": self.normalize_chunk(ctx["a_ref"], ctx["proprio"]).flatten(1),
            "w_ref": ((ctx["w_ref"] - w_t[:, None, :]) / self.wrench_std).flatten(1),
        }


def stack_queries(queries: list[ReferenceQuery]) -> dict[str, torch.Tensor]:
    return {
        name: torch.as_tensor(np.stack([getattr(q, name) for q in queries]), dtype=torch.float32)
        for name in CONTEXT_FIELDS
    }

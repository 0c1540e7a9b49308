"""The frozen Stage I reference as Stage II sees it: one ``ReferenceQuery`` per chunk.

``TorlReferenceSide`` wraps a trained ``torl_reference`` policy (+ its pre-processor and the frozen token encoder):
one ``reference_query`` per chunk gives A_ref, W_ref (absolute) and z_vla. The sim twin, the robot and the deployed
``torl`` policy all query the reference through it; ``WrenchHistory`` keeps the J-sample history it is fed with.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Any

import numpy as np

from lerobot_torl.data.schema import FPS
from lerobot_torl.data.wrench import HISTORY_SPACING_S, WrenchHistoryBuffer
from lerobot_torl.rl.config import ContextDims
from lerobot_torl.rl.refiner.context import ReferenceQuery

# The reference's own execution switches: they shape how lerobot-eval runs the reference alone; Stage II queries it
# once per K-step chunk and the refiner (or base) executes that chunk, so inside Stage II they do nothing.
REFERENCE_EXECUTION_FIELDS = ("temporal_ensemble_coeff", "contact_n_action_steps")


class WrenchHistory:
    """The last J measured wrench samples, ``HISTORY_SPACING_S`` apart, oldest first (raw; the refiner centres them).

    A thin view of ``lerobot_torl.data.wrench.WrenchHistoryBuffer`` — the same sampling the reference
    saw in training; before 2 s have passed the missing samples repeat the episode's first one.
    """

    def __init__(self, dims: ContextDims):
        self.dims = dims
        self.buffer = WrenchHistoryBuffer(
            fps=FPS, history_len=dims.history, history_window_s=HISTORY_SPACING_S * dims.history
        )

    def reset(self, wrench: np.ndarray) -> None:
        self.buffer.reset()
        self.buffer.push(wrench)

    def push(self, wrench: np.ndarray) -> None:
        self.buffer.push(wrench)

    def array(self) -> np.ndarray:
        return self.buffer.history()[0]


class BasePlan:
    """The reference's action the K steps after each query stand for (A_ref, W_ref), per episode.

    ``steps`` = K (the default, the paper's K-step receding horizon): each query's own first K steps.
    ``steps`` = a multiple of K: the chunk of the query that started the plan, ``steps`` steps of it, K at a
    time; the queries in between still run (the estimator routes on each) but their own chunks are not used.
    The base route executes that A_ref and a refiner sees it in its context and is pulled to it by its BC term,
    so the reference it refines is the reference as it was scored: how a reference that needs its whole chunk
    (the shipped ``cup_torl``; docs/online.md, "The base route's horizon") runs inside Stage II.
    """

    def __init__(self, steps: int, chunk: int, flag: str = "--base_chunk_steps"):
        if steps < chunk or steps % chunk:
            raise ValueError(f"{flag}={steps} must be a positive multiple of K={chunk}")
        self.steps, self.chunk, self.flag = steps, chunk, flag
        self.reset()

    def reset(self) -> None:
        self.plan: tuple[np.ndarray, np.ndarray] | None = None
        self.used = 0

    def apply(self, query: ReferenceQuery) -> ReferenceQuery:
        """``query`` with A_ref and W_ref the plan's next K steps (the query itself when ``steps`` = K)."""
        if self.steps == self.chunk:
            return query
        if self.plan is None or self.used >= self.steps:
            for name in ("a_plan", "w_plan"):
                plan = getattr(query, name)
                if plan is None or len(plan) < self.steps:
                    got = "no whole chunk" if plan is None else f"a {len(plan)}-step chunk"
                    raise ValueError(f"{self.flag}={self.steps}: the reference gives {got} ({name})")
            self.plan, self.used = (query.a_plan[: self.steps], query.w_plan[: self.steps]), 0
        window = slice(self.used, self.used + self.chunk)
        self.used += self.chunk
        return dataclasses.replace(query, a_ref=self.plan[0][window], w_ref=self.plan[1][window])


class TorlReferenceSide:
    """A trained ``torl_reference`` policy (+ its pre-processor and the frozen token encoder) as the reference.

    [integration point] Builds the LeRobot observation from the sim observation, runs the policy's
    pre-processor, and calls ``reference_query``; A_ref / W_ref are the first K steps.
    """

    def __init__(
        self,
        policy_path: str,
        dims: ContextDims,
        task_description: str,
        token_encoder_path: str | None = None,
        device: str = "cpu",
    ):
        import torch
        from lerobot.policies.factory import make_pre_post_processors

        from lerobot_torl.policies.torl_reference.modeling_torl_reference import TorlReferencePolicy

        self.torch = torch
        self.policy = TorlReferencePolicy.from_pretrained(policy_path).to(device).eval()
        # The checkpoint's own device step says where it was trained; the query runs where it is asked to.
        self.preprocessor, _ = make_pre_post_processors(
            self.policy.config,
            pretrained_path=policy_path,
            preprocessor_overrides={"device_processor": {"device": str(device)}},
        )
        self.token_encoder = None
        if token_encoder_path is not None:
            from lerobot_torl.policies.torl_reference.token_encoder import VLATokenEncoder

            self.token_encoder = VLATokenEncoder.load(token_encoder_path, device=device).eval()
        self.dims, self.task, self.device = dims, task_description, device
        cfg = self.policy.config
        spacing = cfg.wrench_history_window_s / cfg.wrench_history_len
        if cfg.wrench_history_len != dims.history or abs(spacing - HISTORY_SPACING_S) > 1e-6:
            raise ValueError(
                f"{policy_path}: the reference's wrench history ({cfg.wrench_history_len} samples over "
                f"{cfg.wrench_history_window_s} s) differs from Stage II's ({dims.history} samples, {HISTORY_SPACING_S} s apart)"
            )
        unused = {f: getattr(cfg, f) for f in REFERENCE_EXECUTION_FIELDS if getattr(cfg, f, None) is not None}
        if unused:
            logging.warning(
                "%s: the reference's execution settings %s are not used by Stage II, which queries it once per "
                "%d-step chunk (docs/online.md, 'The reference inside Stage II')",
                policy_path,
                unused,
                dims.chunk,
            )

    def reset(self) -> None:
        self.policy.reset()

    def modules(self) -> list:
        """The torch modules of the reference side (for a caller that moves them, e.g. ``TorlPolicy.to``)."""
        return [m for m in (self.policy, self.token_encoder) if m is not None]

    def set_device(self, device) -> None:
        """Where queries run from now on (after the modules were moved there)."""
        self.device = str(device)

    def query(self, obs: dict) -> ReferenceQuery:
        """Sim-style observation (agent_pos, wrench, pixels HWC uint8, wrench_history) -> ReferenceQuery."""
        torch = self.torch
        from lerobot_torl.data import schema

        raw: dict[str, Any] = {
            schema.STATE: torch.as_tensor(obs["agent_pos"])[None],
            schema.WRENCH: torch.as_tensor(obs["wrench"])[None],
        }
        for cam, image in obs.get("pixels", {}).items():
            raw[schema.image_key(cam)] = torch.as_tensor(image).permute(2, 0, 1)[None].float() / 255.0
        return self.query_lerobot(raw, obs["wrench_history"])

    def query_lerobot(self, raw: dict[str, Any], wrench_history: np.ndarray) -> ReferenceQuery:
        """One reference query from a LeRobot observation of batch size 1 (state, wrench, images as float
        CHW in [0, 1], optional task) plus the raw J x 12 wrench history (oldest first)."""
        torch = self.torch
        from lerobot_torl.data import schema
        from lerobot_torl.data.processor_steps import WRENCH_HISTORY

        raw = {**raw, "task": raw.get("task") or [self.task]}
        batch = self.preprocessor(raw)
        # set_device may have moved the reference after the preprocessor's device step was built
        batch = {k: v.to(self.device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}
        # The same centred history the reference was trained on, in its normalised units (the offset cancels).
        w = raw[schema.WRENCH].reshape(-1).detach().cpu().numpy().astype(np.float32)
        scale = self.policy.wrench_scale.detach().cpu().numpy().reshape(-1)
        centred = (np.asarray(wrench_history, np.float32) - w[None]) / scale
        batch[WRENCH_HISTORY] = torch.as_tensor(centred, dtype=torch.float32, device=self.device)[None]
        result = self.policy.reference_query(batch, token_encoder=self.token_encoder)
        if result.z_vla is None:
            raise ValueError(
                "the reference returned no z_vla: pass the trained token encoder (--env.token_encoder_path)"
            )
        k = self.dims.chunk
        if result.actions_absolute.shape[1] < k:
            raise ValueError(
                f"the reference predicts {result.actions_absolute.shape[1]} steps, fewer than K={k}"
            )
        plan = result.actions_absolute[0].float().cpu().numpy()
        w_plan = (
            result.wrench_future[0].float().cpu().numpy()
            if result.wrench_future is not None
            else np.repeat(w[None], len(plan), axis=0)
        )
        return ReferenceQuery(
            z_vla=result.z_vla[0].float().cpu().numpy(),
            proprio=raw[schema.STATE].reshape(-1).detach().cpu().numpy().astype(np.float32),
            a_ref=plan[:k],
            a_plan=plan,
            w_ref=w_plan[:k],
            w_plan=w_plan,
            wrench=w,
            wrench_history=np.asarray(wrench_history, np.float32),
        )


def token_encoder_width(
    token_encoder_path: str | None, z_vla_dim: int | None = None, flag_prefix: str = "--"
) -> int:
    """z_vla's width read from a trained token encoder (the refiner's z_vla comes from it); ``flag_prefix``
    names the CLI flags in the errors (``--env.`` for torl-online, sim or robot; ``--`` for torl-stage)."""
    if token_encoder_path is None:
        raise ValueError(
            f"{flag_prefix}reference_path needs {flag_prefix}token_encoder_path (the refiner's z_vla comes from the frozen token encoder)"
        )
    import json
    from pathlib import Path

    from lerobot_torl.policies.torl_reference.token_encoder import CONFIG_FILE

    encoder_config = Path(token_encoder_path) / CONFIG_FILE
    if not encoder_config.is_file():
        raise FileNotFoundError(f"{flag_prefix}token_encoder_path: {encoder_config} not found")
    width = int(json.loads(encoder_config.read_text())["d_vl"])
    if z_vla_dim is not None and z_vla_dim != width:
        raise ValueError(
            f"{flag_prefix}z_vla_dim={z_vla_dim} but the token encoder at {token_encoder_path} gives z_vla of width {width}; drop the flag"
        )
    return width

"""``TorlPolicy``: frozen reference -> stage estimator -> route gate -> refiner or base, K-step receding horizon.

Every K steps (per batch row) it runs one reference query (A_ref, W_ref, z_vla from a single VLA forward),
routes it (estimator + gate, or ``fixed_route``), and queues either the refiner's chunk or A_ref (with
``base_chunk_steps``, A_ref is the next K steps of the reference chunk the base is executing: ``BasePlan``); the
other steps pop the queue. The wrench history the refiners and the estimator need is kept from the
per-step ``observation.wrench`` it sees.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path

import numpy as np
import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import OBS_STATE
from torch import Tensor

from lerobot_torl.data.schema import WRENCH
from lerobot_torl.rl.config import ContextDims
from lerobot_torl.rl.reference import BasePlan, TorlReferenceSide, WrenchHistory, token_encoder_width
from lerobot_torl.rl.refiner.context import stack_queries
from lerobot_torl.rl.refiner.learner import load_actor, policy_chunk
from lerobot_torl.rl.stage.gate import BASE_ROUTE, RouteGate, default_route_map

from .configuration_torl import TorlConfig


class _Row:
    """Per-environment state: wrench history, action queue, router, last route, the base route's plan."""

    def __init__(self, dims: ContextDims, router, base_chunk_steps: int):
        self.history = WrenchHistory(dims)
        self.base_plan = BasePlan(base_chunk_steps, dims.chunk, flag="--policy.base_chunk_steps")
        self.queue: deque[np.ndarray] = deque()
        self.router = router
        self.route = BASE_ROUTE
        self.started = False


class TorlPolicy(PreTrainedPolicy):
    config_class = TorlConfig
    name = "torl"

    def __init__(self, config: TorlConfig, policy_dir: str | Path | None = None, **kwargs) -> None:
        """``policy_dir``: where relative part paths in ``config`` start (the policy's own directory)."""
        super().__init__(config)
        self.config = config  # saved as given: relative part paths stay relative
        parts = config.with_parts_resolved(policy_dir) if policy_dir is not None else config
        # The parts are referenced by path, not copied; this buffer is all the policy's own checkpoint holds.
        self.register_buffer("queries", torch.zeros((), dtype=torch.int64))
        device = config.device or "cpu"
        self.refiners = {stage: load_actor(path, device=device) for stage, path in parts.refiners.items()}
        widths = {cfg.dims.z_vla for _, _, cfg in self.refiners.values()}
        self.estimator = None
        if parts.estimator_path:
            from lerobot_torl.rl.stage.estimator import load_estimator

            self.estimator = load_estimator(parts.estimator_path).to(device)
            if self.estimator.cfg.use_vla_token:
                widths.add(self.estimator.cfg.dims.z_vla)
        if len(widths) > 1:
            raise ValueError(f"refiners/estimator disagree on the z_vla width: {sorted(widths)}")
        if not widths and parts.token_encoder_path:  # no refiner or z_vla estimator: the encoder's own width
            widths.add(token_encoder_width(parts.token_encoder_path, flag_prefix="--policy."))
        self.dims = ContextDims(
            z_vla=widths.pop() if widths else ContextDims().z_vla, chunk=config.chunk_steps
        )
        self.reference = (
            TorlReferenceSide(
                parts.reference_path,
                self.dims,
                config.task_description,
                parts.token_encoder_path,
                device=device,
            )
            if parts.reference_path
            else None
        )
        self.route_counts: dict[str, int] = {}
        self._rows: list[_Row] = []

    @classmethod
    def from_pretrained(
        cls, pretrained_name_or_path: str | Path, *, config: TorlConfig | None = None, **kwargs
    ):
        """LeRobot's loader, with the config's relative part paths resolved against the policy directory (a Hub
        repo is downloaded whole first: its parts live in it)."""
        from lerobot.configs.policies import PreTrainedConfig

        hub = {
            key: kwargs[key]
            for key in ("force_download", "proxies", "token", "cache_dir", "local_files_only", "revision")
            if key in kwargs
        }
        policy_dir = Path(pretrained_name_or_path)
        if not policy_dir.is_dir():
            from huggingface_hub import snapshot_download

            policy_dir = Path(snapshot_download(repo_id=str(pretrained_name_or_path), **hub))
        if config is None:
            config = PreTrainedConfig.from_pretrained(policy_dir, **hub)
        return super().from_pretrained(policy_dir, config=config, policy_dir=policy_dir, **kwargs)

    def parts(self) -> list[torch.nn.Module]:
        """Every module the policy runs: the reference (+ token encoder), the estimator, each refiner."""
        modules = [] if getattr(self, "reference", None) is None else self.reference.modules()
        if getattr(self, "estimator", None) is not None:
            modules.append(self.estimator)
        for actor, normalizer, _ in getattr(self, "refiners", {}).values():
            modules += [actor, normalizer]
        return modules

    def _apply(self, fn, *args, **kwargs):
        # The parts are referenced by path and kept out of this module's state dict, so .to()/.cuda() (what
        # lerobot-eval's make_policy calls) reach them only through here.
        super()._apply(fn, *args, **kwargs)
        for module in self.parts():
            module._apply(fn, *args, **kwargs)
        if getattr(self, "reference", None) is not None:
            self.reference.set_device(self.queries.device)
        return self

    def _router(self):
        if self.estimator is None:
            return None
        from lerobot_torl.rl.stage.estimator import OnlineStageRouter

        gate = RouteGate(
            default_route_map(self.estimator.cfg.stage_labels, tuple(self.refiners)),
            self.estimator.cfg.confidence_threshold,
            self.estimator.cfg.consecutive_chunks,
        )
        return OnlineStageRouter(self.estimator, gate)

    def get_optim_params(self) -> list:
        return []

    def reset(self) -> None:
        self._rows = []
        if self.reference is not None:
            self.reference.reset()

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean"):
        raise NotImplementedError(
            "torl is a deployment policy; train its parts with lerobot-train / torl-stage / torl-online"
        )

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        return self.select_action(batch).unsqueeze(1)

    def _plan(self, row: _Row, raw: dict) -> np.ndarray:
        query = row.base_plan.apply(
            self.reference.query_lerobot(raw, row.history.array()).validated(self.dims)
        )
        self.queries += 1
        route = self.config.fixed_route
        if row.router is not None:
            z = query.z_vla if self.estimator.cfg.use_vla_token else None
            route, _, _ = row.router.route(query.proprio, query.wrench, query.wrench_history, z)
        row.route = route
        self.route_counts[route] = self.route_counts.get(route, 0) + 1
        if route == BASE_ROUTE or route not in self.refiners:
            return query.a_ref
        actor, normalizer, _ = self.refiners[route]
        return policy_chunk(actor, normalizer, stack_queries([query]))[0].cpu().numpy()

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        if self.reference is None:
            raise ValueError("torl policy has no --policy.reference_path")
        for key in (OBS_STATE, WRENCH):
            if key not in batch:
                raise KeyError(f"torl needs '{key}' in the observation (got {sorted(batch)})")
        state, wrench = batch[OBS_STATE], batch[WRENCH]
        batch_size = state.shape[0]
        while len(self._rows) < batch_size:
            self._rows.append(
                _Row(self.dims, self._router(), self.config.base_chunk_steps or self.config.chunk_steps)
            )
        tasks = batch.get("task")
        actions = []
        for b, row in enumerate(self._rows[:batch_size]):
            w = wrench[b].detach().cpu().numpy()
            if not row.started:
                row.history.reset(w)
                row.started = True
            else:
                row.history.push(w)
            if not row.queue:
                raw = {
                    k: v[b : b + 1]
                    for k, v in batch.items()
                    if isinstance(v, Tensor) and k.startswith("observation.")
                }
                if isinstance(tasks, (list, tuple)) and tasks and tasks[b]:
                    raw["task"] = [tasks[b]]
                row.queue.extend(self._plan(row, raw))
            actions.append(row.queue.popleft())
        return torch.as_tensor(np.stack(actions), dtype=torch.float32, device=state.device)


def save_torl_policy(directory: str | Path, config: TorlConfig, located: TorlConfig | None = None) -> Path:
    """Write a ``torl`` checkpoint (``config``, referencing the parts, and identity processors) for ``--policy.path``.

    ``located``: the same policy with its parts named where they are now, to build it from (torl-deploy writes into
    a staging directory, and ``config``'s relative paths hold only from the final one); default ``config``."""
    from lerobot_torl.policies.inference_only import save_inference_only_policy

    policy = TorlPolicy(located or config, policy_dir=directory)
    policy.config = config
    return save_inference_only_policy(policy, directory)


__all__ = ["TorlPolicy", "save_torl_policy"]

"""The refiner's learner: one ``step`` = one critic update (+ EMA), and an actor update every
``actor_update_every`` steps; ``updates_owed`` keeps the update-to-data ratio at ``utd_ratio`` per chunk.

Checkpoints are directories of safetensors (weights, optimiser state) plus a JSON state, built in a
temporary sibling and renamed into place, so a crash mid-save never replaces a good checkpoint.
"""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from lerobot_torl.data.io import staged_output
from lerobot_torl.rl.config import ContextDims, LearnerConfig, RefinerConfig
from lerobot_torl.rl.refiner import losses
from lerobot_torl.rl.refiner.context import CONTEXT_FIELDS, ContextNormalizer
from lerobot_torl.rl.refiner.networks import Actor, Critics, ema_update

CHECKPOINT_FORMAT = 1


class Learner:
    def __init__(self, refiner: RefinerConfig, learner: LearnerConfig, *, device: str = "cpu", seed: int = 0):
        self.refiner_cfg = refiner
        self.cfg = learner
        self.device = torch.device(device)
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.normalizer = ContextNormalizer(refiner.dims).to(self.device)
        self.actor = Actor(refiner).to(self.device)
        self.critics = Critics(refiner).to(self.device)
        self.critics_target = copy.deepcopy(self.critics).requires_grad_(False)
        # fused: one kernel over all parameters (the per-tensor loop's update rule and state tensors).
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=learner.actor_lr, fused=True)
        self.critic_optimizer = torch.optim.Adam(self.critics.parameters(), lr=learner.critic_lr, fused=True)
        self.step_count = 0
        self.critic_updates = 0
        self.actor_updates = 0

    # -- batches -----------------------------------------------------------------------------------
    def prepare_batch(self, rows: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        """Replay rows (physical units) -> normalised tensors the losses use."""
        t = {k: torch.as_tensor(v, device=self.device) for k, v in rows.items()}
        ctx = {name: t[name].float() for name in CONTEXT_FIELDS}
        next_ctx = {name: t["next_" + name].float() for name in CONTEXT_FIELDS}
        norm = self.normalizer
        return {
            "groups": norm.context_groups(ctx),
            "next_groups": norm.context_groups(next_ctx),
            "a_data": norm.normalize_chunk(t["a_data"].float(), ctx["proprio"]),
            "a_ref": norm.normalize_chunk(ctx["a_ref"], ctx["proprio"]),
            "step_valid": t["step_valid"].bool(),
            "reward": t["reward"].float(),
            "discount": t["discount"].float(),
            "done": t["done"].bool(),
            "boundary": t["boundary"].bool(),
            "failure": t["failure"].bool(),
            "intervention_dominated": t["intervention_dominated"].bool(),
        }

    # -- updates -----------------------------------------------------------------------------------
    def critic_update(self, b: dict[str, torch.Tensor]) -> dict[str, float]:
        cfg = self.cfg
        with self._autocast():
            with torch.no_grad():
                next_a = self.target_action(b["next_groups"])
                next_q = self.critics_target(b["next_groups"], next_a)
                y_task = losses.td_target(
                    b["reward"], b["discount"], b["done"], next_q["q_task"].min(dim=0).values
                )
                if "q_ic" in next_q:
                    y_ic = losses.q_ic_target(
                        b["reward"],
                        b["discount"],
                        b["done"],
                        next_q["q_ic"].min(dim=0).values,
                        b["boundary"],
                        b["failure"],
                        cfg.c_int,
                    )
            q = self.critics(b["groups"], b["a_data"])
            q_task = losses.q_task_loss(q["q_task"], y_task)
            loss = q_task
            stats = {"q_task": q_task.item(), "q_task_mean": q["q_task"].min(dim=0).values.mean().item()}
            if "q_ic" in q:
                q_ic = losses.q_ic_loss(q["q_ic"], y_ic, b["intervention_dominated"])
                loss = loss + q_ic
                stats["q_ic"] = q_ic.item()
        self.critic_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.critics.parameters(), cfg.grad_clip_norm, foreach=True)
        self.critic_optimizer.step()
        ema_update(self.critics_target, self.critics, cfg.tau)
        self.critic_updates += 1
        return stats

    @torch.no_grad()
    def target_action(self, groups: dict[str, torch.Tensor]) -> torch.Tensor:
        """pi(c') for the critic targets, from the actor as it acts (eval mode): RLT's reference dropout is
        an input augmentation of the actor's own update and must not make the targets random."""
        was_training = self.actor.training
        self.actor.eval()
        try:
            return self.actor(groups)
        finally:
            self.actor.train(was_training)

    def actor_update(self, b: dict[str, torch.Tensor]) -> dict[str, float]:
        cfg = self.cfg
        with self._autocast():
            a_phi = self.actor(b["groups"])
            with torch.no_grad():
                features = self.critics.encode(b["groups"])
                projected = self.critics.project_features(features)  # shared by the A_ref and A_phi passes
                q_ref = (
                    self.critics.heads(features, b["a_ref"], ("q_ic",), projected=projected)
                    if self.refiner_cfg.use_ic_critic
                    else None
                )
            # The actor's gradient flows only through A_phi: critic features and weights enter detached.
            q_actor = self.critics.heads(features, a_phi, frozen=True, projected=projected)
            a_bar = losses.behaviour_target(
                b["a_data"],
                b["a_ref"],
                b["intervention_dominated"],
                self.refiner_cfg.bc_toward_reference_only,
            )
            loss, stats = losses.actor_loss(
                q_actor["q_task"],
                a_phi,
                a_bar,
                b["step_valid"],
                beta=cfg.beta,
                lambda_ic=cfg.lambda_ic,
                q_ic_actor=q_actor.get("q_ic"),
                q_ic_ref=None if q_ref is None else q_ref["q_ic"],
            )
        self.actor_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.actor.parameters(), cfg.grad_clip_norm, foreach=True)
        self.actor_optimizer.step()
        self.actor_updates += 1
        stats["actor_loss"] = loss.detach()
        return {k: float(v) for k, v in stats.items()}

    def _autocast(self) -> torch.autocast:
        """bfloat16 matmuls in the forward passes when ``bf16_matmul`` is set (weights, Adam state and
        gradients stay float32); autocast is thread-local, so the collector's acting is unaffected."""
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.cfg.bf16_matmul)

    def step(self, rows: dict[str, np.ndarray]) -> dict[str, float]:
        """One learner step on one sampled batch: critic always, actor every ``actor_update_every``."""
        self.actor.train()
        b = self.prepare_batch(rows)
        self.step_count += 1
        stats = self.critic_update(b)
        if self.step_count % self.cfg.actor_update_every == 0:
            stats.update(self.actor_update(b))
        return stats

    def updates_owed(self, chunks_collected: int, already_done_online: int) -> int:
        """Learner steps still due to keep ``utd_ratio`` updates per collected chunk."""
        return max(0, self.cfg.utd_ratio * chunks_collected - already_done_online)

    # -- acting ------------------------------------------------------------------------------------
    @torch.no_grad()
    def act(
        self,
        ctx: dict[str, torch.Tensor],
        noise_sigma: float = 0.0,
        noise_clip: float = 0.0,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Batched physical context -> absolute (B, K, 7) chunk from the current actor."""
        return policy_chunk(self.actor, self.normalizer, ctx, noise_sigma, noise_clip, generator)

    # -- checkpoints -------------------------------------------------------------------------------
    def save_checkpoint(self, out_dir: str | Path, extra_state: dict | None = None) -> Path:
        out_dir = Path(out_dir)
        with staged_output(
            out_dir, overwrite=True
        ) as staging:  # a crash mid-write keeps the previous checkpoint
            staging.mkdir()
            save_file(
                _prefixed(
                    {
                        "actor": self.actor,
                        "critics": self.critics,
                        "critics_target": self.critics_target,
                        "normalizer": self.normalizer,
                    }
                ),
                str(staging / "model.safetensors"),
            )
            opt_tensors, opt_groups = {}, {}
            for name, opt in (
                ("actor_optimizer", self.actor_optimizer),
                ("critic_optimizer", self.critic_optimizer),
            ):
                tensors, groups = _flatten_optimizer(opt.state_dict(), name)
                opt_tensors.update(tensors)
                opt_groups[name] = groups
            save_file(opt_tensors, str(staging / "optimizer.safetensors"))
            state = {
                "format": CHECKPOINT_FORMAT,
                "refiner": _to_jsonable(self.refiner_cfg),
                "learner": _to_jsonable(self.cfg),
                "step_count": self.step_count,
                "critic_updates": self.critic_updates,
                "actor_updates": self.actor_updates,
                "optimizer_param_groups": opt_groups,
                "extra": extra_state or {},
            }
            (staging / "learner_state.json").write_text(json.dumps(state, indent=1))
        return out_dir

    @classmethod
    def from_checkpoint(cls, ckpt_dir: str | Path, *, device: str = "cpu") -> "Learner":
        ckpt_dir = Path(ckpt_dir)
        state = read_checkpoint_state(ckpt_dir)
        refiner = refiner_config_from_dict(state["refiner"])
        learner = cls(refiner, LearnerConfig(**state["learner"]), device=device)
        learner.load_weights(ckpt_dir)
        opt_tensors = load_file(str(ckpt_dir / "optimizer.safetensors"))
        for name, opt in (
            ("actor_optimizer", learner.actor_optimizer),
            ("critic_optimizer", learner.critic_optimizer),
        ):
            opt.load_state_dict(
                _unflatten_optimizer(opt_tensors, state["optimizer_param_groups"][name], name)
            )
        learner.step_count = state["step_count"]
        learner.critic_updates = state["critic_updates"]
        learner.actor_updates = state["actor_updates"]
        learner.extra_state = state.get("extra", {})
        return learner

    def load_weights(self, ckpt_dir: str | Path) -> None:
        tensors = load_file(str(Path(ckpt_dir) / "model.safetensors"), device=str(self.device))
        for prefix, module in (
            ("actor", self.actor),
            ("critics", self.critics),
            ("critics_target", self.critics_target),
            ("normalizer", self.normalizer),
        ):
            sub = {k[len(prefix) + 1 :]: v for k, v in tensors.items() if k.startswith(prefix + ".")}
            module.load_state_dict(sub)


@torch.no_grad()
def policy_chunk(
    actor: Actor,
    normalizer: ContextNormalizer,
    ctx: dict[str, torch.Tensor],
    noise_sigma: float = 0.0,
    noise_clip: float = 0.0,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Absolute (B, K, 7) chunk on the actor's device (queries are stacked on the CPU; the actor may not be)."""
    actor.eval()
    device = next(actor.parameters()).device
    ctx = {k: v.to(device) for k, v in ctx.items()}
    a_n = actor(normalizer.context_groups(ctx))
    if noise_sigma > 0.0:
        noise = torch.randn(a_n.shape, generator=generator, device=a_n.device) * noise_sigma
        a_n = a_n + noise.clamp(-noise_clip, noise_clip)
    return normalizer.denormalize_chunk(a_n, ctx["proprio"])


def read_checkpoint_state(ckpt_dir: str | Path) -> dict:
    path = Path(ckpt_dir) / "learner_state.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: not a TORL refiner checkpoint directory")
    state = json.loads(path.read_text())
    if state.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: format {state.get('format')!r}, expected {CHECKPOINT_FORMAT}")
    return state


def refiner_config_from_dict(data: dict) -> RefinerConfig:
    data = dict(data)
    data["dims"] = ContextDims(**data["dims"])
    return RefinerConfig(**data)


def load_actor(ckpt_dir: str | Path, device: str = "cpu") -> tuple[Actor, ContextNormalizer, RefinerConfig]:
    """Actor + normaliser only (what deployment and diagnostics need)."""
    learner = Learner(
        refiner_config_from_dict(read_checkpoint_state(ckpt_dir)["refiner"]), LearnerConfig(), device=device
    )
    learner.load_weights(ckpt_dir)
    return learner.actor.eval(), learner.normalizer, learner.refiner_cfg


def _to_jsonable(cfg) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def _prefixed(modules: dict[str, torch.nn.Module]) -> dict[str, torch.Tensor]:
    out = {}
    for prefix, module in modules.items():
        for k, v in module.state_dict().items():
            out[f"{prefix}.{k}"] = v.detach().contiguous().cpu()
    return out


def _flatten_optimizer(state_dict: dict, name: str) -> tuple[dict[str, torch.Tensor], list]:
    tensors = {}
    for index, per_param in state_dict["state"].items():
        for key, value in per_param.items():
            tensors[f"{name}.{index}.{key}"] = torch.as_tensor(value).detach().contiguous().cpu()
    return tensors, state_dict["param_groups"]


def _unflatten_optimizer(tensors: dict[str, torch.Tensor], param_groups: list, name: str) -> dict:
    state: dict[int, dict] = {}
    for key, value in tensors.items():
        if key.startswith(name + "."):
            _, index, field = key.split(".", 2)
            state.setdefault(int(index), {})[field] = value
    return {"state": state, "param_groups": param_groups}

"""Adapters from the sim twin (``lerobot_torl.envs``) to the online loop's ``ChunkEnv`` / ``ReferenceSide``.

* ``LatchboxChunkEnv`` runs one K-step chunk on ``LatchBoxEnv`` step by step; the twin's
  ``ScriptedSupervisor`` is the human: it may replace any step's action (control source = human).
  ``in_window(obs)`` says whether the refiner's route is active for the next chunk: with
  ``routing="estimator"`` (what ``torl-online`` uses unless told otherwise) the stage estimator + route gate
  decided it on the query (``lerobot_torl.rl.routing``), as in the deployed ``torl`` policy; with
  ``"ground_truth"`` the twin's stage label decides (a diagnosis option: no deployed policy has it).
* ``ScriptedChunkReference`` is a stand-in reference for when no trained ``torl_reference`` checkpoint is
  given: an imperfect scripted expert queried K times per chunk on the query-time observation (open loop
  within the chunk, like a chunked VLA), with W_ref = w_t (no wrench forecast) and z_vla a fixed random
  projection of [q_t, w_t, expert phase]. It is NOT the paper's reference; runs with it say so.
* ``TorlReferenceSide`` wraps a trained ``torl_reference`` policy + token encoder: one
  ``reference_query`` per chunk gives A_ref, W_ref (absolute) and z_vla.

Only numpy/mujoco are needed for the first two; the third imports torch and lerobot.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lerobot_torl.rl.config import ContextDims
from lerobot_torl.rl.context import ReferenceQuery
from lerobot_torl.data.wrench import WrenchHistoryBuffer
from lerobot_torl.rl.interfaces import ChunkOutcome

HISTORY_SPACING_STEPS = 4  # J samples 0.2 s apart at 20 Hz
EXPERT_PHASES = ("start", "latch/approach", "latch/grasp", "latch/flip", "latch/press", "latch/release", "latch", "done")


class WrenchHistory:
    """The last J measured wrench samples at 0.2 s spacing, oldest first (raw; the refiner centres them).

    A thin view of ``lerobot_torl.data.wrench.WrenchHistoryBuffer`` — the same sampling the reference
    saw in training; before 2 s have passed the missing samples repeat the episode's first one.
    """

    def __init__(self, dims: ContextDims):
        self.dims = dims
        self.buffer = WrenchHistoryBuffer(fps=HISTORY_SPACING_STEPS / 0.2, history_len=dims.history,
                                          history_window_s=0.2 * dims.history)

    def reset(self, wrench: np.ndarray) -> None:
        self.buffer.reset()
        self.buffer.push(wrench)

    def push(self, wrench: np.ndarray) -> None:
        self.buffer.push(wrench)

    def array(self) -> np.ndarray:
        return self.buffer.history()[0]


class LatchboxChunkEnv:
    def __init__(self, task: str = "latch", stage: str = "latch_lock", dims: ContextDims = ContextDims(), seed: int = 0, obs_type: str = "agent_pos", supervisor_config=None, image_size: tuple[int, int] = (96, 128), routing: str = "ground_truth"):
        from lerobot_torl.envs.latchbox_env import EPISODE_STEPS, LatchBoxEnv
        from lerobot_torl.envs.supervisor import ScriptedSupervisor, SupervisorConfig

        from lerobot_torl.rl.routing import ROUTINGS

        if routing not in ROUTINGS:
            raise ValueError(f"routing={routing!r}; expected one of {list(ROUTINGS)}")
        self.stage = stage
        self.dims = dims
        self.routing = routing
        self.env = LatchBoxEnv(task=task, obs_type=obs_type, include_environment_state=True, image_size=image_size)
        self.supervisor = ScriptedSupervisor(task, supervisor_config or SupervisorConfig(), seed=seed)
        self.max_steps = EPISODE_STEPS[task]
        self.history = WrenchHistory(dims)
        self._seed = seed
        # Training scenes drawn so far (resets without an explicit seed); OnlineRunner restores it on resume so
        # a resumed run goes on to new scenes instead of replaying the first ones.
        self.training_episodes = 0

    def _pack(self, obs: dict, info: dict) -> dict:
        return {**obs, "info": info, "wrench_history": self.history.array()}

    def reset(self, seed: int | None = None) -> dict:
        if seed is None:
            seed = self._seed * 100_003 + self.training_episodes
            self.training_episodes += 1
        obs, info = self.env.reset(seed=seed)
        self.supervisor.reset(seed=seed)
        self.history.reset(obs["wrench"])
        self.steps = 0
        self.obs, self.info = obs, info
        return self._pack(obs, info)

    def in_window(self, packed_obs: dict) -> bool:
        if self.routing == "ground_truth":
            return packed_obs["info"]["stage_name"] == self.stage
        routed = packed_obs.get("in_window")
        if routed is None:
            raise RuntimeError("routing=estimator but no stage estimator routed this observation "
                               "(wrap the reference side in lerobot_torl.rl.routing.EstimatorRoutedReference)")
        return bool(routed)

    def stage_index(self, packed_obs: dict) -> int:
        """Ground-truth stage label at query time (stored with the chunk; the estimator's training target)."""
        return int(packed_obs["info"]["stage"])

    def execute(self, chunk: np.ndarray, *, allow_intervention: bool = True) -> tuple[dict, ChunkOutcome]:
        chunk = np.asarray(chunk, np.float32).reshape(self.dims.chunk, self.dims.action)
        executed, human, rewards = [], [], []
        terminated = truncated = False
        for j in range(self.dims.chunk):
            if allow_intervention:
                action, is_human = self.supervisor.act(self.obs, self.info, chunk[j])
            else:
                action, is_human = chunk[j], False
            self.obs, reward, terminated, _, self.info = self.env.step(action)
            self.history.push(self.obs["wrench"])
            self.steps += 1
            executed.append(np.clip(np.asarray(action, np.float32), self.env.action_space.low, self.env.action_space.high))
            human.append(1.0 if is_human else 0.0)
            rewards.append(float(reward))
            truncated = not terminated and self.steps >= self.max_steps
            if terminated or truncated:
                break
        outcome = ChunkOutcome(np.array(executed), np.array(human), np.array(rewards), bool(terminated), bool(truncated), bool(self.info["is_success"]), {"failure": self.info["failure"]})
        return self._pack(self.obs, self.info), outcome

    def close(self) -> None:
        self.env.close()


class ScriptedChunkReference:
    def __init__(self, task: str, dims: ContextDims, seed: int = 0):
        from lerobot_torl.envs.expert import Imperfection, ScriptedExpert

        self.dims = dims
        self.expert = ScriptedExpert(task, Imperfection(), seed=seed)
        in_dim = dims.proprio + dims.wrench + len(EXPERT_PHASES)
        self.projection = np.random.default_rng(seed).normal(0.0, 1.0 / np.sqrt(in_dim), (dims.z_vla, in_dim))
        self._seed, self._episodes = seed, 0

    def reset(self) -> None:
        self.expert.reset(self._seed * 7_919 + self._episodes)
        self._episodes += 1

    def query(self, obs: dict) -> ReferenceQuery:
        d = self.dims
        a_ref = np.stack([self.expert.act(obs) for _ in range(d.chunk)])
        phase = np.zeros(len(EXPERT_PHASES))
        phase[EXPERT_PHASES.index(self.expert.phase) if self.expert.phase in EXPERT_PHASES else -2] = 1.0
        q, w = np.asarray(obs["agent_pos"], np.float32), np.asarray(obs["wrench"], np.float32)
        return ReferenceQuery(
            z_vla=np.tanh(self.projection @ np.r_[q, w / 10.0, phase]),
            proprio=q,
            a_ref=a_ref,
            w_ref=np.repeat(w[None], d.chunk, axis=0),
            wrench=w,
            wrench_history=obs["wrench_history"],
        )


class TorlReferenceSide:
    """A trained ``torl_reference`` policy (+ its pre-processor and the frozen token encoder) as the reference.

    [integration point] Builds the LeRobot observation from the sim observation, runs the policy's
    pre-processor, and calls ``reference_query``; A_ref / W_ref are the first K steps.
    """

    def __init__(self, policy_path: str, dims: ContextDims, task_description: str, token_encoder_path: str | None = None, device: str = "cpu"):
        import torch
        from lerobot.policies.factory import make_pre_post_processors

        from lerobot_torl.policies.torl_reference.modeling_torl_reference import TorlReferencePolicy

        self.torch = torch
        self.policy = TorlReferencePolicy.from_pretrained(policy_path).to(device).eval()
        # The checkpoint's own device step says where it was trained; the query runs where it is asked to.
        self.preprocessor, _ = make_pre_post_processors(self.policy.config, pretrained_path=policy_path,
                                                        preprocessor_overrides={"device_processor": {"device": str(device)}})
        self.token_encoder = None
        if token_encoder_path is not None:
            from lerobot_torl.policies.torl_reference.token_encoder import VLATokenEncoder

            self.token_encoder = VLATokenEncoder.load(token_encoder_path, device=device).eval()
        self.dims, self.task, self.device = dims, task_description, device
        cfg = self.policy.config
        spacing = cfg.wrench_history_window_s / cfg.wrench_history_len
        if cfg.wrench_history_len != dims.history or abs(spacing - HISTORY_SPACING_STEPS / 20.0) > 1e-6:
            raise ValueError(f"{policy_path}: the reference's wrench history ({cfg.wrench_history_len} samples over "
                             f"{cfg.wrench_history_window_s} s) differs from Stage II's ({dims.history} samples, 0.2 s apart)")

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

        raw: dict[str, Any] = {schema.STATE: torch.as_tensor(obs["agent_pos"])[None], schema.WRENCH: torch.as_tensor(obs["wrench"])[None]}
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
            raise ValueError("the reference returned no z_vla: pass the trained token encoder (--env.token_encoder_path)")
        k = self.dims.chunk
        if result.actions_absolute.shape[1] < k:
            raise ValueError(f"the reference predicts {result.actions_absolute.shape[1]} steps, fewer than K={k}")
        w_ref = result.wrench_future[0, :k].cpu().numpy() if result.wrench_future is not None else np.repeat(w[None], k, axis=0)
        return ReferenceQuery(
            z_vla=result.z_vla[0].float().cpu().numpy(),
            proprio=raw[schema.STATE].reshape(-1).detach().cpu().numpy().astype(np.float32),
            a_ref=result.actions_absolute[0, :k].float().cpu().numpy(),
            w_ref=w_ref,
            wrench=w,
            wrench_history=np.asarray(wrench_history, np.float32),
        )


def token_encoder_width(token_encoder_path: str | None, z_vla_dim: int | None = None, flag_prefix: str = "--") -> int:
    """z_vla's width read from a trained token encoder (the refiner's z_vla comes from it); ``flag_prefix``
    names the CLI flags in the errors (``--env.`` for the sim, ``--`` on the robot)."""
    if token_encoder_path is None:
        raise ValueError(f"{flag_prefix}reference_path needs {flag_prefix}token_encoder_path (the refiner's z_vla comes from the frozen token encoder)")
    import json
    from pathlib import Path

    from lerobot_torl.policies.torl_reference.token_encoder import CONFIG_FILE

    encoder_config = Path(token_encoder_path) / CONFIG_FILE
    if not encoder_config.is_file():
        raise FileNotFoundError(f"{flag_prefix}token_encoder_path: {encoder_config} not found")
    width = int(json.loads(encoder_config.read_text())["d_vl"])
    if z_vla_dim is not None and z_vla_dim != width:
        raise ValueError(f"{flag_prefix}z_vla_dim={z_vla_dim} but the token encoder at {token_encoder_path} gives z_vla of width {width}; drop the flag")
    return width


def build_latchbox(cfg, stage: str):
    """``--env.type=torl_latchbox`` (``cfg``: its LatchboxEnvConfig): (ChunkEnv, ReferenceSide, ContextDims)."""
    try:
        from lerobot_torl.envs.supervisor import SupervisorConfig
    except ImportError as exc:
        raise ImportError(f"--env.type=torl_latchbox needs the sim twin (lerobot_torl.envs with its supervisor): {exc}") from exc
    from lerobot_torl.rl.routing import ROUTING_REQUIRED, EstimatorRoutedReference, make_stage_router

    routing = cfg.resolved_routing()  # a valid choice that agrees with estimator_path (LatchboxEnvConfig checks)
    if routing is None:
        raise ValueError(ROUTING_REQUIRED)
    supervisor = SupervisorConfig(latch_precursors=cfg.supervisor_latch_precursors)
    if cfg.reference_path is None:
        dims = ContextDims(z_vla=cfg.z_vla_dim or 64)
        env = LatchboxChunkEnv(cfg.task, stage, dims, seed=cfg.seed, supervisor_config=supervisor, routing=routing)
        reference = ScriptedChunkReference(cfg.task, dims, seed=cfg.seed)
    else:
        dims = ContextDims(z_vla=token_encoder_width(cfg.token_encoder_path, cfg.z_vla_dim, flag_prefix="--env."))
        env = LatchboxChunkEnv(cfg.task, stage, dims, seed=cfg.seed, obs_type="pixels_agent_pos", image_size=(cfg.image_height, cfg.image_width),
                               supervisor_config=supervisor, routing=routing)
        reference = TorlReferenceSide(cfg.reference_path, dims, env.env.task_description, cfg.token_encoder_path, device=cfg.device)
    if routing == "estimator":
        reference = EstimatorRoutedReference(reference, make_stage_router(cfg.estimator_path, stage, dims.z_vla, "--env.estimator_path"), stage)
    return env, reference, dims

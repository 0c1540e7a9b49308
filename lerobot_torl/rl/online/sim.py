"""Adapters from the sim twin (``lerobot_torl.envs``) to the online loop's ``ChunkEnv`` / ``ReferenceSide``.

* ``LatchboxChunkEnv`` runs one K-step chunk on ``LatchBoxEnv`` step by step; the twin's
  ``ScriptedSupervisor`` is the human: it may replace any step's action (control source = human).
  ``in_window(obs)`` says whether the refiner's route is active for the next chunk: with
  ``routing="estimator"`` (what ``torl-online`` uses unless told otherwise) the stage estimator + route gate
  decided it on the query (``lerobot_torl.rl.stage.routing``), as in the deployed ``torl`` policy; with
  ``"ground_truth"`` the twin's stage label decides (a diagnosis option: no deployed policy has it).
* ``ScriptedChunkReference`` is a stand-in reference for when no trained ``torl_reference`` checkpoint is
  given: an imperfect scripted expert queried K times per chunk on the query-time observation (open loop
  within the chunk, like a chunked VLA), with W_ref = w_t (no wrench forecast) and z_vla a fixed random
  projection of [q_t, w_t, expert phase]. It is NOT the paper's reference; runs with it say so.

A trained reference is queried through ``lerobot_torl.rl.reference.TorlReferenceSide`` (the same one the robot and
the deployed ``torl`` policy use). Only numpy/mujoco are needed here; the trained reference imports torch and lerobot.
"""

from __future__ import annotations

import numpy as np

from lerobot_torl.rl.config import ContextDims
from lerobot_torl.rl.online.protocol import ChunkOutcome
from lerobot_torl.rl.reference import TorlReferenceSide, WrenchHistory, token_encoder_width
from lerobot_torl.rl.refiner.context import ReferenceQuery

EXPERT_PHASES = (
    "start",
    "latch/approach",
    "latch/grasp",
    "latch/flip",
    "latch/press",
    "latch/release",
    "latch",
    "done",
)


class LatchboxChunkEnv:
    def __init__(
        self,
        task: str = "latch",
        stage: str = "latch_lock",
        dims: ContextDims = ContextDims(),
        seed: int = 0,
        obs_type: str = "agent_pos",
        supervisor_config=None,
        image_size: tuple[int, int] = (96, 128),
        routing: str = "ground_truth",
        sensor_realism: bool = True,
        randomize: bool = True,
        episode_length: int | None = None,
    ):
        from lerobot_torl.envs.latchbox_env import EPISODE_STEPS, LatchBoxEnv
        from lerobot_torl.envs.supervisor import ScriptedSupervisor, SupervisorConfig
        from lerobot_torl.rl.stage.routing import ROUTINGS

        if routing not in ROUTINGS:
            raise ValueError(f"routing={routing!r}; expected one of {list(ROUTINGS)}")
        self.stage = stage
        self.dims = dims
        self.routing = routing
        self.env = LatchBoxEnv(
            task=task,
            obs_type=obs_type,
            include_environment_state=True,
            image_size=image_size,
            sensor_realism=sensor_realism,
            randomize=randomize,
        )
        self.supervisor = ScriptedSupervisor(task, supervisor_config or SupervisorConfig(), seed=seed)
        self.max_steps = episode_length or EPISODE_STEPS[task]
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
            raise RuntimeError(
                "routing=estimator but no stage estimator routed this observation "
                "(wrap the reference side in lerobot_torl.rl.stage.routing.EstimatorRoutedReference)"
            )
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
            executed.append(
                np.clip(np.asarray(action, np.float32), self.env.action_space.low, self.env.action_space.high)
            )
            human.append(1.0 if is_human else 0.0)
            rewards.append(float(reward))
            truncated = not terminated and self.steps >= self.max_steps
            if terminated or truncated:
                break
        outcome = ChunkOutcome(
            np.array(executed),
            np.array(human),
            np.array(rewards),
            bool(terminated),
            bool(truncated),
            bool(self.info["is_success"]),
            {"failure": self.info["failure"]},
        )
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


def build_latchbox(cfg, stage: str, seed: int = 0):
    """``--env.type=torl_latchbox`` (``cfg``: its LatchboxEnvConfig; ``seed``: torl-online's ``--seed``):
    (ChunkEnv, ReferenceSide, ContextDims)."""
    try:
        from lerobot_torl.envs.supervisor import SupervisorConfig
    except ImportError as exc:
        raise ImportError(
            f"--env.type=torl_latchbox needs the sim twin (lerobot_torl.envs with its supervisor): {exc}"
        ) from exc
    from lerobot_torl.rl.stage.routing import ROUTING_REQUIRED, EstimatorRoutedReference, make_stage_router

    routing = (
        cfg.resolved_routing()
    )  # a valid choice that agrees with estimator_path (LatchboxEnvConfig checks)
    if routing is None:
        raise ValueError(ROUTING_REQUIRED)
    # the task's episodes never pass through the stage (TorlOnlineConfig checks too)
    mismatch = cfg.stage_mismatch(stage)
    if mismatch:
        raise ValueError(mismatch)
    supervisor = SupervisorConfig()
    scene = {
        "sensor_realism": cfg.sensor_realism,
        "randomize": cfg.randomize,
        "episode_length": cfg.episode_length,
    }
    if cfg.reference_path is None:
        dims = ContextDims(z_vla=cfg.z_vla_dim or 64)
        env = LatchboxChunkEnv(
            cfg.task, stage, dims, seed=seed, supervisor_config=supervisor, routing=routing, **scene
        )
        reference = ScriptedChunkReference(cfg.task, dims, seed=seed)
    else:
        dims = ContextDims(
            z_vla=token_encoder_width(cfg.token_encoder_path, cfg.z_vla_dim, flag_prefix="--env.")
        )
        env = LatchboxChunkEnv(
            cfg.task,
            stage,
            dims,
            seed=seed,
            obs_type="pixels_agent_pos",
            image_size=(cfg.observation_height, cfg.observation_width),
            supervisor_config=supervisor,
            routing=routing,
            **scene,
        )
        reference = TorlReferenceSide(
            cfg.reference_path, dims, env.env.task_description, cfg.token_encoder_path, device=cfg.device
        )
    if routing == "estimator":
        reference = EstimatorRoutedReference(
            reference, make_stage_router(cfg.estimator_path, stage, dims.z_vla, "--env.estimator_path"), stage
        )
    return env, reference, dims

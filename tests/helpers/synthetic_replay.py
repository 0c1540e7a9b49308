"""A synthetic chunk replay with a known cause of interventions, for tests, diagnostics demos and benchmarks.

Every episode has ``chunks_per_episode`` chunks and ends with r = 1 on its last step whoever is in control,
so task return does not depend on who finished. In a ``bad_fraction`` of episodes the policy executes a
known bad chunk (joint-1 delta of +``bad_offset`` normalised units) at a random position; the supervisor
takes over from the next chunk on. So boundary chunks differ from clean chunks only by their action, and
only an intervention-censored critic has a reason to score them lower (the paper's Table 7 pattern).
"""

from __future__ import annotations

import numpy as np

from lerobot_torl.rl.config import ContextDims
from lerobot_torl.rl.refiner.context import ReferenceQuery
from lerobot_torl.rl.refiner.replay import ChunkRecord, ChunkReplay


def _query(rng: np.random.Generator, dims: ContextDims, progress: float) -> ReferenceQuery:
    proprio = rng.normal(0.0, 0.2, dims.proprio)
    proprio[-1] = progress
    wrench = rng.normal(0.0, 1.0, dims.wrench)
    return ReferenceQuery(
        z_vla=rng.normal(0.0, 1.0, dims.z_vla),
        proprio=proprio,
        a_ref=proprio[None, :] + rng.normal(0.0, 0.1, (dims.chunk, dims.action)),
        w_ref=wrench[None, :] + rng.normal(0.0, 0.5, (dims.chunk, dims.wrench)),
        wrench=wrench,
        wrench_history=wrench[None, :] + rng.normal(0.0, 0.5, (dims.history, dims.wrench)),
    )


def synthetic_replay(
    dims: ContextDims,
    *,
    episodes: int = 200,
    chunks_per_episode: int = 6,
    bad_fraction: float = 0.5,
    bad_offset: float = 1.0,
    gamma: float = 0.99,
    rho_int: float = 0.5,
    seed: int = 0,
) -> ChunkReplay:
    rng = np.random.default_rng(seed)
    replay = ChunkReplay(dims, gamma=gamma, rho_int=rho_int, initial_capacity=episodes * chunks_per_episode)
    k, a = dims.chunk, dims.action
    for ep in range(episodes):
        bad_at = int(rng.integers(0, chunks_per_episode - 1)) if rng.random() < bad_fraction else None
        queries = [_query(rng, dims, i / chunks_per_episode) for i in range(chunks_per_episode)]
        for i, q in enumerate(queries):
            human = bad_at is not None and i > bad_at
            delta = rng.normal(0.0, 0.3, (k, a))
            if i == bad_at:
                delta[:, 0] += bad_offset
            elif human:
                delta[:, 0] -= 0.5  # the supervisor's correction
            a_data = q.proprio[None, :] + delta
            is_human = np.full(k, 1.0 if human else 0.0)
            if human and i == bad_at + 1:
                is_human[: int(rng.integers(0, 3))] = 0.0  # takeover a few steps into the chunk (rho >= 0.8)
            last = i == chunks_per_episode - 1
            reward = np.zeros(k)
            reward[-1] = 1.0 if last else 0.0
            replay.add(
                ChunkRecord(
                    context=q,
                    a_data=a_data,
                    a_policy=a_data if not human else q.a_ref,
                    step_is_human=is_human,
                    step_reward=reward,
                    step_terminated=reward > 0,
                    next_context=None if last else queries[i + 1],
                    episode=ep,
                    episode_end=last,
                )
            )
    return replay

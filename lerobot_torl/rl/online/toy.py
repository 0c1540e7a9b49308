"""A tiny numpy contact-window task with a scripted supervisor, to exercise the online loop end to end.

Not a stand-in for the sim twin (that is ``--env.type=torl_latchbox``): it exists so ``torl-online``
and its tests run in seconds. Task ("press the latch"): joint 1 moves freely until it meets a latch
edge at an episode-specific position; commanding past the edge presses with force k * excess, read on
the left pad's fx. Success = press force inside [f_lo, f_hi] at the end of a chunk. The reference
assumes the nominal edge position, so it under- or over-presses when the edge is shifted; the wrench
context reveals the shift once in contact. The supervisor takes over when the force exceeds
``f_warn`` (near an unsafe press), presses correctly for ``takeover_steps`` and hands back.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_torl.data.schema import FPS
from lerobot_torl.data.wrench import HISTORY_SPACING_S
from lerobot_torl.rl.config import ContextDims
from lerobot_torl.rl.online.protocol import ChunkOutcome
from lerobot_torl.rl.refiner.context import ReferenceQuery


@dataclass(frozen=True)
class ToyLatchParams:
    stiffness: float = 10.0  # N per rad of commanded excess past the edge
    edge_nominal: float = 0.5
    edge_spread: float = 0.15  # uniform +- shift of the edge per episode
    f_target: float = 1.5
    f_band: float = 0.5
    f_warn: float = 2.6
    lag: float = 0.5  # first-order joint response per step
    max_chunks: int = 8
    takeover_steps: int = 12


class ToyLatchEnv:
    stage = "latch_lock"

    def __init__(
        self,
        dims: ContextDims = ContextDims(z_vla=16),
        params: ToyLatchParams = ToyLatchParams(),
        seed: int = 0,
    ):
        self.dims, self.p = dims, params
        self.rng = np.random.default_rng(seed)
        self.history_every = round(
            HISTORY_SPACING_S * FPS
        )  # control steps between history samples, as the real one
        self.training_episodes = 0  # ChunkEnv protocol; the toy draws scenes from its own generator

    def reset(self, seed: int | None = None) -> dict:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        p = self.p
        self.edge = p.edge_nominal + self.rng.uniform(-p.edge_spread, p.edge_spread)
        self.q = np.zeros(self.dims.proprio)
        self.q[0] = p.edge_nominal - 0.3  # start clear of the edge: its position is unknown until contact
        self.q[1:6] = self.rng.normal(0, 0.05, 5)
        self.q[6] = 0.02
        self.cmd0 = self.q[0]
        self.chunks = 0
        self.human_left = 0
        self.wrench_log = [self._wrench()] * (self.dims.history * self.history_every)
        return self._obs()

    def in_window(self, observation: dict) -> bool:
        return True  # the whole toy episode is the press stage

    def stage_index(self, observation: dict) -> int:
        return 0

    def _force(self) -> float:
        return self.p.stiffness * max(0.0, self.cmd0 - self.edge)

    def _wrench(self) -> np.ndarray:
        w = np.zeros(self.dims.wrench)
        w[0] = self._force()
        w[6] = -0.8 * w[0]
        return w

    def _obs(self) -> dict:
        hist = np.stack(self.wrench_log[-self.dims.history * self.history_every :: self.history_every])
        return {"q": self.q.copy(), "wrench": self._wrench(), "wrench_history": hist, "chunks": self.chunks}

    def expert_chunk(self) -> np.ndarray:
        target = self.q.copy()
        target[0] = self.edge + self.p.f_target / self.p.stiffness
        return np.repeat(target[None], self.dims.chunk, axis=0)

    def execute(self, chunk: np.ndarray, *, allow_intervention: bool = True) -> tuple[dict, ChunkOutcome]:
        p, k = self.p, self.dims.chunk
        chunk = np.asarray(chunk, dtype=np.float64).reshape(k, self.dims.action)
        expert = self.expert_chunk()
        executed, human, rewards = [], [], []
        success = failure = False
        for j in range(k):
            if allow_intervention and self.human_left == 0:
                # the supervisor looks at where the policy's command would take the press force
                predicted = p.stiffness * max(0.0, chunk[j, 0] - self.edge)
                if predicted > p.f_warn:
                    self.human_left = p.takeover_steps
            by_human = self.human_left > 0
            cmd = expert[j] if by_human else chunk[j]
            self.human_left = max(0, self.human_left - 1)
            self.cmd0 += p.lag * (cmd[0] - self.cmd0)
            self.q[1:] += p.lag * (cmd[1:] - self.q[1:])
            self.q[0] = min(self.cmd0, self.edge)
            self.wrench_log.append(self._wrench())
            executed.append(cmd.copy())
            human.append(1.0 if by_human else 0.0)
            force = self._force()
            failure = force > 2.0 * p.f_warn  # unsafe press
            success = j == k - 1 and abs(force - p.f_target) <= p.f_band
            rewards.append(1.0 if success else 0.0)
            if failure:
                break
        self.chunks += 1
        terminated = success or failure
        truncated = not terminated and self.chunks >= p.max_chunks
        return self._obs(), ChunkOutcome(
            np.array(executed),
            np.array(human),
            np.array(rewards),
            terminated,
            truncated,
            success,
            {"failure": "unsafe_press" if failure else None},
        )

    def close(self) -> None:
        pass


class ToyReference:
    """A 'frozen reference' for the toy task: presses for the nominal edge; predicts the nominal wrench."""

    def __init__(self, env: ToyLatchEnv, seed: int = 0):
        self.env = env
        self.projection = np.random.default_rng(seed).normal(0, 1.0, (env.dims.z_vla, env.dims.proprio))

    def reset(self) -> None:
        pass

    def query(self, obs: dict) -> ReferenceQuery:
        d, p = self.env.dims, self.env.p
        target = obs["q"].copy()
        target[0] = p.edge_nominal + p.f_target / p.stiffness
        a_ref = np.repeat(target[None], d.chunk, axis=0)
        w_ref = np.zeros((d.chunk, d.wrench))
        w_ref[:, 0] = p.f_target
        w_ref[:, 6] = -0.8 * p.f_target
        return ReferenceQuery(
            z_vla=np.tanh(self.projection @ obs["q"]),
            proprio=obs["q"],
            a_ref=a_ref,
            w_ref=w_ref,
            wrench=obs["wrench"],
            wrench_history=obs["wrench_history"],
        )

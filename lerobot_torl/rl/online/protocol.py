"""The two sides the online loop talks to, as small protocols, so sim, robot and tests plug in the same way.

* ``ChunkEnv`` — the robot or sim side. It executes one K-step chunk at 20 Hz and owns the human: during
  execution the supervisor (scripted in the sim, a teleoperator on the robot) may take over; the outcome
  reports, per executed step, the command actually sent and who sent it.
* ``ReferenceSide`` — the frozen reference. One ``query`` per chunk gives a ``ReferenceQuery``
  (z_vla, q_t, A_ref, W_ref, w_t, wrench history) for the env's latest observation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from lerobot_torl.rl.refiner.context import ReferenceQuery


@dataclass
class ChunkOutcome:
    executed: np.ndarray  # (n, 7) absolute commands actually sent (n <= K: the window may end early)
    is_human: np.ndarray  # (n,) 1.0 where the supervisor/teleoperator had control
    # (n,) sparse stage reward: 1 on the success step, else 0. A terminal step without reward is read as a
    # failure (chunks.label_chunks), whose Q_ic target is -c_int like a takeover's.
    rewards: np.ndarray
    terminated: bool  # stage success or failure ended the window
    truncated: bool  # time limit ended the window
    success: bool
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def terminated_steps(self) -> np.ndarray:
        flags = np.zeros(len(self.is_human), dtype=bool)
        if self.terminated:
            flags[-1] = True
        return flags


class ChunkEnv(Protocol):
    stage: str  # the refined stage this env's episodes cover (e.g. "latch_lock")
    # Training episodes run before this process. The runner sets it when it resumes, so a sim continues its
    # sequence of training scenes instead of replaying the first ones; a robot ignores it (the operator sets
    # the scene).
    training_episodes: int

    def reset(self, seed: int | None = None) -> Any:
        """Start an episode at the beginning of the stage window; returns the first observation."""

    def in_window(self, observation: Any) -> bool:
        """Whether the chunk queried at this observation is the refiner's (its stage window is open): only those
        chunks are executed from the actor and stored."""

    def stage_index(self, observation: Any) -> int:
        """Index of the stage label at this observation, stored with the chunk (the replay's stage column)."""

    def execute(self, chunk: np.ndarray, *, allow_intervention: bool = True) -> tuple[Any, ChunkOutcome]:
        """Run one (K, 7) absolute chunk; returns the next observation and what happened."""

    def close(self) -> None: ...


class ReferenceSide(Protocol):
    def reset(self) -> None: ...

    def query(self, observation: Any) -> ReferenceQuery: ...

"""Chunk-level labels, computed in exactly one place: ``label_chunks``.

Every consumer (replay sampling, the Q_ic target, behaviour regularisation, diagnostics, intervention
statistics) reads these labels; nothing else re-derives them from the per-step control-source flags.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ChunkLabels:
    """Labels of the executed chunks of one episode, in execution order (length N)."""

    rho: np.ndarray  # (N,) float32: fraction of the chunk's executed steps under human control
    intervention_dominated: np.ndarray  # (N,) bool: rho >= rho_int
    boundary: np.ndarray  # (N,) bool: policy-dominated and the next chunk is intervention-dominated
    reward: np.ndarray  # (N,) float32: R = sum_{j<n} gamma^j r_j over the n executed steps
    discount: np.ndarray  # (N,) float32: gamma^n, the bootstrap factor onto the next context
    done: np.ndarray  # (N,) bool: a terminal step (stage success/failure) occurred inside the chunk
    failure: np.ndarray  # (N,) bool: done, and the terminal step earned no reward (the stage failed)


def label_chunks(
    step_is_human: np.ndarray,
    step_reward: np.ndarray,
    step_terminated: np.ndarray,
    step_valid: np.ndarray | None = None,
    segment_end: np.ndarray | None = None,
    *,
    gamma: float,
    rho_int: float,
) -> ChunkLabels:
    """Label one episode's chunks from its per-step records, all shaped (N, K).

    ``step_valid`` marks executed steps (a chunk cut short by the end of the stage window has fewer than
    K); invalid steps are ignored everywhere, so a short chunk bootstraps with gamma^n, n its length.
    ``segment_end`` (N,) marks the last stored chunk before a window exit: the episode went on outside the
    refiner's window, so the next stored chunk (after a re-entry, if any) is not its successor.
    The last chunk of an episode or of a window segment is never a boundary: there is no next refiner
    chunk to hand over to.

    A failure is a terminal chunk whose terminal step has no reward: the reward is the sparse success
    indicator (paper App. A.3; docs/online.md), so success and failure are told apart without another record.
    """
    step_is_human = np.asarray(step_is_human, dtype=np.float32)
    if step_is_human.ndim != 2:
        raise ValueError(f"step_is_human must be (num_chunks, K), got shape {step_is_human.shape}")
    shape = step_is_human.shape
    step_reward = np.asarray(step_reward, dtype=np.float64)
    step_terminated = np.asarray(step_terminated, dtype=bool)
    step_valid = np.ones(shape, dtype=bool) if step_valid is None else np.asarray(step_valid, dtype=bool)
    for name, arr in (
        ("step_reward", step_reward),
        ("step_terminated", step_terminated),
        ("step_valid", step_valid),
    ):
        if arr.shape != shape:
            raise ValueError(f"{name} has shape {arr.shape}, expected {shape} like step_is_human")
    if not 0.0 < rho_int <= 1.0:
        raise ValueError(f"rho_int must be in (0, 1], got {rho_int}")
    num_steps = step_valid.sum(axis=1)
    if shape[0] and (num_steps == 0).any():
        raise ValueError(f"chunks {np.flatnonzero(num_steps == 0).tolist()} have no executed step")

    human_steps = (step_is_human * step_valid).sum(axis=1)
    rho = (human_steps / np.maximum(num_steps, 1)).astype(np.float32)
    intervention_dominated = rho >= rho_int
    segment_end = (
        np.zeros(shape[0], dtype=bool)
        if segment_end is None
        else np.asarray(segment_end, dtype=bool).reshape(-1)
    )
    if segment_end.shape != (shape[0],):
        raise ValueError(f"segment_end has shape {segment_end.shape}, expected ({shape[0]},)")
    boundary = np.zeros(shape[0], dtype=bool)
    boundary[:-1] = ~intervention_dominated[:-1] & intervention_dominated[1:] & ~segment_end[:-1]

    # Discount by the position of each *executed* step, so a short chunk sums exactly its steps.
    step_index = np.cumsum(step_valid, axis=1) - 1
    weights = np.where(step_valid, float(gamma) ** step_index, 0.0)
    reward = (weights * step_reward).sum(axis=1).astype(np.float32)
    discount = (float(gamma) ** num_steps).astype(np.float32)
    terminal = step_terminated & step_valid
    done = terminal.any(axis=1)
    failure = done & ~(terminal & (step_reward > 0)).any(axis=1)
    return ChunkLabels(rho, intervention_dominated, boundary, reward, discount, done, failure)


def count_takeovers(step_is_human: np.ndarray) -> int:
    """Human takeover events in one episode's flattened step sequence (policy -> human transitions)."""
    flags = np.asarray(step_is_human, dtype=bool).reshape(-1)
    if flags.size == 0:
        return 0
    return int(flags[0]) + int((~flags[:-1] & flags[1:]).sum())

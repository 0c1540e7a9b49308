"""IC-critic diagnostics (appendix A.4.2, Tables 6-9) on a chunk replay and refiner checkpoints.

Definitions follow the appendix: a *clean* chunk is policy-dominated and not followed by an
intervention-dominated chunk; a *boundary* chunk is policy-dominated and immediately followed by one
(``label_chunks``). Critic values are the min over each double-Q pair; AUC ranks boundary above clean
with score -Q.
"""

from __future__ import annotations

import numpy as np
import torch

from lerobot_torl.rl.refiner.chunks import count_takeovers
from lerobot_torl.rl.refiner.learner import Learner, policy_chunk
from lerobot_torl.rl.refiner.replay import ChunkReplay


def auc(positive_scores: np.ndarray, negative_scores: np.ndarray) -> float:
    """P(score_pos > score_neg) + 0.5 P(tie) (Mann-Whitney U / (n_pos n_neg))."""
    pos, neg = np.asarray(positive_scores, float), np.asarray(negative_scores, float)
    if pos.size == 0 or neg.size == 0:
        return float("nan")
    scores = np.concatenate([pos, neg])
    order = scores.argsort(kind="mergesort")
    ranks = np.empty(len(scores))
    sorted_scores = scores[order]
    # average ranks over ties
    i = 0
    while i < len(scores):
        j = i
        while j + 1 < len(scores) and sorted_scores[j + 1] == sorted_scores[i]:
            j += 1
        ranks[order[i : j + 1]] = 0.5 * (i + j) + 1.0
        i = j + 1
    u = ranks[: pos.size].sum() - pos.size * (pos.size + 1) / 2.0
    return float(u / (pos.size * neg.size))


def chunk_groups(replay: ChunkReplay) -> tuple[np.ndarray, np.ndarray]:
    """Row indices of (clean, boundary) chunks; clean = policy-dominated, not a boundary and not a failure
    (a failure's Q_ic target is -c_int like a boundary's, so counting it clean would blur the separation)."""
    labels = replay.labels()
    policy = ~labels.intervention_dominated
    return np.flatnonzero(policy & ~labels.boundary & ~labels.failure), np.flatnonzero(labels.boundary)


def boundary_distribution(replay: ChunkReplay) -> dict:
    """Table 6 (left): how boundary contexts spread over episodes."""
    boundary = replay.labels().boundary
    per_episode = np.array([int(boundary[rows].sum()) for rows in replay.episodes().values()])
    n = len(per_episode)
    frac = lambda m: f"{int(m.sum())} / {n} = {100.0 * m.mean():.1f}%" if n else "0 / 0"  # noqa: E731
    return {
        "episodes_with_replay": n,
        "boundary_contexts": int(per_episode.sum()),
        "episodes_ge_1_boundary": frac(per_episode >= 1),
        "episodes_ge_2_boundaries": frac(per_episode >= 2),
        "episodes_ge_3_boundaries": frac(per_episode >= 3),
        "mean_per_episode": float(per_episode.mean()) if n else 0.0,
        "median_per_episode": float(np.median(per_episode)) if n else 0.0,
        "p90_per_episode": float(np.percentile(per_episode, 90)) if n else 0.0,
        "max_per_episode": int(per_episode.max()) if n else 0,
    }


@torch.no_grad()
def critic_values(
    learner: Learner, replay: ChunkReplay, rows: np.ndarray, actor=None, batch: int = 1024
) -> dict[str, np.ndarray]:
    """min-pair Q_task / Q_ic of A_data, A_ref and A_phi (``actor`` or the learner's) at ``rows``."""
    actor = actor if actor is not None else learner.actor
    actor.eval()
    out: dict[str, list] = {}
    for start in range(0, len(rows), batch):
        b = learner.prepare_batch(replay.rows(rows[start : start + batch]))
        features = learner.critics.encode(b["groups"])
        a_phi = actor(b["groups"])
        for action_name, chunk in (("data", b["a_data"]), ("ref", b["a_ref"]), ("phi", a_phi)):
            for critic, q in learner.critics.heads(features, chunk).items():
                out.setdefault(f"{critic}/{action_name}", []).append(q.min(dim=0).values.cpu().numpy())
    return {k: np.concatenate(v) if v else np.zeros(0) for k, v in out.items()} if len(rows) else {}


def boundary_risk_table(learner: Learner, replay: ChunkReplay) -> list[dict]:
    """Table 7: clean/boundary means, their difference and AUC (score -Q) per critic and action."""
    clean, boundary = chunk_groups(replay)
    vc, vb = critic_values(learner, replay, clean), critic_values(learner, replay, boundary)
    table = []
    for key in vc:
        table.append(
            {
                "critic_action": key,
                "clean_mean": float(vc[key].mean()),
                "boundary_mean": float(vb[key].mean()) if len(boundary) else float("nan"),
                "clean_minus_boundary": float(vc[key].mean() - vb[key].mean())
                if len(boundary)
                else float("nan"),
                "auc": auc(-vb[key], -vc[key]) if len(boundary) else float("nan"),
            }
        )
    return table


def actor_on_boundaries(learner: Learner, replay: ChunkReplay) -> dict:
    """Table 6 (right): logged vs reference vs actor Q_ic on the boundary contexts."""
    if not learner.refiner_cfg.use_ic_critic:
        raise ValueError("this checkpoint's variant has no IC critic; Table 6 needs one")
    _, boundary = chunk_groups(replay)
    v = critic_values(learner, replay, boundary)
    if not len(boundary):
        return {"boundary_contexts": 0}
    active = v["q_ic/phi"] < v["q_ic/ref"]
    return {
        "logged_q_ic": float(v["q_ic/data"].mean()),
        "reference_q_ic": float(v["q_ic/ref"].mean()),
        "actor_q_ic": float(v["q_ic/phi"].mean()),
        "delta_actor_vs_reference": float((v["q_ic/phi"] - v["q_ic/ref"]).mean()),
        "delta_actor_vs_logged": float((v["q_ic/phi"] - v["q_ic/data"]).mean()),
        "hinge_active": f"{int(active.sum())} / {len(boundary)} = {100.0 * active.mean():.2f}%",
    }


def actor_checkpoint_table(
    final: Learner, replay: ChunkReplay, actor_checkpoints: list[tuple[str, torch.nn.Module]]
) -> dict:
    """Table 8: IC-hinge-active fractions per actor checkpoint, the final Q_ic as the fixed scorer."""
    if not final.refiner_cfg.use_ic_critic:
        raise ValueError("this checkpoint's variant has no IC critic; Table 8 needs one")
    _, boundary = chunk_groups(replay)
    rows, margins = [], []
    for name, actor in actor_checkpoints:
        v = critic_values(final, replay, boundary, actor=actor)
        margin = v["q_ic/phi"] - v["q_ic/ref"] if len(boundary) else np.zeros(0)
        margins.append(margin)
        active = margin < 0
        rows.append(
            {
                "checkpoint": name,
                "hinge_active": f"{int(active.sum())} / {len(boundary)} = {100.0 * active.mean() if len(boundary) else 0.0:.2f}%",
            }
        )
    result = {"checkpoints": rows}
    if len(actor_checkpoints) >= 2 and len(boundary):
        first_active = margins[0] < 0
        n = int(first_active.sum())
        resolved = int((margins[-1][first_active] >= 0).sum())
        result.update(
            {
                "first_active_resolved_by_final": f"{resolved} / {n} = {100.0 * resolved / max(n, 1):.1f}%",
                "mean_margin_first_on_first_active": float(margins[0][first_active].mean())
                if n
                else float("nan"),
                "mean_margin_final_on_first_active": float(margins[-1][first_active].mean())
                if n
                else float("nan"),
                "mean_margin_improvement": float(
                    (margins[-1][first_active] - margins[0][first_active]).mean()
                )
                if n
                else float("nan"),
            }
        )
    return result


def intervention_statistics(replay: ChunkReplay, last_episodes: int | None = None) -> dict:
    """Table 9 on replay episodes: human-controlled step ratio, takeovers per episode, intervention-free share."""
    items = sorted(replay.episodes().items())
    if last_episodes is not None:
        items = items[-last_episodes:]
    human = replay.column("step_is_human")
    valid = replay.column("step_valid").astype(bool)
    ratios, takeovers = [], []
    for _, rows in items:
        flags = human[rows][valid[rows]]
        ratios.append(flags.mean() if flags.size else 0.0)
        takeovers.append(count_takeovers(flags))
    takeovers = np.asarray(takeovers)
    steps_human = sum(float(human[rows][valid[rows]].sum()) for _, rows in items)
    steps_all = sum(int(valid[rows].sum()) for _, rows in items)
    return {
        "episodes": len(items),
        "human_step_ratio": steps_human / max(steps_all, 1),
        "interventions_per_episode": float(takeovers.mean()) if len(items) else 0.0,
        "intervention_free_episodes": float((takeovers == 0).mean()) if len(items) else 0.0,
    }


def reference_vs_actor_chunks(learner: Learner, replay: ChunkReplay, rows: np.ndarray) -> np.ndarray:
    """Absolute actor chunks at ``rows`` (for plots and spot checks)."""
    b = replay.rows(rows)
    ctx = {
        k: torch.as_tensor(b[k], dtype=torch.float32)
        for k in ("z_vla", "proprio", "wrench", "wrench_history", "a_ref", "w_ref")
    }
    return policy_chunk(learner.actor, learner.normalizer, ctx).numpy()

import copy

import numpy as np
import pytest
import torch

from lerobot_torl.rl.config import LearnerConfig
from lerobot_torl.rl.refiner import losses
from lerobot_torl.rl.refiner.learner import Learner, load_actor
from lerobot_torl.rl.refiner.networks import Actor, Critics, context_group_dims
from lerobot_torl.rl.refiner.replay import ChunkRecord, ChunkReplay

from .conftest import SMALL_DIMS, random_query, small_refiner


def filled_replay(rng, episodes=3, chunks=4):
    replay = ChunkReplay(SMALL_DIMS, gamma=0.99, rho_int=0.5)
    for ep in range(episodes):
        for i in range(chunks):
            last = i == chunks - 1
            replay.add(
                ChunkRecord(
                    context=random_query(rng),
                    a_data=rng.normal(size=(10, 7)),
                    a_policy=rng.normal(size=(10, 7)),
                    step_is_human=np.full(10, float(i == 2)),
                    step_reward=np.eye(10)[9] * last,
                    step_terminated=np.eye(10)[9] * last,
                    next_context=None if last else random_query(rng),
                    episode=ep,
                    episode_end=last,
                )
            )
    return replay


def test_utd_and_actor_delay_counts(rng, learner_cfg):
    learner = Learner(small_refiner(), learner_cfg)
    replay = filled_replay(rng)
    chunks_collected = 3
    owed = learner.updates_owed(chunks_collected, already_done_online=0)
    assert owed == 5 * 3
    for _ in range(owed):
        learner.step(replay.sample(16, rng))
    assert learner.step_count == 15
    assert learner.critic_updates == 15  # critic every learner step
    assert learner.actor_updates == 7  # actor at steps 2, 4, ..., 14
    assert learner.updates_owed(chunks_collected, already_done_online=15) == 0
    assert learner.updates_owed(4, already_done_online=15) == 5


def test_actor_parameters_change_only_on_actor_steps(rng, learner_cfg):
    learner = Learner(small_refiner(), learner_cfg)
    replay = filled_replay(rng)
    before = copy.deepcopy(learner.actor.state_dict())
    learner.step(replay.sample(16, rng))  # step 1: critic only
    assert all(torch.equal(before[k], v) for k, v in learner.actor.state_dict().items())
    learner.step(replay.sample(16, rng))  # step 2: critic + actor
    assert any(not torch.equal(before[k], v) for k, v in learner.actor.state_dict().items())


def test_target_critic_follows_by_ema_after_each_critic_update(rng):
    cfg = LearnerConfig(batch_size=16, tau=0.1)
    learner = Learner(small_refiner(), cfg)
    replay = filled_replay(rng)
    target_before = [p.detach().clone() for p in learner.critics_target.parameters()]
    learner.step(replay.sample(16, rng))
    for old, new_target, online in zip(
        target_before, learner.critics_target.parameters(), learner.critics.parameters()
    ):
        torch.testing.assert_close(new_target, 0.9 * old + 0.1 * online.detach())


@pytest.mark.parametrize(
    "variant, has_ic, has_wrench",
    [
        ("torl", True, True),
        ("rlt", False, False),
        ("no_wrench_context", True, False),
        ("no_ic_critic", False, True),
    ],
)
def test_variants_switch_context_groups_and_critics(rng, learner_cfg, variant, has_ic, has_wrench):
    cfg = small_refiner(variant)
    groups = context_group_dims(cfg)
    assert (
        ("w_ref" in groups) == has_wrench
        and ("wrench_history" in groups) == has_wrench
        and ("wrench" in groups) == has_wrench
    )
    assert {"z_vla", "proprio", "a_ref"} <= set(groups)
    critics = Critics(cfg)
    assert ("q_ic" in critics.heads_names) == has_ic
    learner = Learner(cfg, learner_cfg)
    reward = 3.0
    b = terminal_batch(learner, rng, reward)
    with torch.no_grad():
        before = learner.critics(b["groups"], b["a_data"])
    stats = learner.critic_update(b)
    with torch.no_grad():
        after = learner.critics(b["groups"], b["a_data"])
    # y = R on terminal chunks (y_ic too: neither boundary nor failure), far above the untrained Q ~ 0:
    # one critic step moves every head the variant has toward it, on every row of the batch
    assert set(after) == set(critics.heads_names)
    for head in critics.heads_names:
        assert ((after[head] - reward).abs() < (before[head] - reward).abs()).all(), head
    # and the reported losses are the ones that step descended
    y = b["reward"]
    assert stats["q_task"] == pytest.approx(losses.q_task_loss(before["q_task"], y).item(), rel=1e-5)
    if has_ic:
        expected = losses.q_ic_loss(before["q_ic"], y, b["intervention_dominated"]).item()
        assert stats["q_ic"] == pytest.approx(expected, rel=1e-5)


def terminal_batch(learner: Learner, rng, reward: float) -> dict[str, torch.Tensor]:
    """A prepared batch of random contexts whose chunks all end the episode with ``reward`` and are policy
    chunks that are neither a boundary nor a failure: both TD targets are exactly y = R (no bootstrap)."""
    b = learner.prepare_batch(filled_replay(rng).sample(16, rng))
    n = b["reward"].shape[0]
    no = torch.zeros(n, dtype=torch.bool)
    b.update(
        reward=torch.full((n,), reward),
        done=torch.ones(n, dtype=torch.bool),
        boundary=no,
        failure=no,
        intervention_dominated=no,
    )
    return b


@pytest.mark.parametrize("reward", [3.0, -3.0])
def test_a_critic_step_moves_q_toward_the_td_target_from_either_side(rng, learner_cfg, reward):
    learner = Learner(small_refiner(), learner_cfg)
    b = terminal_batch(learner, rng, reward)
    with torch.no_grad():
        before = learner.critics(b["groups"], b["a_data"])
    learner.critic_update(b)
    with torch.no_grad():
        after = learner.critics(b["groups"], b["a_data"])
    for head in ("q_task", "q_ic"):
        moved = after[head] - before[head]
        assert (torch.sign(moved) == np.sign(reward)).all(), head  # toward y, on both members of the pair
        assert ((after[head] - reward).abs() < (before[head] - reward).abs()).all(), head


def actor_chunk(learner: Learner, groups: dict[str, torch.Tensor]) -> torch.Tensor:
    with torch.no_grad():
        return learner.target_action(groups)  # eval mode: the chunk the actor acts with


@pytest.mark.parametrize("variant", ["torl", "no_ic_critic"])
def test_an_actor_step_raises_min_q_task_of_its_chunk(rng, variant):
    """beta = lambda_ic = 0 leaves only -min_i Q_task(c, A_phi): one actor step must raise it, and must not
    touch the critics it climbs."""
    learner = Learner(small_refiner(variant), LearnerConfig(batch_size=16, beta=0.0, lambda_ic=0.0))
    b = learner.prepare_batch(filled_replay(rng).sample(16, rng))

    def min_q_task() -> torch.Tensor:
        with torch.no_grad():
            return learner.critics(b["groups"], actor_chunk(learner, b["groups"]))["q_task"].min(dim=0).values

    critics_before = copy.deepcopy(learner.critics.state_dict())
    q_before = min_q_task()
    stats = learner.actor_update(b)
    assert min_q_task().mean() > q_before.mean()
    assert stats["actor_loss"] == pytest.approx(stats["q_task_term"])  # nothing but the Q term
    assert all(torch.equal(critics_before[k], v) for k, v in learner.critics.state_dict().items())


@pytest.mark.parametrize(
    "variant, dominated, target",
    [
        ("torl", True, "a_data"),  # the human's chunk on intervention-dominated chunks
        ("torl", False, "a_ref"),
        ("rlt", True, "a_ref"),  # RLT: toward the reference whoever acted
    ],
)
def test_an_actor_step_pulls_its_chunk_toward_a_bar(rng, variant, dominated, target):
    """A heavy bc term (beta 1e3): A_data and A_ref sit 0.5 either side of the actor's current chunk, so one
    step toward A_bar is one step away from the other."""
    cfg = small_refiner(variant, reference_dropout=0.0)
    learner = Learner(cfg, LearnerConfig(batch_size=16, beta=1e3, lambda_ic=0.0))
    b = learner.prepare_batch(filled_replay(rng).sample(16, rng))
    a_before = actor_chunk(learner, b["groups"])
    b.update(
        a_data=a_before + 0.5,
        a_ref=a_before - 0.5,
        intervention_dominated=torch.full_like(b["intervention_dominated"], dominated),
    )
    other = "a_ref" if target == "a_data" else "a_data"
    learner.actor_update(b)
    a_after = actor_chunk(learner, b["groups"])

    def distance(a, name):  # squared, over the executed steps (written out: not losses.bc_term)
        return (((a - b[name]) ** 2) * b["step_valid"][..., None]).sum()

    assert distance(a_after, target) < distance(a_before, target)
    assert distance(a_after, other) > distance(a_before, other)
    # and not by luck of a few entries: most of the chunk moves A_bar's way (about half would by chance)
    toward = torch.sign(b[target] - a_before)
    assert ((a_after - a_before) * toward > 0).float().mean() > 2 / 3


def test_an_actor_step_closes_the_ic_hinge(rng):
    """A heavy hinge (lambda_ic 1e3, beta 0): where min_i Q_ic(c, A_phi) is below min_i Q_ic(c, A_ref), one
    actor step shrinks the gap."""
    learner = Learner(small_refiner(), LearnerConfig(batch_size=16, beta=0.0, lambda_ic=1e3))
    b = learner.prepare_batch(filled_replay(rng).sample(16, rng))

    def hinge() -> torch.Tensor:
        with torch.no_grad():
            actor_q = (
                learner.critics(b["groups"], actor_chunk(learner, b["groups"]))["q_ic"].min(dim=0).values
            )
            ref_q = learner.critics(b["groups"], b["a_ref"])["q_ic"].min(dim=0).values
        return torch.relu(ref_q - actor_q)  # written out: the test does not trust losses.ic_hinge

    before = hinge()
    assert (before > 0).any()  # the crafted batch has active contexts: the check below is not vacuous
    stats = learner.actor_update(b)
    assert stats["ic_hinge"] == pytest.approx(before.mean().item(), rel=1e-5)
    assert hinge().mean() < before.mean()


def test_rlt_reference_dropout_zeroes_a_ref_only_in_training(rng):
    cfg = small_refiner("rlt", reference_dropout=1.0)
    actor = Actor(cfg)
    groups = {name: torch.randn(4, width) for name, width in context_group_dims(cfg).items()}
    blank = {**groups, "a_ref": torch.zeros_like(groups["a_ref"])}
    actor.train()
    torch.testing.assert_close(actor(groups), actor(blank))
    actor.eval()
    assert not torch.allclose(actor(groups), actor(blank))
    assert small_refiner("torl", reference_dropout=1.0).actor_reference_dropout == 0.0


def test_actor_outputs_full_chunk_and_act_returns_absolute(rng, learner_cfg):
    learner = Learner(small_refiner(), learner_cfg)
    q = random_query(rng)
    ctx = {k: torch.as_tensor(v[None], dtype=torch.float32) for k, v in q.as_dict().items()}
    chunk = learner.act(ctx)
    assert chunk.shape == (1, 10, 7)
    a_n = learner.actor(learner.normalizer.context_groups(ctx))
    torch.testing.assert_close(chunk, a_n * learner.normalizer.delta_std + ctx["proprio"][:, None])


def trained_learner(rng, cfg: LearnerConfig, steps: int) -> tuple[Learner, ChunkReplay]:
    learner = Learner(small_refiner(), cfg)
    replay = filled_replay(rng)
    learner.normalizer.fit({k: replay.column(k) for k in ("z_vla", "proprio", "wrench", "a_ref", "a_data")})
    for _ in range(steps):
        learner.step(replay.sample(16, rng))
    return learner, replay


def test_checkpoint_roundtrip_and_resume_state(tmp_path, rng, learner_cfg):
    learner, replay = trained_learner(rng, learner_cfg, steps=4)
    learner.save_checkpoint(tmp_path / "ckpt", extra_state={"chunks_collected": 7})
    restored = Learner.from_checkpoint(tmp_path / "ckpt")
    assert (restored.step_count, restored.actor_updates, restored.critic_updates) == (4, 2, 4)
    assert restored.extra_state == {"chunks_collected": 7}
    for a, b in zip(learner.critics_target.parameters(), restored.critics_target.parameters()):
        assert torch.equal(a, b)
    assert torch.equal(learner.normalizer.delta_std, restored.normalizer.delta_std)
    # identical next update from identical state (optimizer moments restored)
    batch = replay.sample(16, np.random.default_rng(5))
    torch.manual_seed(0)
    s1 = learner.step(batch)
    torch.manual_seed(0)
    s2 = restored.step(batch)
    assert s1["q_task"] == pytest.approx(s2["q_task"], rel=1e-5)
    for a, b in zip(learner.critics.parameters(), restored.critics.parameters()):
        torch.testing.assert_close(a, b)
    actor, normalizer, cfg = load_actor(tmp_path / "ckpt")
    assert cfg.variant == "torl" and normalizer.fitted


def test_bf16_matmul_learner_tracks_the_float32_one(rng):
    replay = filled_replay(rng)
    fit = {k: replay.column(k) for k in ("z_vla", "proprio", "wrench", "a_ref", "a_data")}
    runs = []
    for bf16 in (False, True):
        learner = Learner(small_refiner(), LearnerConfig(batch_size=16, bf16_matmul=bf16))
        learner.normalizer.fit(fit)
        batch_rng = np.random.default_rng(3)
        runs.append([learner.step(replay.sample(16, batch_rng)) for _ in range(2)])
        assert all(
            p.dtype == torch.float32 for p in [*learner.critics.parameters(), *learner.actor.parameters()]
        )
    for fp32, bf16 in zip(*runs):
        assert fp32.keys() == bf16.keys()
        for key in ("q_task", "q_ic", "bc_term"):
            if key in fp32:
                assert bf16[key] == pytest.approx(fp32[key], rel=0.05, abs=1e-3), key


def test_failed_checkpoint_save_keeps_previous(tmp_path, rng, learner_cfg, monkeypatch):
    learner = Learner(small_refiner(), learner_cfg)
    learner.save_checkpoint(tmp_path / "ckpt")
    learner.step_count = 99
    import lerobot_torl.rl.refiner.learner as module

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(module, "save_file", broken)
    with pytest.raises(OSError):
        learner.save_checkpoint(tmp_path / "ckpt")
    assert Learner.from_checkpoint(tmp_path / "ckpt").step_count == 0
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt"]


def test_actor_chunk_is_softly_bounded():
    cfg = small_refiner(actor_output_bound=2.0)
    actor = Actor(cfg)
    huge = {name: 1e4 * torch.randn(3, width) for name, width in context_group_dims(cfg).items()}
    out = actor(huge)
    assert out.abs().max() <= 2.0 + 1e-5
    small = {name: torch.zeros(1, width) for name, width in context_group_dims(cfg).items()}
    raw = actor.head(actor.encoder(small)).view(1, 10, 7)
    torch.testing.assert_close(actor(small), 2.0 * torch.tanh(raw / 2.0))


def test_reference_dropout_does_not_act_in_the_critic_targets(rng, learner_cfg):
    """RLT drops A_ref from the actor's input while it trains; the critic's TD target uses pi(c') and must
    not depend on that draw: two critic updates from the same state and batch under different torch seeds
    (the only thing the dropout mask depends on) give the same critic."""
    learner = Learner(small_refiner("rlt", reference_dropout=0.5), learner_cfg)
    assert learner.refiner_cfg.actor_reference_dropout == 0.5
    batch = learner.prepare_batch(filled_replay(rng).sample(16, rng))
    modules = (learner.critics, learner.critics_target, learner.critic_optimizer)
    start = [copy.deepcopy(m.state_dict()) for m in modules]
    after = []
    for seed in (0, 1):
        for m, state in zip(modules, start):
            m.load_state_dict(copy.deepcopy(state))
        learner.actor.train()
        torch.manual_seed(seed)
        learner.critic_update(batch)
        after.append(copy.deepcopy(learner.critics.state_dict()))
    assert all(torch.equal(after[0][k], after[1][k]) for k in after[0])
    assert learner.actor.training  # the actor's own update still trains with the dropout
    # the dropout itself is live in train mode, so the equality above is not vacuous
    torch.manual_seed(0)
    first = learner.actor(batch["next_groups"])
    torch.manual_seed(1)
    assert not torch.equal(first, learner.actor(batch["next_groups"]))

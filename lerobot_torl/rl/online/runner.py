"""The Stage II online loop: warmup, then closed-loop collection with a concurrent learner.

Collection runs in the calling thread (it drives the env at the control rate); the learner runs in a
background thread and never blocks it: the collector only reads the latest published actor snapshot
(every ``snapshot_every`` learner steps) and appends finished chunks to the replay. The learner keeps
``utd_ratio`` updates per online chunk, waiting for data when ahead; when it falls behind, collection
simply goes on with an older snapshot. Every ``checkpoint_every`` learner steps the learner state is
checkpointed; the replay is flushed after every episode, so a crash loses at most the current episode,
and ``resume`` continues from the last checkpoint and the replay on disk.

Output directory layout::

    replay/                      chunk replay shards + manifest (ChunkReplay)
    checkpoints/<step:09d>/      refiner checkpoints (weights, optimiser, state)
    episodes.csv                 one row per episode (phase, success, human step ratio, takeovers, ...)
    learning_curve.png           success rate and intervention ratio over training
    summary.json                 final evaluation (reference vs refiner, autonomous, no interventions)
"""

from __future__ import annotations

import copy
import logging
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from tqdm import tqdm

from lerobot_torl.rl.config import LearnerConfig, RefinerConfig, ScheduleConfig
from lerobot_torl.rl.online.episode_log import (
    EPISODE_LOG,
    TRAINING_PHASES,
    EpisodeStats,
    append_episode,
    read_episode_log,
)
from lerobot_torl.rl.online.protocol import ChunkEnv, ReferenceSide
from lerobot_torl.rl.reference import BasePlan
from lerobot_torl.rl.refiner.chunks import count_takeovers
from lerobot_torl.rl.refiner.context import ReferenceQuery, stack_queries
from lerobot_torl.rl.refiner.learner import Learner, policy_chunk
from lerobot_torl.rl.refiner.replay import ChunkRecord, ChunkReplay

logger = logging.getLogger(__name__)


class ActorSnapshot:
    """The latest actor weights the learner published, read by the collector without waiting.

    The collector's copy lives on the CPU whatever the learner's device: it runs beside the control loop.
    """

    def __init__(self, actor: torch.nn.Module, normalizer: torch.nn.Module, version: int):
        self._lock = threading.Lock()
        self.actor = copy.deepcopy(actor).cpu().eval()
        self.normalizer = copy.deepcopy(normalizer).cpu()
        self._pending: tuple[dict, int] | None = None
        self._latest: tuple[dict, int] | None = None
        self.version = version

    def publish(self, actor: torch.nn.Module, version: int) -> None:
        self.publish_state({k: v.detach().cpu().clone() for k, v in actor.state_dict().items()}, version)

    def publish_state(self, state: dict[str, torch.Tensor], version: int) -> None:
        with self._lock:
            self._pending = self._latest = (state, version)

    def latest(self) -> tuple[dict, int] | None:
        """The last published (actor state, version), for streaming to a remote collector."""
        with self._lock:
            return self._latest

    def refresh(self) -> int:
        with self._lock:
            pending, self._pending = self._pending, None
        if pending is not None:
            self.actor.load_state_dict(pending[0])
            self.version = pending[1]
        return self.version


class LearnerThread(threading.Thread):
    def __init__(self, runner: "OnlineRunner"):
        super().__init__(name="torl-learner", daemon=True)
        self.runner = runner
        self.stop_event = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        r = self.runner
        try:
            while not self.stop_event.is_set():
                owed = r._owed()
                if owed == 0:
                    with r.data_ready:
                        r.data_ready.wait(timeout=0.05)
                    continue
                for _ in range(owed):
                    if self.stop_event.is_set():
                        break
                    r.learner_step()
        except BaseException as exc:  # noqa: BLE001 - surfaced by the collector
            self.error = exc
            logger.exception("learner thread failed")


class OnlineRunner:
    """Runs one refiner's online training on any ``ChunkEnv`` + ``ReferenceSide`` pair."""

    def __init__(
        self,
        env: ChunkEnv,
        reference: ReferenceSide,
        refiner: RefinerConfig,
        learner_cfg: LearnerConfig,
        schedule: ScheduleConfig,
        output_dir: str | Path,
        *,
        seed: int = 0,
        device: str = "cpu",
        resume: bool = False,
        learner_step_hook: Callable[[], None] | None = None,
        progress: bool = True,
        wait_for_learner: bool = False,
        max_idle_episodes: int = 20,
        base_chunk_steps: int | None = None,
    ):
        """``base_chunk_steps``: how many steps of one reference chunk A_ref is taken from (``BasePlan``; None = K,
        the paper's receding horizon)."""
        self.env, self.reference = env, reference
        self.base_plan = BasePlan(base_chunk_steps or refiner.dims.chunk, refiner.dims.chunk)
        self.schedule = schedule
        self.out = Path(output_dir)
        self.seed = seed
        self.progress = progress
        # Sim only: simulated time stands still while the collector waits, so waiting at episode ends keeps
        # UTD exact without touching control timing. A robot run leaves this off.
        self.wait_for_learner = wait_for_learner
        self.max_idle_episodes = max_idle_episodes
        self.learner_step_hook = learner_step_hook
        self.rng = np.random.default_rng(seed)
        self.noise_generator = torch.Generator().manual_seed(seed)
        self.data_ready = threading.Condition()
        self._learner_lock = threading.Lock()
        self.warmup_updates_done = 0
        # learner steps when the online budget was collected (utd_report); None until then
        self.updates_at_collection_end: int | None = None
        self.checkpoint_dir = self.out / "checkpoints"
        replay_dir = self.out / "replay"
        last = self.last_checkpoint()
        if (last is not None or (replay_dir / "manifest.json").exists()) and not resume:
            raise FileExistsError(
                f"{self.out} already holds a run; pass --resume=true to continue it or choose another --output_dir"
            )
        if resume and (replay_dir / "manifest.json").exists():
            self.replay = ChunkReplay.load(replay_dir, gamma=learner_cfg.gamma, rho_int=learner_cfg.rho_int)
            if self.replay.dims != refiner.dims:
                raise ValueError(
                    f"{replay_dir}: replay dims {self.replay.dims} differ from the refiner's {refiner.dims}"
                )
        else:
            self.replay = ChunkReplay(
                refiner.dims, gamma=learner_cfg.gamma, rho_int=learner_cfg.rho_int, directory=replay_dir
            )
        if resume and last is not None:
            self.learner = Learner.from_checkpoint(last, device=device)
            self.warmup_updates_done = int(self.learner.extra_state.get("warmup_updates_done", 0))
            logger.info(
                "resumed from %s (learner step %d, %d chunks in replay)",
                last,
                self.learner.step_count,
                len(self.replay),
            )
        else:
            self.learner = Learner(refiner, learner_cfg, device=device, seed=seed)
        self.snapshot = ActorSnapshot(self.learner.actor, self.learner.normalizer, self.learner.step_count)
        self.stats: list[EpisodeStats] = (
            read_episode_log(self.out) if (self.out / EPISODE_LOG).is_file() else []
        )
        self.env.training_episodes = sum(s.phase in TRAINING_PHASES for s in self.stats)
        if resume:
            # LeRobot's import sets logging to WARNING, so an INFO line never shows: a resuming user would see only a
            # progress bar starting part-way. tqdm.write keeps the line above any bar.
            tqdm.write(self.resume_summary(last))

    def resume_summary(self, checkpoint: Path | None) -> str:
        if checkpoint is None and not len(self.replay) and not self.stats:
            return f"torl-online: --resume=true but {self.out} holds no run yet: starting a new one"
        source = (
            f"checkpoint {checkpoint}" if checkpoint is not None else "no checkpoint (learner starts fresh)"
        )
        return (
            f"torl-online: resumed {self.out} from {source}: learner step {self.learner.step_count}, "
            f"{len(self.replay)} chunks in replay ({self.warmup_chunks()} warmup, {self.online_chunks()} online), "
            f"{len(self.stats)} episodes logged"
        )

    # -- bookkeeping ---------------------------------------------------------------------------------
    def last_checkpoint(self) -> Path | None:
        if not self.checkpoint_dir.is_dir():
            return None
        steps = sorted(
            p
            for p in self.checkpoint_dir.iterdir()
            if p.is_dir() and p.name.isdigit() and (p / "learner_state.json").is_file()
        )
        return steps[-1] if steps else None

    def online_chunks(self) -> int:
        return self.replay.num_actor_chunks

    def _owed(self) -> int:
        return self.learner.updates_owed(
            self.online_chunks(), self.learner.step_count - self.warmup_updates_done
        )

    def warmup_chunks(self) -> int:
        return len(self.replay) - self.online_chunks()

    def _log_episode(self, stats: EpisodeStats) -> None:
        self.stats.append(stats)
        append_episode(self.out, stats)

    # -- learner side --------------------------------------------------------------------------------
    def learner_step(self) -> dict[str, float]:
        with self._learner_lock:
            stats = self.learner.step(self.replay.sample(self.learner.cfg.batch_size, self.rng))
            step = self.learner.step_count
        if self.learner_step_hook is not None:
            self.learner_step_hook()
        if step % self.schedule.snapshot_every == 0:
            self.snapshot.publish(self.learner.actor, step)
        if step % self.schedule.checkpoint_every == 0:
            self.save_checkpoint()
        return stats

    def save_checkpoint(self) -> Path:
        with self._learner_lock:
            path = self.learner.save_checkpoint(
                self.checkpoint_dir / f"{self.learner.step_count:09d}",
                extra_state={
                    "warmup_updates_done": self.warmup_updates_done,
                    "online_chunks": self.online_chunks(),
                    "seed": self.seed,
                },
            )
        self.replay.flush()
        return path

    # -- collection ----------------------------------------------------------------------------------
    def _act(self, query: ReferenceQuery, use_actor: bool, explore: bool) -> np.ndarray:
        if not use_actor:
            return query.a_ref
        ctx = stack_queries([query])
        sigma = self.learner.refiner_cfg.exploration_sigma if explore else 0.0
        chunk = policy_chunk(
            self.snapshot.actor,
            self.snapshot.normalizer,
            ctx,
            sigma,
            self.learner.refiner_cfg.exploration_clip,
            self.noise_generator,
        )
        return chunk[0].numpy()

    def run_episode(
        self,
        phase: str,
        *,
        use_actor: bool,
        allow_intervention: bool = True,
        store: bool = True,
        seed: int | None = None,
    ) -> EpisodeStats:
        """One episode. Only chunks routed to the refiner (the env's ``in_window``) are its transitions: outside the window the reference's A_ref is executed and nothing is stored.
        The last chunk before a window exit is stored with ``segment_end``: it bootstraps onto the first
        out-of-window context like a time-limit cut, and is never a boundary (docs/online.md).

        Every query's A_ref is the base's plan (``BasePlan``: with ``base_chunk_steps`` > K, the next K steps of
        the reference chunk being executed), inside the window too, where the refiner refines it."""
        start = time.perf_counter()
        episode = self.replay.next_episode_index
        dims = self.learner.refiner_cfg.dims
        obs = self.env.reset(seed=seed)
        self.reference.reset()
        self.base_plan.reset()
        # an estimator-routed reference routes here; A_ref is the base's plan (BasePlan)
        query = self.base_plan.apply(self.reference.query(obs).validated(dims))
        active = self.env.in_window(obs)
        human_flags, chunks, success, stored = [], 0, False, 0
        version = self.snapshot.refresh() if use_actor else -1
        while True:
            stage = self.env.stage_index(obs)
            if use_actor:
                version = self.snapshot.refresh()
            proposal = self._act(query, use_actor and active, explore=phase == "online")
            obs, outcome = self.env.execute(proposal, allow_intervention=allow_intervention)
            end = outcome.terminated or outcome.truncated
            if np.any(outcome.is_human):
                self.base_plan.reset()  # the plan was made for a path the supervisor has left: re-plan
            next_query = (
                None
                if outcome.terminated
                else self.base_plan.apply(self.reference.query(obs).validated(dims))
            )
            next_active = not end and self.env.in_window(obs)
            n = len(outcome.is_human)
            if store and active:
                self.replay.add(
                    ChunkRecord(
                        context=query,
                        a_data=outcome.executed,
                        a_policy=np.asarray(proposal)[:n],
                        step_is_human=outcome.is_human,
                        step_reward=outcome.rewards,
                        step_terminated=outcome.terminated_steps,
                        next_context=next_query,
                        episode=episode,
                        stage=stage,
                        actor_version=version if use_actor else -1,
                        episode_end=end,
                        segment_end=not end and not next_active,
                    )
                )
                stored += 1
                with self.data_ready:
                    self.data_ready.notify_all()
            human_flags.append(outcome.is_human)
            chunks += 1
            if end:
                success = outcome.success
                break
            query, active = next_query, next_active
        storing = stored > 0
        if storing:
            self.replay.end_episode(episode)  # it may have ended outside the window, after a segment_end
            self.replay.flush()
        flags = np.concatenate(human_flags) if human_flags else np.zeros(0)
        takeovers = count_takeovers(flags)
        stats = EpisodeStats(
            episode=episode if storing else -1,
            phase=phase,
            learner_step=self.learner.step_count,
            actor_version=version,
            chunks=chunks,
            steps=int(flags.size),
            human_steps=int(flags.sum()),
            human_step_ratio=float(flags.mean()) if flags.size else 0.0,
            interventions=takeovers,
            intervention_free=takeovers == 0,
            success=bool(success),
            wall_s=time.perf_counter() - start,
            failure=str(outcome.info.get("failure") or ""),
        )
        self._log_episode(stats)
        return stats

    # -- schedule ------------------------------------------------------------------------------------
    def warmup(self) -> None:
        self.collect_warmup()
        self.warmup_updates()

    def _check_window_opens(self, stats: EpisodeStats, idle: int) -> int:
        """Count consecutive episodes that stored nothing; fail loudly instead of looping forever."""
        idle = 0 if stats.episode >= 0 else idle + 1
        if idle >= self.max_idle_episodes:
            raise RuntimeError(
                f"{idle} episodes in a row never entered the {self.env.stage} window, so nothing was stored; "
                "the reference does not reach the stage (check the reference checkpoint / --stage)"
            )
        return idle

    def collect_warmup(self) -> None:
        s = self.schedule
        idle = 0
        with tqdm(
            total=s.warmup_chunks,
            initial=min(self.warmup_chunks(), s.warmup_chunks),
            desc="warmup chunks (reference + interventions)",
            disable=not self.progress,
        ) as bar:
            while self.warmup_chunks() < s.warmup_chunks:
                before = self.warmup_chunks()
                idle = self._check_window_opens(self.run_episode("warmup", use_actor=False), idle)
                bar.update(self.warmup_chunks() - before)

    def warmup_updates(self) -> None:
        """Fit the normaliser on the warmup replay (once), run the warmup updates, publish the actor."""
        s = self.schedule
        if not bool(self.learner.normalizer.fitted):
            self.learner.normalizer.fit(
                {k: self.replay.column(k) for k in ("z_vla", "proprio", "wrench", "a_ref", "a_data")}
            )
            self.snapshot = ActorSnapshot(
                self.learner.actor, self.learner.normalizer, self.learner.step_count
            )
        remaining = s.warmup_updates - self.warmup_updates_done
        for _ in tqdm(range(remaining), desc="warmup updates", disable=not self.progress):
            self.learner_step()
            self.warmup_updates_done += 1
        self.snapshot.publish(self.learner.actor, self.learner.step_count)

    def train(self) -> None:
        """Warmup (skipped where already done), then online collection until ``total_chunks`` online chunks."""
        self.warmup()
        learner_thread = LearnerThread(self)
        learner_thread.start()
        idle = 0
        try:
            with tqdm(
                total=self.schedule.total_chunks,
                initial=min(self.online_chunks(), self.schedule.total_chunks),
                desc="online chunks",
                disable=not self.progress,
            ) as bar:
                while self.online_chunks() < self.schedule.total_chunks:
                    if learner_thread.error is not None:
                        raise RuntimeError("the learner thread failed") from learner_thread.error
                    before = self.online_chunks()
                    stats = self.run_episode("online", use_actor=True)
                    idle = self._check_window_opens(stats, idle)
                    bar.update(self.online_chunks() - before)
                    while self.wait_for_learner and learner_thread.is_alive() and self._owed() > 0:
                        time.sleep(0.002)
                    bar.set_postfix(
                        success=int(stats.success),
                        human=f"{stats.human_step_ratio:.2f}",
                        learner=self.learner.step_count,
                    )
        finally:
            learner_thread.stop_event.set()
            learner_thread.join()
        if learner_thread.error is not None:
            raise RuntimeError("the learner thread failed") from learner_thread.error
        self.updates_at_collection_end = self.learner.step_count
        # finish the updates owed for the last chunks, then a final checkpoint
        while self._owed() > 0:
            self.learner_step()
        self.snapshot.publish(self.learner.actor, self.learner.step_count)
        self.save_checkpoint()

    def utd_report(self) -> dict[str, float | int]:
        """The update-to-data ratio the run kept while it collected, beside the configured one. Without
        ``wait_for_learner`` a learner slower than the collector falls behind: the collector acts with older
        snapshots (``mean_snapshot_lag``, learner steps between the snapshot an episode ended with and the
        learner) and the updates still owed run after collection, where they no longer shape the data."""
        collected = self.online_chunks()
        total = self.learner.step_count - self.warmup_updates_done
        end = (
            self.learner.step_count
            if self.updates_at_collection_end is None
            else self.updates_at_collection_end
        )
        during = end - self.warmup_updates_done
        online = [s for s in self.stats if s.phase == "online"]
        lag = [s.learner_step - s.actor_version for s in online if s.actor_version >= 0]
        return {
            "utd_ratio_configured": self.learner.cfg.utd_ratio,
            "utd_ratio_during_collection": round(during / collected, 3) if collected else 0.0,
            "utd_ratio_overall": round(total / collected, 3) if collected else 0.0,
            "updates_after_collection": total - during,
            "mean_snapshot_lag": round(float(np.mean(lag)), 1) if lag else 0.0,
        }

    def evaluate(self, episodes: int, *, use_actor: bool, seed0: int = 10_000) -> dict:
        """Autonomous trials: no interventions, no updates, nothing stored."""
        self.snapshot.publish(self.learner.actor, self.learner.step_count)
        phase = "eval_refiner" if use_actor else "eval_reference"
        results = []
        for seed in range(seed0, seed0 + episodes):
            # The reference samples its flow-matching noise from torch's global generator: seeding it per trial
            # makes a trial's score depend on the policy and the scene only, not on what ran before it.
            torch.manual_seed(seed)
            results.append(
                self.run_episode(phase, use_actor=use_actor, allow_intervention=False, store=False, seed=seed)
            )
        successes = sum(r.success for r in results)
        return {"trials": episodes, "successes": successes, "success_rate": successes / max(episodes, 1)}

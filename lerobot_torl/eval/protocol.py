"""The paper's evaluation protocol (paper App. A.1, docs/sim.md) in the sim twin.

N autonomous trials per task (default 30) on fixed seeds drawn from the held-out scoring split that
training never sees (``configs/eval_protocol.yaml``); no interventions or updates while scoring; a
trial with any failure event fails, and the failure is recorded by name. For the full task it also
reports the mean duration of successful rollouts and the time-bounded throughput: full-task successes
inside a fixed window (60 min) of simulated time, counting each trial's duration plus a reset time.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from lerobot_torl.data import schema

TASKS = ("coffee_cup", "latch", "egg", "full_task")
TASK_TITLES = {"coffee_cup": "Cup", "latch": "Latch", "egg": "Egg", "full_task": "Full task"}

# The paper's real-robot results (successes out of 30, its main results table): a different setting, shown for reference.
PAPER_MAIN_TABLE = {
    "pi0.5": (18, 15, 20, 12, 199.65, 7),
    "TA-VLA": (19, 17, 20, 12, 204.45, 5),
    "ForceVLA": (21, 20, 22, 15, 195.34, 9),
    "TORL-VLA w/o RL": (25, 23, 25, 21, 191.91, 12),
    "RLT": (26, 25, 25, 23, 175.23, 16),
    "TORL-VLA": (30, 29, 30, 28, 165.45, 21),
}
PAPER_REFERENCE_ABLATIONS = {
    "w/o history token": (24, 22, 22),
    "w/o future wrench": (25, 21, 24),
    "w/o MoE": (18, 17, 19),
    "w/o bypass": (23, 20, 21),
    "full reference": (25, 23, 25),
}
PAPER_ONLINE_ABLATIONS = {
    "w/o wrench context": (27, 27, 26),
    "w/o IC critic": (27, 26, 28),
    "full TORL-VLA": (30, 29, 30),
}


@dataclass(frozen=True)
class ScoringSplit:
    """Seeds for scoring; the env draws object poses and physics perturbations from each seed."""

    first_seed: int = 1_000_000
    trials: int = 30
    reset_time_s: float = 30.0  # time a person needs to reset the scene between full-task trials
    throughput_window_s: float = 3600.0

    def seeds(self, task: str) -> list[int]:
        offset = TASKS.index(task) * 10_000
        return [self.first_seed + offset + i for i in range(self.trials)]


def load_split(path: str | Path | None = None, trials: int | None = None) -> ScoringSplit:
    """The scoring split declared in ``configs/eval_protocol.yaml`` (or ``path``)."""
    import yaml

    from lerobot_torl.configs import config_path

    text = Path(path or config_path("eval_protocol.yaml")).read_text()
    raw = yaml.safe_load(text) or {}
    scoring = raw.get("scoring", {})
    unknown = set(scoring) - set(ScoringSplit.__dataclass_fields__)
    if unknown:
        raise ValueError(f"{path or 'configs/eval_protocol.yaml'}: unknown scoring keys {sorted(unknown)}")
    split = ScoringSplit(**scoring)
    if trials is not None:
        split = ScoringSplit(**{**asdict(split), "trials": trials})
    return split


@dataclass
class TrialResult:
    task: str
    seed: int
    success: bool
    failure: str | None
    steps: int
    sim_time_s: float
    max_normal_force: float
    wall_time_s: float


@dataclass
class TaskResult:
    task: str
    trials: list[TrialResult] = field(default_factory=list)

    @property
    def successes(self) -> int:
        return sum(t.success for t in self.trials)

    def failure_counts(self) -> dict[str, int]:
        return dict(Counter(t.failure or "timeout" for t in self.trials if not t.success))

    def mean_success_time_s(self) -> float | None:
        times = [t.sim_time_s for t in self.trials if t.success]
        return float(np.mean(times)) if times else None

    def throughput(self, split: ScoringSplit) -> int:
        """Successes within ``throughput_window_s`` of back-to-back trials (duration + reset each)."""
        clock, count = 0.0, 0
        for trial in self.trials:
            clock += trial.sim_time_s
            if clock > split.throughput_window_s:
                break
            count += trial.success
            clock += split.reset_time_s
        return count


def run_trial(env, actor, task: str, seed: int, max_steps: int, on_step=None) -> TrialResult:
    """One trial; ``on_step(step, action, observation, info)``, when given, sees every step after it ran."""
    start = time.perf_counter()
    actor.reset()
    observation, info = env.reset(seed=seed)
    steps, success, failure, max_force = 0, bool(info.get("is_success")), info.get("failure"), 0.0
    while not (success or failure) and steps < max_steps:
        action = actor.act(observation, info)
        observation, _, terminated, truncated, info = env.step(action)
        steps += 1
        if on_step is not None:
            on_step(steps, action, observation, info)
        success, failure = bool(info.get("is_success")), info.get("failure")
        max_force = max(max_force, float(info.get("max_fingertip_force", 0.0)))  # the twin's info key (N)
        if terminated or truncated:
            break
    return TrialResult(
        task,
        seed,
        success and failure is None,
        failure,
        steps,
        steps / schema.FPS,
        max_force,
        time.perf_counter() - start,
    )


def run_protocol(
    make_actor: Callable[[str], Any],
    tasks: tuple[str, ...],
    split: ScoringSplit,
    env_kwargs: dict | None = None,
    progress: bool = True,
) -> dict[str, TaskResult]:
    """Score ``make_actor(task)`` on every task of ``tasks`` over the split's seeds."""
    import gymnasium as gym
    from tqdm import tqdm

    from lerobot_torl.envs import EPISODE_STEPS, gym_id

    results = {}
    for task in tasks:
        env = gym.make(gym_id(task), disable_env_checker=True, **(env_kwargs or {})).unwrapped
        actor = make_actor(task)
        result = TaskResult(task)
        for seed in tqdm(
            split.seeds(task),
            desc=f"protocol {getattr(actor, 'name', 'policy')} / {task}",
            disable=not progress,
            unit="trial",
        ):
            result.trials.append(run_trial(env, actor, task, seed, EPISODE_STEPS[task]))
        env.close()
        results[task] = result
    return results


def results_to_json(method: str, results: dict[str, TaskResult], split: ScoringSplit) -> dict:
    return {
        "method": method,
        "split": asdict(split),
        "tasks": {
            task: {
                "successes": r.successes,
                "trials": len(r.trials),
                "failures": r.failure_counts(),
                "mean_success_time_s": r.mean_success_time_s(),
                "throughput_per_window": r.throughput(split) if task == "full_task" else None,
                "per_trial": [asdict(t) for t in r.trials],
            }
            for task, r in results.items()
        },
    }


def write_json(payload: dict, path: str | Path) -> Path:
    from lerobot_torl.data.io import atomic_write_text

    return atomic_write_text(path, json.dumps(payload, indent=2))


def _cell(task_entry: dict | None) -> str:
    if not task_entry:
        return "—"
    return f"{task_entry['successes']}/{task_entry['trials']}"


def main_table(runs: list[dict]) -> str:
    """Markdown in the paper's layout: methods as rows; ours, then the paper's real-robot numbers."""
    lines = [
        "| method | Cup | Latch | Egg | Full task | mean full-task time (s) | full-task successes / 60 min |",
        "|---|---|---|---|---|---|---|",
    ]
    for run in runs:
        tasks = run["tasks"]
        full = tasks.get("full_task") or {}
        mean_time = full.get("mean_success_time_s")
        per_window = full.get("throughput_per_window")
        cells = [_cell(tasks.get(t)) for t in TASKS]
        cells.append(f"{mean_time:.2f}" if mean_time is not None else "—")
        cells.append(str(per_window) if per_window is not None else "—")
        lines.append(f"| {run['method']} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Paper, real robot (a different setting: 30 trials each, for reference only):",
        "",
        "| method | Cup | Latch | Egg | Full task | mean full-task time (s) | full-task successes / 60 min |",
        "|---|---|---|---|---|---|---|",
    ]
    for method, (cup, latch, egg, full_task, mean_time, per_hour) in PAPER_MAIN_TABLE.items():
        lines.append(
            f"| {method} | {cup}/30 | {latch}/30 | {egg}/30 | {full_task}/30 | {mean_time:.2f} | {per_hour} |"
        )
    return "\n".join(lines)


def ablation_table(runs: list[dict], paper: dict[str, tuple[int, int, int]], title: str) -> str:
    """One of the paper's ablation tables: every paper row, with ours beside it where a run of that name exists."""
    ours = {run["method"]: run["tasks"] for run in runs}
    lines = [
        f"**{title}** — ours (sim) | paper (real robot, out of 30)",
        "",
        "| variant | Cup | Latch | Egg |",
        "|---|---|---|---|",
    ]
    for method, reference in paper.items():
        tasks = ours.get(method, {})
        cells = [
            f"{_cell(tasks.get(t))} \\| {reference[i]}/30"
            for i, t in enumerate(("coffee_cup", "latch", "egg"))
        ]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def failure_table(runs: list[dict]) -> str:
    lines = ["| method | task | failures by name |", "|---|---|---|"]
    for run in runs:
        for task, entry in run["tasks"].items():
            failures = (
                ", ".join(f"{name} {count}" for name, count in sorted(entry["failures"].items())) or "none"
            )
            lines.append(f"| {run['method']} | {TASK_TITLES[task]} | {failures} |")
    return "\n".join(lines)

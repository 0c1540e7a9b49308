"""``torl-eval``: the paper's evaluation protocol, its tables, the latency benchmark, the open-loop check and
a per-step trace of one trial beside the scripted expert.

  torl-eval protocol --policy.path=CKPT [--env.task=latch] [--env.randomize=false] [--env.observation_height=48
      --env.observation_width=64] [--trials=30] [--method=NAME] [--output_dir=outputs/eval]
  torl-eval table --runs='[a.json,b.json]' [--output_path=TABLE.md]
  torl-eval plots --policy.path=CKPT --dataset.root=DIR [--estimator_path=DIR [--token_encoder_path=DIR]]
      [--output_dir=outputs/plots]
  torl-eval latency --base.path=NONE_CKPT --policy.path=TORL_POLICY [--policy.device=cuda] [--output_path=FILE.md]
  torl-eval open-loop --policy.path=CKPT --dataset.root=DIR [--frames=64] [--draws=4] [--wrench_effect=true]
      [--frame_set=all|contact|squeeze]
  torl-eval trace --policy.path=CKPT --env.task=egg [--seed=SEED] [--trials=1] [--env.observation_height=48
      --env.observation_width=64] [--output_dir=outputs/trace]

``protocol`` scores one method on the held-out scoring split of configs/eval_protocol.yaml (30 trials per
task by default, no interventions, no updates) and writes ``<output_dir>/<method>.json``; ``table`` renders
several runs in the paper's layout next to the paper's real-robot numbers. The first argument is the
command; the flags after it are that command's draccus config (``torl-eval <command> --help`` lists them).
"""

from __future__ import annotations

import json
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

from lerobot_torl.config_errors import (
    ConfigError,
    check_choice,
    check_dir,
    check_range,
    parse_subcommand_or_exit,
)
from lerobot_torl.data.io import atomic_write_text
from lerobot_torl.eval.open_loop import FRAME_SETS
from lerobot_torl.eval.protocol import (
    PAPER_ONLINE_ABLATIONS,
    PAPER_REFERENCE_ABLATIONS,
    TASKS,
    ablation_table,
    failure_table,
    load_split,
    main_table,
    results_to_json,
    run_protocol,
    write_json,
)

PROTOCOL_ENV_TYPE = "torl_latchbox"  # the protocol's scenes, seeds and judges are the sim twin's


@dataclass
class EvalPolicyConfig:
    path: str | None = None  # LeRobot checkpoint directory (.../checkpoints/N/pretrained_model)
    device: str = "cpu"


@dataclass
class EvalDatasetConfig:
    root: str | None = None  # LeRobot dataset in the project schema


@dataclass
class ProtocolEnvConfig:
    type: str = PROTOCOL_ENV_TYPE
    # One subtask (coffee_cup, latch, egg, full_task); None scores all four.
    task: str | None = None
    # false: the nominal scene on every seed (the learnability ladder's R0, docs/reference.md); true: the
    # protocol's randomised scenes.
    randomize: bool = True
    # Camera size the policy was trained on; None keeps the twin's default (96 x 128).
    observation_height: int | None = None
    observation_width: int | None = None

    def env_kwargs(self) -> dict:
        """Keyword arguments of the twin's env for these flags."""
        image_size = self.image_size()
        return {"randomize": self.randomize, **({"image_size": image_size} if image_size else {})}

    def image_size(self) -> tuple[int, int] | None:
        if (self.observation_height is None) != (self.observation_width is None):
            raise ConfigError("--env.observation_height and --env.observation_width go together")
        if self.observation_height is None:
            return None
        check_range("--env.observation_height", self.observation_height, 1)
        check_range("--env.observation_width", self.observation_width, 1)
        return (self.observation_height, self.observation_width)


@dataclass
class ProtocolConfig:
    policy: EvalPolicyConfig = field(default_factory=EvalPolicyConfig)
    env: ProtocolEnvConfig = field(default_factory=ProtocolEnvConfig)
    trials: int | None = None  # trials per task (default: configs/eval_protocol.yaml, 30)
    split_path: str | None = None  # scoring split YAML (default: the shipped configs/eval_protocol.yaml)
    method: str | None = None  # row name in the tables (default: the run folder name)
    output_dir: str = "outputs/eval"  # folder for <method>.json

    def check(self) -> None:
        if not self.policy.path:
            raise ConfigError("torl-eval protocol needs --policy.path (a checkpoint directory)")
        check_dir("--policy.path", self.policy.path)
        if self.env.type != PROTOCOL_ENV_TYPE:
            raise ConfigError(
                f"--env.type={self.env.type}: the protocol runs on the sim twin ({PROTOCOL_ENV_TYPE})"
            )
        if self.env.task is not None:
            check_choice("--env.task", self.env.task, TASKS)
        check_range("--trials", self.trials, 1, allow_none=True)
        self.env.image_size()


@dataclass
class TableConfig:
    runs: list[str] = field(default_factory=list)  # protocol JSONs written by torl-eval protocol
    output_path: str | None = None  # also write the tables (Markdown) here

    def check(self) -> None:
        if not self.runs:
            raise ConfigError(
                "torl-eval table needs --runs='[a.json,b.json]' (files from torl-eval protocol)"
            )
        missing = [run for run in self.runs if not Path(run).is_file()]
        if missing:
            raise ConfigError(f"--runs: no such file {missing}")


@dataclass
class PlotsConfig:
    policy: EvalPolicyConfig = field(
        default_factory=EvalPolicyConfig
    )  # a reference that predicts future wrench
    dataset: EvalDatasetConfig = field(default_factory=EvalDatasetConfig)
    estimator_path: str | None = None  # stage estimator directory (adds stage_trace.png)
    token_encoder_path: str | None = (
        None  # the reference's token encoder (an estimator with the z_vla stream)
    )
    episode_index: int = 0  # episode of the stage trace
    queries: int = 4  # contact query times in the Fig. 13 panel
    output_dir: str = "outputs/plots"

    def check(self) -> None:
        if not (self.policy.path and self.dataset.root):
            raise ConfigError("torl-eval plots needs --policy.path and --dataset.root")
        check_dir("--policy.path", self.policy.path)
        check_dir("--dataset.root", self.dataset.root)
        check_dir("--estimator_path", self.estimator_path)
        check_dir("--token_encoder_path", self.token_encoder_path)
        check_range("--episode_index", self.episode_index, 0)
        check_range("--queries", self.queries, 1)


@dataclass
class LatencyBaseConfig:
    path: str | None = None  # fusion=none torl_reference checkpoint (the pi0.5-style base)


@dataclass
class LatencyEnvConfig:
    task: str = "latch"  # sim task the observation comes from
    observation_height: int = 48
    observation_width: int = 64


@dataclass
class LatencyConfig:
    base: LatencyBaseConfig = field(default_factory=LatencyBaseConfig)
    policy: EvalPolicyConfig = field(default_factory=EvalPolicyConfig)  # deployable torl policy (torl-deploy)
    env: LatencyEnvConfig = field(default_factory=LatencyEnvConfig)
    stage: str = "latch_lock"  # refined stage whose actor is timed
    warmup: int = 5  # warm-up calls per row (paper: 5)
    calls: int = 30  # timed calls per row (paper: 30)
    output_path: str | None = None  # also write the table (Markdown) here

    def check(self) -> None:
        if not (self.base.path and self.policy.path):
            raise ConfigError("torl-eval latency needs --base.path and --policy.path")
        check_dir("--base.path", self.base.path)
        check_dir("--policy.path", self.policy.path)
        check_choice("--env.task", self.env.task, TASKS)
        check_range("--warmup", self.warmup, 0)
        check_range("--calls", self.calls, 1)


@dataclass
class OpenLoopConfig:
    policy: EvalPolicyConfig = field(default_factory=EvalPolicyConfig)  # torl_reference checkpoint
    dataset: EvalDatasetConfig = field(default_factory=EvalDatasetConfig)  # the dataset it was trained on
    frames: int = 64  # random training frames
    draws: int = 4  # flow-matching noise draws per frame
    seed: int = 0
    # Which training frames: "all", "contact" (a pad above the policy's contact threshold) or "squeeze" (a pad
    # touches and the demonstrated gripper command is still closing).
    frame_set: str = "all"
    # Also measure how far the wrench moves the chunk (own wrench vs free air, same noise), on frames in contact
    # (or at a squeeze with --frame_set=squeeze).
    wrench_effect: bool = False

    def check(self) -> None:
        if not (self.policy.path and self.dataset.root):
            raise ConfigError("torl-eval open-loop needs --policy.path and --dataset.root")
        check_dir("--policy.path", self.policy.path)
        check_dir("--dataset.root", self.dataset.root)
        check_range("--frames", self.frames, 1)
        check_range("--draws", self.draws, 1)
        check_choice("--frame_set", self.frame_set, list(FRAME_SETS))


@dataclass
class TraceConfig:
    policy: EvalPolicyConfig = field(default_factory=EvalPolicyConfig)
    env: ProtocolEnvConfig = field(default_factory=ProtocolEnvConfig)  # --env.task is required here
    # Scene seed; None: the task's first held-out protocol seed (its first scored trial).
    seed: int | None = None
    # Trace this many consecutive protocol seeds from --seed (or from the first), with a summary table.
    trials: int = 1
    # The tool counts as off the expert's path once it is this far (m) from every point of it.
    divergence_m: float = 0.01
    output_dir: str = "outputs/trace"  # trace_<task>_<seed>.csv and .png (+ trace_<task>_summary.md)

    def check(self) -> None:
        if not self.policy.path:
            raise ConfigError("torl-eval trace needs --policy.path (a checkpoint directory)")
        check_dir("--policy.path", self.policy.path)
        if self.env.task is None:
            raise ConfigError(f"torl-eval trace needs --env.task (one of {list(TASKS)})")
        check_choice("--env.task", self.env.task, TASKS)
        check_range("--seed", self.seed, 0, allow_none=True)
        check_range("--trials", self.trials, 1)
        check_range("--divergence_m", self.divergence_m, 0.0)
        self.env.image_size()


def protocol_actor_factory(policy_path: str, device: str, method: str):
    """task id -> actor; the policy is prompted with the env's task description, as lerobot-eval does
    (prompting it with the task id gave a latch reference 5/30 where lerobot-eval scored 26/30)."""
    from lerobot_torl.envs.tasks import TASK_DESCRIPTIONS
    from lerobot_torl.eval.actors import LeRobotPolicyActor

    return lambda task: LeRobotPolicyActor(policy_path, TASK_DESCRIPTIONS[task], device=device, name=method)


def run_protocol_command(cfg: ProtocolConfig) -> int:
    split = load_split(cfg.split_path, trials=cfg.trials)
    tasks = (cfg.env.task,) if cfg.env.task else TASKS
    method = cfg.method or Path(cfg.policy.path).resolve().parent.parent.name
    results = run_protocol(
        protocol_actor_factory(cfg.policy.path, cfg.policy.device, method),
        tasks,
        split,
        env_kwargs=cfg.env.env_kwargs(),
    )
    payload = results_to_json(method, results, split)
    payload["randomize"] = cfg.env.randomize
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", method).strip("_")
    out = write_json(payload, Path(cfg.output_dir) / f"{name}.json")
    print(main_table([payload]))
    print()
    print(failure_table([payload]))
    print(f"\nwrote {out}")
    return 0


def run_table_command(cfg: TableConfig) -> int:
    runs = [json.loads(Path(p).read_text()) for p in cfg.runs]
    tables = [
        main_table(runs),
        failure_table(runs),
        ablation_table(
            runs, PAPER_REFERENCE_ABLATIONS, "Reference ablations (name a run after a row to fill it)"
        ),
        ablation_table(runs, PAPER_ONLINE_ABLATIONS, "Online ablations"),
    ]
    text = "\n\n".join(tables) + "\n"
    if cfg.output_path:
        atomic_write_text(cfg.output_path, text)
    print(text)
    return 0


def run_latency_command(cfg: LatencyConfig) -> int:
    from lerobot_torl.eval.latency import latency_table, measure

    rows, sizes = measure(
        cfg.base.path,
        cfg.policy.path,
        stage=cfg.stage,
        task=cfg.env.task,
        image_size=(cfg.env.observation_height, cfg.env.observation_width),
        device=cfg.policy.device,
        warmup=cfg.warmup,
        calls=cfg.calls,
    )
    text = latency_table(rows, sizes, cfg.policy.device, cfg.warmup, cfg.calls)
    if cfg.output_path:
        atomic_write_text(cfg.output_path, text + "\n")
    print(text)
    return 0


def run_plots_command(cfg: PlotsConfig) -> int:
    from lerobot_torl.eval.plots import future_wrench_figures, stage_trace_figure

    paths = future_wrench_figures(
        cfg.policy.path, cfg.dataset.root, cfg.output_dir, queries=cfg.queries, device=cfg.policy.device
    )
    if cfg.estimator_path:
        paths.append(
            stage_trace_figure(
                cfg.estimator_path,
                cfg.dataset.root,
                cfg.episode_index,
                cfg.output_dir,
                reference_path=cfg.policy.path,
                token_encoder_path=cfg.token_encoder_path,
            )
        )
    for path in paths:
        print(f"wrote {path}")
    return 0


def run_open_loop_command(cfg: OpenLoopConfig) -> int:
    from lerobot_torl.eval.open_loop import open_loop_report

    report = open_loop_report(
        cfg.policy.path,
        cfg.dataset.root,
        frames=cfg.frames,
        draws=cfg.draws,
        seed=cfg.seed,
        device=cfg.policy.device,
        frame_set=cfg.frame_set,
    )
    print(report.table())
    if cfg.wrench_effect:
        from lerobot_torl.eval.open_loop import wrench_effect_report

        effect = wrench_effect_report(
            cfg.policy.path,
            cfg.dataset.root,
            frames=cfg.frames,
            seed=cfg.seed,
            device=cfg.policy.device,
            frame_set=cfg.frame_set,
        )
        print()
        print(effect.table())
    return 0


def run_trace_command(cfg: TraceConfig) -> int:
    from lerobot_torl.eval.trace import run_trace, summary_table

    first = cfg.seed if cfg.seed is not None else load_split().seeds(cfg.env.task)[0]
    seeds = list(range(first, first + cfg.trials))
    reports, paths = run_trace(
        cfg.policy.path,
        cfg.env.task,
        seeds,
        cfg.output_dir,
        cfg.env.env_kwargs(),
        device=cfg.policy.device,
        divergence_m=cfg.divergence_m,
    )
    if len(reports) == 1:
        print(f"{cfg.env.task}, seed {first}")
        print(reports[first].table())
    else:
        print(summary_table(reports))
    print(f"wrote {len(paths)} files to {cfg.output_dir}")
    return 0


COMMANDS = {
    "protocol": (ProtocolConfig, run_protocol_command),
    "table": (TableConfig, run_table_command),
    "plots": (PlotsConfig, run_plots_command),
    "latency": (LatencyConfig, run_latency_command),
    "open-loop": (OpenLoopConfig, run_open_loop_command),
    "trace": (TraceConfig, run_trace_command),
}


def main(argv: list[str] | None = None) -> int:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")  # the sim renders headless unless told otherwise
    command, cfg = parse_subcommand_or_exit(
        COMMANDS,
        args=argv,
        prog="torl-eval",
        description=__doc__,
    )
    try:
        cfg.check()
    except ConfigError as exc:
        print(f"torl-eval {command}: error: {exc}", file=sys.stderr)
        return 2
    return COMMANDS[command][1](cfg)


if __name__ == "__main__":
    sys.exit(main())

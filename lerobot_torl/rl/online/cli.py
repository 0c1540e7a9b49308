"""``torl-online``: Stage II online refinement of one stage's refiner.

    torl-online --env.type=toy_latch --output_dir=outputs/online_toy
    torl-online --env.type=torl_latchbox --env.task=latch --env.estimator_path=outputs/stage_estimator \
        --stage=latch_lock --variant=torl --output_dir=outputs/latch_torl
    torl-online <the first run's flags> --resume=true   # after a crash
    torl-online --env.type=torl_latchbox --env.task=latch --env.routing=ground_truth ...   # diagnosis: route by the twin's stage label
    torl-online --env.type=real_robot --env.robot.type=piper_pika --env.robot.cameras='{...}' \
        --env.teleop.type=piper_pika_teleop --env.reference_path=<torl_reference checkpoint> \
        --env.token_encoder_path=<dir> --env.task="lock the latch" --stage=latch_lock --output_dir=outputs/latch_robot
    torl-online --config_path=configs/stage2.yaml --env.type=toy_latch ...   # settings from a YAML file

``--env.type`` picks the world: ``toy_latch`` (numpy toy task), ``torl_latchbox`` (the MuJoCo sim twin; its
``--env.task``/``--env.observation_height``/... are lerobot-eval's ``--env.type=torl_latchbox`` fields, same names
and defaults) or ``real_robot`` (the rig: LeRobot's robot and teleoperator choice types as ``--env.robot.*`` and
``--env.teleop.*``, as lerobot-record takes them as ``--robot.*``/``--teleop.*``; ``lerobot_torl.rl.online.robot``).

Network sizes come from ``configs/refiners/<stage>.yaml``. Without ``--config_path`` the learner and schedule
settings are the dataclass defaults, the paper's Table 5; ``configs/stage2.yaml`` is the same numbers in this
config's own layout (``learner:``, ``schedule:``, any other flag as a key), read by draccus with
``--config_path=<file>``; flags given beside it win (``--schedule.total_chunks=2000``).
"""

from __future__ import annotations

import abc
import dataclasses
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

# The learner thread shares the CPU with the collector: with OpenMP's default spin-wait a multi-threaded
# learner fell below 1 update/s whenever another thread held a core (docs/online.md, Speed). libgomp reads
# this once, when torch loads, so it is set before anything below imports torch; an explicit value wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import draccus  # noqa: E402
from lerobot.robots import RobotConfig  # noqa: E402
from lerobot.teleoperators import TeleoperatorConfig  # noqa: E402

from lerobot_torl.config_errors import (
    ConfigError,
    check_choice,
    check_dir,
    check_dir_or_repo,
    check_multiple,
    check_range,
    parse_or_exit,
)  # noqa: E402
from lerobot_torl.data.io import atomic_write_text  # noqa: E402
from lerobot_torl.data.schema import DEFAULT_STAGE_LABELS, FPS  # noqa: E402
from lerobot_torl.envs.ids import TASK_STAGES  # noqa: E402
from lerobot_torl.envs.twin_config import LatchBoxTwinFields  # noqa: E402
from lerobot_torl.rl.config import (
    REFINED_STAGES,
    VARIANTS,
    ContextDims,
    LearnerConfig,
    ScheduleConfig,
    load_refiner_config,
)  # noqa: E402


@dataclass
class OnlineEnvConfig(draccus.ChoiceRegistry, abc.ABC):
    """Which world (toy task, sim twin, real rig) and reference side the online loop drives (``--env.type``)."""

    @abc.abstractmethod
    def build(self, stage: str, seed: int = 0, *, device: str = "cpu", connect: bool = True):
        """Returns (ChunkEnv, ReferenceSide, ContextDims). ``seed``: torl-online's ``--seed``; ``device``: its
        ``--device``; ``connect=False``: the learner process of the two-process mode (it opens no robot)."""


@OnlineEnvConfig.register_subclass("toy_latch")
@dataclass
class ToyLatchEnvConfig(OnlineEnvConfig):
    """The built-in numpy press-the-latch task with a scripted supervisor (seconds per run)."""

    z_vla_dim: int = 16

    def __post_init__(self) -> None:
        check_range("--env.z_vla_dim", self.z_vla_dim, low=1)

    def build(self, stage: str, seed: int = 0, *, device: str = "cpu", connect: bool = True):
        from lerobot_torl.rl.online.toy import ToyLatchEnv, ToyReference

        if stage != "latch_lock":
            raise ValueError(f"--env.type=toy_latch only has the latch_lock stage, got --stage={stage}")
        dims = ContextDims(z_vla=self.z_vla_dim)
        env = ToyLatchEnv(dims, seed=seed)
        return env, ToyReference(env, seed=seed), dims


@OnlineEnvConfig.register_subclass("torl_latchbox")
@dataclass
class LatchboxEnvConfig(LatchBoxTwinFields, OnlineEnvConfig):
    """The MuJoCo sim twin (lerobot_torl.envs) with its scripted supervisor as the human.

    task, episode_length, observation_height/width, sensor_realism, randomize: lerobot-eval's
    ``--env.type=torl_latchbox`` fields, same names and defaults (``envs.twin_config.LatchBoxTwinFields``)."""

    reference_path: str | None = (
        None  # trained torl_reference checkpoint; None = the scripted stand-in reference
    )
    token_encoder_path: str | None = None  # frozen z_vla token encoder trained for that reference
    z_vla_dim: int | None = None  # None: the token encoder's width (with reference_path), else 64
    # Which chunks are the refiner's, in collection and in the scored trials: estimator = the stage estimator
    # at estimator_path + the route gate on every reference query, as the deployed torl policy routes;
    # ground_truth = the twin's stage label (diagnosis: it sees the true phase boundary, no deployed policy
    # does). None: estimator when estimator_path is given; with neither, build() names both flags.
    routing: str | None = None
    estimator_path: str | None = None  # a torl-stage output directory
    device: str = "cpu"  # where the trained reference runs (with reference_path)

    def __post_init__(self) -> None:
        self.check_twin_fields()
        check_dir_or_repo("--env.reference_path", self.reference_path)
        check_dir("--env.token_encoder_path", self.token_encoder_path)
        check_dir("--env.estimator_path", self.estimator_path)
        if self.routing is not None:
            from lerobot_torl.rl.stage.routing import ROUTINGS

            check_choice("--env.routing", self.routing, ROUTINGS)
            if (self.routing == "estimator") != (self.estimator_path is not None):
                raise ConfigError(
                    "--env.routing=estimator needs --env.estimator_path=<torl-stage output>, and "
                    "--env.routing=ground_truth takes no --env.estimator_path"
                )
        check_range("--env.z_vla_dim", self.z_vla_dim, low=1, allow_none=True)

    def resolved_routing(self) -> str | None:
        """``routing``, else estimator when ``estimator_path`` is given; None when neither says (an error)."""
        return self.routing or ("estimator" if self.estimator_path else None)

    def stage_mismatch(self, stage: str) -> str | None:
        """Why ``--env.task`` cannot refine ``stage`` (its episodes never pass through it); None when it can."""
        if stage in TASK_STAGES[self.task]:
            return None
        tasks = [t for t, stages in TASK_STAGES.items() if stage in stages]
        return (
            f"--env.task={self.task} has no {stage} stage (its stages: {list(TASK_STAGES[self.task])}); "
            f"--stage={stage} runs on --env.task={' or '.join(tasks)} (--env.task defaults to coffee_cup, "
            "as in lerobot-eval)"
        )

    def build(self, stage: str, seed: int = 0, *, device: str = "cpu", connect: bool = True):
        from lerobot_torl.rl.online.sim import build_latchbox

        return build_latchbox(self, stage, seed)


@OnlineEnvConfig.register_subclass("real_robot")
@dataclass
class RealRobotEnvConfig(OnlineEnvConfig):
    """The real rig: a LeRobot robot + a HIL teleoperator (the human), as lerobot-record takes them."""

    robot: RobotConfig | None = None  # --env.robot.type=piper_pika --env.robot.*
    teleop: TeleoperatorConfig | None = None  # --env.teleop.type=piper_pika_teleop --env.teleop.*
    reference_path: str | None = None  # trained torl_reference checkpoint (pretrained_model dir)
    token_encoder_path: str | None = None  # its frozen z_vla token encoder
    task: str | None = None  # the language instruction the reference was trained with
    # Which chunks are the stage's window. episode = the operator starts each episode at the start of the
    # window (all chunks refined); keys = the stage's number key opens it; estimator = --env.estimator_path's
    # estimator + route gate. None: estimator with --env.estimator_path, else episode.
    stage_window: str | None = None
    estimator_path: str | None = None  # a torl-stage output directory
    stage_labels: list[str] = field(
        default_factory=lambda: list(DEFAULT_STAGE_LABELS)
    )  # number key i -> label i
    fps: int = FPS  # control rate
    episode_time_s: float = 30.0  # episode time limit (truncated, bootstrapped)
    operator_reset: bool = True  # each episode starts after the operator took control and handed it back
    tare_s: float = 0.0  # tare the pads for this long after connecting (nothing may touch them)

    def __post_init__(self) -> None:
        if self.robot is None or self.teleop is None:
            raise ConfigError(
                "--env.type=real_robot needs both --env.robot.type=... and --env.teleop.type=... "
                "(e.g. piper_pika and piper_pika_teleop; the teleoperator is the human)"
            )
        if self.stage_window not in (None, "episode", "keys", "estimator"):
            raise ConfigError(
                f"--env.stage_window={self.stage_window!r}; expected episode, keys or estimator"
            )
        check_dir_or_repo("--env.reference_path", self.reference_path)
        check_dir("--env.token_encoder_path", self.token_encoder_path)
        check_dir("--env.estimator_path", self.estimator_path)
        check_range("--env.fps", self.fps, low=1)
        check_range("--env.episode_time_s", self.episode_time_s, low=0.0, low_open=True)
        check_range("--env.tare_s", self.tare_s, low=0.0)

    def build(self, stage: str, seed: int = 0, *, device: str = "cpu", connect: bool = True):
        """The reference runs on ``device`` (torl-online's ``--device``); ``seed`` is unused (the world draws it)."""
        from lerobot_torl.rl.online.robot import build_robot

        return build_robot(self, stage, device=device, connect=connect)


@dataclass
class TorlOnlineConfig:
    # toy_latch | torl_latchbox (sim twin) | real_robot (the rig: --env.robot.*, --env.teleop.*)
    env: OnlineEnvConfig | None = None
    stage: str = "latch_lock"
    variant: str = "torl"  # torl | rlt | no_wrench_context | no_ic_critic
    refiner_config: str | None = None  # default configs/refiners/<stage>.yaml
    learner: LearnerConfig = field(default_factory=LearnerConfig)  # paper Table 5 (configs/stage2.yaml)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)  # paper Table 5 (configs/stage2.yaml)
    output_dir: str = "outputs/torl_online"
    resume: bool = False
    seed: int = 0  # the one seed: learner, exploration, and the env's scenes and supervisor
    device: str = "cpu"  # the learner's; on a robot also the reference's
    # Autonomous trials (no interventions) for reference and refiner at the end; None: 30 on a sim/toy env, 0 on
    # a robot (there the takeover key is ignored during scoring: score with the protocol, supervised, instead).
    eval_episodes: int | None = None
    torch_threads: int = 0  # 0 = torch default
    # Sim only: the collector waits at episode ends for the learner to catch up (UTD stays exact; simulated
    # time does not run meanwhile). Never on a robot: there the learner must not stall control.
    wait_for_learner: bool = False
    # Only score: load the last checkpoint in output_dir and run eval_episodes autonomous trials of the
    # reference and of the refiner (no collection, no updates).
    eval_only: bool = False
    # single: collector + learner thread in one process. learner / actor: the two-process mode over
    # LeRobot's gRPC transport (start the learner first; each side has its own output_dir).
    mode: str = "single"
    learner_host: str = "127.0.0.1"  # actor mode: where the learner listens
    learner_port: int = 50051
    # Steps of one reference chunk the base route (every chunk outside the refiner's window) executes before it
    # adopts a new one; a multiple of K. None = K, the paper's receding horizon. 50 for cup_torl (docs/online.md).
    # torl-deploy --base_chunk_steps must match.
    base_chunk_steps: int | None = None

    def __post_init__(self) -> None:
        if self.mode not in ("single", "learner", "actor"):
            raise ConfigError(f"--mode={self.mode!r}; expected single, learner or actor")
        if self.variant not in VARIANTS:
            raise ConfigError(f"--variant={self.variant!r} is not one of {list(VARIANTS)}")
        if self.env is None:
            raise ConfigError(
                "nothing to run on: give --env.type=toy_latch|torl_latchbox (sim), or --env.type=real_robot "
                "with --env.robot.type=piper_pika --env.teleop.type=piper_pika_teleop (real robot)"
            )
        on_robot = isinstance(self.env, RealRobotEnvConfig)
        if on_robot and self.wait_for_learner:
            raise ConfigError(
                "--wait_for_learner=true is for the sim only: on a robot the collector must never stall the control loop"
            )
        if isinstance(self.env, LatchboxEnvConfig) and self.env.resolved_routing() is None:
            # Checked here, not in LatchboxEnvConfig, so the config stays constructible in code; build() checks again.
            from lerobot_torl.rl.stage.routing import ROUTING_REQUIRED

            raise ConfigError(ROUTING_REQUIRED)
        check_choice("--stage", self.stage, REFINED_STAGES)
        if isinstance(self.env, LatchboxEnvConfig) and self.env.stage_mismatch(self.stage):
            raise ConfigError(self.env.stage_mismatch(self.stage))  # build() checks again
        if self.refiner_config is not None and not Path(self.refiner_config).expanduser().is_file():
            raise ConfigError(f"--refiner_config={self.refiner_config!r}: no such file")
        check_range("--seed", self.seed, low=0)
        check_range("--eval_episodes", self.eval_episodes, low=0, allow_none=True)
        check_range("--torch_threads", self.torch_threads, low=0)
        check_range("--learner_port", self.learner_port, 1, 65535)
        check_multiple("--base_chunk_steps", self.base_chunk_steps, ContextDims().chunk, "K")
        if self.eval_episodes is None:
            self.eval_episodes = 0 if on_robot else 30

    def build(self):
        """(ChunkEnv, ReferenceSide, ContextDims). The learner process of the two-process mode opens no robot."""
        return self.env.build(self.stage, self.seed, device=self.device, connect=self.mode != "learner")


def run(cfg: TorlOnlineConfig) -> dict:
    import torch

    from lerobot_torl.rl.online.episode_log import plot_learning_curve
    from lerobot_torl.rl.online.runner import OnlineRunner

    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    out = Path(cfg.output_dir)
    if cfg.eval_only and not (out / "checkpoints").is_dir():
        raise FileNotFoundError(
            f"--eval_only=true needs a finished run in --output_dir={out} (no checkpoints/ there)"
        )
    refiner = load_refiner_config(cfg.stage, cfg.refiner_config, variant=cfg.variant)
    env, reference, dims = cfg.build()
    try:
        refiner = dataclasses.replace(refiner, dims=dims)
        runner = OnlineRunner(
            env,
            reference,
            refiner,
            cfg.learner,
            cfg.schedule,
            cfg.output_dir,
            seed=cfg.seed,
            device=cfg.device,
            resume=cfg.resume or cfg.eval_only,
            wait_for_learner=cfg.wait_for_learner,
            base_chunk_steps=cfg.base_chunk_steps,
        )
        if cfg.mode != "single":
            from lerobot_torl.rl.online.remote import run_actor, serve_learner

            if cfg.mode == "learner":
                serve_learner(runner, cfg.learner_port)
            else:
                run_actor(runner, f"{cfg.learner_host}:{cfg.learner_port}")
            summary = {
                "mode": cfg.mode,
                "variant": cfg.variant,
                "learner_steps": runner.learner.step_count,
                "online_chunks": runner.online_chunks(),
                "warmup_chunks": runner.warmup_chunks(),
            }
            print(json.dumps(summary))
            return summary
        if not cfg.eval_only:
            runner.train()
        summary = {
            "variant": cfg.variant,
            "stage": cfg.stage,
            "base_chunk_steps": runner.base_plan.steps,
            "learner_steps": runner.learner.step_count,
            "online_chunks": runner.online_chunks(),
            "warmup_chunks": runner.warmup_chunks(),
        }
        if not cfg.eval_only:
            summary["utd"] = runner.utd_report()
        if cfg.eval_episodes:
            summary["reference_eval"] = runner.evaluate(cfg.eval_episodes, use_actor=False)
            summary["refiner_eval"] = runner.evaluate(cfg.eval_episodes, use_actor=True)
        plot_learning_curve(runner.stats, out / "learning_curve.png", title=f"{cfg.stage} / {cfg.variant}")
        name = "eval.json" if cfg.eval_only else "summary.json"
        atomic_write_text(out / name, json.dumps(summary, indent=1))
    finally:
        env.close()
    print(json.dumps(summary))
    return summary


def main(argv: list[str] | None = None) -> dict:
    logging.basicConfig(level=logging.INFO)
    from lerobot_torl.registry import register_all

    register_all()  # --env.robot.type=piper_pika, --env.teleop.type=piper_pika_teleop
    # A bad flag (or a bad key in --config_path's YAML) is one "error:" line and exit 2, before anything is
    # written (config_errors.ConfigError).
    cfg = parse_or_exit(TorlOnlineConfig, args=argv, prog="torl-online")
    return run(cfg)


def cli() -> None:
    main()


if __name__ == "__main__":
    cli()

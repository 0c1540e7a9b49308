"""``torl-online``: Stage II online refinement of one stage's refiner.

    torl-online --env.type=toy_latch --output_dir=outputs/online_toy
    torl-online --env.type=torl_latchbox --stage=latch_lock --variant=torl --output_dir=outputs/latch_torl
    torl-online --env.type=torl_latchbox --output_dir=outputs/latch_torl --resume=true

Network sizes come from ``configs/refiners/<stage>.yaml``; learner and schedule defaults are the paper's
Table 5 (``configs/stage2.yaml``) and can be overridden (``--schedule.total_chunks=2000``).
"""

from __future__ import annotations

import abc
import dataclasses
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import draccus

from lerobot_torl.rl.config import VARIANTS, ContextDims, LearnerConfig, ScheduleConfig, load_refiner_config


@dataclass
class OnlineEnvConfig(draccus.ChoiceRegistry, abc.ABC):
    """Which env/robot side and reference side the online loop drives."""

    seed: int = 0

    @abc.abstractmethod
    def build(self, stage: str):
        """Returns (ChunkEnv, ReferenceSide, ContextDims)."""


@OnlineEnvConfig.register_subclass("toy_latch")
@dataclass
class ToyLatchEnvConfig(OnlineEnvConfig):
    """The built-in numpy press-the-latch task with a scripted supervisor (seconds per run)."""

    z_vla_dim: int = 16

    def build(self, stage: str):
        from lerobot_torl.rl.toy_env import ToyLatchEnv, ToyReference

        if stage != "latch_lock":
            raise ValueError(f"--env.type=toy_latch only has the latch_lock stage, got --stage={stage}")
        dims = ContextDims(z_vla=self.z_vla_dim)
        env = ToyLatchEnv(dims, seed=self.seed)
        return env, ToyReference(env, seed=self.seed), dims


@OnlineEnvConfig.register_subclass("torl_latchbox")
@dataclass
class LatchboxEnvConfig(OnlineEnvConfig):
    """The MuJoCo sim twin (lerobot_torl.envs) with its scripted supervisor as the human."""

    reference_path: str | None = None  # trained torl_reference checkpoint; None = the scripted stand-in reference
    token_encoder_path: str | None = None  # frozen z_vla token encoder trained for that reference
    z_vla_dim: int | None = None  # None: the token encoder's width (with reference_path), else 64
    task: str = "latch"
    image_height: int = 96  # camera images rendered for the reference (with reference_path)
    image_width: int = 128

    def build(self, stage: str):
        from lerobot_torl.rl.sim_adapter import build_latchbox

        return build_latchbox(self, stage)


@dataclass
class TorlOnlineConfig:
    env: OnlineEnvConfig = field(default_factory=ToyLatchEnvConfig)
    stage: str = "latch_lock"
    variant: str = "torl"  # torl | rlt | no_wrench_context | no_ic_critic
    refiner_config: str | None = None  # default configs/refiners/<stage>.yaml
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    output_dir: str = "outputs/torl_online"
    resume: bool = False
    seed: int = 0
    device: str = "cpu"
    eval_episodes: int = 30  # autonomous trials (no interventions) for reference and refiner at the end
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

    def __post_init__(self) -> None:
        if self.mode not in ("single", "learner", "actor"):
            raise ValueError(f"--mode={self.mode!r}; expected single, learner or actor")
        if self.variant not in VARIANTS:
            raise ValueError(f"--variant={self.variant!r} is not one of {list(VARIANTS)}")


def run(cfg: TorlOnlineConfig) -> dict:
    import torch

    from lerobot_torl.rl.online import OnlineRunner, plot_learning_curve

    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    env, reference, dims = cfg.env.build(cfg.stage)
    refiner = load_refiner_config(cfg.stage, cfg.refiner_config, variant=cfg.variant)
    refiner = dataclasses.replace(refiner, dims=dims)
    out = Path(cfg.output_dir)
    if cfg.eval_only and not (out / "checkpoints").is_dir():
        raise FileNotFoundError(f"--eval_only=true needs a finished run in --output_dir={out} (no checkpoints/ there)")
    runner = OnlineRunner(env, reference, refiner, cfg.learner, cfg.schedule, cfg.output_dir, seed=cfg.seed, device=cfg.device, resume=cfg.resume or cfg.eval_only, wait_for_learner=cfg.wait_for_learner)
    try:
        if cfg.mode != "single":
            from lerobot_torl.rl.remote import run_actor, serve_learner

            if cfg.mode == "learner":
                serve_learner(runner, cfg.learner_port)
            else:
                run_actor(runner, f"{cfg.learner_host}:{cfg.learner_port}")
            summary = {"mode": cfg.mode, "variant": cfg.variant, "learner_steps": runner.learner.step_count, "online_chunks": runner.online_chunks(), "warmup_chunks": runner.warmup_chunks()}
            print(json.dumps(summary))
            return summary
        if not cfg.eval_only:
            runner.train()
        summary = {"variant": cfg.variant, "stage": cfg.stage, "learner_steps": runner.learner.step_count, "online_chunks": runner.online_chunks(), "warmup_chunks": runner.warmup_chunks()}
        if cfg.eval_episodes:
            summary["reference_eval"] = runner.evaluate(cfg.eval_episodes, use_actor=False)
            summary["refiner_eval"] = runner.evaluate(cfg.eval_episodes, use_actor=True)
        plot_learning_curve(runner.stats, out / "learning_curve.png", title=f"{cfg.stage} / {cfg.variant}")
        name = "eval.json" if cfg.eval_only else "summary.json"
        tmp = out / f".{name}.tmp"
        tmp.write_text(json.dumps(summary, indent=1))
        tmp.replace(out / name)
    finally:
        env.close()
    print(json.dumps(summary))
    return summary


def main(argv: list[str] | None = None) -> dict:
    logging.basicConfig(level=logging.INFO)
    cfg = draccus.parse(config_class=TorlOnlineConfig, args=argv)
    return run(cfg)


def cli() -> None:
    main()


if __name__ == "__main__":
    cli()

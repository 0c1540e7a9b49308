"""``torl-sim``: record demonstrations on the latch-box twin, render camera views, check the expert.

  torl-sim record --env.task=coffee_cup --dataset.num_episodes=20 --dataset.root=data/sim_cup
      [--env.observation_height=96 --env.observation_width=128] [--taxels=true] [--dataset.video=false]
  torl-sim render --env.task=latch --output_dir=docs/images
  torl-sim expert --env.task=egg --eval.n_episodes=10

``record`` writes a LeRobot v3 dataset in the project schema (lerobot_torl.data.schema): three cameras,
state, 12-D wrench (optionally taxels), absolute actions, control source = human (a demonstration),
ground-truth stage labels, reward 1 on the success step. Only successful episodes are kept unless
``--keep_failures=true``. The first argument is the command; the flags after it are one draccus config
(``RecordConfig``, ``RenderConfig``, ``ExpertConfig``; also from ``--config_path``), named as in lerobot-record
(``--dataset.*``) and lerobot-eval (``--env.*``, ``--seed``, ``--eval.n_episodes``); ``torl-sim <command> --help``
lists them. Exit codes: 0 ok, 1 failed (e.g. not enough successful episodes), 2 bad arguments.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from lerobot_torl.config_errors import ConfigError, check_choice, check_range, parse_subcommand_or_exit
from lerobot_torl.envs.ids import SIM_ROBOT_TYPE
from lerobot_torl.envs.tasks import TASKS

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def _check_task(task: str | None) -> None:
    if task is None:
        raise ConfigError(f"--env.task is required: one of {list(TASKS)}")
    check_choice("--env.task", task, TASKS)


@dataclass
class SimTaskConfig:
    """The latch-box twin (the names of lerobot-eval's --env.type=torl_latchbox)."""

    task: str | None = None  # required: coffee_cup | latch | egg | full_task

    def __post_init__(self) -> None:
        if self.task is not None:
            check_choice("--env.task", self.task, TASKS)


@dataclass
class RenderEnvConfig(SimTaskConfig):
    """The latch-box twin and the size of its camera pictures."""

    observation_height: int = 240  # camera image height in pixels (>= 16)
    observation_width: int = 320  # camera image width in pixels (>= 16)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range("--env.observation_height", self.observation_height, low=16)
        check_range("--env.observation_width", self.observation_width, low=16)


@dataclass
class RecordEnvConfig(RenderEnvConfig):
    """The latch-box twin the demonstrations are recorded on (lerobot-eval's --env.* names)."""

    observation_height: int = 96  # camera image height in pixels (>= 16)
    observation_width: int = 128  # camera image width in pixels (>= 16)
    # false: the nominal scene, start poses and physics at their nominal values (tasks.Randomization, as
    # lerobot-eval's --env.randomize=false); the learnability ladder's R0 rung (docs/reference.md)
    randomize: bool = True
    # false: clean fingertip signals (no noise, drift, quantisation)
    sensor_realism: bool = True


@dataclass
class SimDatasetConfig:
    """The dataset written (lerobot-record's --dataset.* names)."""

    root: str | None = None  # required: dataset directory (written atomically)
    repo_id: str | None = None  # dataset repo id; None = local/latchbox_<task>
    num_episodes: int | None = None  # required: number of (successful) episodes to write
    video: bool = True  # false: store PNG frames instead of MP4 videos
    push_to_hub: bool = False  # push to the Hugging Face Hub as --dataset.repo_id after writing


@dataclass
class RecordConfig:
    """torl-sim record: scripted demonstrations as a LeRobot v3 dataset in the project schema."""

    env: RecordEnvConfig = field(default_factory=RecordEnvConfig)
    dataset: SimDatasetConfig = field(default_factory=SimDatasetConfig)
    seed: int = 0  # seed of the first attempt; attempt k uses seed + k
    taxels: bool = False  # also store the 2 x (8, 6, 3) taxel arrays
    clean_expert: bool = False  # true: the perfect expert; false: imperfect, teleoperation-like
    keep_failures: bool = False  # also keep episodes that did not succeed
    max_attempts: int | None = None  # episodes to try at most; None = 2 x --dataset.num_episodes + 5
    overwrite: bool = False  # replace --dataset.root if it exists
    # rad: std of a random offset on each arm joint added to the *executed* target only, redrawn every
    # execution_noise_steps steps; the recorded action stays the expert's, so the data shows how the expert's
    # targets bring a perturbed arm back (DART-style corrective demonstrations; docs/reference.md). 0 = off.
    execution_noise: float = 0.0
    execution_noise_steps: int = 10
    # m, half-width of a uniform horizontal offset of the expert's cup grasp point (Imperfection.cup_grasp_offset):
    # demonstrations of carrying an off-centre grasp to the holder. 0 = off; at most 15 mm (the open jaw clears
    # the cup by 12.5 mm a side)
    cup_grasp_offset: float = 0.0
    # m, how far the expert's first descent into the cup holder aims off the seat (Imperfection.cup_place_error):
    # demonstrations of catching the rim, feeling it on the pads, lifting and retrying. 0 = off; at most 12 mm
    # (beyond that the cup clears the holder's 6 mm wall and misses it instead of catching the rim)
    cup_place_error: float = 0.0
    # lifts and retries after a rim catch (Imperfection.cup_rim_retries); 0 = push on: demonstrations without a
    # retry (with --execution_noise most descents touch the rim, and 1 gives a retry in about two of three)
    cup_rim_retries: int = 1

    def __post_init__(self) -> None:
        _check_task(self.env.task)
        check_range("--execution_noise", self.execution_noise, low=0.0)
        check_range("--cup_grasp_offset", self.cup_grasp_offset, low=0.0, high=0.015)
        check_range("--cup_place_error", self.cup_place_error, low=0.0, high=0.012)
        check_range("--cup_rim_retries", self.cup_rim_retries, low=0, high=3)
        check_range("--execution_noise_steps", self.execution_noise_steps, low=1)
        if self.dataset.root is None:
            raise ConfigError("--dataset.root is required: the dataset directory to write")
        if self.dataset.num_episodes is None:
            raise ConfigError("--dataset.num_episodes is required: the number of episodes to write")
        check_range("--dataset.num_episodes", self.dataset.num_episodes, low=1)
        if self.dataset.push_to_hub and not self.dataset.repo_id:
            raise ConfigError(
                "--dataset.push_to_hub=true needs --dataset.repo_id (e.g. your-name/latchbox_demos)"
            )
        check_range("--seed", self.seed, low=0)
        check_range("--max_attempts", self.max_attempts, low=1, allow_none=True)
        if self.max_attempts is None:
            self.max_attempts = 2 * self.dataset.num_episodes + 5

    @property
    def repo_id(self) -> str:
        return self.dataset.repo_id or f"local/latchbox_{self.env.task}"


@dataclass
class RenderConfig:
    """torl-sim render: one picture per camera of a task, the expert a few steps in."""

    env: RenderEnvConfig = field(default_factory=RenderEnvConfig)
    output_dir: str | None = None  # required: directory for <task>_<camera>.png
    seed: int = 0  # episode seed of the scene
    step: int = 60  # expert steps before the pictures

    def __post_init__(self) -> None:
        _check_task(self.env.task)
        if self.output_dir is None:
            raise ConfigError("--output_dir is required: the directory for <task>_<camera>.png")
        check_range("--seed", self.seed, low=0)
        check_range("--step", self.step, low=0)


@dataclass
class ExpertEvalConfig:
    """How many episodes (lerobot-eval's --eval.* names)."""

    n_episodes: int = 10  # episodes to roll out


@dataclass
class ExpertConfig:
    """torl-sim expert: run the scripted expert (no rendering) and print its success rate."""

    env: SimTaskConfig = field(default_factory=SimTaskConfig)
    eval: ExpertEvalConfig = field(default_factory=ExpertEvalConfig)
    seed: int = 0  # seed of the first episode; episode k uses seed + k
    clean_expert: bool = False  # true: the perfect expert; false: imperfect, teleoperation-like

    def __post_init__(self) -> None:
        _check_task(self.env.task)
        check_range("--eval.n_episodes", self.eval.n_episodes, low=1)
        check_range("--seed", self.seed, low=0)


def _make_env(
    task: str, image_size, taxels: bool, realism: bool, pixels: bool = True, randomize: bool = True
):
    from lerobot_torl.envs.latchbox_env import LatchBoxEnv

    return LatchBoxEnv(
        task,
        obs_type="pixels_agent_pos" if pixels else "agent_pos",
        image_size=tuple(image_size),
        include_tactile=taxels,
        include_environment_state=True,
        sensor_realism=realism,
        randomize=randomize,
    )


def run_episode(env, expert, seed: int, on_step=None, execute=None) -> dict:
    """Roll the expert out once; ``on_step(obs, action, info_before, reward, done)`` sees every step with the
    expert's action; ``execute(step, action)``, when given, is what the env executes instead."""
    from lerobot_torl.envs.latchbox_env import EPISODE_STEPS

    obs, info = env.reset(seed=seed)
    expert.reset(seed)
    for step in range(EPISODE_STEPS[env.task_name]):
        action = expert.act(obs)
        executed = action if execute is None else execute(step, action)
        next_obs, reward, terminated, truncated, next_info = env.step(executed)
        done = terminated or truncated
        if on_step is not None:
            on_step(obs, action, info, reward, done)
        obs, info = next_obs, next_info
        if done:
            break
    return info


def execution_noise(cfg: RecordConfig, seed: int):
    """``execute(step, action)`` adding the held arm-joint offset of ``--execution_noise`` (None when off)."""
    if cfg.execution_noise == 0.0:
        return None
    rng = np.random.default_rng([seed, 1])  # the episode's scene seed, a stream of its own
    offset = np.zeros(7, dtype=np.float32)

    def execute(step: int, action: np.ndarray) -> np.ndarray:
        if step % cfg.execution_noise_steps == 0:
            offset[:6] = rng.normal(0.0, cfg.execution_noise, 6)
        return action + offset

    return execute


def run_record(cfg: RecordConfig) -> int:
    from tqdm import tqdm

    from lerobot_torl.data import schema
    from lerobot_torl.data.io import DatasetWriter
    from lerobot_torl.envs.expert import Imperfection, ScriptedExpert

    task, episodes, out = cfg.env.task, cfg.dataset.num_episodes, cfg.dataset.root
    image_size = (cfg.env.observation_height, cfg.env.observation_width)
    options = schema.SchemaOptions(
        image_shape=(image_size[0], image_size[1], 3),
        use_videos=cfg.dataset.video,
        include_taxels=cfg.taxels,
    )
    env = _make_env(task, image_size, cfg.taxels, realism=cfg.env.sensor_realism, randomize=cfg.env.randomize)
    imperfection = Imperfection.none() if cfg.clean_expert else Imperfection()
    expert = ScriptedExpert(
        task,
        replace(
            imperfection,
            cup_grasp_offset=cfg.cup_grasp_offset,
            cup_place_error=cfg.cup_place_error,
            cup_rim_retries=cfg.cup_rim_retries,
        ),
    )
    repo_id = cfg.repo_id
    saved, attempts, failures = 0, 0, {}
    progress = tqdm(total=episodes, desc=f"record {task}", unit="ep")
    with DatasetWriter(out, repo_id, options, robot_type=SIM_ROBOT_TYPE, overwrite=cfg.overwrite) as writer:
        while saved < episodes and attempts < cfg.max_attempts:
            seed = cfg.seed + attempts
            attempts += 1

            def on_step(obs, action, info, reward, done):
                frame = schema.Frame(
                    state=obs["agent_pos"],
                    wrench=obs["wrench"],
                    action=action,
                    images=dict(obs["pixels"]),
                    taxels=dict(obs["tactile"]) if cfg.taxels else None,
                    is_intervention=True,
                    stage=info["stage"],
                    reward=reward,
                    done=done,
                )
                writer.add_frame(frame, task=env.task_description)

            final = run_episode(env, expert, seed, on_step, execution_noise(cfg, seed))
            if final["is_success"] or cfg.keep_failures:
                writer.save_episode()
                saved += 1
                progress.update(1)
            else:
                writer.discard_episode()
                failures[final["failure"] or "timeout"] = failures.get(final["failure"] or "timeout", 0) + 1
            progress.set_postfix(attempts=attempts, failed=sum(failures.values()))
        progress.close()
        if saved < episodes:
            raise SystemExit(
                f"torl-sim record: only {saved}/{episodes} successful episodes in {attempts} attempts "
                f"(failures: {failures}); nothing was written to {out}"
            )
    env.close()
    print(f"wrote {saved} episodes to {out} ({attempts} attempts, failures: {failures or 'none'})")
    if cfg.dataset.push_to_hub:
        from dataset_tools.push import push  # the project's dataset card + upload

        files = push(Path(out), repo_id)
        print(f"pushed {len(files)} file(s) to https://huggingface.co/datasets/{repo_id}")
    return EXIT_OK


def run_render(cfg: RenderConfig) -> int:
    from PIL import Image

    from lerobot_torl.envs.expert import Imperfection, ScriptedExpert
    from lerobot_torl.envs.latchbox_env import LatchBoxEnv
    from lerobot_torl.envs.model import CAMERAS

    task, image_size = cfg.env.task, (cfg.env.observation_height, cfg.env.observation_width)
    env = LatchBoxEnv(task, image_size=image_size, include_environment_state=True)
    expert = ScriptedExpert(task, Imperfection.none())
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    obs, info = env.reset(seed=cfg.seed)
    expert.reset(cfg.seed)
    for _ in range(cfg.step):  # advance into the task so the pictures show contact
        obs, _, terminated, _, info = env.step(expert.act(obs))
        if terminated:
            break
    for camera in CAMERAS:
        path = out / f"{task}_{camera}.png"
        Image.fromarray(env._render_camera(camera, image_size)).save(path)
        print(path)
    env.close()
    return EXIT_OK


def run_expert(cfg: ExpertConfig) -> int:
    from tqdm import tqdm

    from lerobot_torl.envs.expert import Imperfection, ScriptedExpert

    task, episodes = cfg.env.task, cfg.eval.n_episodes
    env = _make_env(task, (96, 128), False, realism=True, pixels=False)
    scripted = ScriptedExpert(task, Imperfection.none() if cfg.clean_expert else Imperfection())
    results = []
    for k in tqdm(range(episodes), desc=f"expert {task}", unit="ep"):
        info = run_episode(env, scripted, cfg.seed + k)
        results.append(info)
        tqdm.write(
            f"seed {cfg.seed + k}: {'success' if info['is_success'] else info['failure'] or 'timeout'} "
            f"(max fingertip force {info['max_fingertip_force']:.1f} N)"
        )
    rate = np.mean([r["is_success"] for r in results])
    print(f"{task}: success {rate:.0%} over {episodes} seeds")
    return EXIT_OK


COMMANDS = {
    "record": (RecordConfig, run_record),
    "render": (RenderConfig, run_render),
    "expert": (ExpertConfig, run_expert),
}


def main(argv: list[str] | None = None) -> int:
    command, cfg = parse_subcommand_or_exit(COMMANDS, args=argv, prog="torl-sim", description=__doc__)
    return COMMANDS[command][1](cfg)


if __name__ == "__main__":
    sys.exit(main())

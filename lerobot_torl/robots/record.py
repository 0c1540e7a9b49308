"""``torl-record``: record demonstrations/interventions straight into the project schema.

Same flags as ``lerobot-record`` (``--robot.*``, ``--teleop.*``, ``--dataset.*``, ``--display_data``,
``--play_sounds``) plus ``--taxels``, ``--stage_labels``, ``--image_height/--image_width``. Unlike stock
``lerobot-record`` it writes a separate ``observation.wrench``, optional raw taxels
(``observation.tactile.<pad>``), the control source of every step (``complementary_info.is_intervention``,
1.0 = human) and stage labels from number-key presses (``stage``), through
``lerobot_torl.data.io.DatasetWriter`` (temp dir renamed into place: an error leaves nothing half-written).

Per step: observe -> read teleop events -> if the human is in control, send the leader's action, else
hold the measured pose (no policy runs here) -> record what the robot was actually sent.
Keys (teleop): takeover key/pedal, ``s`` success, ``f`` failure, ``q`` end episode, ``r`` re-record,
``e`` emergency stop (ends the session), ``0``-``9`` stage label.

    torl-record --robot.type=piper_pika --robot.cameras='{...}' --teleop.type=piper_pika_teleop \\
        --dataset.repo_id=local/latch_demos --dataset.root=data/latch_demos --dataset.single_task="lock the latch" \\
        --dataset.num_episodes=20 --dataset.fps=20 --dataset.push_to_hub=false
"""

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lerobot_torl.config_errors import ConfigError, check_range
from lerobot_torl.data import schema

logger = logging.getLogger("torl-record")


def _record_config_class():
    # Built lazily so importing this module stays lerobot-free (it is a console-script entry point).
    from lerobot.configs.dataset import DatasetRecordConfig
    from lerobot.robots import RobotConfig
    from lerobot.teleoperators import TeleoperatorConfig

    @dataclass
    class TorlRecordConfig:
        robot: RobotConfig
        dataset: DatasetRecordConfig
        teleop: TeleoperatorConfig | None = None
        display_data: bool = False
        play_sounds: bool = False
        resume: bool = False
        # Also store each pad's raw (8, 6, 3) taxel grid as observation.tactile.<pad>.
        taxels: bool = False
        # Names of the stage indices set by number keys (index 0 is the default).
        stage_labels: list[str] = field(default_factory=lambda: list(schema.DEFAULT_STAGE_LABELS))
        # Resize every camera to this size (None: cameras must already share one size).
        image_height: int | None = None
        image_width: int | None = None
        overwrite: bool = False  # replace an existing dataset at --dataset.root
        # Tare both pads for this many seconds after connecting (nothing may touch them); 0 = keep offsets.
        tare_s: float = 0.0

        def __post_init__(self) -> None:
            if self.teleop is None:
                raise ConfigError(
                    "torl-record needs a teleoperator: --teleop.type=piper_pika_teleop (see docs/hardware.md)"
                )
            if self.resume:
                raise ConfigError(
                    "torl-record writes each session atomically and cannot --resume; record a new dataset and merge"
                )
            if not self.dataset.repo_id:
                raise ConfigError("--dataset.repo_id is required (e.g. local/latch_demos)")
            if not self.dataset.single_task:
                raise ConfigError(
                    '--dataset.single_task is required (the language instruction, e.g. "lock the latch")'
                )
            check_range("--image_height", self.image_height, low=16, allow_none=True)
            check_range("--image_width", self.image_width, low=16, allow_none=True)
            if (self.image_height is None) != (self.image_width is None):
                raise ConfigError("--image_height and --image_width go together (give both or neither)")
            check_range("--tare_s", self.tare_s, low=0.0)
            check_range("--dataset.num_episodes", self.dataset.num_episodes, low=1)
            check_range("--dataset.fps", self.dataset.fps, low=1)
            check_range("--dataset.episode_time_s", self.dataset.episode_time_s, low=0, low_open=True)
            check_range("--dataset.reset_time_s", self.dataset.reset_time_s, low=0)
            if not schema.valid_stage_labels(self.stage_labels):
                raise ConfigError(
                    f"--stage_labels must be a non-empty list of unique names, got {self.stage_labels}"
                )

    return TorlRecordConfig


def _schema_options(cfg, robot) -> schema.SchemaOptions:
    cams = getattr(robot.config, "cameras", {}) or {}
    unknown = [c for c in cams if c not in schema.CAMERAS]
    if unknown:
        raise ValueError(f"--robot.cameras: names {unknown} are not schema cameras {list(schema.CAMERAS)}")
    if cfg.taxels:
        # A pad configured 6 x 8 would deliver grids the (8, 6, 3) column cannot hold without scrambling them.
        for pad, pad_cfg in (getattr(robot.config, "tactile", None) or {}).items():
            if (pad_cfg.rows, pad_cfg.cols) != schema.TAXEL_SHAPE[:2]:
                raise ValueError(
                    f"--taxels: --robot.tactile.{pad} is {pad_cfg.rows} x {pad_cfg.cols} taxels, the schema's "
                    f"observation.tactile.{pad} column is {schema.TAXEL_SHAPE} (rows, cols, axis)"
                )
    if cfg.image_height and cfg.image_width:
        shape = (cfg.image_height, cfg.image_width, 3)
    else:
        shapes = {(c.height, c.width, 3) for c in cams.values()}
        if len(shapes) > 1:
            raise ValueError(
                f"cameras have different sizes {sorted(shapes)}; pass --image_height/--image_width to resize"
            )
        shape = shapes.pop() if shapes else schema.SchemaOptions().image_shape
    return schema.SchemaOptions(
        cameras=tuple(c for c in schema.CAMERAS if c in cams),
        image_shape=shape,
        use_videos=cfg.dataset.video,
        include_taxels=cfg.taxels,
        stage_labels=tuple(cfg.stage_labels),
        fps=cfg.dataset.fps,
    )


def resize_image(image: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    if image.shape[:2] == shape[:2]:
        return image
    import cv2

    return cv2.resize(image, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)


MAX_STALE_ATTEMPTS = 3  # consecutive episode attempts lost to a stale pad before the session gives up


class Recorder:
    """The record loop, separate from the CLI so it can run against injected robots/teleops."""

    def __init__(self, cfg, robot, teleop):
        self.cfg = cfg
        self.robot = robot
        self.teleop = teleop
        self.options = _schema_options(cfg, robot)
        self.stop_session = False
        self.guard_events_logged = 0
        self.discarded_stale = 0

    def _events(self) -> dict[str, bool]:
        raw = self.teleop.get_teleop_events()
        return {getattr(k, "value", k): bool(v) for k, v in raw.items()}

    def _stage(self) -> int:
        stage = getattr(getattr(self.teleop, "core", None), "stage", None)
        if stage is None:
            return 0
        if stage >= len(self.options.stage_labels):
            logger.warning(
                "stage key %d has no label (stage_labels=%s); keeping 0", stage, self.options.stage_labels
            )
            return 0
        return stage

    def _estop_requested(self) -> bool:
        return bool(getattr(getattr(self.teleop, "core", None), "estop_requested", False))

    def _step(self) -> tuple[schema.Frame, dict[str, bool]]:
        obs = self.robot.get_observation()
        events = self._events()
        human = events.get("is_intervention", False)
        if self._estop_requested():
            self.robot.driver.emergency_stop()
            self.stop_session = True
        leader_action = self.teleop.get_action()
        state = np.array([obs[k] for k in schema.STATE_NAMES], dtype=np.float32)
        if human:
            sent = self.robot.send_action(leader_action)
        else:
            # No policy runs in torl-record: outside a takeover the arm holds where it is.
            sent = self.robot.send_action({k: float(obs[k]) for k in schema.STATE_NAMES})
        frame = schema.Frame(
            state=state,
            wrench=np.array([obs[k] for k in schema.WRENCH_NAMES], dtype=np.float32),
            action=np.array([sent[k] for k in schema.ACTION_NAMES], dtype=np.float32),
            images={
                cam: resize_image(np.asarray(obs[cam]), self.options.image_shape)
                for cam in self.options.cameras
            },
            taxels=self.robot.driver.observed_taxels() if self.options.include_taxels else None,
            is_intervention=human,
            stage=self._stage(),
        )
        driver = self.robot.driver
        for event in driver.guard_events[self.guard_events_logged :]:
            logger.warning("safety event: %s pad=%s force=%.1f N", event.kind, event.pad, event.force_n)
        self.guard_events_logged = len(driver.guard_events)
        return frame, events

    def run_episode(self, writer, record: bool, duration_s: float) -> str:
        """Returns 'saved', 'rerecord', 'stale', 'stopped' or 'reset'."""
        period = 1.0 / self.options.fps
        previous: schema.Frame | None = None
        start = time.perf_counter()
        outcome = "saved"
        while time.perf_counter() - start < duration_s:
            tick = time.perf_counter()
            frame, events = self._step()
            if self.stop_session:
                outcome = "stopped"
                break
            if events.get("rerecord_episode"):
                outcome = "rerecord"
                break
            if record and not np.all(np.isfinite(frame.wrench)):
                # A stale pad (NaN wrench) would make the whole dataset invalid: drop this attempt.
                logger.error(
                    "a fingertip pad went stale during the episode; discarding it (check the pad cables)"
                )
                outcome = "stale"
                break
            if record:
                if previous is not None:
                    writer.add_frame(previous, task=self.cfg.dataset.single_task)
                previous = frame
            if events.get("terminate_episode"):
                if previous is not None and events.get("success"):
                    previous.reward = 1.0
                break
            time.sleep(max(0.0, period - (time.perf_counter() - tick)))
        if not record:
            return "reset"
        if outcome == "saved" and previous is not None:
            previous.done = True
            writer.add_frame(previous, task=self.cfg.dataset.single_task)
            writer.save_episode()
            return "saved"
        if outcome == "saved":
            return "rerecord"  # not a single step was recorded
        writer.discard_episode()
        return outcome

    def run(self, out_dir: Path) -> int:
        from lerobot_torl.data.io import DatasetWriter

        saved = stale_in_a_row = 0
        with DatasetWriter(
            out_dir,
            self.cfg.dataset.repo_id,
            self.options,
            robot_type=self.robot.name,
            overwrite=self.cfg.overwrite,
        ) as writer:
            while saved < self.cfg.dataset.num_episodes and not self.stop_session:
                logger.info("recording episode %d / %d", saved + 1, self.cfg.dataset.num_episodes)
                outcome = self.run_episode(writer, record=True, duration_s=self.cfg.dataset.episode_time_s)
                stale_in_a_row = stale_in_a_row + 1 if outcome == "stale" else 0
                if outcome == "stale":
                    self.discarded_stale += 1
                    if stale_in_a_row >= MAX_STALE_ATTEMPTS:
                        logger.error(
                            "fingertip pads stale in %d attempts in a row: ending the session, keeping the "
                            "%d saved episode(s); check the pad cables/ports",
                            stale_in_a_row,
                            saved,
                        )
                        self.stop_session = True
                if outcome == "saved":
                    saved += 1
                elif outcome in ("rerecord", "stale"):
                    logger.info("re-recording episode %d", saved + 1)
                if self.stop_session:
                    break
                if saved < self.cfg.dataset.num_episodes and self.cfg.dataset.reset_time_s > 0:
                    logger.info("reset the scene (%.0f s)", self.cfg.dataset.reset_time_s)
                    self.run_episode(writer, record=False, duration_s=self.cfg.dataset.reset_time_s)
            if saved == 0:
                raise RuntimeError("no episode was recorded; nothing written")
        logger.info("wrote %d episode(s) to %s", saved, out_dir)
        return saved


def record(cfg) -> Path:
    from lerobot.robots import make_robot_from_config
    from lerobot.teleoperators import make_teleoperator_from_config
    from lerobot.utils.constants import HF_LEROBOT_HOME

    robot = make_robot_from_config(cfg.robot)
    teleop = make_teleoperator_from_config(cfg.teleop)
    if not hasattr(robot, "driver") or not hasattr(teleop, "get_teleop_events"):
        raise ValueError(
            f"torl-record needs --robot.type=piper_pika (got {cfg.robot.type}) and a HIL teleoperator with "
            f"get_teleop_events (got {cfg.teleop.type})"
        )
    if cfg.dataset.fps != schema.FPS:
        logger.warning(
            "--dataset.fps=%d: the paper's rig and the project's models use %d Hz",
            cfg.dataset.fps,
            schema.FPS,
        )
    out_dir = Path(cfg.dataset.root) if cfg.dataset.root else HF_LEROBOT_HOME / cfg.dataset.repo_id
    teleop.connect()
    robot.connect()
    try:
        if cfg.tare_s > 0:
            robot.driver.tare(cfg.tare_s)
        Recorder(cfg, robot, teleop).run(out_dir)
    finally:
        robot.disconnect()
        teleop.disconnect()
    if cfg.dataset.push_to_hub:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        LeRobotDataset(cfg.dataset.repo_id, root=out_dir).push_to_hub(
            tags=cfg.dataset.tags, private=cfg.dataset.private
        )
    return out_dir


def main() -> None:
    from lerobot.configs import parser
    from lerobot.utils.import_utils import register_third_party_plugins

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    register_third_party_plugins()
    from lerobot_torl.registry import register_all

    register_all()

    def run(cfg) -> None:
        record(cfg)

    # LeRobot's parser (as in lerobot-record): --help per choice, --config_path, --*.discover_packages_path.
    run.__annotations__ = {"cfg": _record_config_class()}
    parser.wrap()(run)()


if __name__ == "__main__":
    main()

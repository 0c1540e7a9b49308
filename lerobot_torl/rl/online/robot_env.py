"""The real robot as the online loop's ``ChunkEnv`` (``lerobot_torl.rl.online.protocol``), human in the loop.

``execute`` runs one (K, 7) chunk of absolute joint/gripper targets at ``fps`` (20 Hz: K=10 steps =
0.5 s); at every step the teleoperator's takeover toggle (``is_intervention``) decides who commands the
robot: the leader's action replaces the chunk's while the human holds control, and the step is labelled
human. Every command passes the robot's safety layer (``PiperPikaDriver.send_action``: clamps, step
limits, wrench guard, stale-pad hold) and the outcome reports what was actually sent.

The wrench is recorded at every control step into a ``WrenchHistoryBuffer`` (the same sampling the
reference was trained on), so each observation handed to the online loop carries the J=10 samples at
0.2 s spacing over the last 2.0 s (``wrench_history``, oldest first, the last one = the current wrench).
Observations are packed like the sim twin's (``agent_pos``, ``wrench``, ``wrench_history``, ``pixels``)
so the same ``TorlReferenceSide`` queries the reference on both; the raw robot observation stays in the
dict under its own keys.

Operator protocol (keys of ``piper_pika_teleop``, docs/hardware.md §5):

* reset: with ``wait_for_operator`` the episode starts only after the operator took control (takeover
  key), set the scene up with the leader, and handed control back (takeover key again);
* takeover key mid-chunk: human control from that step on, until pressed again;
* ``s`` success (reward 1 on that step, window ends), ``f`` failure (window ends), ``q``/``r`` end the
  episode without a verdict (truncated), ``e`` emergency stop (the firmware e-stop, then the run stops);
* stage window (``window``): ``episode`` — the operator starts every episode at the beginning of the
  stage window, every chunk is in the window; ``keys`` — the stage's number key (``--stage_labels``
  index, e.g. ``2`` for latch_lock) opens the window, another number key closes it (reset clears it);
  ``estimator`` — the stage estimator + route gate decide (set on the observation by the reference side,
  key ``in_window``).

Lerobot- and torch-free (numpy, plus cv2 only when a camera has to be resized).
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from lerobot_torl.data.schema import (
    ACTION_NAMES,
    CAMERAS,
    DEFAULT_STAGE_LABELS,
    FPS,
    STATE_NAMES,
    WRENCH_NAMES,
)
from lerobot_torl.data.wrench import HISTORY_LEN, HISTORY_WINDOW_S, WrenchHistoryBuffer
from lerobot_torl.robots.piper_pika.driver import EmergencyStopError

logger = logging.getLogger(__name__)

WINDOWS = ("episode", "keys", "estimator")


class PiperPikaChunkEnv:
    def __init__(
        self,
        robot,
        teleop,
        stage: str,
        fps: int = FPS,
        max_episode_steps: int = 600,
        connect: bool = True,
        *,
        window: str = "episode",
        stage_labels: tuple[str, ...] = DEFAULT_STAGE_LABELS,
        image_shapes: dict[str, tuple[int, int]] | None = None,
        wait_for_operator: bool = False,
        history_len: int = HISTORY_LEN,
        history_window_s: float = HISTORY_WINDOW_S,
        fresh_timeout_s: float = 1.0,
    ):
        """``image_shapes``: camera -> (H, W) the reference expects (frames are resized to it, as
        ``torl-record --image_height/--image_width`` did for its training data); None = every schema
        camera the robot has, unresized."""
        if window not in WINDOWS:
            raise ValueError(f"window={window!r}; expected one of {WINDOWS}")
        if window != "estimator" and stage not in stage_labels:
            raise ValueError(f"stage {stage!r} is not in the stage labels {list(stage_labels)}")
        self.robot = robot
        self.teleop = teleop
        self.stage = stage
        self.fps = fps
        self.max_episode_steps = max_episode_steps
        self.window = window
        self.stage_labels = tuple(stage_labels)
        self.image_shapes = image_shapes
        self.wait_for_operator = wait_for_operator
        self.fresh_timeout_s = fresh_timeout_s
        self.history = WrenchHistoryBuffer(
            fps=fps, history_len=history_len, history_window_s=history_window_s
        )
        self.steps = 0
        self.overruns = 0  # control steps that took more than 1.5 periods (timing diagnostics)
        self.training_episodes = 0  # ChunkEnv protocol; the operator sets every scene, so nothing reads it
        if connect:
            if not teleop.is_connected:
                teleop.connect()
            if not robot.is_connected:
                robot.connect()

    # -- operator side ---------------------------------------------------------------------------
    def _events(self) -> dict[str, bool]:
        events = {getattr(k, "value", k): bool(v) for k, v in self.teleop.get_teleop_events().items()}
        core = getattr(self.teleop, "core", None)
        if getattr(core, "estop_requested", False):
            self.robot.driver.emergency_stop()
            raise EmergencyStopError(
                "emergency stop requested from the teleop (key 'e'): the arm is stopped and the run "
                "ends; the replay and checkpoints written so far are kept"
            )
        return events

    def _operator_stage(self) -> int | None:
        return getattr(getattr(self.teleop, "core", None), "stage", None)

    def _follow_leader(self, period: float) -> dict[str, bool]:
        """While the human holds control the arm follows the leader; returns the events after handback."""
        events = self._events()
        while events.get("is_intervention", False):
            tick = time.perf_counter()
            self.robot.send_action(self.teleop.get_action())
            time.sleep(max(0.0, period - (time.perf_counter() - tick)))
            events = self._events()
        return events

    def reset(self, seed: int | None = None) -> dict[str, Any]:
        """Operator-driven reset. With ``wait_for_operator`` the arm holds still until the operator takes
        control; the arm then follows the leader while they set the scene up, and the episode starts when
        they hand control back. Without it, the episode starts at once (after any running takeover ends)."""
        self.steps = 0
        period = 1.0 / self.fps
        core = getattr(self.teleop, "core", None)
        if self.window == "keys" and core is not None:
            core.stage = None  # every episode's window is declared anew
        if self.wait_for_operator:
            logger.info(
                "reset: take control (takeover key), set the scene up at the start of the %s window, then hand "
                "control back to start the episode",
                self.stage,
            )
            while not self._events().get("is_intervention", False):
                time.sleep(period)  # the firmware holds the last target
        self._follow_leader(period)
        raw = self._fresh_observation()
        self.history.reset()
        self.history.push(self._wrench(raw))
        return self._pack(raw)

    # -- observations ----------------------------------------------------------------------------
    @staticmethod
    def _wrench(raw: dict[str, Any]) -> np.ndarray:
        return np.array([raw[k] for k in WRENCH_NAMES], dtype=np.float32)

    def _fresh_observation(self) -> dict[str, Any]:
        """An observation with a finite wrench; a pad stale for ``fresh_timeout_s`` stops the run."""
        deadline = time.monotonic() + self.fresh_timeout_s
        while True:
            raw = self.robot.get_observation()
            if np.all(np.isfinite(self._wrench(raw))):
                return raw
            if time.monotonic() > deadline:
                raise RuntimeError(
                    f"fingertip pads stale for {self.fresh_timeout_s} s (NaN wrench); the arm holds its "
                    "pose. Check the pad cables/ports, then restart with --resume=true"
                )
            time.sleep(0.02)

    def _pack(self, raw: dict[str, Any]) -> dict[str, Any]:
        cams = self.image_shapes if self.image_shapes is not None else {c: None for c in CAMERAS if c in raw}
        pixels = {}
        for cam, hw in cams.items():
            if cam not in raw:
                raise KeyError(
                    f"the reference needs camera '{cam}' but the robot has {[c for c in CAMERAS if c in raw]} "
                    "(--robot.cameras names must be the dataset's: global, fisheye, wrist)"
                )
            image = np.asarray(raw[cam])
            if hw is not None:
                from lerobot_torl.robots.record import resize_image

                image = resize_image(image, (hw[0], hw[1], 3))
            pixels[cam] = image
        history, _ = self.history.history()
        packed = {
            **raw,
            "agent_pos": np.array([raw[k] for k in STATE_NAMES], dtype=np.float32),
            "wrench": self._wrench(raw),
            "wrench_history": history.astype(np.float32),
            "pixels": pixels,
        }
        if self.window == "episode":
            packed["in_window"], packed["stage_index"] = True, self.stage_labels.index(self.stage)
        elif self.window == "keys":
            stage = self._operator_stage()
            packed["stage_index"] = 0 if stage is None else int(stage)
            packed["in_window"] = stage is not None and stage == self.stage_labels.index(self.stage)
        else:
            packed["in_window"], packed["stage_index"] = None, 0  # set by the estimator-routed reference side
        return packed

    def in_window(self, packed_obs: dict[str, Any]) -> bool:
        """Whether the next chunk is routed to the refiner (see ``window``)."""
        value = packed_obs.get("in_window")
        if value is None:
            raise RuntimeError(
                "window=estimator but no stage estimator routed this observation "
                "(build the reference side with lerobot_torl.rl.stage.routing.EstimatorRoutedReference)"
            )
        return bool(value)

    def stage_index(self, packed_obs: dict[str, Any]) -> int:
        """Stage label stored with the chunk (declared, keyed by the operator, or predicted)."""
        return int(packed_obs.get("stage_index", 0))

    # -- acting ----------------------------------------------------------------------------------
    def execute(self, chunk: np.ndarray, *, allow_intervention: bool = True):
        from lerobot_torl.rl.online.protocol import ChunkOutcome

        chunk = np.asarray(chunk, dtype=np.float64)
        if chunk.ndim != 2 or chunk.shape[1] != len(ACTION_NAMES):
            raise ValueError(
                f"chunk must be (K, {len(ACTION_NAMES)}) absolute {list(ACTION_NAMES)}, got {chunk.shape}"
            )
        period = 1.0 / self.fps
        executed, is_human, rewards = [], [], []
        terminated = success = truncated = stale = False
        ended_by = None
        raw = None
        for target in chunk:
            tick = time.perf_counter()
            events = self._events()
            human = allow_intervention and events.get("is_intervention", False)
            command = (
                self.teleop.get_action() if human else dict(zip(ACTION_NAMES, target.tolist(), strict=True))
            )
            sent = self.robot.send_action(command)
            executed.append([sent[k] for k in ACTION_NAMES])
            is_human.append(1.0 if human else 0.0)
            success = bool(events.get("success", False))
            rewards.append(1.0 if success else 0.0)
            self.steps += 1
            elapsed = time.perf_counter() - tick
            self.overruns += elapsed > 1.5 * period
            time.sleep(max(0.0, period - elapsed))
            raw = self.robot.get_observation()
            wrench = self._wrench(raw)
            if not np.all(np.isfinite(wrench)):
                # The driver already refused to move on it; a chunk with a blind step is not learning data.
                logger.error("fingertip pad stale at step %d: ending the episode (truncated)", self.steps)
                stale = truncated = True
                raw = self._fresh_observation()
                self.history.push(self._wrench(raw))
                break
            self.history.push(wrench)
            if success or events.get("failure", False):
                terminated, ended_by = True, "success" if success else "failure"
                break
            if events.get(
                "terminate_episode", False
            ):  # q / r: the operator ends the episode without a verdict
                truncated, ended_by = True, "operator"
                break
            if self.steps >= self.max_episode_steps:
                truncated, ended_by = True, "time_limit"
                break
        info = {
            "guard_active": self.robot.driver.guard_active,
            "refused_stale_steps": self.robot.driver.refused_stale_steps,
            "stale": stale,
            "ended_by": ended_by,
            "overruns": self.overruns,
            "failure": "operator_verdict" if ended_by == "failure" else None,
        }
        return self._pack(raw), ChunkOutcome(
            executed=np.asarray(executed, dtype=np.float32),
            is_human=np.asarray(is_human, dtype=np.float32),
            rewards=np.asarray(rewards, dtype=np.float32),
            terminated=terminated,
            truncated=truncated,
            success=success,
            info=info,
        )

    def close(self) -> None:
        self.robot.disconnect()
        self.teleop.disconnect()

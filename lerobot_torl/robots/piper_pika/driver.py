"""Piper arm (piper_sdk over CAN) + Pika gripper (serial) + two fingertip pads, with the safety layer.

Lerobot- and torch-free: ``PiperPikaDriver`` does all the work and ``piper_pika.PiperPika`` (LeRobot
glue) only forwards to it. Units at this boundary: joints in rad, gripper opening in m, wrench in N and
N*m; conversion to the SDK's 0.001 deg happens in exactly one place (``_to_sdk``).

Every ``send_action`` goes through, in order: stale-sensor refusal -> joint/gripper limit clamp ->
``max_relative_target`` -> wrench guard. What was actually commanded is returned (and recorded).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lerobot_torl.config_errors import ConfigError
from lerobot_torl.data.schema import JOINT_NAMES, PADS, STATE_NAMES, WRENCH_AXES, WRENCH_NAMES
from lerobot_torl.robots.piper_pika import constants
from lerobot_torl.robots.piper_pika.pika_serial import PikaGripper
from lerobot_torl.robots.tactile import (
    StaleTactileError,
    TactaSensorConfig,
    TactileFrame,
    TactileSensor,
    TactileSensorConfig,
    make_tactile_sensor,
)

logger = logging.getLogger(__name__)

GRIPPER_KEY = "gripper.pos"


class PiperPikaError(RuntimeError):
    """A connection or configuration problem; the message says what to check."""


class EmergencyStopError(PiperPikaError):
    """Motion was requested while the emergency stop is engaged."""


def _default_tactile() -> dict[str, TactileSensorConfig]:
    return {pad: TactaSensorConfig(device=f"/dev/tacta_{pad}") for pad in PADS}


@dataclass(kw_only=True)
class PiperPikaSettings:
    """Everything about the rig except cameras (which are LeRobot camera configs in the glue config)."""

    # --- arm (piper_sdk over CAN) ---
    can_name: str = "can0"  # socketcan interface of the arm (see docs/hardware.md for naming)
    # python-can interface: "socketcan" (USB-CAN adapter), "slcan" (serial adapters), "virtual" (tests).
    can_interface: str = "socketcan"
    # Let piper_sdk check that the socketcan port exists, is up and runs at 1 Mbit/s (needs ip/ethtool).
    can_check_port: bool = True
    speed_percent: int = 30  # firmware planner speed, MotionCtrl_2 move_spd_rate_ctrl, 0-100 [%]
    # MOVE J with is_mit_mode=0xAD ("fastest response"); off = firmware position-velocity planner.
    use_mit_mode: bool = False
    # On connect the current pose is re-sent this many times at 1 % speed before speed_percent applies,
    # so the controller's remembered target from an earlier session is overwritten, not driven to.
    connect_hold_repeats: int = 5
    connect_timeout_s: float = 3.0  # wait for joint feedback / enable [s]
    feedback_timeout_s: float = 0.1  # joint feedback older than this is an error [s]
    # --- gripper (Pika over USB serial) ---
    gripper_port: str = "/dev/ttyUSB81"  # udev name from Pika's multi_device_detector (docs/hardware.md)
    gripper_baudrate: int = 460800
    gripper_current_limit_a: float = 1.5  # motor current cap = grip force cap (~2 A ~ 20 N) [A]
    gripper_max_opening_m: float = constants.PIKA_MAX_OPENING_M
    # --- limits ---
    # Extra joint limits [rad], intersected with the SDK and model tables (None = those tables only).
    joint_limits_lower: list[float] | None = None
    joint_limits_upper: list[float] | None = None
    # Largest change of a joint target relative to the measured position, per send_action [rad];
    # None disables it (not recommended on hardware).
    max_relative_target: float | None = 0.05
    max_gripper_step_m: float | None = 0.02  # same for the gripper opening [m]
    # --- shutdown ---
    rest_pose: list[float] = field(default_factory=lambda: list(constants.REST_POSE_RAD))  # [rad]
    rest_on_disconnect: bool = True  # drive to rest_pose before disabling the motors
    rest_timeout_s: float = 8.0  # give up waiting for rest_pose after this [s]
    rest_tolerance_rad: float = 0.02
    disable_on_disconnect: bool = True  # motors off after reaching rest (the arm must be at rest!)
    # --- fingertip pads & wrench guard ---
    tactile: dict[str, TactileSensorConfig] = field(default_factory=_default_tactile)
    # Stop motion (hold the measured pose, no further gripper closing) while any pad's force magnitude
    # exceeds this [N]; released below release_ratio * limit. On by default.
    wrench_guard: bool = True
    max_pad_force_n: float = 15.0
    wrench_guard_release_ratio: float = 0.8
    # What send_action does when a pad is stale/disconnected: "hold" keeps the measured pose and
    # logs, "raise" raises StaleTactileError. Either way no motion is commanded.
    stale_wrench_policy: str = "hold"

    def __post_init__(self) -> None:
        if sorted(self.tactile) != sorted(PADS):
            raise ConfigError(
                f"tactile must configure exactly the pads {list(PADS)}, got {sorted(self.tactile)}"
            )
        if not 0 <= self.speed_percent <= 100:
            raise ConfigError(f"speed_percent must be within 0..100, got {self.speed_percent}")
        if self.stale_wrench_policy not in ("hold", "raise"):
            raise ConfigError(
                f"stale_wrench_policy must be 'hold' or 'raise', got '{self.stale_wrench_policy}'"
            )
        for name in ("joint_limits_lower", "joint_limits_upper", "rest_pose"):
            value = getattr(self, name)
            if value is not None and len(value) != len(JOINT_NAMES):
                raise ConfigError(f"{name} needs {len(JOINT_NAMES)} values (rad), got {len(value)}")
        if self.max_relative_target is not None and self.max_relative_target <= 0:
            raise ConfigError(f"max_relative_target must be positive or None, got {self.max_relative_target}")
        if not 0 < self.gripper_max_opening_m <= constants.PIKA_MAX_OPENING_M:
            raise ConfigError(
                f"gripper_max_opening_m must be in (0, {constants.PIKA_MAX_OPENING_M}] m, got {self.gripper_max_opening_m}"
            )
        if self.max_pad_force_n <= 0 or not 0 < self.wrench_guard_release_ratio <= 1:
            raise ConfigError("max_pad_force_n must be > 0 and wrench_guard_release_ratio within (0, 1]")

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        lower, upper = (np.array(v) for v in constants.default_joint_limits())
        if self.joint_limits_lower is not None:
            lower = np.maximum(lower, self.joint_limits_lower)
        if self.joint_limits_upper is not None:
            upper = np.minimum(upper, self.joint_limits_upper)
        if np.any(lower > upper):
            raise ValueError(
                f"joint limits are empty after intersection: lower {lower.tolist()} > upper {upper.tolist()}"
            )
        return lower, upper


@dataclass
class GuardEvent:
    t: float  # time.monotonic()
    pad: str
    force_n: float
    kind: str  # "engaged" | "released" | "stale"


def _to_sdk(rad: float) -> int:
    return int(round(rad * constants.MILLIDEG_PER_RAD))


def _from_sdk(millideg: int) -> float:
    return float(millideg) / constants.MILLIDEG_PER_RAD


class PiperPikaDriver:
    """The rig without LeRobot. ``cameras`` are objects with connect()/async_read()/disconnect()."""

    def __init__(
        self,
        settings: PiperPikaSettings,
        cameras: dict[str, Any] | None = None,
        tactile_source: Any | None = None,
    ):
        self.settings = settings
        self.cameras = dict(cameras or {})
        self.lower, self.upper = settings.joint_limits()
        self.piper = None
        self.gripper = PikaGripper(settings.gripper_port, settings.gripper_baudrate)
        self.pads: dict[str, TactileSensor] = {
            pad: make_tactile_sensor(cfg, pad, source=tactile_source) for pad, cfg in settings.tactile.items()
        }
        self._connected = False
        self._estopped = False
        self._guard_active = False
        self.guard_events: list[GuardEvent] = []
        self.refused_stale_steps = 0
        self._observed_frames: dict[str, TactileFrame] | None = None

    # ------------------------------------------------------------------------------------------
    # connection
    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        if self._connected:
            raise PiperPikaError("piper_pika is already connected")
        opened: list = []
        try:
            for sensor in self.pads.values():
                sensor.connect()
                opened.append(sensor)
            # Cameras before the arm: a missing camera must fail before any motor is enabled.
            for name, camera in self.cameras.items():
                try:
                    camera.connect()
                except Exception as exc:  # noqa: BLE001 - camera classes raise various types
                    raise PiperPikaError(
                        f"camera '{name}' failed to connect ({exc}); check it is plugged in, its serial number/"
                        "video node in --robot.cameras, and `lerobot-find-cameras realsense|opencv`"
                    ) from exc
                opened.append(camera)
            self._connect_arm()
            opened.append("arm")
            self.gripper.connect()
            opened.append(self.gripper)
            self._enable_and_hold()
        except BaseException:
            for item in reversed(opened):
                try:
                    if item == "arm":
                        self.piper.DisconnectPort()
                    else:
                        item.disconnect()
                except Exception:  # noqa: BLE001 - best effort cleanup of a failed connect
                    pass
            raise
        self._connected = True
        logger.info(
            "piper_pika connected (CAN %s, gripper %s)", self.settings.can_name, self.settings.gripper_port
        )

    def _connect_arm(self) -> None:
        from piper_sdk import C_PiperInterface_V2

        s = self.settings
        socketcan = s.can_interface == "socketcan"
        try:
            # piper_sdk caches one interface object per CAN name. The bus is created explicitly so the
            # python-can interface (socketcan / slcan / virtual) is ours to choose.
            self.piper = C_PiperInterface_V2(
                can_name=s.can_name, judge_flag=socketcan and s.can_check_port, can_auto_init=False
            )
            self.piper.CreateCanBus(
                s.can_name, bustype=s.can_interface, judge_flag=socketcan and s.can_check_port
            )
            self.piper.ConnectPort(can_init=True, piper_init=socketcan, start_thread=True)
        except Exception as exc:  # noqa: BLE001
            raise PiperPikaError(
                f"cannot open CAN '{s.can_name}' ({s.can_interface}): {exc}. Check the USB-CAN adapter is plugged in, "
                f"`ip link show {s.can_name}` says UP with bitrate 1000000 (bring it up with "
                f"`sudo ip link set {s.can_name} type can bitrate 1000000 && sudo ip link set {s.can_name} up`)"
            ) from exc
        deadline = time.monotonic() + s.connect_timeout_s
        while time.monotonic() < deadline and self._feedback_age() > s.feedback_timeout_s:
            time.sleep(0.005)
        if self._feedback_age() > s.feedback_timeout_s:
            self.piper.DisconnectPort()
            raise PiperPikaError(
                f"no joint feedback from the Piper on CAN '{s.can_name}' within {s.connect_timeout_s} s; check the arm "
                "is powered (24 V), the CAN_H/CAN_L wiring, and that the adapter is on this interface "
                "(`candump " + s.can_name + "` should show 0x2A5-0x2A8 frames)"
            )

    def _feedback_age(self) -> float:
        stamp = self.piper.GetArmJointMsgs().time_stamp
        return time.time() - stamp if stamp else float("inf")

    def _enable_and_hold(self) -> None:
        s = self.settings
        deadline = time.monotonic() + s.connect_timeout_s
        while not self.piper.EnablePiper():
            if time.monotonic() > deadline:
                raise PiperPikaError(
                    f"the Piper on CAN '{s.can_name}' did not report its motors enabled within {s.connect_timeout_s} s; "
                    "check the emergency-stop button is released and no joint reports an error (piper_read_status demo)"
                )
            time.sleep(0.01)
        hold = self.measured_joints()
        for _ in range(max(1, s.connect_hold_repeats)):
            self._command_joints(hold, speed_percent=1)
            time.sleep(0.01)
        self.gripper.set_current_limit(s.gripper_current_limit_a)
        self.gripper.enable()
        self.gripper.set_opening(self.gripper.opening())

    def disconnect(self) -> None:
        if not self._connected:
            return
        s = self.settings
        try:
            # After an e-stop nothing moves the arm to rest, so its motors must stay on (off = it falls).
            at_rest = not self._estopped
            if s.rest_on_disconnect and not self._estopped:
                try:
                    at_rest = self.go_to_rest()
                except PiperPikaError as exc:
                    logger.error("piper_pika: cannot drive to rest (%s)", exc)
                    at_rest = False
            if s.disable_on_disconnect and at_rest:
                self.piper.DisableArm(7)
                self.gripper.disable()
            elif s.disable_on_disconnect:
                # Motors off away from rest would let the arm fall: leave it holding its pose.
                logger.warning(
                    "piper_pika: arm not at rest; leaving motors enabled (disable by hand once supported)"
                )
        finally:
            for camera in self.cameras.values():
                try:
                    camera.disconnect()
                except Exception as exc:  # noqa: BLE001
                    logger.warning("camera disconnect failed: %s", exc)
            self.gripper.disconnect()
            self.piper.DisconnectPort()
            for sensor in self.pads.values():
                sensor.disconnect()
            self._connected = False
            logger.info("piper_pika disconnected")

    def go_to_rest(self) -> bool:
        """Drive to ``rest_pose`` in max_relative_target steps; True when reached within tolerance."""
        s = self.settings
        target = np.clip(np.array(s.rest_pose), self.lower, self.upper)
        deadline = time.monotonic() + s.rest_timeout_s
        while time.monotonic() < deadline:
            present = self.measured_joints()
            if np.max(np.abs(present - target)) <= s.rest_tolerance_rad:
                return True
            step = target - present
            if s.max_relative_target is not None:
                step = np.clip(step, -s.max_relative_target, s.max_relative_target)
            self._command_joints(present + step, speed_percent=max(10, s.speed_percent // 2))
            time.sleep(0.05)
        logger.warning("piper_pika: rest pose not reached within %.1f s", s.rest_timeout_s)
        return False

    # ------------------------------------------------------------------------------------------
    # state
    def _require_connected(self) -> None:
        if not self._connected:
            raise PiperPikaError("piper_pika is not connected; call connect() first")

    def measured_joints(self) -> np.ndarray:
        age = self._feedback_age()
        if age > self.settings.feedback_timeout_s:
            raise PiperPikaError(
                f"Piper joint feedback on CAN '{self.settings.can_name}' is {age * 1000:.0f} ms old "
                f"(limit {self.settings.feedback_timeout_s * 1000:.0f} ms); check the CAN cable and arm power"
            )
        js = self.piper.GetArmJointMsgs().joint_state
        return np.array([_from_sdk(getattr(js, f"joint_{i}")) for i in range(1, 7)])

    def read_pads(self) -> dict[str, TactileFrame]:
        """Each pad's latest sample; a pad gets up to its ``stale_after_s`` to catch up from a momentary gap
        (a late sample, a starved reader thread), then StaleTactileError."""
        return {pad: self.pads[pad].wait_fresh() for pad in PADS}

    def read_wrench(self) -> np.ndarray:
        """12 floats left.fx..right.tz (see read_pads)."""
        frames = self.read_pads()
        return np.concatenate([frames[pad].wrench for pad in PADS]).astype(np.float32)

    def observed_taxels(self) -> dict[str, np.ndarray]:
        """The (rows, cols, 3) taxels of the samples the last get_observation() used (NaN if they were stale)."""
        if self._observed_frames is None:
            shape = (self.settings.tactile[PADS[0]].rows, self.settings.tactile[PADS[0]].cols, 3)
            return {pad: np.full(shape, np.nan, dtype=np.float32) for pad in PADS}
        return {pad: frame.taxels for pad, frame in self._observed_frames.items()}

    def get_observation(self) -> dict[str, Any]:
        self._require_connected()
        joints = self.measured_joints()
        obs: dict[str, Any] = {name: float(v) for name, v in zip(JOINT_NAMES, joints, strict=True)}
        obs[GRIPPER_KEY] = float(self.gripper.opening())
        try:
            self._observed_frames = self.read_pads()
            wrench = np.concatenate([self._observed_frames[pad].wrench for pad in PADS])
        except StaleTactileError as exc:
            # Observations keep flowing (the recorder must not die mid-episode); acting is refused.
            logger.error("piper_pika: %s; observation carries NaN wrench", exc)
            self._observed_frames = None
            wrench = np.full(len(WRENCH_NAMES), np.nan, dtype=np.float32)
        obs.update({name: float(v) for name, v in zip(WRENCH_NAMES, wrench, strict=True)})
        for name, camera in self.cameras.items():
            obs[name] = camera.async_read()
        return obs

    # ------------------------------------------------------------------------------------------
    # acting
    def send_action(self, action: dict[str, float]) -> dict[str, float]:
        self._require_connected()
        if self._estopped:
            raise EmergencyStopError(
                "emergency stop engaged: call resume() (after checking the scene) before moving"
            )
        missing = [k for k in STATE_NAMES if k not in action]
        if missing:
            raise KeyError(f"piper_pika action lacks {missing}; expected keys {list(STATE_NAMES)} (rad, m)")
        present = self.measured_joints()
        present_gripper = self.gripper.opening()
        target = np.array([float(action[k]) for k in JOINT_NAMES])
        target_gripper = float(action[GRIPPER_KEY])
        if not np.all(np.isfinite(target)) or not math.isfinite(target_gripper):
            raise ValueError(f"piper_pika action has non-finite values: {action}")

        try:
            wrench = self.read_wrench()
        except StaleTactileError as exc:
            self.refused_stale_steps += 1
            stale = ",".join(pad for pad, sensor in self.pads.items() if sensor.is_stale())
            self.guard_events.append(GuardEvent(time.monotonic(), stale, float("nan"), "stale"))
            logger.error("piper_pika: refusing to move on stale wrench (%s); holding the measured pose", exc)
            if self.settings.stale_wrench_policy == "raise":
                raise
            return self._hold(present, present_gripper)

        target = np.clip(target, self.lower, self.upper)
        target_gripper = min(max(target_gripper, 0.0), self.settings.gripper_max_opening_m)
        if self.settings.max_relative_target is not None:
            m = self.settings.max_relative_target
            target = present + np.clip(target - present, -m, m)
        if self.settings.max_gripper_step_m is not None:
            m = self.settings.max_gripper_step_m
            target_gripper = present_gripper + min(max(target_gripper - present_gripper, -m), m)

        if self.settings.wrench_guard and self._update_guard(wrench):
            target = present
            target_gripper = max(target_gripper, present_gripper)  # may open, never close further

        self._command_joints(target, self.settings.speed_percent)
        self.gripper.set_opening(target_gripper)
        return self._as_action(target, target_gripper)

    def _hold(self, joints: np.ndarray, gripper: float) -> dict[str, float]:
        self._command_joints(joints, self.settings.speed_percent)
        self.gripper.set_opening(gripper)
        return self._as_action(joints, gripper)

    @staticmethod
    def _as_action(joints: np.ndarray, gripper: float) -> dict[str, float]:
        out = {name: float(v) for name, v in zip(JOINT_NAMES, joints, strict=True)}
        out[GRIPPER_KEY] = float(gripper)
        return out

    def pad_forces(self, wrench: np.ndarray) -> dict[str, float]:
        n = len(WRENCH_AXES)
        return {pad: float(np.linalg.norm(wrench[i * n : i * n + 3])) for i, pad in enumerate(PADS)}

    def _update_guard(self, wrench: np.ndarray) -> bool:
        forces = self.pad_forces(wrench)
        pad, force = max(forces.items(), key=lambda kv: kv[1])
        limit = self.settings.max_pad_force_n
        if not self._guard_active and force > limit:
            self._guard_active = True
            self.guard_events.append(GuardEvent(time.monotonic(), pad, force, "engaged"))
            logger.warning(
                "piper_pika wrench guard: pad '%s' force %.1f N > %.1f N; holding pose", pad, force, limit
            )
        elif self._guard_active and force < limit * self.settings.wrench_guard_release_ratio:
            self._guard_active = False
            self.guard_events.append(GuardEvent(time.monotonic(), pad, force, "released"))
            logger.info("piper_pika wrench guard released (max pad force %.1f N)", force)
        return self._guard_active

    @property
    def guard_active(self) -> bool:
        return self._guard_active

    def _command_joints(self, joints_rad: np.ndarray, speed_percent: int) -> None:
        # The firmware expects the mode frame before every joint target (vendor demos do the same).
        mit = 0xAD if self.settings.use_mit_mode else 0x00
        self.piper.MotionCtrl_2(0x01, 0x01, int(speed_percent), mit)
        self.piper.JointCtrl(*(_to_sdk(v) for v in joints_rad))

    # ------------------------------------------------------------------------------------------
    # emergency stop
    def emergency_stop(self) -> None:
        """Stop the arm where it is (firmware e-stop) and hold the gripper; motion is refused until resume()."""
        self._estopped = True
        if self.piper is not None:
            self.piper.EmergencyStop(0x01)
        if self.gripper.is_connected:
            try:
                self.gripper.set_opening(self.gripper.opening())
            except Exception as exc:  # noqa: BLE001 - e-stop must not fail on the gripper
                logger.error("gripper hold during e-stop failed: %s", exc)
        logger.error("piper_pika EMERGENCY STOP")

    def resume(self) -> None:
        self._require_connected()
        self.piper.EmergencyStop(0x02)
        self._estopped = False
        hold = self.measured_joints()
        for _ in range(max(1, self.settings.connect_hold_repeats)):
            self._command_joints(hold, speed_percent=1)
        logger.warning("piper_pika resumed from emergency stop")

    @property
    def estopped(self) -> bool:
        return self._estopped

    def tare(self, duration_s: float = 0.3) -> None:
        """Zero both pads (nothing may touch them)."""
        for sensor in self.pads.values():
            sensor.zero(duration_s)

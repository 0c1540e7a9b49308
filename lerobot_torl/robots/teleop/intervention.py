"""Human takeover for demonstrations and online learning: a leader device + a takeover toggle + keys.

``InterventionTeleopCore`` (lerobot-free) reads the leader (Piper leader arm, gripper from it or from
the Pika Sense) and the human inputs, and keeps the state LeRobot's HIL loop asks for through
``get_teleop_events()``: ``is_intervention`` (a state: toggled or held), and the one-shot events
``success``, ``failure``, ``terminate_episode``, ``rerecord_episode`` (cleared when read). It also
tracks a stage label set by number keys and an ``emergency_stop`` request.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from lerobot_torl.config_errors import ConfigError
from lerobot_torl.data.schema import JOINT_NAMES
from lerobot_torl.robots.teleop.inputs import InputSource, KeyEvent, QueueInput, make_input
from lerobot_torl.robots.teleop.leaders import PikaSenseGripper, PiperLeaderArm

logger = logging.getLogger(__name__)

GRIPPER_KEY = "gripper.pos"
EVENT_NAMES = ("is_intervention", "success", "failure", "terminate_episode", "rerecord_episode")


@dataclass(kw_only=True)
class InterventionSettings:
    # --- leader ---
    leader_can_name: str = "can_leader"  # CAN interface of the leader Piper (its own adapter)
    leader_can_interface: str = "socketcan"  # "virtual" in tests
    # A read fails when the newest sample of a leader device (the arm's control frames, the Pika Sense's
    # trigger) is older than this [s]: a loose cable or a powered-off leader stops the episode instead of
    # replaying a stale pose.
    leader_timeout_s: float = 0.2
    configure_leader_mode: bool = (
        False  # send MasterSlaveConfig(0xFA) on connect (then power-cycle the leader)
    )
    # Where gripper.pos comes from: "piper_leader" (its stock gripper stroke) or "pika_sense" (trigger).
    gripper_source: str = "piper_leader"
    leader_gripper_scale: float = (
        1.0  # leader stroke [m] -> Pika opening [m] (V1 stock 0.07 m -> Pika 0.09 m: 1.286)
    )
    sense_port: str = "/dev/ttyUSB82"  # Pika Sense serial port (udev name, docs/hardware.md)
    # --- takeover ---
    # "keyboard" (pynput), "terminal" (keys typed in this terminal), "pedal" (evdev foot pedal),
    # "sense_button" (the Pika Sense Command button), "none" (only events injected from code).
    takeover_input: str = "keyboard"
    takeover_mode: str = "toggle"  # "toggle": each press flips; "hold": intervening while held (dead-man)
    takeover_key: str = "space"
    pedal_device: str = ""  # /dev/input/by-id/<pedal>-event-kbd
    pedal_key_code: int | None = None  # only this evdev key code counts (None: any)
    start_intervening: bool = False  # True for pure demonstrations: every step is human-controlled
    # --- episode keys (read from the keyboard/terminal source, or injected) ---
    success_key: str = "s"
    failure_key: str = "f"
    terminate_key: str = "q"
    rerecord_key: str = "r"
    estop_key: str = "e"
    # Number keys 0-9 set the stage label of the following steps (see the dataset's stage_labels).
    stage_keys: bool = True

    def __post_init__(self) -> None:
        if self.gripper_source not in ("piper_leader", "pika_sense"):
            raise ConfigError(
                f"gripper_source must be 'piper_leader' or 'pika_sense', got '{self.gripper_source}'"
            )
        if self.takeover_input not in ("keyboard", "terminal", "pedal", "sense_button", "none"):
            raise ConfigError(
                f"takeover_input must be keyboard, terminal, pedal, sense_button or none, got '{self.takeover_input}'"
            )
        if not self.leader_timeout_s > 0:
            raise ConfigError(f"leader_timeout_s must be > 0 seconds, got {self.leader_timeout_s}")
        if self.takeover_mode not in ("toggle", "hold"):
            raise ConfigError(f"takeover_mode must be 'toggle' or 'hold', got '{self.takeover_mode}'")
        if self.takeover_mode == "hold" and self.takeover_input == "terminal":
            raise ConfigError(
                "takeover_mode=hold needs key releases; the terminal input has none (use toggle)"
            )


class InterventionTeleopCore:
    def __init__(
        self,
        settings: InterventionSettings,
        inputs: list[InputSource] | None = None,
        leader: PiperLeaderArm | None = None,
        sense: PikaSenseGripper | None = None,
    ):
        """``inputs``/``leader``/``sense`` replace the devices the settings name (tests inject fakes)."""
        self.settings = settings
        s = settings
        self.leader = leader or PiperLeaderArm(
            s.leader_can_name,
            s.leader_can_interface,
            s.leader_gripper_scale,
            s.configure_leader_mode,
            max_age_s=s.leader_timeout_s,
        )
        needs_sense = s.gripper_source == "pika_sense" or s.takeover_input == "sense_button"
        self.sense = sense or (
            PikaSenseGripper(s.sense_port, max_age_s=s.leader_timeout_s) if needs_sense else None
        )
        if inputs is None:
            inputs = []
            if s.takeover_input in ("keyboard", "terminal", "pedal"):
                inputs.append(
                    make_input(s.takeover_input, pedal_device=s.pedal_device, pedal_key_code=s.pedal_key_code)
                )
            inputs.append(QueueInput())  # events injected from code (scripts, GUIs, tests)
        self.inputs = inputs
        self.injected = next((i for i in inputs if isinstance(i, QueueInput)), None)
        self.is_intervention = s.start_intervening
        self.stage: int | None = None
        self.estop_requested = False
        self._latched = dict.fromkeys(EVENT_NAMES[1:], False)
        self._sense_button_was = False
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        started = []
        try:
            self.leader.connect()
            started.append(self.leader)
            if self.sense is not None:
                self.sense.connect()
                started.append(self.sense)
            for source in self.inputs:
                source.start()
                started.append(source)
        except BaseException:
            for item in reversed(started):
                (item.stop if hasattr(item, "stop") else item.disconnect)()
            raise
        self._connected = True

    def disconnect(self) -> None:
        for source in self.inputs:
            source.stop()
        if self.sense is not None:
            self.sense.disconnect()
        self.leader.disconnect()
        self._connected = False

    # ------------------------------------------------------------------------------------------
    def _takeover_key(self) -> str:
        if self.settings.takeover_input == "pedal":
            return "pedal"
        if self.settings.takeover_input == "sense_button":
            return "sense_button"
        return self.settings.takeover_key

    def poll(self) -> None:
        """Consume pending inputs and update the state (called by get_action and get_events)."""
        events: list[KeyEvent] = []
        for source in self.inputs:
            events.extend(source.poll())
        if self.settings.takeover_input == "sense_button" and self.sense is not None:
            pressed = self.sense.button()
            if pressed != self._sense_button_was:
                events.append(KeyEvent("sense_button", pressed))
                self._sense_button_was = pressed
        s = self.settings
        takeover = self._takeover_key()
        for event in events:
            if event.key == takeover:
                if s.takeover_mode == "hold":
                    self._set_intervention(event.pressed)
                elif event.pressed:
                    self._set_intervention(not self.is_intervention)
                continue
            if not event.pressed:
                continue
            if event.key == s.success_key:
                self._latched.update(success=True, terminate_episode=True)
            elif event.key == s.failure_key:
                self._latched.update(failure=True, terminate_episode=True)
            elif event.key == s.terminate_key:
                self._latched["terminate_episode"] = True
            elif event.key == s.rerecord_key:
                self._latched.update(rerecord_episode=True, terminate_episode=True)
            elif event.key == s.estop_key:
                self.estop_requested = True
                logger.error("teleop: emergency stop requested (key '%s')", s.estop_key)
            elif s.stage_keys and len(event.key) == 1 and event.key.isdigit():
                self.stage = int(event.key)
                logger.info("teleop: stage label -> %d", self.stage)

    def _set_intervention(self, value: bool) -> None:
        if value != self.is_intervention:
            logger.info("teleop: %s", "human takes over" if value else "policy resumes")
        self.is_intervention = value

    def get_action(self) -> dict[str, float]:
        self.poll()
        joints, leader_gripper = self.leader.read()
        if self.settings.gripper_source == "pika_sense":
            gripper = self.sense.opening()
        else:
            gripper = 0.0 if leader_gripper is None else leader_gripper
        action = {name: float(v) for name, v in zip(JOINT_NAMES, np.asarray(joints), strict=True)}
        action[GRIPPER_KEY] = float(gripper)
        return action

    def get_events(self) -> dict[str, bool]:
        """HIL events by name; one-shot events are cleared once returned."""
        self.poll()
        events = {"is_intervention": self.is_intervention, **self._latched}
        self._latched = dict.fromkeys(EVENT_NAMES[1:], False)
        return events

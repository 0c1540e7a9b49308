"""Leader devices that produce ``joint_1.pos..joint_6.pos`` [rad] and ``gripper.pos`` [m] targets.

- ``PiperLeaderArm``: a second Piper set to *leader* (master) mode on its own CAN interface. In that mode
  the arm streams the control frames a follower would execute (0x155-0x157 joints, 0x159 gripper);
  piper_sdk decodes them into ``GetArmJointCtrl()`` / ``GetArmGripperCtrl()``.
- ``PikaSenseGripper``: the Pika Sense handheld's trigger (gripper opening) and Command button.
Lerobot-free.
"""

from __future__ import annotations

import time

import numpy as np

from lerobot_torl.robots.piper_pika.constants import MILLIDEG_PER_RAD
from lerobot_torl.robots.piper_pika.pika_serial import PikaSense


class LeaderError(RuntimeError):
    """The leader device is missing or silent; the message says what to check."""


class PiperLeaderArm:
    def __init__(
        self,
        can_name: str,
        can_interface: str = "socketcan",
        stroke_to_opening: float = 1.0,
        configure_leader_mode: bool = False,
        timeout_s: float = 3.0,
        max_age_s: float = 0.2,
    ):
        self.can_name = can_name
        self.can_interface = can_interface
        self.stroke_to_opening = stroke_to_opening  # leader gripper stroke [m] -> Pika opening [m]
        self.configure_leader_mode = configure_leader_mode
        self.timeout_s = timeout_s
        self.max_age_s = max_age_s
        self.piper = None

    def connect(self) -> None:
        from piper_sdk import C_PiperInterface_V2

        socketcan = self.can_interface == "socketcan"
        try:
            self.piper = C_PiperInterface_V2(
                can_name=self.can_name, judge_flag=socketcan, can_auto_init=False
            )
            self.piper.CreateCanBus(self.can_name, bustype=self.can_interface, judge_flag=socketcan)
            self.piper.ConnectPort(can_init=True, piper_init=False, start_thread=True)
        except Exception as exc:  # noqa: BLE001
            raise LeaderError(
                f"leader Piper: cannot open CAN '{self.can_name}' ({exc}); check its USB-CAN adapter and "
                f"`ip link show {self.can_name}` (UP, bitrate 1000000)"
            ) from exc
        if self.configure_leader_mode:
            # Persisted by the firmware; power-cycle the arm after switching it (vendor note).
            self.piper.MasterSlaveConfig(0xFA, 0, 0, 0)
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline and self.age() > self.max_age_s:
            time.sleep(0.005)
        if self.age() > self.max_age_s:
            self.disconnect()
            raise LeaderError(
                f"leader Piper on CAN '{self.can_name}' sends no control frames (0x155-0x157) within {self.timeout_s} s; "
                "check it is powered and in leader mode (MasterSlaveConfig(0xFA) once, then power-cycle; "
                "--teleop.configure_leader_mode=true does that)"
            )

    def age(self) -> float:
        stamp = self.piper.GetArmJointCtrl().time_stamp
        return time.time() - stamp if stamp else float("inf")

    def read(self) -> tuple[np.ndarray, float | None]:
        """(joints [rad], gripper opening [m] or None when the leader reports no gripper)."""
        if self.age() > self.max_age_s:
            raise LeaderError(
                f"leader Piper on CAN '{self.can_name}' went silent ({self.age() * 1000:.0f} ms, limit "
                f"{self.max_age_s * 1000:.0f} ms, --teleop.leader_timeout_s); check its CAN cable and power"
            )
        ctrl = self.piper.GetArmJointCtrl().joint_ctrl
        joints = (
            np.array([getattr(ctrl, f"joint_{i}") for i in range(1, 7)], dtype=np.float64) / MILLIDEG_PER_RAD
        )
        gripper_msg = self.piper.GetArmGripperCtrl()
        if not gripper_msg.time_stamp:
            return joints, None
        stroke_m = gripper_msg.gripper_ctrl.grippers_angle / 1e6  # 0.001 mm -> m
        return joints, stroke_m * self.stroke_to_opening

    def disconnect(self) -> None:
        if self.piper is not None:
            self.piper.DisconnectPort()


class PikaSenseGripper:
    def __init__(self, port: str, baudrate: int = 460800, max_age_s: float = 0.2):
        self.sense = PikaSense(port, baudrate)
        self.max_age_s = max_age_s

    def connect(self) -> None:
        self.sense.connect()

    def opening(self) -> float:
        if self.sense.age() > self.max_age_s:
            raise LeaderError(
                f"Pika Sense on {self.sense.port} went silent ({self.sense.age() * 1000:.0f} ms, limit "
                f"{self.max_age_s * 1000:.0f} ms, --teleop.leader_timeout_s); check its USB cable"
            )
        return self.sense.opening()

    def button(self) -> bool:
        return self.sense.button()

    def disconnect(self) -> None:
        self.sense.disconnect()

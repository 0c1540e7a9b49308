"""EnsuringTech Tacta fingertip pad, through the vendor SDK.

The SDK is not public, so this adapter fixes the small interface it expects and you point it at the
SDK (or at a ~30-line shim around it) with ``--robot.tactile.<pad>.sdk_module=<module>``:

```python
# <sdk_module>.py
class TactaDevice:
    def __init__(self, device: str, baud_rate: int): ...   # no I/O yet
    def open(self) -> None: ...                            # raise on failure, with the vendor's message
    def close(self) -> None: ...
    def read_frame(self, timeout_s: float) -> dict | None: ...
        # blocks until the next frame (or timeout -> None) and returns
        # {"taxels": (rows, cols, 3) N in the pad frame,   # rows=8, cols=6 for the paper's pads
        #  "wrench": (6,) fx fy fz [N], tx ty tz [N*m] about the pad's sensor origin,
        #  "timestamp": device time [s] (optional)}
```

Taxel order is row-major from the pad's proximal edge; flip/transpose inside your shim if the vendor
differs. Tare is done here (``TactileSensor.zero``), so the shim need not expose one.
"""

from __future__ import annotations

import importlib
import time

import numpy as np

from lerobot_torl.robots.tactile.base import TactileError, TactileFrame, TactileSensor
from lerobot_torl.robots.tactile.configs import TactaSensorConfig

EXPECTED_INTERFACE = "class TactaDevice(device: str, baud_rate: int) with open(), close(), read_frame(timeout_s) -> dict | None"


class TactaSensor(TactileSensor):
    def __init__(self, config: TactaSensorConfig, pad: str):
        super().__init__(config, pad)
        self._device = None

    def _open(self) -> None:
        if not self.config.device:
            raise TactileError(
                f"Tacta pad '{self.pad}': no device given; set --robot.tactile='{{{self.pad}: {{type: tacta, "
                f"device: /dev/tacta_{self.pad}}}, ...}}' (see docs/hardware.md for the udev names)"
            )
        try:
            sdk = importlib.import_module(self.config.sdk_module)
        except ImportError as exc:
            raise TactileError(
                f"Tacta pad '{self.pad}': the vendor SDK module '{self.config.sdk_module}' is not importable ({exc}). "
                f"Install the EnsuringTech SDK, or write a shim module exposing {EXPECTED_INTERFACE} "
                f"(documented in lerobot_torl/robots/tactile/tacta.py) and pass its name as "
                f"--robot.tactile.<pad>.sdk_module=<module>"
            ) from exc
        device_class = getattr(sdk, "TactaDevice", None)
        if device_class is None:
            raise TactileError(
                f"Tacta SDK module '{self.config.sdk_module}' has no TactaDevice; expected {EXPECTED_INTERFACE}"
            )
        device = device_class(self.config.device, self.config.baud_rate)
        try:
            device.open()
        except Exception as exc:  # noqa: BLE001 - vendor errors vary; re-raised with what to check
            raise TactileError(
                f"Tacta pad '{self.pad}': cannot open {self.config.device} ({exc}); check the USB cable, the udev "
                "rule and that no other process holds the port"
            ) from exc
        self._device = device

    def _read_sample(self) -> TactileFrame | None:
        raw = self._device.read_frame(timeout_s=2.0 / self.config.fps)
        now = time.monotonic()
        if raw is None:
            return None
        try:
            taxels = np.asarray(raw["taxels"], dtype=np.float32).reshape(
                self.config.rows, self.config.cols, 3
            )
            wrench = np.asarray(raw["wrench"], dtype=np.float32).reshape(6)
        except (KeyError, ValueError) as exc:
            raise TactileError(
                f"Tacta pad '{self.pad}': read_frame() returned {sorted(raw) if isinstance(raw, dict) else type(raw)}; "
                f"expected {{'taxels': ({self.config.rows}, {self.config.cols}, 3), 'wrench': (6,)}} ({exc})"
            ) from exc
        sign = np.float32(self.config.force_sign)
        return TactileFrame(t=now, taxels=taxels * sign, wrench=wrench * sign, device_t=raw.get("timestamp"))

    def _close(self) -> None:
        if self._device is not None:
            try:
                self._device.close()
            finally:
                self._device = None

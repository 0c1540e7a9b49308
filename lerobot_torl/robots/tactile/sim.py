"""Reads fingertip pads from a simulation (the MuJoCo twin in ``lerobot_torl.envs``) as a live sensor.

The simulation object only has to implement ``SimPadSource``. ``read_pads`` is called from the reader
thread, so it must return copies (a snapshot taken after the last physics step), not views into
``MjData`` that the stepping thread is writing.
"""

from __future__ import annotations

import importlib
import time
from typing import Any, Protocol, runtime_checkable

import numpy as np

from lerobot_torl.data.schema import PADS
from lerobot_torl.robots.tactile.base import TactileError, TactileFrame, TactileSensor
from lerobot_torl.robots.tactile.configs import SimTactileConfig


@runtime_checkable
class SimPadSource(Protocol):
    def read_pads(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """``{"left": (taxels (rows, cols, 3) N, wrench (6,) N / N*m), "right": (...)}`` in the pad frame,
        sign: force applied by the object on the pad (the project convention, docs/hardware.md §3)."""
        ...


def resolve_source(spec: str) -> Any:
    """``"package.module:attribute"`` -> the object (called when it is callable)."""
    module_name, _, attribute = spec.partition(":")
    if not module_name or not attribute:
        raise TactileError(f"sim tactile source '{spec}' must look like 'package.module:attribute'")
    try:
        obj = getattr(importlib.import_module(module_name), attribute)
    except (ImportError, AttributeError) as exc:
        raise TactileError(f"sim tactile source '{spec}' cannot be loaded: {exc}") from exc
    # A class or factory function is called; an object that already has read_pads() is used as is.
    return obj() if isinstance(obj, type) or (callable(obj) and not hasattr(obj, "read_pads")) else obj


class SensorStreamPads:
    """``SimPadSource`` over the sim twin: a ``LatchBoxEnv`` (wrapped or not), its ``physics``, or its
    ``physics.stream`` (a ``SensorStream`` with ``taxels`` (2, rows, cols, 3) and ``wrench`` (12,), left
    then right). The stream replaces both arrays on every sensor sample, so reading them from the reader
    thread sees one whole sample."""

    def __init__(self, sim: Any):
        sim = getattr(sim, "unwrapped", sim)
        stream = getattr(getattr(sim, "physics", sim), "stream", sim)
        if not (hasattr(stream, "taxels") and hasattr(stream, "wrench")):
            raise TactileError(
                f"{type(sim).__name__} is neither a SimPadSource (read_pads()) nor a sim twin exposing "
                "physics.stream.taxels / .wrench"
            )
        self.stream = stream

    def read_pads(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        taxels, wrench = self.stream.taxels, self.stream.wrench
        return {pad: (np.array(taxels[k]), np.array(wrench[6 * k : 6 * k + 6])) for k, pad in enumerate(PADS)}


class SimTactileSensor(TactileSensor):
    def __init__(self, config: SimTactileConfig, pad: str, source: Any | None = None):
        super().__init__(config, pad)
        self._source = source

    def _open(self) -> None:
        if self._source is None:
            if self.config.source is None:
                raise TactileError(
                    f"sim tactile pad '{self.pad}' has no source: pass source=<env> in code or set .source='module:attr'"
                )
            self._source = resolve_source(self.config.source)
        if not isinstance(self._source, SimPadSource):
            self._source = SensorStreamPads(self._source)
        if not isinstance(self._source, SimPadSource):
            raise TactileError(
                f"sim tactile source {type(self._source).__name__} has no read_pads() -> "
                "{'left': (taxels, wrench), 'right': ...}"
            )

    def _read_sample(self) -> TactileFrame | None:
        pads = self._source.read_pads()
        if self.pad not in pads:
            raise TactileError(f"sim tactile source returned pads {sorted(pads)}, not '{self.pad}'")
        taxels, wrench = pads[self.pad]
        return TactileFrame(
            t=time.monotonic(),
            taxels=np.array(taxels, dtype=np.float32),
            wrench=np.array(wrench, dtype=np.float32),
        )

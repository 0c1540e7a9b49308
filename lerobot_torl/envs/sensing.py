"""Fingertip sensing: per-taxel forces and the 6-D pad wrench, computed from contacts, plus sensor realism.

Frames and signs follow the real (Tacta-class) sensor: each pad's frame has x along the finger toward
the tip (taxel rows), z into the pad, origin on the contact surface; values are the force applied BY the
object ON the pad, so squeezing something reads fz > 0. The wrench is the sum of the taxel forces and
their moments about the pad origin, so it never includes the pad's own weight or inertia.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from lerobot_torl.envs.model import PADS, TAXEL_COLS, TAXEL_ROWS

TAXELS_PER_PAD = TAXEL_ROWS * TAXEL_COLS


@dataclass(frozen=True)
class SensorRealism:
    """What makes the simulated fingertip look like the real one. ``enabled=False`` gives clean values."""

    enabled: bool = True
    rate_hz: float = 100.0  # sensor sample rate; observations use the latest sample before the query
    force_noise_std: float = 0.04  # N, white noise per wrench force axis
    torque_noise_std: float = 0.0015  # N*m
    taxel_noise_std: float = 0.01  # N per taxel axis
    force_drift_std: float = (
        0.03  # N / sqrt(s), slow random-walk offset (pulled back over drift_time_constant)
    )
    torque_drift_std: float = 0.001  # N*m / sqrt(s)
    drift_time_constant: float = 60.0  # s
    force_resolution: float = 0.01  # N, quantisation step
    torque_resolution: float = 0.0001  # N*m

    def __post_init__(self) -> None:
        if self.rate_hz <= 0:
            raise ValueError(f"SensorRealism.rate_hz must be > 0, got {self.rate_hz}")


class PadSensors:
    """Reads the 2 x 48 taxel contact sensors of a compiled model."""

    def __init__(self, model: mujoco.MjModel) -> None:
        adr = []
        for pad in PADS:
            for row in range(TAXEL_ROWS):
                for col in range(TAXEL_COLS):
                    sensor = model.sensor(f"{pad}_pad_tx_{row}_{col}")
                    if sensor.dim[0] != 6:
                        raise ValueError(
                            f"sensor {sensor.name} must report force+pos (6 values), has {sensor.dim[0]}"
                        )
                    adr.append(sensor.adr[0])
        self._adr = np.array(adr)[:, None] + np.arange(6)[None, :]
        self.site_ids = np.array([model.site(f"{pad}_pad_ft").id for pad in PADS])
        self.taxel_geom_ids = np.array(
            [
                [model.geom(f"{pad}_pad_tx_{r}_{c}").id for r in range(TAXEL_ROWS) for c in range(TAXEL_COLS)]
                for pad in PADS
            ]
        )

    def read(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Clean (taxels (2, 8, 6, 3), wrench (12,)) in the pad frames, from the current contacts."""
        raw = data.sensordata[self._adr].reshape(2, TAXELS_PER_PAD, 6)
        force = -raw[..., :3]  # sensor: force by the taxel (geom1) on the object; we want the reverse
        rot = data.site_xmat[self.site_ids].reshape(2, 3, 3)
        active = (force != 0.0).any(axis=-1, keepdims=True)
        lever = np.where(active, raw[..., 3:] - data.site_xpos[self.site_ids][:, None, :], 0.0)
        taxels = np.einsum("pti,pij->ptj", force, rot)  # world -> pad frame
        # Moment of each taxel force about the pad origin (lever x force), summed per pad.
        lx, ly, lz = lever[..., 0], lever[..., 1], lever[..., 2]
        fx, fy, fz = force[..., 0], force[..., 1], force[..., 2]
        torque_world = np.stack(
            [(ly * fz - lz * fy).sum(1), (lz * fx - lx * fz).sum(1), (lx * fy - ly * fx).sum(1)], 1
        )
        wrench = np.concatenate([taxels.sum(axis=1), np.einsum("pi,pij->pj", torque_world, rot)], axis=1)
        return taxels.reshape(2, TAXEL_ROWS, TAXEL_COLS, 3), wrench.reshape(12)  # [left fx..tz, right fx..tz]


def contact_wrench_reference(model: mujoco.MjModel, data: mujoco.MjData, sensors: PadSensors) -> np.ndarray:
    """Independent check: the 12-D wrench from ``mj_contactForce`` over ``data.contact`` (slow, for tests)."""
    wrench = np.zeros(12)
    f6 = np.zeros(6)
    for i in range(data.ncon):
        contact = data.contact[i]
        if contact.efc_address < 0:
            continue
        for k, site in enumerate(sensors.site_ids):
            pad_geoms = sensors.taxel_geom_ids[k]
            if contact.geom1 in pad_geoms:
                sign = -1.0  # force is by geom1 on geom2; the pad is geom1
            elif contact.geom2 in pad_geoms:
                sign = 1.0
            else:
                continue
            mujoco.mj_contactForce(model, data, i, f6)
            frame = contact.frame.reshape(3, 3)  # rows: normal, tangent1, tangent2
            force_world = sign * (frame.T @ f6[:3])
            rot = data.site_xmat[site].reshape(3, 3)
            lever = contact.pos - data.site_xpos[site]
            wrench[6 * k : 6 * k + 3] += force_world @ rot
            wrench[6 * k + 3 : 6 * k + 6] += np.cross(lever, force_world) @ rot
    return wrench


class SensorStream:
    """Samples the pads at ``rate_hz`` and serves the latest sample at or before the query time."""

    def __init__(self, sensors: PadSensors, realism: SensorRealism) -> None:
        self.sensors = sensors
        self.realism = realism
        self._period = 1.0 / realism.rate_hz
        per_pad = lambda force, torque: np.tile(np.r_[np.full(3, force), np.full(3, torque)], 2)  # noqa: E731
        self._drift_std = per_pad(realism.force_drift_std, realism.torque_drift_std)
        self._noise_std = per_pad(realism.force_noise_std, realism.torque_noise_std)
        self._resolution = per_pad(realism.force_resolution, realism.torque_resolution)

    def reset(self, data: mujoco.MjData, rng: np.random.Generator) -> None:
        self._rng = rng
        self._drift = np.zeros(12)
        self._next_sample = data.time + (rng.uniform(0, self._period) if self.realism.enabled else 0.0)
        self.clean_taxels, self.clean_wrench = self.sensors.read(data)
        self.taxels, self.wrench = self._corrupt(self.clean_taxels, self.clean_wrench, dt=0.0)
        self.sample_time = data.time

    def due_after(self, time: float) -> bool:
        """Whether a sample will be due once the simulation reaches ``time``."""
        return time + 1e-9 >= self._next_sample

    def maybe_sample(self, data: mujoco.MjData) -> bool:
        """Call after every physics step; takes a sample when one is due. Returns True if it did."""
        if not self.due_after(data.time):
            return False
        dt = data.time - self.sample_time
        self.clean_taxels, self.clean_wrench = self.sensors.read(data)
        self.taxels, self.wrench = self._corrupt(self.clean_taxels, self.clean_wrench, dt)
        self.sample_time = data.time
        self._next_sample += self._period
        return True

    def _corrupt(self, taxels: np.ndarray, wrench: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.realism
        if not cfg.enabled:
            return taxels.copy(), wrench.copy()
        rng = self._rng
        drift_std, noise_std, resolution = self._drift_std, self._noise_std, self._resolution
        if dt > 0:
            self._drift += -self._drift * dt / cfg.drift_time_constant + drift_std * np.sqrt(
                dt
            ) * rng.standard_normal(12)
        noisy_wrench = wrench + self._drift + noise_std * rng.standard_normal(12)
        noisy_taxels = taxels + cfg.taxel_noise_std * rng.standard_normal(taxels.shape)
        return (
            np.round(noisy_taxels / cfg.force_resolution) * cfg.force_resolution,
            np.round(noisy_wrench / resolution) * resolution,
        )

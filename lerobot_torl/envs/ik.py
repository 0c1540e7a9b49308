"""Inverse kinematics of the Piper arm to the Pika tool centre point (damped least squares).

Uses an arm-only MuJoCo model compiled from the same Piper numbers as the sim, so it needs no scene
and runs equally for the sim expert, the scripted supervisor, or a real-robot planner.
"""

from __future__ import annotations

import mujoco
import numpy as np

from lerobot_torl.envs.model import ARM_JOINTS, arm_joint_limits, build_model

GRASP_PITCH = 0.65  # rad; the Piper's +-70 deg wrist reaches straight-down grasps only below ~0.11 m


def grasp_rotation(yaw: float, pitch: float = GRASP_PITCH) -> np.ndarray:
    """Tool frame for a pinch whose closing axis (tool y) is horizontal at heading ``yaw + 90 deg``.

    The approach (tool z) points down, tilted by ``pitch`` away from the robot about the closing axis, so
    a vertical cylinder, a bar along the radial direction, or an egg sit flat between the pads whatever the pitch.
    """
    radial = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    y_axis = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    z_axis = np.sin(pitch) * radial - np.cos(pitch) * np.array([0.0, 0.0, 1.0])
    x_axis = np.cross(y_axis, z_axis)
    return np.stack([x_axis, y_axis, z_axis], axis=1)


class PiperKinematics:
    """Forward/inverse kinematics of the tool centre point ``tcp`` (midway between the pads)."""

    def __init__(self) -> None:
        self.model = build_model(with_scene=False)
        self.data = mujoco.MjData(self.model)
        self.site_id = self.model.site("tcp").id
        self.limits = arm_joint_limits()
        self.dof = np.array([self.model.joint(name).dofadr[0] for name in ARM_JOINTS])
        self._jacp = np.zeros((3, self.model.nv))
        self._jacr = np.zeros((3, self.model.nv))

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.data.qpos[:6] = q
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self.site_id].copy(), self.data.site_xmat[self.site_id].reshape(
            3, 3
        ).copy()

    def solve(
        self,
        position: np.ndarray,
        rotation: np.ndarray,
        q_init: np.ndarray,
        iterations: int = 60,
        tolerance: float = 2e-4,
        damping: float = 1e-3,
        orientation_weight: float = 0.3,
    ) -> tuple[np.ndarray, float]:
        """Joint angles reaching ``position``/``rotation`` from ``q_init``; returns (q, position error in m)."""
        q = np.clip(np.asarray(q_init, float).copy(), self.limits[:, 0], self.limits[:, 1])
        err_norm = np.inf
        for _ in range(iterations):
            pos, mat = self.forward(q)
            err_pos = position - pos
            # Orientation error: 0.5 * sum_i (current axis i) x (target axis i), written out (hot loop).
            a, b = mat, rotation
            err_rot = 0.5 * np.array(
                [
                    (a[1] * b[2] - a[2] * b[1]).sum(),
                    (a[2] * b[0] - a[0] * b[2]).sum(),
                    (a[0] * b[1] - a[1] * b[0]).sum(),
                ]
            )
            err_norm = float(np.linalg.norm(err_pos))
            if err_norm < tolerance and np.linalg.norm(err_rot) < 5 * tolerance / 0.05:
                break
            mujoco.mj_comPos(self.model, self.data)
            mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self.site_id)
            jac = np.vstack([self._jacp[:, self.dof], orientation_weight * self._jacr[:, self.dof]])
            err = np.concatenate([err_pos, orientation_weight * err_rot])
            step = jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(6), err)
            step_norm = np.linalg.norm(step)
            if step_norm > 0.3:
                step *= 0.3 / step_norm
            q = np.clip(q + step, self.limits[:, 0], self.limits[:, 1])
        pos, _ = self.forward(q)
        return q, float(np.linalg.norm(position - pos))

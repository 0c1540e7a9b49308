"""Numbers of the Piper arm and Pika gripper that the driver needs (copied here: the package must not
read the shared spec assets at run time). Radians, metres."""

from __future__ import annotations

import math

from lerobot_torl.data.schema import JOINT_NAMES

# rad -> piper_sdk JointCtrl / feedback units (0.001 deg).
MILLIDEG_PER_RAD = 1000.0 * 180.0 / math.pi

# Joint limits stated in piper_sdk's JointCtrl docstring [deg].
SDK_JOINT_LIMITS_DEG = (
    (-150.0, 150.0),
    (0.0, 180.0),
    (-170.0, 0.0),
    (-100.0, 100.0),
    (-70.0, 70.0),
    (-120.0, 120.0),
)
# Joint ranges of the kinematic model (MuJoCo Menagerie agilex_piper, = the sim twin) [rad].
MODEL_JOINT_LIMITS_RAD = (
    (-2.618, 2.618),
    (0.0, 3.14),
    (-2.697, 0.0),
    (-1.832, 1.832),
    (-1.22, 1.22),
    (-3.14, 3.14),
)


def default_joint_limits() -> tuple[list[float], list[float]]:
    """Intersection of the SDK and model tables [rad]: (lower, upper) per joint."""
    lower, upper = [], []
    for (sdk_lo, sdk_hi), (model_lo, model_hi) in zip(
        SDK_JOINT_LIMITS_DEG, MODEL_JOINT_LIMITS_RAD, strict=True
    ):
        lower.append(max(math.radians(sdk_lo), model_lo))
        upper.append(min(math.radians(sdk_hi), model_hi))
    return lower, upper


# Piper's folded transport pose (all joints at zero) is where it can be safely disabled.
REST_POSE_RAD = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

# Pika gripper opening range [m] (vendor: 0 ... ~90 mm).
PIKA_MAX_OPENING_M = 0.09

assert len(JOINT_NAMES) == len(SDK_JOINT_LIMITS_DEG) == len(MODEL_JOINT_LIMITS_RAD)

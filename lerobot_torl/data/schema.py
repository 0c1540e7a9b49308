"""The project's LeRobot v3 dataset schema: one place that names every column, its dtype, shape and units.

Pure Python + numpy on purpose: the robot driver, the sim twin and the dataset tools import it without
torch or lerobot. ``make_features`` returns the dict ``LeRobotDataset.create(features=...)`` expects.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SCHEMA_VERSION = 1
# LeRobot's DatasetInfo drops unknown top-level keys of meta/info.json, but keeps extra keys inside a
# feature entry: the stage label names live in features["stage"]["labels"], the control-source names in
# features["complementary_info.is_intervention"]["labels"], the schema version in features["observation.wrench"].
LABELS_KEY = "labels"
VERSION_KEY = "torl_schema_version"

FPS = 20  # control / logging rate of the paper's rig [paper]
CAMERAS = ("global", "fisheye", "wrist")
JOINT_NAMES = tuple(f"joint_{i}.pos" for i in range(1, 7))
STATE_NAMES = JOINT_NAMES + ("gripper.pos",)  # radians x6, metres of gripper opening
ACTION_NAMES = STATE_NAMES  # absolute joint/gripper targets, same names and units as the state
GRIPPER_INDEX = STATE_NAMES.index("gripper.pos")
PADS = ("left", "right")
WRENCH_AXES = ("fx", "fy", "fz", "tx", "ty", "tz")
WRENCH_NAMES = tuple(f"{pad}.{axis}" for pad in PADS for axis in WRENCH_AXES)
# Where each pad's normal force (its fz, pressing into the object) sits in a wrench row.
PAD_NORMAL_INDICES = tuple(WRENCH_NAMES.index(f"{pad}.fz") for pad in PADS)
# ... and its shear (fx, fy, along the pad's face).
PAD_SHEAR_INDICES = tuple(WRENCH_NAMES.index(f"{pad}.{axis}") for pad in PADS for axis in ("fx", "fy"))
# Feature dtypes that are not numeric columns of the parquet files (cameras, text).
NON_NUMERIC_DTYPES = ("image", "video", "string", "language")
TAXEL_SHAPE = (8, 6, 3)  # rows x cols x (fx, fy, fz) in the pad frame, N
TAXEL_NAMES = ("row", "col", "axis")

STATE_DIM = len(STATE_NAMES)
ACTION_DIM = len(ACTION_NAMES)
WRENCH_DIM = len(WRENCH_NAMES)

# Column keys.
STATE = "observation.state"
WRENCH = "observation.wrench"
ACTION = "action"
IMAGE_PREFIX = "observation.images."
TACTILE_PREFIX = "observation.tactile."
IS_INTERVENTION = "complementary_info.is_intervention"  # LeRobot HIL convention, float32 1.0 = human
STAGE = "stage"
REWARD = "next.reward"
DONE = "next.done"

CONTROL_SOURCES = ("policy", "human")  # value of is_intervention: 0.0 -> policy, 1.0 -> human
DEFAULT_STAGE_LABELS = ("base", "cup_insert", "latch_lock", "egg_grasp", "egg_place")

# Physical plausibility bound for one wrench component; larger values are flagged as outliers
# (Tacta-class fingertip pads saturate well below this).
WRENCH_OUTLIER_FORCE_N = 200.0
WRENCH_OUTLIER_TORQUE_NM = 10.0


def image_key(camera: str) -> str:
    return IMAGE_PREFIX + camera


def tactile_key(pad: str) -> str:
    return TACTILE_PREFIX + pad


def valid_stage_labels(labels) -> bool:
    """Stage label names: at least one, none repeated (a stage column's value indexes them)."""
    return bool(labels) and len(set(labels)) == len(labels)


@dataclass(frozen=True)
class SchemaOptions:
    """What a dataset in the schema carries beyond its fixed columns."""

    cameras: tuple[str, ...] = CAMERAS
    image_shape: tuple[int, int, int] = (96, 128, 3)  # H, W, C
    use_videos: bool = True
    include_taxels: bool = False
    stage_labels: tuple[str, ...] = DEFAULT_STAGE_LABELS
    fps: int = FPS

    def __post_init__(self) -> None:
        unknown = [c for c in self.cameras if c not in CAMERAS]
        if unknown:
            raise ValueError(f"cameras {unknown} are not in the schema; expected a subset of {list(CAMERAS)}")
        if len(self.image_shape) != 3 or self.image_shape[2] != 3:
            raise ValueError(f"image_shape must be (H, W, 3), got {self.image_shape}")
        if not valid_stage_labels(self.stage_labels):
            raise ValueError(
                f"stage_labels must be a non-empty list of unique names, got {self.stage_labels}"
            )


def make_features(options: SchemaOptions = SchemaOptions()) -> dict[str, dict]:
    """LeRobot ``features`` for a dataset in the project schema."""
    features: dict[str, dict] = {}
    for camera in options.cameras:
        features[image_key(camera)] = {
            "dtype": "video" if options.use_videos else "image",
            "shape": tuple(options.image_shape),
            "names": ["height", "width", "channels"],
        }
    features[STATE] = {"dtype": "float32", "shape": (STATE_DIM,), "names": list(STATE_NAMES)}
    features[WRENCH] = {
        "dtype": "float32",
        "shape": (WRENCH_DIM,),
        "names": list(WRENCH_NAMES),
        VERSION_KEY: SCHEMA_VERSION,
    }
    if options.include_taxels:
        for pad in PADS:
            features[tactile_key(pad)] = {
                "dtype": "float32",
                "shape": TAXEL_SHAPE,
                "names": list(TAXEL_NAMES),
            }
    features[ACTION] = {"dtype": "float32", "shape": (ACTION_DIM,), "names": list(ACTION_NAMES)}
    features[IS_INTERVENTION] = {
        "dtype": "float32",
        "shape": (1,),
        "names": ["is_intervention"],
        LABELS_KEY: list(CONTROL_SOURCES),
    }
    features[STAGE] = {
        "dtype": "int64",
        "shape": (1,),
        "names": ["stage"],
        LABELS_KEY: list(options.stage_labels),
    }
    features[REWARD] = {"dtype": "float32", "shape": (1,), "names": ["reward"]}
    features[DONE] = {"dtype": "bool", "shape": (1,), "names": ["done"]}
    return features


def stage_labels_of(features: dict) -> tuple[str, ...]:
    """The stage label names a dataset declares (``features["stage"]["labels"]``)."""
    entry = features.get(STAGE)
    if entry is None or LABELS_KEY not in entry:
        raise KeyError(f"dataset has no '{STAGE}' column with '{LABELS_KEY}' (the stage label names)")
    return tuple(entry[LABELS_KEY])


@dataclass
class Frame:
    """One step in the schema, before it becomes ``LeRobotDataset.add_frame`` input."""

    state: np.ndarray
    wrench: np.ndarray
    action: np.ndarray
    images: dict[str, np.ndarray] = field(default_factory=dict)
    taxels: dict[str, np.ndarray] | None = None
    is_intervention: bool = False
    stage: int = 0
    reward: float = 0.0
    done: bool = False

    def to_lerobot(self, task: str) -> dict:
        frame = {
            STATE: _exact(STATE, self.state, (STATE_DIM,)),
            WRENCH: _exact(WRENCH, self.wrench, (WRENCH_DIM,)),
            ACTION: _exact(ACTION, self.action, (ACTION_DIM,)),
            IS_INTERVENTION: np.array([1.0 if self.is_intervention else 0.0], dtype=np.float32),
            STAGE: np.array([int(self.stage)], dtype=np.int64),
            REWARD: np.array([float(self.reward)], dtype=np.float32),
            DONE: np.array([bool(self.done)], dtype=bool),
            "task": task,
        }
        for camera, image in self.images.items():
            frame[image_key(camera)] = image
        if self.taxels is not None:
            for pad in PADS:
                frame[tactile_key(pad)] = _exact(tactile_key(pad), self.taxels[pad], TAXEL_SHAPE)
        return frame


def _exact(key: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as float32 of exactly ``shape``: reshaping would store a (6, 8, 3) taxel grid as a scrambled (8, 6, 3)."""
    array = np.asarray(value, dtype=np.float32)
    if array.shape != shape:
        names = f" ({', '.join(TAXEL_NAMES)})" if shape == TAXEL_SHAPE else ""
        raise ValueError(f"{key}: got an array of shape {array.shape}, the schema expects {shape}{names}")
    return array

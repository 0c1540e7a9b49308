"""The latch-box tasks: reset distributions, physics randomisation, success and named failure detectors.

Each task reads the world only through ``LatchBoxPhysics`` and the last commanded action, once per
control step, and reports a ``TaskStatus``. Failure names are those of the paper's protocol (TORL-VLA paper, appendix A.1.2).
Stage labels are indices into ``schema.DEFAULT_STAGE_LABELS``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from lerobot_torl.data.schema import DEFAULT_STAGE_LABELS
from lerobot_torl.envs.model import GripperParams
from lerobot_torl.envs.physics import (
    CAT,
    GRIPPER_CATEGORIES,
    STATIC_CATEGORIES,
    LatchBoxPhysics,
    LatchDetent,
    PhysicsParams,
)

STAGE = {name: i for i, name in enumerate(DEFAULT_STAGE_LABELS)}
SETTLE_STEPS = 10  # control steps (0.5 s) an outcome must hold after release to count
UNSAFE_PAD_FORCE = 35.0  # N of fingertip normal force
UNSAFE_CONTACT_FORCE = 25.0  # N between the gripper and the fixed scene

# Every failure name a subtask can report (full_task prefixes them with the subtask: "latch/rebound").
CUP_FAILURES = ("holder_miss", "rim_hangup", "partial_insertion", "large_tilt", "drop", "unsafe_contact")
LATCH_FAILURES = (
    "missed_latch",
    "slip_during_flip",
    "missed_locking_edge",
    "incomplete_lock",
    "rebound",
    "unsafe_force",
)
EGG_FAILURES = ("slip", "drop", "holder_collision", "rolled_out", "excessive_grasp_force", "damaged")
UNDONE_FAILURES = ("dislodged", "rebound", "rolled_out")  # full_task: an earlier subtask's result undone


@dataclass(frozen=True)
class Randomization:
    """Ranges sampled per episode from the seed. ``enabled=False`` gives nominal values (and nominal poses):
    the centre of each range, except the jaw stiffness, whose nominal is the compiled model's (its soft end).

    The jaw ranges are hidden rig variation (docs/sim.md "Does touch matter?"): nothing a camera or the
    joint state shows tells them, so only the fingertips can.
    """

    enabled: bool = True
    start_xy: float = 0.015  # m, half-width of the square start region of the cup and the egg
    latch_start_angle: tuple[float, float] = (1.65, 1.85)  # rad, lever open past upright, resting on its stop
    friction_scale: tuple[float, float] = (0.85, 1.15)
    cup_mass: tuple[float, float] = (0.06, 0.10)
    egg_mass: tuple[float, float] = (0.05, 0.07)
    cup_holder_clearance: tuple[float, float] = (0.002, 0.004)
    detent_stiffness_scale: tuple[float, float] = (0.8, 1.25)
    egg_break_force: tuple[float, float] = (10.0, 14.0)
    jaw_stiffness_scale: tuple[float, float] = (
        1.0,
        7.0,
    )  # x GripperParams.kp: squeeze per mm of over-closing
    jaw_zero_offset: tuple[float, float] = (-0.0015, 0.0015)  # m, opening reading minus true pad gap


@dataclass
class TaskStatus:
    is_success: bool = False
    failure: str | None = None
    stage: int = 0
    contact_window: bool = False  # ground truth: a pad touches the task object (or the gripper a fixed part)


def _uniform(rng: np.random.Generator, bounds: tuple[float, float], enabled: bool) -> float:
    return float(rng.uniform(*bounds)) if enabled else float(np.mean(bounds))


def sample_physics(rng: np.random.Generator, rand: Randomization) -> PhysicsParams:
    stiffness = LatchDetent().stiffness * _uniform(rng, rand.detent_stiffness_scale, rand.enabled)
    return PhysicsParams(
        friction_scale=_uniform(rng, rand.friction_scale, rand.enabled),
        cup_mass=_uniform(rng, rand.cup_mass, rand.enabled),
        egg_mass=_uniform(rng, rand.egg_mass, rand.enabled),
        cup_holder_clearance=_uniform(rng, rand.cup_holder_clearance, rand.enabled),
        detent=LatchDetent(stiffness=stiffness),
        egg_break_force=_uniform(rng, rand.egg_break_force, rand.enabled),
    )


def sample_jaw(rng: np.random.Generator, rand: Randomization, params: PhysicsParams) -> PhysicsParams:
    """``params`` with the hidden jaw parameters drawn (after the placements: a seed's scene looks as before)."""
    scale = float(rng.uniform(*rand.jaw_stiffness_scale)) if rand.enabled else 1.0
    return replace(
        params,
        jaw_stiffness=GripperParams().kp * scale,
        jaw_zero_offset=_uniform(rng, rand.jaw_zero_offset, rand.enabled),
    )


class Subtask:
    """One of cup / latch / egg: placement at reset and a detector evaluated every control step."""

    name: str
    description: str

    def place(self, physics: LatchBoxPhysics, rng: np.random.Generator, rand: Randomization) -> None:
        raise NotImplementedError

    def evaluate(self, physics: LatchBoxPhysics, action: np.ndarray) -> TaskStatus:
        raise NotImplementedError

    def still_done(self, physics: LatchBoxPhysics) -> str | None:
        """After success, the failure name if the result got undone (None while it holds)."""
        return None


def _offset(rng, rand: Randomization) -> np.ndarray:
    return rng.uniform(-rand.start_xy, rand.start_xy, size=2) if rand.enabled else np.zeros(2)


class CoffeeCup(Subtask):
    name = "coffee_cup"
    description = "Pick up the coffee cup and insert it upright into the narrow cup holder, then let go."
    seat_tolerance = 0.003  # m of cup bottom above the holder floor
    tilt_limit = np.deg2rad(5.0)

    def place(self, physics, rng, rand):
        layout = physics.layout
        xy = np.array(layout.cup_start) + _offset(rng, rand)
        physics.set_free_body(physics.cup_qpos, [*xy, layout.cup_half_height + 0.0005])
        self.was_grasped = False
        self.released_steps = 0
        self.hangup_steps = 0

    def _measure(self, physics):
        layout = physics.layout
        bottom = physics.site_pos("cup_bottom")
        seat = physics.site_pos("cup_holder_seat")
        inner = layout.cup_radius + physics.params.cup_holder_clearance
        return {
            "depth": bottom[2] - seat[2],
            "offset": float(np.linalg.norm(bottom[:2] - seat[:2])),
            "inside_radius": inner - layout.cup_radius + 0.001,
            "tilt": physics.body_tilt("cup"),
            "rim_top": seat[2] + layout.cup_holder_depth,
            "bottom_z": bottom[2],
        }

    def evaluate(self, physics, action):
        s = self._measure(physics)
        grasped = physics.pinched("cup")
        touched = physics.gripper_touching("cup")
        self.was_grasped |= grasped
        near_holder = s["offset"] < 0.06
        status = TaskStatus(
            stage=STAGE["cup_insert"] if (grasped or (touched and near_holder)) else STAGE["base"],
            contact_window=touched or physics.force_between(GRIPPER_CATEGORIES, STATIC_CATEGORIES) > 0.05,
        )
        if (
            physics.max_pad_normal_step > UNSAFE_PAD_FORCE
            or physics.force_between(GRIPPER_CATEGORIES, STATIC_CATEGORIES, peak=True) > UNSAFE_CONTACT_FORCE
        ):
            status.failure = "unsafe_contact"
            return status
        if s["tilt"] > np.deg2rad(35):
            status.failure = "large_tilt"
            return status
        inside = s["offset"] < s["inside_radius"] and s["bottom_z"] < s["rim_top"]
        rim_contact = physics.force_between("cup", "cup_holder") > 0.05
        if rim_contact and not inside and s["bottom_z"] > s["rim_top"] - 0.004:
            self.hangup_steps += 1
            if self.hangup_steps >= 2 * SETTLE_STEPS:
                status.failure = "rim_hangup"
                return status
        else:
            self.hangup_steps = 0
        closed_command = action[6] < 2 * physics.layout.cup_radius - 0.002
        if self.was_grasped and not touched:
            if closed_command and not inside and s["bottom_z"] > s["rim_top"]:
                status.failure = "drop"  # lost it in the air without opening the gripper
                return status
            self.released_steps += 1
        else:
            self.released_steps = 0
        if self.released_steps >= SETTLE_STEPS and physics.body_at_rest("cup"):
            if not inside:
                status.failure = "holder_miss"
            elif s["depth"] > 0.005:
                status.failure = "partial_insertion"
            elif s["tilt"] > self.tilt_limit:
                status.failure = "large_tilt"
            elif s["depth"] < self.seat_tolerance:
                status.is_success = True
        return status

    def still_done(self, physics):
        s = self._measure(physics)
        if s["depth"] > 0.005 or s["offset"] > s["inside_radius"] or s["tilt"] > self.tilt_limit:
            return "dislodged"
        return None


class Latch(Subtask):
    name = "latch"
    description = (
        "Grip the latch, flip it toward the locking side and press it past the detent until it locks."
    )
    stage_radius = 0.07  # m of tool-to-bar distance where the latch_lock stage begins

    def place(self, physics, rng, rand):
        # The open stop moves with the sampled start angle: past upright, gravity keeps the lever on it.
        start = _uniform(rng, rand.latch_start_angle, rand.enabled)
        physics.model.jnt_range[physics.latch_joint, 1] = start
        physics.data.qpos[physics.latch_qpos] = start
        self.was_grasped = False
        self.pressed_in = False
        self.free_steps = 0

    def evaluate(self, physics, action):
        detent = physics.params.detent
        angle = physics.latch_angle
        grasped = physics.pinched("latch")
        touched = physics.gripper_touching("latch")
        self.was_grasped |= grasped
        bar = physics.site_pos("latch_bar_center")
        distance = float(np.linalg.norm(physics.tcp_pos - bar))
        near = distance < 0.03
        # The stage starts with the final approach: the reference's grasps go wrong there (the gripper closing
        # short of the bar), so the latch refiner has to be in control before the fingers reach it.
        in_stage = touched or (distance < self.stage_radius and not detent.is_locked(angle))
        status = TaskStatus(stage=STAGE["latch_lock"] if in_stage else STAGE["base"], contact_window=touched)
        if (
            physics.max_pad_normal_step > UNSAFE_PAD_FORCE
            or physics.force_between(GRIPPER_CATEGORIES, STATIC_CATEGORIES, peak=True) > UNSAFE_CONTACT_FORCE
        ):
            status.failure = "unsafe_force"
            return status
        closed_command = action[6] < 2 * physics.layout.latch_bar_radius
        if self.was_grasped and grasped and angle < detent.detent_angle + detent.detent_width:
            self.pressed_in = True
        if (
            near
            and not touched
            and closed_command
            and physics.gripper_opening < physics.layout.latch_closed_past_bar
        ):
            status.failure = (
                "slip_during_flip"
                if self.was_grasped and angle > detent.visually_closed_angle
                else (None if self.was_grasped else "missed_latch")
            )
            if status.failure:
                return status
        if touched:
            self.free_steps = 0
            return status
        if not self.was_grasped:
            return status
        self.free_steps += 1
        if detent.is_locked(angle):
            if self.free_steps >= SETTLE_STEPS:
                status.is_success = True
            return status
        if angle > detent.visually_closed_angle:
            status.failure = (
                "rebound"
                if self.pressed_in
                else ("missed_locking_edge" if self.free_steps >= SETTLE_STEPS else None)
            )
            return status
        if self.free_steps >= SETTLE_STEPS:
            status.failure = "incomplete_lock"
        return status

    def still_done(self, physics):
        return None if physics.params.detent.is_locked(physics.latch_angle) else "rebound"


class Egg(Subtask):
    name = "egg"
    description = "Gently grasp the egg, carry it to the egg holder and release it there without cracking it."
    impact_limit = 15.0  # N between the egg and anything but the pads

    def place(self, physics, rng, rand):
        layout = physics.layout
        xy = np.array(layout.egg_start) + _offset(rng, rand) * 0.5
        cradle = physics.model.body("egg_cradle")
        physics.model.body_pos[cradle.id][:2] = xy  # the cradle moves with the egg's start
        seat = physics.model.site("egg_cradle_seat").pos[2]
        physics.set_free_body(physics.egg_qpos, [*xy, seat + 0.0005])
        self.start_z = seat
        self.was_lifted = False
        self.released_steps = 0
        self.was_in_holder = False
        self.grip_offset = None

    def evaluate(self, physics, action):
        egg = physics.body_pos("egg")
        seat = physics.site_pos("egg_holder_seat")
        offset = float(np.linalg.norm(egg[:2] - seat[:2]))
        grasped = physics.pinched("egg")
        touched = physics.gripper_touching("egg")
        if grasped and egg[2] > self.start_z + 0.01:
            self.was_lifted = True
        in_holder = offset < 0.006 and abs(egg[2] - seat[2]) < 0.005
        near = float(np.linalg.norm(physics.tcp_pos - egg)) < 0.04
        if self.was_lifted and (grasped or not in_holder) and self.released_steps == 0:
            stage = STAGE["egg_place"]
        elif near and not self.was_lifted:
            stage = STAGE["egg_grasp"]
        else:
            stage = STAGE["base"]
        status = TaskStatus(stage=stage, contact_window=touched)
        # The shell cracks when the fingertip normal force on it (pad z, as the sensor reads it) passes the limit.
        if touched and physics.max_pad_normal_step > physics.params.egg_break_force:
            status.failure = "excessive_grasp_force"
            return status
        others = [
            c
            for c in range(len(CAT))
            if c not in (CAT["left_pad"], CAT["right_pad"], CAT["egg"], CAT["none"])
        ]
        if physics.force_between([CAT["egg"]], others, peak=True) > self.impact_limit:
            status.failure = "damaged"
            return status
        if physics.force_between(GRIPPER_CATEGORIES, [CAT["egg_holder"]], peak=True) > 1.0:
            status.failure = "holder_collision"
            return status
        if grasped and self.was_lifted:
            rel = egg - physics.tcp_pos
            if self.grip_offset is None:
                self.grip_offset = rel
            elif np.linalg.norm(rel - self.grip_offset) > 0.012:
                status.failure = "slip"
                return status
        if not self.was_lifted or touched:
            self.released_steps = 0
            return status
        closed_command = action[6] < 2 * physics.layout.egg_radii[0] - 0.002
        if self.released_steps == 0 and closed_command and not in_holder and offset > 0.015:
            status.failure = "drop"
            return status
        self.released_steps += 1
        self.was_in_holder |= in_holder
        if self.was_in_holder and (offset > 0.012 or egg[2] < seat[2] - 0.01):
            status.failure = "rolled_out"
            return status
        if self.released_steps >= SETTLE_STEPS and physics.body_at_rest("egg"):
            if in_holder:
                status.is_success = True
            else:
                status.failure = "drop"
        return status

    def still_done(self, physics):
        egg = physics.body_pos("egg")
        seat = physics.site_pos("egg_holder_seat")
        return None if np.linalg.norm(egg[:2] - seat[:2]) < 0.012 else "rolled_out"


SUBTASKS = {"coffee_cup": CoffeeCup, "latch": Latch, "egg": Egg}
TASKS = ("coffee_cup", "latch", "egg", "full_task")
TASK_DESCRIPTIONS = {
    "coffee_cup": CoffeeCup.description,
    "latch": Latch.description,
    "egg": Egg.description,
    "full_task": "Insert the coffee cup into its holder, then lock the latch, then place the egg in its holder.",
}


@dataclass
class LatchBoxTask:
    """A sequence of subtasks (one for the single tasks, three for ``full_task``)."""

    name: str
    randomization: Randomization = field(default_factory=Randomization)

    def __post_init__(self) -> None:
        if self.name not in TASKS:
            raise ValueError(f"unknown task {self.name!r}; expected one of {list(TASKS)}")
        order = ["coffee_cup", "latch", "egg"] if self.name == "full_task" else [self.name]
        self.subtasks = [SUBTASKS[n]() for n in order]
        self.description = TASK_DESCRIPTIONS[self.name]

    def reset(self, physics: LatchBoxPhysics, rng: np.random.Generator) -> None:
        params = sample_physics(rng, self.randomization)
        # Everything is placed every episode (single tasks too) so the scene always looks the same.
        for name, cls in SUBTASKS.items():
            sub = next((s for s in self.subtasks if s.name == name), None) or cls()
            sub.place(physics, rng, self.randomization)
        physics.apply_params(sample_jaw(rng, self.randomization, params))
        if self.name == "egg" or self.name == "coffee_cup":
            physics.data.qpos[physics.latch_qpos] = 0.0  # latch shut (locked) and out of the way
        self.active = 0
        self.max_fingertip_force = 0.0

    @property
    def active_subtask(self) -> Subtask | None:
        return self.subtasks[self.active] if self.active < len(self.subtasks) else None

    def evaluate(self, physics: LatchBoxPhysics, action: np.ndarray) -> TaskStatus:
        self.max_fingertip_force = max(self.max_fingertip_force, physics.max_pad_normal_step)
        for done in self.subtasks[: self.active]:
            undone = done.still_done(physics)
            if undone:
                prefix = f"{done.name}/" if len(self.subtasks) > 1 else ""
                return TaskStatus(failure=prefix + undone)
        sub = self.active_subtask
        if sub is None:
            return TaskStatus(is_success=True)
        status = sub.evaluate(physics, action)
        if status.failure and len(self.subtasks) > 1:
            status.failure = f"{sub.name}/{status.failure}"
        if status.is_success:
            self.active += 1
            status.is_success = self.active == len(self.subtasks)
        return status

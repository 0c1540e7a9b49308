"""Scripted expert for the latch-box tasks: IK on the Piper kinematics + per-stage, wrench-aware controllers.

It reads the same observation dict the env returns, with the privileged ``environment_state`` (object
poses; ``include_environment_state=True``), and returns the 7 absolute targets. Each subtask is a
generator of actions (approach, grasp to a force measured by the pads, transfer, insert / flip / place,
release, retreat), so a plan reads top to bottom. ``Imperfection`` makes demonstrations varied and
imperfect like teleoperation: waypoint offsets, speed and timing jitter, force errors, action noise.

``force_feedback=False`` is the open-loop oracle of docs/sim.md "Does touch matter?": the same plans with
everything the fingertips tell replaced by the nominal plan (squeeze by a fixed amount, press a fixed depth,
never detect rim contact or the click). It still sees object poses, i.e. what vision could see, so where it
fails and the force-servoing expert succeeds, the outcome depended on touch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import numpy as np

from lerobot_torl.data.schema import PAD_NORMAL_INDICES, PAD_SHEAR_INDICES
from lerobot_torl.envs.ik import PiperKinematics, grasp_rotation
from lerobot_torl.envs.latchbox_env import ENV_STATE_NAMES
from lerobot_torl.envs.model import GripperParams, SceneLayout

DT = 0.05
MAX_TURN_RATE = 1.0  # rad/s of tool heading change
# Squeeze force per metre of over-closing of the compiled jaw; each episode's jaw differs (jaw_stiffness).
GRIPPER_STIFFNESS = GripperParams().kp
GRIP_CLOSE_STEP = 0.0015  # m of opening per step while closing on an object (finer once it pushes back)
# Open-loop latch press (force_feedback=False): the depth below the closed bar pose at which the nominal
# lever (centre of every randomised range) clicks under the force-servoing expert, pressed at its rate.
NOMINAL_PRESS_DEPTH = 0.0045
# N: change of the pads' shear (both fingertips, summed) since the descent began that reads as the cup caught on
# the holder's rim (carrying it reads ~0.5 N; the first rim contacts 1.5-5 N, growing as the tool keeps lowering)
RIM_SHEAR = 2.5
IDX = {name: i for i, name in enumerate(ENV_STATE_NAMES)}


@dataclass(frozen=True)
class Imperfection:
    """How far from perfect the expert is. ``Imperfection.none()`` is the clean expert."""

    position_noise: float = 0.0015  # m, std of a constant offset added to each waypoint
    speed_range: tuple[float, float] = (0.75, 1.25)  # scale on every motion's speed
    pause_probability: float = 0.02  # per step: hesitate for 1-4 steps
    force_error: float = 0.15  # relative std of target grip/press forces
    action_noise: float = 0.002  # rad, per-step joint target noise
    # m, half-width of a uniform offset of the cup grasp point in the horizontal plane, so demonstrations carry
    # off-centre grasps to the holder (the transfer corrects by the measured in-hand offset); 0 = aim at the cup
    cup_grasp_offset: float = 0.0
    # m: the first descent into the cup holder aims this far off the seat (random heading, 0.5-1 x this), so
    # the cup lands on the rim and the demonstration shows the rim contact on the pads, the lift and the retry
    # onto the seat (a teleoperator who feels the cup catch); 0 = aim at the seat
    cup_place_error: float = 0.0
    # lifts and retries after a rim catch felt on the pads; the last descent pushes on while the xy servo slides the
    # cup over the edge (with execution noise most catches go in that way, and retry after retry runs out of time:
    # docs/sim.md); 0 = never lift, as the expert of before 2026-12-18 in effect did
    cup_rim_retries: int = 1

    @staticmethod
    def none() -> "Imperfection":
        return Imperfection(0.0, (1.0, 1.0), 0.0, 0.0, 0.0)


def _pad_normal(wrench: np.ndarray) -> float:
    return float(min(wrench[i] for i in PAD_NORMAL_INDICES))


class ScriptedExpert:
    """``act(obs) -> action``; ``reset(seed)`` before each episode. Works on one env (not batched)."""

    def __init__(
        self,
        task: str,
        imperfection: Imperfection = Imperfection(),
        seed: int | None = None,
        layout: SceneLayout = SceneLayout(),
        force_feedback: bool = True,
    ) -> None:
        self.task = task
        self.imperfection = imperfection
        self.layout = layout
        self.force_feedback = force_feedback
        self.kin = PiperKinematics()
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)
        self._plan: Iterator[np.ndarray] | None = None
        self._q_cmd = None
        self._pause = 0
        self._bias = np.zeros(3)
        self.phase = "start"
        self.subtask = None  # the subtask whose plan is running

    # ------------------------------------------------------------------ public
    def act(self, obs: dict) -> np.ndarray:
        if "environment_state" not in obs:
            raise KeyError(
                "ScriptedExpert needs obs['environment_state'] (make the env with include_environment_state=True)"
            )
        if not self.force_feedback:  # touch-blind: any read of the fingertips fails loudly instead of leaking
            obs = {k: v for k, v in obs.items() if k not in ("wrench", "tactile")}
        self.obs = obs
        if self._q_cmd is None:
            self._q_cmd = np.asarray(obs["agent_pos"][:6], float).copy()
            self._opening = float(obs["agent_pos"][6])
            tool_y = self.kin.forward(self._q_cmd)[1][:, 1]  # grasp_rotation(yaw) has y = (-sin, cos, 0)
            self._yaw = float(np.arctan2(-tool_y[0], tool_y[1]))
            self._plan = self._episode()
        if self._pause > 0:
            self._pause -= 1
            return self._action()
        if self.rng.random() < self.imperfection.pause_probability:
            self._pause = int(self.rng.integers(1, 5))
        try:
            return next(self._plan)
        except StopIteration:
            self._plan = iter(())
            return self._action()

    def replan(self) -> None:
        """Forget the current plan (e.g. after someone else moved the arm); the next ``act`` starts over from the state."""
        self._q_cmd = None

    # ------------------------------------------------------------------ helpers
    @property
    def state(self) -> np.ndarray:
        return np.asarray(self.obs["environment_state"], float)

    def _get(self, *names: str) -> np.ndarray:
        return self.state[[IDX[n] for n in names]]

    def _action(self) -> np.ndarray:
        noise = self.imperfection.action_noise * self.rng.standard_normal(6)
        return np.r_[self._q_cmd + noise, self._opening].astype(np.float32)

    def _speed(self, nominal: float) -> float:
        return nominal * self.rng.uniform(*self.imperfection.speed_range)

    def _jitter(self) -> np.ndarray:
        return self.imperfection.position_noise * self.rng.standard_normal(3)

    def _tcp(self) -> tuple[np.ndarray, np.ndarray]:
        return self.kin.forward(np.asarray(self.obs["agent_pos"][:6], float))

    def _cmd_tcp(self) -> np.ndarray:
        """Where the expert means the tool to be (command minus the learned friction offset)."""
        return self.kin.forward(self._q_cmd)[0] - self._bias

    def move(
        self,
        target,
        yaw: float,
        speed: float = 0.12,
        opening: float | None = None,
        tol: float = 0.004,
        max_steps: int = 40,
        settle: bool = True,
        track: bool = False,
    ) -> Iterator[np.ndarray]:
        """Straight-line tool motion to ``target`` with heading ``yaw``; gripper to ``opening`` on the way.

        Joint friction leaves the real and simulated arm a few mm short of a target, so while settling the
        expert servoes on the measured tool position (as a teleoperator does by eye), keeping the learned
        offset for the next motion. ``track=True`` also servoes sideways along the way (straight-in
        approaches to a grasp, where a few mm off the line means a finger lands on the object).
        """
        target = np.asarray(target, float)
        rotation = grasp_rotation(yaw)
        start = self._cmd_tcp()
        distance = float(np.linalg.norm(target - start))
        yaw_start = self._yaw
        turn = float(np.angle(np.exp(1j * (yaw - yaw_start))))  # shortest way round
        speed = self._speed(speed)
        # Position and heading are interpolated together so no step asks the wrist for a jump.
        n = max(1, int(np.ceil(distance / (speed * DT))), int(np.ceil(abs(turn) / (MAX_TURN_RATE * DT))))
        open_start = self._opening
        direction = (target - start) / max(distance, 1e-9)
        previous = start
        for k in range(1, n + 1):
            point = start + (target - start) * k / n
            if track:
                error = previous - self._tcp()[0]
                lateral = error - direction * (error @ direction)  # lag along the path is expected
                self._bias = np.clip(self._bias + 0.4 * lateral, -0.015, 0.015)
            previous = point
            heading = grasp_rotation(yaw_start + turn * k / n)
            self._q_cmd, _ = self.kin.solve(point + self._bias, heading, self._q_cmd, iterations=20)
            if opening is not None:
                self._opening = open_start + (opening - open_start) * k / n
            yield self._action()
        self._yaw = yaw
        for _ in range(max_steps if settle else 0):
            error = target - self._tcp()[0]
            if np.linalg.norm(error) < tol:
                break
            self._bias = np.clip(self._bias + 0.4 * error, -0.015, 0.015)
            self._q_cmd, _ = self.kin.solve(target + self._bias, rotation, self._q_cmd, iterations=20)
            yield self._action()

    def servo_down(
        self, start, depth: float, yaw: float, xy_error, speed: float = 0.03, max_steps: int = 60
    ) -> Iterator[np.ndarray]:
        """Lower the tool by ``depth`` while servoing the held object's xy onto its goal (``xy_error()``)."""
        rotation = grasp_rotation(yaw)
        point = np.asarray(start, float).copy()
        self._tcp_goal = point
        end_z = point[2] - depth
        speed = self._speed(speed)
        for _ in range(max_steps):
            point[2] = max(end_z, point[2] - speed * DT)
            self._bias[:2] = np.clip(self._bias[:2] + 0.35 * xy_error(), -0.015, 0.015)
            self._q_cmd, _ = self.kin.solve(point + self._bias, rotation, self._q_cmd, iterations=20)
            yield self._action()
            if point[2] <= end_z and abs(self._tcp()[0][2] - end_z) < 0.004:
                break

    def hold(self, steps: int) -> Iterator[np.ndarray]:
        for _ in range(steps):
            yield self._action()

    def set_opening(self, opening: float, steps: int = 6) -> Iterator[np.ndarray]:
        start = self._opening
        for k in range(1, steps + 1):
            self._opening = start + (opening - start) * k / steps
            yield self._action()

    def grip(self, target_force: float, width: float, max_steps: int = 40) -> Iterator[np.ndarray]:
        """Close on an object of ``width`` until both pads read ``target_force`` (N, pad normal).

        Open loop: close at the same rate to the opening that would give ``target_force`` on an object of
        exactly ``width`` in the compiled jaw (``GRIPPER_STIFFNESS``), whatever this episode's jaw is.
        """
        target_force *= max(0.3, 1.0 + self.imperfection.force_error * self.rng.standard_normal())
        yield from self.set_opening(width + 0.004, steps=4)
        if self.force_feedback:
            yield from self._squeeze(target_force, max_steps)
        else:
            squeezed = max(0.0, width - target_force / GRIPPER_STIFFNESS)
            steps = max(1, int(np.ceil((self._opening - squeezed) / GRIP_CLOSE_STEP)))
            yield from self.set_opening(squeezed, steps=steps)
        yield from self.hold(3)

    def _squeeze(self, target_force: float, max_steps: int) -> Iterator[np.ndarray]:
        """Close until both pads read ``target_force``: the squeeze per mm of the jaw is not known."""
        for _ in range(max_steps):
            force = _pad_normal(self.obs["wrench"])
            if force >= target_force:
                break
            # Opening error becomes squeeze force at the gripper's stiffness: close in small steps.
            self._opening = max(
                0.0, self._opening - (GRIP_CLOSE_STEP if force < 0.3 * target_force else 0.0005)
            )
            yield self._action()

    def _holding(
        self, position: np.ndarray, width: float, min_force: float = 1.0, radius: float = 0.03
    ) -> bool:
        """Both pads press on something near ``position``: the object is already in the hand.

        Open loop the fingers' opening stands in for the pads: stopped at about the object's ``width``.
        """
        near = np.linalg.norm(self._tcp()[0] - position) < radius
        if not self.force_feedback:
            return bool(near and abs(float(self.obs["agent_pos"][6]) - width) < 0.003)
        return bool(near and _pad_normal(self.obs["wrench"]) > min_force)

    def clear_up(self, yaw: float, safe_z: float = 0.13) -> Iterator[np.ndarray]:
        """Tool low and empty-handed (e.g. when taking over): rise first so the next motion sweeps over the scene."""
        tcp = self._cmd_tcp()
        if tcp[2] < safe_z:
            yield from self.move(np.r_[tcp[:2], safe_z], yaw, speed=0.08, tol=0.01, max_steps=10)

    def regrip(self, target_force: float, width: float, max_steps: int = 40) -> Iterator[np.ndarray]:
        """Taking over an object someone else holds: set the squeeze to ``target_force`` (N), gently.

        The plan starts at the measured opening, which squeezes nothing: one step in makes the squeeze the
        expert's own before the pads are read. Open loop: the nominal squeeze for an object of ``width``.
        """
        if not self.force_feedback:
            yield from self.set_opening(max(0.0, width - target_force / GRIPPER_STIFFNESS), steps=4)
            return
        self._opening = max(0.0, self._opening - GRIP_CLOSE_STEP)
        yield self._action()
        yield from self._squeeze(target_force, max_steps)

    # ------------------------------------------------------------------ plans
    def _episode(self) -> Iterator[np.ndarray]:
        order = ["coffee_cup", "latch", "egg"] if self.task == "full_task" else [self.task]
        if self.task == "full_task":  # (re)start at the subtask the scene is at
            order = order[min(int(round(self._get("active_subtask")[0])), len(order) - 1) :]
        for name in order:
            self.subtask = name
            self.phase = name
            self._bias = np.zeros(3)  # the friction offset depends on the arm's configuration: relearn it
            yield from getattr(self, f"_{name}")()
        self.subtask = self.phase = "done"
        while True:
            yield self._action()

    def _coffee_cup(self) -> Iterator[np.ndarray]:
        lay = self.layout
        cup = self._get("cup.x", "cup.y", "cup.z")
        yaw = float(np.arctan2(cup[1], cup[0]))
        grasp_height = 0.015  # pads 15 mm above the cup centre: little swing, fingers clear of the holder
        grasp = cup + np.array([0, 0, grasp_height]) + self._jitter() * np.array([1, 1, 0.5])
        # drawn only when on, so every other demonstration keeps its random stream
        if self.imperfection.cup_grasp_offset > 0:
            grasp[:2] += self.rng.uniform(-1, 1, 2) * self.imperfection.cup_grasp_offset
        approach = grasp - 0.06 * grasp_rotation(yaw)[:, 2]
        if not self._holding(cup, 2 * lay.cup_radius, radius=0.05):
            self.phase = "cup/approach"
            yield from self.clear_up(yaw)
            yield from self.move(approach, yaw, opening=2 * lay.cup_radius + 0.025, tol=0.002)
            yield from self.move(grasp, yaw, speed=0.06, track=True)
            self.phase = "cup/grasp"
            yield from self.grip(target_force=8.0, width=2 * lay.cup_radius)
        else:
            yield from self.regrip(8.0, width=2 * lay.cup_radius)
        seat = self._get("cup_holder.x", "cup_holder.y", "cup_holder.z")
        holder_top = seat[2] + lay.cup_holder_depth
        lift_z = holder_top + 0.035 + lay.cup_half_height + grasp_height  # clear the rim despite arm sag
        self.phase = "cup/lift"
        tcp = self._cmd_tcp()
        yield from self.move([tcp[0], tcp[1], lift_z], yaw, speed=0.08)
        hyaw = float(np.arctan2(seat[1], seat[0]))
        # drawn only when on, so every other demonstration keeps its random stream
        miss = np.zeros(2)
        if self.imperfection.cup_place_error > 0:
            heading = self.rng.uniform(-np.pi, np.pi)
            miss = (
                self.rng.uniform(0.5, 1.0)
                * self.imperfection.cup_place_error
                * np.r_[np.cos(heading), np.sin(heading)]
            )
        for attempt in range(self.imperfection.cup_rim_retries + 1):
            aim = seat[:2] + (miss if attempt == 0 else 0.0)
            cup = self._get("cup.x", "cup.y", "cup.z")
            tcp_now = self._tcp()[0]
            offset = (cup - tcp_now)[:2]  # where the cup axis sits relative to the tool, as held
            above = np.r_[seat[:2] - offset, lift_z]
            self.phase = "cup/transfer"
            yield from self.move(above, hyaw, speed=0.10, tol=0.002)
            cup = self._get("cup.x", "cup.y", "cup.z")
            correction = aim - cup[:2]
            above = above + np.r_[correction, 0.0]
            yield from self.move(above, hyaw, speed=0.03, tol=0.0015)
            self.phase = "cup/insert"
            cup_bottom = self._cup_bottom()
            hung = False
            # Without the pads a cup caught on the rim looks like one going in; the last descent pushes on.
            feel_rim = self.force_feedback and attempt < self.imperfection.cup_rim_retries
            if feel_rim:  # the shear of the carried cup (its weight, the sensors' bias)
                carried_shear = self.obs["wrench"][list(PAD_SHEAR_INDICES)].copy()
            for action in self.servo_down(
                above, cup_bottom[2] - (seat[2] - 0.003), hyaw, lambda aim=aim: aim - self._cup_bottom()[:2]
            ):
                yield action
                if not feel_rim:
                    continue
                bottom = self._cup_bottom()
                # Rim contact shows as shear along the pads (the cup pushed up in the grasp) before depth.
                shear = np.abs(self.obs["wrench"][list(PAD_SHEAR_INDICES)] - carried_shear).sum()
                if shear > RIM_SHEAR and bottom[2] > seat[2] + 0.015:
                    hung = True
                    break
            if not hung:
                break
            self.phase = "cup/retry"
            yield from self.move(above, hyaw, speed=0.05)
        self.phase = "cup/straighten"
        # The cup can rotate a little between the pads while sliding in; stand it upright before letting go
        # (the holder floor and walls hold the bottom, so moving the tool moves the top).
        for _ in range(20):
            axis = self._cup_axis()
            if np.linalg.norm(axis[:2]) < np.sin(np.deg2rad(1.0)):
                break
            self._bias[:2] = np.clip(self._bias[:2] - 0.5 * axis[:2] * (2 * lay.cup_half_height), -0.02, 0.02)
            self._q_cmd, _ = self.kin.solve(
                self._tcp_goal + self._bias, grasp_rotation(hyaw), self._q_cmd, iterations=20
            )
            yield self._action()
        self.phase = "cup/release"
        yield from self.set_opening(2 * lay.cup_radius + 0.025, steps=6)
        yield from self.hold(3)
        tcp = self._cmd_tcp()
        yield from self.move(
            tcp - 0.07 * grasp_rotation(hyaw)[:, 2] + np.array([0, 0, 0.03]), hyaw, speed=0.10
        )
        yield from self.hold(12)

    def _cup_axis(self) -> np.ndarray:
        w, x, y, z = self._get("cup.qw", "cup.qx", "cup.qy", "cup.qz")
        return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])

    def _cup_bottom(self) -> np.ndarray:
        return self._get("cup.x", "cup.y", "cup.z") - self.layout.cup_half_height * self._cup_axis()

    def _latch(self) -> Iterator[np.ndarray]:
        hinge = self._get("latch_hinge.x", "latch_hinge.y", "latch_hinge.z")
        bar = self._get("latch_bar.x", "latch_bar.y", "latch_bar.z")
        angle = float(self._get("latch.angle")[0])
        yaw = 0.0
        # Bar position in the hinge's y-z plane as a function of the lever angle (hinge axis = -x).
        rel = bar - hinge
        c, s = np.cos(angle), np.sin(angle)
        closed = np.array([rel[1] * c - rel[2] * s, rel[1] * s + rel[2] * c])  # undo the rotation

        def bar_at(theta: float) -> np.ndarray:
            ct, st = np.cos(theta), np.sin(theta)
            return hinge + np.array(
                [rel[0], closed[0] * ct + closed[1] * st, -closed[0] * st + closed[1] * ct]
            )

        grip_point = bar_at(angle) + np.array([0, 0, 0.003]) + self._jitter() * np.array([0.5, 0.3, 0.3])
        approach = grip_point - 0.05 * grasp_rotation(yaw)[:, 2]
        if not self._holding(bar, 2 * self.layout.latch_bar_radius, radius=0.02):
            self.phase = "latch/approach"
            if self._opening < 0.02:  # taking over a gripper shut beside the bar: open before moving away
                yield from self.set_opening(0.028, steps=2)
            yield from self.clear_up(yaw)
            yield from self.move(approach, yaw, opening=0.028, tol=0.0015)
            yield from self.move(grip_point, yaw, speed=0.05, tol=0.002, track=True)
            self.phase = "latch/grasp"
            yield from self.grip(target_force=8.0, width=2 * self.layout.latch_bar_radius)
        else:
            yield from self.regrip(8.0, width=2 * self.layout.latch_bar_radius)
        self.phase = "latch/flip"
        theta = angle
        step = 0.6 * DT * self.rng.uniform(*self.imperfection.speed_range)
        while theta > 0.12:
            theta = max(0.12, theta - step)
            point = bar_at(theta) + np.array([0, 0, 0.003])
            self._q_cmd, _ = self.kin.solve(
                point + self._bias, grasp_rotation(yaw), self._q_cmd, iterations=20
            )
            yield self._action()
        self.phase = "latch/press"
        # Press along the closing arc and past it; stop when the lever clicks (force drop) or after a limit.
        # Open loop: press to the nominal depth (no click to feel), still stopping if the lever is seen down.
        max_depth = 0.02 if self.force_feedback else NOMINAL_PRESS_DEPTH
        peak = 0.0
        depth = 0.0
        for _ in range(40):
            depth = min(depth + 0.0015, max_depth)
            point = bar_at(0.0) + np.array([0, 0, 0.003 - depth])
            self._q_cmd, _ = self.kin.solve(
                point + self._bias, grasp_rotation(yaw), self._q_cmd, iterations=20
            )
            yield self._action()
            lever_down = float(self._get("latch.angle")[0]) < 0.03
            if not self.force_feedback:
                if lever_down or depth >= max_depth:
                    break
                continue
            press = abs(self.obs["wrench"][0]) + abs(self.obs["wrench"][6])
            peak = max(peak, press)
            clicked = peak > 2.0 and press < 0.5 * peak
            if clicked or lever_down:
                break
        yield from self.hold(4)
        self.phase = "latch/release"
        yield from self.set_opening(0.03, steps=5)
        tcp = self._cmd_tcp()
        yield from self.move(tcp - 0.06 * grasp_rotation(yaw)[:, 2] + np.array([0, 0, 0.02]), yaw, speed=0.08)
        yield from self.hold(12)

    def _egg(self) -> Iterator[np.ndarray]:
        lay = self.layout
        egg = self._get("egg.x", "egg.y", "egg.z")
        yaw = float(np.arctan2(egg[1], egg[0]))
        grasp = egg + self._jitter() * np.array([0.7, 0.7, 0.5])
        approach = grasp - 0.06 * grasp_rotation(yaw)[:, 2]
        if not self._holding(egg, 2 * lay.egg_radii[0], min_force=0.8):
            self.phase = "egg/approach"
            yield from self.clear_up(yaw)
            yield from self.move(approach, yaw, opening=2 * lay.egg_radii[0] + 0.02, tol=0.002)
            yield from self.move(grasp, yaw, speed=0.05, tol=0.003, track=True)
            self.phase = "egg/grasp"
            yield from self.grip(target_force=3.0, width=2 * lay.egg_radii[0])
        else:
            yield from self.regrip(3.0, width=2 * lay.egg_radii[0])
        self.phase = "egg/lift"
        tcp = self._cmd_tcp()
        cradle = self._get("egg_cradle.x", "egg_cradle.y", "egg_cradle.z")
        carry_z = max(tcp[2], cradle[2] + 0.045)
        yield from self.move([tcp[0], tcp[1], carry_z], yaw, speed=0.06)
        seat = self._get("egg_holder.x", "egg_holder.y", "egg_holder.z")
        hyaw = float(np.arctan2(seat[1], seat[0]))
        egg = self._get("egg.x", "egg.y", "egg.z")
        offset = egg - self._tcp()[0]
        self.phase = "egg/transfer"
        above = np.r_[seat[:2] - offset[:2], carry_z]
        yield from self.move(above, hyaw, speed=0.08, tol=0.002)
        egg = self._get("egg.x", "egg.y", "egg.z")
        above = above + np.r_[seat[:2] - egg[:2], 0.0]
        yield from self.move(above, hyaw, speed=0.03, tol=0.0015)
        self.phase = "egg/place"
        egg = self._get("egg.x", "egg.y", "egg.z")
        down = above - np.array([0, 0, egg[2] - seat[2] - 0.002])
        yield from self.move(down, hyaw, speed=0.025, tol=0.002, max_steps=20)
        self.phase = "egg/release"
        yield from self.set_opening(2 * lay.egg_radii[0] + 0.02, steps=6)
        yield from self.hold(3)
        tcp = self._cmd_tcp()
        yield from self.move(
            tcp - 0.06 * grasp_rotation(hyaw)[:, 2] + np.array([0, 0, 0.02]), hyaw, speed=0.08
        )
        yield from self.hold(12)

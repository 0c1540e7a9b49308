"""Runtime side of the latch-box model: the control-step loop, the latch detent, contact bookkeeping.

Kept apart from the model builder (what exists) and the tasks (what counts as success): this is how the
world behaves. One control step (50 ms at 20 Hz) is ``n_substeps`` physics steps; the latch detent torque
and the sensor sampling run between physics steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from lerobot_torl.envs.model import ARM_JOINTS, PADS, GripperParams, SceneLayout, build_model
from lerobot_torl.envs.sensing import PadSensors, SensorRealism, SensorStream

# Contact categories: geoms are grouped so a control step can summarise "who pushes whom, how hard".
CATEGORIES = (
    "none",
    "left_pad",
    "right_pad",
    "gripper",
    "table",
    "cup_holder",
    "latch_box",
    "egg_holder",
    "egg_cradle",
    "cup",
    "egg",
    "latch",
)
CAT = {name: i for i, name in enumerate(CATEGORIES)}
STATIC_CATEGORIES = [CAT[n] for n in ("table", "cup_holder", "latch_box", "egg_holder", "egg_cradle")]
GRIPPER_CATEGORIES = [CAT[n] for n in ("left_pad", "right_pad", "gripper")]


@dataclass(frozen=True)
class LatchDetent:
    """Torque profile of the latch hinge (angle 0 = lying closed on the lid, positive = opening).

    Below ``detent_angle`` a snap spring pulls the lever shut: it is locked. Between ``detent_angle`` and
    ``detent_angle + detent_width`` a stiff spring pushes it back open: pressing in without crossing the
    detent and letting go leaves the lever visually closed but unlocked (or throws it back open: rebound).
    The force at the fingertip needed to click is about stiffness * width / lever length.
    """

    detent_angle: float = 0.10  # rad
    detent_width: float = 0.07  # rad
    stiffness: float = 5.0  # N*m/rad inside the detent band
    snap_torque: float = 0.12  # N*m pulling a locked lever shut
    visually_closed_angle: float = 0.35  # rad; below this the lever looks shut

    def torque(self, angle: float) -> float:
        if angle < self.detent_angle:
            return -self.snap_torque * min(1.0, (self.detent_angle - angle) / 0.01 + 0.3)
        if angle < self.detent_angle + self.detent_width:
            return self.stiffness * (self.detent_angle + self.detent_width - angle)
        return 0.0

    def is_locked(self, angle: float) -> bool:
        return angle < self.detent_angle


@dataclass
class PhysicsParams:
    """Per-episode physical parameters (randomised from the seed by the task, see ``randomize``)."""

    friction_scale: float = 1.0
    cup_mass: float = 0.08
    egg_mass: float = 0.06
    cup_holder_clearance: float = 0.003
    detent: LatchDetent = field(default_factory=LatchDetent)
    egg_break_force: float = 12.0  # N of fingertip normal force
    # The jaw as a force source: squeeze per metre of over-closing, and how far the opening reading is off
    # (true pad gap = reading - jaw_zero_offset). Neither shows in the images nor in the state.
    jaw_stiffness: float = GripperParams().kp  # N/m
    jaw_zero_offset: float = 0.0  # m


class LatchBoxPhysics:
    """The compiled model plus everything that runs between physics steps."""

    def __init__(
        self,
        layout: SceneLayout = SceneLayout(),
        realism: SensorRealism = SensorRealism(),
        timestep: float = 0.0025,
        control_dt: float = 0.05,
        image_size: tuple[int, int] = (96, 128),
    ) -> None:
        n_substeps = control_dt / timestep
        if abs(n_substeps - round(n_substeps)) > 1e-6:
            raise ValueError(f"control_dt {control_dt} must be a multiple of timestep {timestep}")
        self.layout = layout
        self.model = build_model(layout=layout, timestep=timestep, image_size=image_size)
        self.data = mujoco.MjData(self.model)
        self.n_substeps = int(round(n_substeps))
        self.control_dt = control_dt
        self.params = PhysicsParams()
        self.sensors = PadSensors(self.model)
        self.stream = SensorStream(self.sensors, realism)
        m = self.model
        self.arm_qpos = np.array([m.joint(j).qposadr[0] for j in ARM_JOINTS])
        self.finger_qpos = np.array([m.joint(f"gripper_{s}_slide").qposadr[0] for s in ("left", "right")])
        self.latch_joint = m.joint("latch_hinge").id
        self.latch_qpos = m.joint("latch_hinge").qposadr[0]
        self.latch_dof = m.joint("latch_hinge").dofadr[0]
        self.cup_qpos = m.joint("cup_free").qposadr[0]
        self.egg_qpos = m.joint("egg_free").qposadr[0]
        self.cup_body, self.egg_body = m.body("cup").id, m.body("egg").id
        self.tcp_site = m.site("tcp").id
        self.geom_category = self._categorise_geoms()
        self.cup_holder_walls = [g for g in range(m.ngeom) if m.geom(g).name.startswith("cup_holder_wall_")]
        self._wall_angles = np.array(
            [np.arctan2(m.geom_pos[g][1], m.geom_pos[g][0]) for g in self.cup_holder_walls]
        )
        self._wall_half_thickness = m.geom_size[self.cup_holder_walls[0]][0]
        self._base_friction = m.geom_friction.copy()
        self._base_mass = m.body_mass.copy()
        self._base_inertia = m.body_inertia.copy()
        self._jaw = m.actuator("gripper").id
        self._base_jaw_gain = m.actuator_gainprm[self._jaw].copy()
        self._base_jaw_bias = m.actuator_biasprm[self._jaw].copy()
        self._pads = [m.body(f"{side}_pad").id for side in PADS]
        self._base_pad_pos = m.body_pos[self._pads].copy()
        self.pair_force = np.zeros((len(CATEGORIES), len(CATEGORIES)))
        self.pair_force_max = np.zeros_like(self.pair_force)
        self.max_pad_normal_step = 0.0

    def _categorise_geoms(self) -> np.ndarray:
        m = self.model
        prefixes = [
            ("left_pad", "left_pad"),
            ("right_pad", "right_pad"),
            ("gripper", "gripper"),
            ("table", "table"),
            ("cup_holder", "cup_holder"),
            ("latch_box", "latch_box"),
            ("latch_keeper", "latch_box"),
            ("egg_holder", "egg_holder"),
            ("egg_cradle", "egg_cradle"),
            ("cup", "cup"),
            ("egg", "egg"),
            ("latch", "latch"),
        ]
        category = np.zeros(m.ngeom, dtype=int)
        for g in range(m.ngeom):
            name = m.geom(g).name
            for prefix, cat in prefixes:
                if name.startswith(prefix):
                    category[g] = CAT[cat]
                    break
        return category

    # ----------------------------------------------------------------- episode setup
    def apply_params(self, params: PhysicsParams) -> None:
        """Write per-episode parameters into the model (no recompile: walls move, masses rescale)."""
        m = self.model
        self.params = params
        m.geom_friction[:] = self._base_friction
        m.geom_friction[:, 0] *= params.friction_scale
        for body, mass in ((self.cup_body, params.cup_mass), (self.egg_body, params.egg_mass)):
            m.body_mass[body] = mass  # set from the compiled values, never compounded across episodes
            m.body_inertia[body] = self._base_inertia[body] * (mass / self._base_mass[body])
        radius = self.layout.cup_radius + params.cup_holder_clearance + self._wall_half_thickness
        for g, phi in zip(self.cup_holder_walls, self._wall_angles):
            m.geom_pos[g][:2] = radius * np.cos(phi), radius * np.sin(phi)
        # Jaw gains scale from the compiled ones; damping with the square root keeps the fingers' damping ratio.
        ratio = params.jaw_stiffness / self._base_jaw_gain[0]
        m.actuator_gainprm[self._jaw] = self._base_jaw_gain * np.r_[ratio, np.ones(9)]
        m.actuator_biasprm[self._jaw] = self._base_jaw_bias * np.r_[1.0, ratio, np.sqrt(ratio), np.ones(7)]
        # A zero offset is thicker (or thinner) pads: each contact surface moves half of it toward the middle,
        # along the finger's opening axis (left finger +y), so the opening reading no longer is the gap.
        for k, (body, sign) in enumerate(zip(self._pads, (1.0, -1.0))):
            m.body_pos[body] = self._base_pad_pos[k] - np.array([0.0, sign * params.jaw_zero_offset / 2, 0.0])

    def reset(self, arm_q: np.ndarray, gripper_opening: float, rng: np.random.Generator) -> None:
        """Put the robot at ``arm_q`` (objects are placed by the task afterwards, then ``settle``)."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self.arm_qpos] = arm_q
        self.data.qpos[self.finger_qpos] = gripper_opening / 2
        self.data.ctrl[:6] = arm_q
        self.data.ctrl[6] = gripper_opening
        self._rng = rng

    def settle(self) -> None:
        mujoco.mj_forward(self.model, self.data)
        self.stream.reset(self.data, self._rng)
        self.pair_force[:] = 0
        self.pair_force_max[:] = 0
        self.max_pad_normal_step = 0.0

    # ----------------------------------------------------------------- stepping
    def step(self, ctrl: np.ndarray) -> None:
        """One control step: hold ``ctrl`` for ``n_substeps`` physics steps."""
        m, d = self.model, self.data
        d.ctrl[:] = ctrl
        self.pair_force_max[:] = 0
        self.max_pad_normal_step = 0.0
        detent = self.params.detent
        sensor_off = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        for _ in range(self.n_substeps):
            d.qfrc_applied[self.latch_dof] = detent.torque(d.qpos[self.latch_qpos])
            # The 96 taxel sensors are only evaluated on the physics step a sample is taken after (~15% faster).
            if self.stream.due_after(d.time + m.opt.timestep):
                m.opt.disableflags &= ~sensor_off
            else:
                m.opt.disableflags |= sensor_off
            mujoco.mj_step(m, d)
            # Contact bookkeeping runs with the fingertip sensor (100 Hz): peaks are seen at the sensor's rate.
            if self.stream.maybe_sample(d):
                self._update_contacts()
                normal = self.stream.clean_wrench[[2, 8]].max()
                self.max_pad_normal_step = max(self.max_pad_normal_step, float(normal))
        m.opt.disableflags &= ~sensor_off
        self._update_contacts()

    def _update_contacts(self) -> None:
        d = self.data
        self.pair_force[:] = 0
        if d.ncon:
            contacts = d.contact
            address = contacts.efc_address[: d.ncon]
            valid = address >= 0
            if valid.any():
                geoms = contacts.geom[: d.ncon][valid]
                normal = d.efc_force[address[valid]]  # elliptic cones: first row is the normal force
                cat = self.geom_category[geoms]
                np.add.at(self.pair_force, (cat[:, 0], cat[:, 1]), normal)
                self.pair_force += self.pair_force.T.copy()
                np.maximum(self.pair_force_max, self.pair_force, out=self.pair_force_max)

    # ----------------------------------------------------------------- readouts
    def force_between(self, a: str | list[int], b: str | list[int], peak: bool = False) -> float:
        table = self.pair_force_max if peak else self.pair_force
        rows = [CAT[a]] if isinstance(a, str) else a
        cols = [CAT[b]] if isinstance(b, str) else b
        return float(table[np.ix_(rows, cols)].sum())

    def touching(self, pad: str, obj: str, threshold: float = 0.05) -> bool:
        return self.force_between(f"{pad}_pad", obj) > threshold

    def pinched(self, obj: str) -> bool:
        return self.touching("left", obj) and self.touching("right", obj)

    def gripper_touching(self, obj: str, threshold: float = 0.05) -> bool:
        return self.force_between(GRIPPER_CATEGORIES, [CAT[obj]]) > threshold

    @property
    def arm_q(self) -> np.ndarray:
        return self.data.qpos[self.arm_qpos].copy()

    @property
    def gripper_opening(self) -> float:
        return float(self.data.qpos[self.finger_qpos].sum())

    @property
    def latch_angle(self) -> float:
        return float(self.data.qpos[self.latch_qpos])

    def body_pos(self, name: str) -> np.ndarray:
        return self.data.body(name).xpos.copy()

    def site_pos(self, name: str) -> np.ndarray:
        return self.data.site(name).xpos.copy()

    def body_tilt(self, name: str) -> float:
        """Angle between the body's z axis and world z (rad)."""
        zz = self.data.body(name).xmat[8]
        return float(np.arccos(np.clip(zz, -1.0, 1.0)))

    def body_speed(self, name: str) -> float:
        """Linear speed of the body's frame (m/s)."""
        return float(np.linalg.norm(self._body_velocity(name)[3:]))

    def body_at_rest(self, name: str, linear: float = 0.01, angular: float = 0.1) -> bool:
        vel = self._body_velocity(name)
        return bool(np.linalg.norm(vel[3:]) < linear and np.linalg.norm(vel[:3]) < angular)

    def _body_velocity(self, name: str) -> np.ndarray:
        vel = np.zeros(6)  # (angular, linear), world-aligned
        mujoco.mj_objectVelocity(
            self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, self.model.body(name).id, vel, 0
        )
        return vel

    @property
    def tcp_pos(self) -> np.ndarray:
        return self.data.site_xpos[self.tcp_site].copy()

    def set_free_body(self, qpos_adr: int, pos, quat=(1.0, 0.0, 0.0, 0.0)) -> None:
        self.data.qpos[qpos_adr : qpos_adr + 3] = pos
        self.data.qpos[qpos_adr + 3 : qpos_adr + 7] = quat

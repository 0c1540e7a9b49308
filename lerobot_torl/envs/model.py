"""MjSpec model of the Piper + Pika rig and the latch-box scene, from primitives only.

The arm uses the published Piper numbers copied into ``piper_kinematics.json`` (package data) (Menagerie /
piper_description, MIT). The Pika-like gripper, the tactile fingertips (one box geom per taxel, each
with its own contact force sensor) and the latch box are built here. No meshes: the model is small and fast to
compile. Names follow the robot: ``joint1..joint6``, ``gripper_left_finger``, ``left_pad``, ``left_pad_tx_3_2``,
cameras ``global``, ``wrist``, ``fisheye``.

Collision groups (contype / conaffinity bits) keep the contact search small:
STATIC (table, holders, box) collides with OBJECT and GRIPPER; OBJECT (cup, egg) with everything;
LATCH (the hinged lever) only with the GRIPPER (the box top is modelled by the hinge range);
arm link geoms are visual only (they never reach the workspace in these tasks).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import resources

import mujoco
import numpy as np

STATIC, OBJECT, GRIPPER, LATCH = 1, 2, 4, 8

PADS = ("left", "right")
TAXEL_ROWS, TAXEL_COLS = 8, 6
PAD_LENGTH = 0.021  # along the finger (rows), m
PAD_WIDTH = 0.0185  # across the finger (cols), m
TAXEL_HALF_THICKNESS = 0.001

ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 7))
GRIPPER_MAX_OPENING = 0.09  # Pika: 0-90 mm between the pads
CAMERAS = ("global", "wrist", "fisheye")
# Rolling resistance of the egg (MuJoCo rolling friction: a lever arm, m; torque = 2 mm x normal force), an
# effective value: c_rr = 0.002 / 0.021 ~ 0.1 lumps the shell-on-table resistance with the real egg's asymmetry, which
# makes it roll in a circle about its pointed end and rock to rest (docs/sim.md "Egg rolling resistance").
EGG_ROLLING_FRICTION = 0.002


def load_piper_kinematics() -> dict:
    """The Piper numbers shipped with the package (never read from /work/shared at run time)."""
    text = resources.files("lerobot_torl.envs").joinpath("piper_kinematics.json").read_text()
    return json.loads(text)


def arm_joint_limits(kin: dict | None = None) -> np.ndarray:
    """(6, 2) joint limits: intersection of the model ranges and the SDK command limits."""
    kin = kin or load_piper_kinematics()
    by_joint = {link["joint"]["name"]: link["joint"]["range"] for link in kin["links"] if link["joint"]}
    limits = []
    for name in ARM_JOINTS:
        lo, hi = by_joint[name]
        sdk_lo, sdk_hi = np.deg2rad(kin["sdk_joint_limits_deg"][name])
        limits.append((max(lo, sdk_lo), min(hi, sdk_hi)))
    return np.array(limits)


@dataclass(frozen=True)
class GripperParams:
    """Pika-like parallel jaw. The tendon force is the squeeze force each pad applies."""

    kp: float = 600.0  # N/m of opening error
    kv: float = 12.0  # N s/m
    grip_force_limit: float = 40.0  # N, actuator force range (Pika-class grippers ~ 40 N)
    finger_mass: float = 0.04


@dataclass(frozen=True)
class SceneLayout:
    """Where things are on the table (world frame: robot base at the origin, table top z = 0)."""

    cup_start: tuple[float, float] = (0.22, 0.20)
    cup_radius: float = 0.022
    cup_half_height: float = 0.045
    cup_holder: tuple[float, float] = (0.31, 0.16)
    cup_holder_depth: float = 0.04
    cup_holder_clearance: float = 0.003  # radial gap; randomised per episode by moving the walls
    latch_box: tuple[float, float] = (0.37, 0.0)
    latch_box_half: tuple[float, float, float] = (0.05, 0.05, 0.03)
    latch_lever_length: float = 0.07
    latch_bar_offset: float = 0.015  # bar height above the lever plate (posts)
    latch_bar_radius: float = 0.005
    latch_bar_half_length: float = 0.019  # along the hinge axis
    egg_start: tuple[float, float] = (0.22, -0.20)
    egg_holder: tuple[float, float] = (0.31, -0.16)
    egg_radii: tuple[float, float, float] = (0.021, 0.021, 0.028)
    egg_ring_radius: float = 0.015
    egg_ring_height: float = 0.02

    @property
    def latch_closed_past_bar(self) -> float:
        """Gripper opening (m) below which the fingers have closed past the latch bar: nothing is between them."""
        return 2 * self.latch_bar_radius - 0.003


def _quat_from_mat(mat: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.asarray(mat, dtype=float).reshape(9))
    return quat


def lookat_quat(pos, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera quaternion looking from pos to target (MuJoCo cameras look along -z, image up = +y)."""
    forward = np.asarray(target, float) - np.asarray(pos, float)
    forward /= np.linalg.norm(forward)
    z_axis = -forward
    x_axis = np.cross(up, z_axis)
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(z_axis, x_axis)
    return _quat_from_mat(np.stack([x_axis, y_axis, z_axis], axis=1))


def _add_piper_arm(spec: mujoco.MjSpec, kin: dict) -> mujoco.MjsBody:
    defaults = kin["joint_defaults"]
    gains = kin["position_actuators"]
    links = kin["links"]
    child_pos = {link["parent"]: np.array(link["pos"]) for link in links if link["parent"]}
    bodies = {}
    parent = spec.worldbody
    arm_rgba = [0.85, 0.85, 0.88, 1]
    for link in links:
        body = (bodies[link["parent"]] if link["parent"] else parent).add_body(
            name=link["body"], pos=link["pos"], quat=link["quat"], gravcomp=1.0
        )
        inertial = link["inertial"]
        body.ipos = inertial["pos"]
        body.iquat = inertial["quat"]
        body.mass = inertial["mass"]
        body.inertia = inertial["diaginertia"]
        body.explicitinertial = True
        if link["joint"]:
            joint = link["joint"]
            body.add_joint(
                name=joint["name"],
                type=mujoco.mjtJoint.mjJNT_HINGE,
                axis=joint["axis"],
                range=joint["range"],
                limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                frictionloss=defaults["frictionloss"],
                armature=defaults["armature"],
            )
        # Visual capsule from this link's origin to its child's origin (or a stub): looks like an arm.
        end = child_pos.get(link["body"])
        if end is not None and np.linalg.norm(end) > 1e-3:
            body.add_geom(
                name=f"{link['body']}_shell",
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                size=[0.028, 0, 0],
                fromto=[0, 0, 0, *end],
                contype=0,
                conaffinity=0,
                rgba=arm_rgba,
                group=1,
            )
        else:
            body.add_geom(
                name=f"{link['body']}_shell",
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                size=[0.032, 0.03, 0],
                pos=[0, 0, 0.03 if link["body"] == "base_link" else 0],
                contype=0,
                conaffinity=0,
                rgba=[0.25, 0.25, 0.28, 1] if link["body"] == "base_link" else arm_rgba,
                group=1,
            )
        bodies[link["body"]] = body
    for name in ARM_JOINTS:
        gain = gains[name]
        spec.add_actuator(
            name=name,
            target=name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            gainprm=[gain["kp"]] + [0] * 9,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            biasprm=[0, -gain["kp"], -gain["kv"]] + [0] * 7,
            forcerange=gains["forcerange"],
            forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            ctrlrange=_ctrl_range(kin, name),
            ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )
    return bodies["link6"]


def _ctrl_range(kin: dict, joint_name: str) -> list[float]:
    limits = arm_joint_limits(kin)
    return list(limits[ARM_JOINTS.index(joint_name)])


def _add_fingertip_pad(finger: mujoco.MjsBody, side: str, y_surface: float, z_center: float, inward: float):
    """A welded pad whose frame is the sensor frame: x along the finger (rows), z into the pad.

    The pad origin sits on the contact surface; a force pressing the pad reads +z (force applied by the
    object on the pad, the Tacta convention). ``inward`` is +1 when pad z = gripper +y.
    """
    x_pad = np.array([0.0, 0.0, 1.0])
    z_pad = np.array([0.0, inward, 0.0])
    y_pad = np.cross(z_pad, x_pad)
    pad = finger.add_body(
        name=f"{side}_pad",
        pos=[0, y_surface, z_center],
        quat=_quat_from_mat(np.stack([x_pad, y_pad, z_pad], 1)),
        gravcomp=1.0,
    )
    pad.add_site(name=f"{side}_pad_ft", size=[0.002, 0, 0], rgba=[1, 0, 0, 0.5], group=4)
    pad.add_geom(
        name=f"{side}_pad_backing",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[PAD_LENGTH / 2, PAD_WIDTH / 2, 0.0015],
        pos=[0, 0, 2 * TAXEL_HALF_THICKNESS + 0.0015],
        contype=0,
        conaffinity=0,
        rgba=[0.1, 0.1, 0.12, 1],
        mass=0.002,
    )
    row_pitch, col_pitch = PAD_LENGTH / TAXEL_ROWS, PAD_WIDTH / TAXEL_COLS
    for row in range(TAXEL_ROWS):
        for col in range(TAXEL_COLS):
            pad.add_geom(
                name=f"{side}_pad_tx_{row}_{col}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[row_pitch / 2 - 5e-5, col_pitch / 2 - 5e-5, TAXEL_HALF_THICKNESS],
                pos=[
                    (row - (TAXEL_ROWS - 1) / 2) * row_pitch,
                    (col - (TAXEL_COLS - 1) / 2) * col_pitch,
                    TAXEL_HALF_THICKNESS,
                ],
                contype=GRIPPER,
                conaffinity=STATIC | OBJECT | LATCH,
                condim=4,
                friction=[1.0, 0.005, 0.0001],
                solref=[0.01, 1.0],
                solimp=[0.9, 0.97, 0.002, 0.5, 2],
                mass=0.0002,
                rgba=[0.95, 0.55, 0.15, 1] if (row + col) % 2 else [0.85, 0.45, 0.1, 1],
            )


def _add_pika_gripper(spec: mujoco.MjSpec, link6: mujoco.MjsBody, params: GripperParams) -> None:
    dark = [0.15, 0.15, 0.17, 1]
    base = link6.add_body(name="gripper_base", pos=[0, 0, 0], gravcomp=1.0)
    base.add_geom(
        name="gripper_housing",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.03, 0.055, 0.03],
        pos=[0, 0, 0.045],
        contype=GRIPPER,
        conaffinity=STATIC | OBJECT,
        rgba=dark,
        mass=0.3,
    )
    base.add_geom(
        name="gripper_rail",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.012, 0.055, 0.006],
        pos=[0, 0, 0.081],
        contype=0,
        conaffinity=0,
        rgba=[0.3, 0.3, 0.32, 1],
        mass=0.01,
    )
    # Tool centre point: midway between the pad centres.
    base.add_site(name="tcp", pos=[0, 0, 0.1345], size=[0.003, 0, 0], rgba=[0, 1, 0, 0.6], group=4)
    # Wrist camera (D405-like) on the housing and the fisheye under it, both looking at the fingers.
    base.add_camera(
        name="wrist",
        pos=[0.042, 0, 0.09],
        fovy=58.0,
        quat=lookat_quat([0.042, 0, 0.09], [0.0, 0, 0.17], up=(1.0, 0, 0)),
    )
    base.add_camera(
        name="fisheye",
        pos=[-0.036, 0, 0.08],
        fovy=120.0,
        quat=lookat_quat([-0.036, 0, 0.08], [0.0, 0, 0.17], up=(1.0, 0, 0)),
    )
    base.add_geom(
        name="wrist_camera_shell",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.008, 0.021, 0.012],
        pos=[0.042, 0, 0.076],
        contype=0,
        conaffinity=0,
        rgba=[0.2, 0.2, 0.2, 1],
        mass=0.01,
    )
    for side, sign in (("left", 1.0), ("right", -1.0)):
        finger = base.add_body(name=f"gripper_{side}_finger", pos=[0, 0, 0.0], gravcomp=1.0)
        finger.add_joint(
            name=f"gripper_{side}_slide",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[0, sign, 0],
            range=[0, GRIPPER_MAX_OPENING / 2],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            damping=1.0,
            armature=0.01,
        )
        # Finger: a plate whose inner face (toward the other finger) is 4 mm behind the pad surface.
        finger.add_geom(
            name=f"gripper_{side}_finger_plate",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.011, 0.004, 0.027],
            pos=[0, sign * 0.0080, 0.116],
            contype=GRIPPER,
            conaffinity=STATIC | OBJECT | LATCH,
            rgba=dark,
            mass=params.finger_mass,
        )
        _add_fingertip_pad(finger, side, y_surface=0.0, z_center=0.1345, inward=sign)
    spec.add_equality(
        name="gripper_mirror",
        type=mujoco.mjtEq.mjEQ_JOINT,
        name1="gripper_left_slide",
        name2="gripper_right_slide",
        objtype=mujoco.mjtObj.mjOBJ_JOINT,
        data=[0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
    )
    tendon = spec.add_tendon(name="gripper_opening")
    tendon.wrap_joint("gripper_left_slide", 1.0)
    tendon.wrap_joint("gripper_right_slide", 1.0)
    spec.add_actuator(
        name="gripper",
        target="gripper_opening",
        trntype=mujoco.mjtTrn.mjTRN_TENDON,
        gaintype=mujoco.mjtGain.mjGAIN_FIXED,
        gainprm=[params.kp] + [0] * 9,
        biastype=mujoco.mjtBias.mjBIAS_AFFINE,
        biasprm=[0, -params.kp, -params.kv] + [0] * 7,
        forcerange=[-params.grip_force_limit, params.grip_force_limit],
        forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
        ctrlrange=[0, GRIPPER_MAX_OPENING],
        ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
    )


def _ring(
    body: mujoco.MjsBody,
    name: str,
    inner_radius: float,
    half_height: float,
    z: float,
    segments: int,
    thickness: float,
    rgba,
    group_bits=(STATIC, OBJECT | GRIPPER),
) -> None:
    """A tube of box walls whose inscribed radius is ``inner_radius`` (walls moved radially to resize)."""
    half_chord = (inner_radius + thickness) * math.tan(math.pi / segments) + 1e-3
    for k in range(segments):
        phi = 2 * math.pi * k / segments
        radius = inner_radius + thickness / 2
        body.add_geom(
            name=f"{name}_wall_{k}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[thickness / 2, half_chord, half_height],
            pos=[radius * math.cos(phi), radius * math.sin(phi), z],
            quat=[math.cos(phi / 2), 0, 0, math.sin(phi / 2)],
            contype=group_bits[0],
            conaffinity=group_bits[1],
            rgba=rgba,
            friction=[0.6, 0.005, 0.0001],
        )


def _add_scene(spec: mujoco.MjSpec, layout: SceneLayout) -> None:
    world = spec.worldbody
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.6, 0.5, 0.02],
        pos=[0.25, 0, -0.02],
        contype=STATIC,
        conaffinity=OBJECT | GRIPPER,
        rgba=[0.55, 0.42, 0.3, 1],
        friction=[0.7, 0.005, 1e-4],
    )
    world.add_light(
        name="top_light", pos=[0.3, 0, 1.2], dir=[0, 0, -1], diffuse=[0.7, 0.7, 0.7], castshadow=False
    )
    world.add_light(
        name="side_light",
        pos=[0.8, 0.6, 0.8],
        dir=[-0.5, -0.5, -0.6],
        diffuse=[0.35, 0.35, 0.35],
        castshadow=False,
    )
    global_pos = [0.80, 0.0, 0.62]
    world.add_camera(
        name="global", pos=global_pos, fovy=45.0, quat=lookat_quat(global_pos, [0.27, 0.0, 0.02])
    )

    # Cup and its narrow holder.
    cup = world.add_body(name="cup", pos=[*layout.cup_start, layout.cup_half_height + 0.001])
    cup.add_freejoint(name="cup_free")
    cup.add_geom(
        name="cup_body",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[layout.cup_radius, layout.cup_half_height, 0],
        contype=OBJECT,
        conaffinity=STATIC | OBJECT | GRIPPER,
        mass=0.08,
        rgba=[0.92, 0.92, 0.95, 1],
        friction=[0.8, 0.005, 1e-4],
        condim=4,
    )
    cup.add_geom(
        name="cup_rim",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[layout.cup_radius + 0.0015, 0.003, 0],
        pos=[0, 0, layout.cup_half_height - 0.003],
        contype=0,
        conaffinity=0,
        mass=0.001,
        rgba=[0.2, 0.35, 0.7, 1],
    )
    cup.add_site(name="cup_bottom", pos=[0, 0, -layout.cup_half_height], size=[0.003, 0, 0], group=4)
    holder = world.add_body(name="cup_holder", pos=[*layout.cup_holder, 0])
    holder.add_geom(
        name="cup_holder_floor",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.04, 0.003, 0],
        pos=[0, 0, 0.003],
        contype=STATIC,
        conaffinity=OBJECT | GRIPPER,
        rgba=[0.3, 0.3, 0.35, 1],
    )
    holder.add_site(name="cup_holder_seat", pos=[0, 0, 0.006], size=[0.003, 0, 0], group=4)
    _ring(
        holder,
        "cup_holder",
        layout.cup_radius + layout.cup_holder_clearance,
        layout.cup_holder_depth / 2,
        0.006 + layout.cup_holder_depth / 2,
        16,
        0.006,
        [0.3, 0.3, 0.35, 1],
    )

    # Latch box: a hinged lever with a bar on posts; the detent is a torque profile applied by the task.
    bx, by = layout.latch_box
    hx, hy, hz = layout.latch_box_half
    box = world.add_body(name="latch_box", pos=[bx, by, 0])
    box.add_geom(
        name="latch_box_shell",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[hx, hy, hz],
        pos=[0, 0, hz],
        contype=STATIC,
        conaffinity=OBJECT | GRIPPER,
        rgba=[0.2, 0.45, 0.3, 1],
    )
    # The hinge runs along x (radial from the robot) on the +y edge; closed, the lever lies on the lid
    # pointing to -y, with the bar (on posts) parallel to the hinge so the pads pinch it across y.
    length, offset = layout.latch_lever_length, layout.latch_bar_offset
    hinge_y = hy - 0.005
    box.add_geom(
        name="latch_keeper",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.02, 0.006, 0.0015],
        pos=[0, hinge_y - length - 0.012, 2 * hz + 0.0015],
        contype=0,
        conaffinity=0,
        rgba=[0.7, 0.7, 0.2, 1],
    )
    lever = box.add_body(name="latch", pos=[0, hinge_y, 2 * hz + 0.004])
    lever.add_joint(
        name="latch_hinge",
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=[-1, 0, 0],
        range=[0, 1.9],
        limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        frictionloss=0.03,
        damping=0.02,
        armature=1e-4,
    )
    lever.add_geom(
        name="latch_lever",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.02, length / 2, 0.002],
        pos=[0, -length / 2, 0],
        contype=LATCH,
        conaffinity=GRIPPER,
        mass=0.02,
        rgba=[0.75, 0.75, 0.2, 1],
    )
    # The bar sits beyond the lever tip and above it, so fingers pinching it clear the lever plate.
    bar_y, bar_z = -length - 0.012, offset
    for x in (-0.016, 0.016):
        lever.add_geom(
            name=f"latch_post_{'front' if x > 0 else 'back'}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.003, 0.008, 0.003],
            pos=[x, -length - 0.004, bar_z / 2 + 0.003],
            quat=[math.cos(-0.55), math.sin(-0.55), 0, 0],
            contype=0,
            conaffinity=0,
            mass=0.002,
            rgba=[0.75, 0.75, 0.2, 1],
        )
    lever.add_geom(
        name="latch_bar",
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        size=[layout.latch_bar_radius, layout.latch_bar_half_length, 0],
        pos=[0, bar_y, bar_z],
        quat=[math.cos(math.pi / 4), 0, math.sin(math.pi / 4), 0],
        contype=LATCH,
        conaffinity=GRIPPER,
        mass=0.005,
        rgba=[0.9, 0.3, 0.2, 1],
        friction=[1.0, 0.005, 1e-4],
        condim=4,
    )
    lever.add_site(name="latch_bar_center", pos=[0, bar_y, bar_z], size=[0.003, 0, 0], group=4)

    # Egg on its start cradle, and the egg holder.
    egg_radius_z = layout.egg_radii[2]
    seat = egg_radius_z * math.sqrt(1 - (layout.egg_ring_radius / layout.egg_radii[0]) ** 2)
    for name, (x, y) in (("egg_cradle", layout.egg_start), ("egg_holder", layout.egg_holder)):
        ring_body = world.add_body(name=name, pos=[x, y, 0])
        ring_body.add_geom(
            name=f"{name}_base",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[0.03, 0.002, 0],
            pos=[0, 0, 0.002],
            contype=STATIC,
            conaffinity=OBJECT | GRIPPER,
            rgba=[0.35, 0.3, 0.5, 1] if name == "egg_holder" else [0.5, 0.5, 0.5, 1],
        )
        _ring(
            ring_body,
            name,
            layout.egg_ring_radius,
            layout.egg_ring_height / 2,
            0.004 + layout.egg_ring_height / 2,
            10,
            0.004,
            [0.35, 0.3, 0.5, 1] if name == "egg_holder" else [0.5, 0.5, 0.5, 1],
        )
        ring_body.add_site(
            name=f"{name}_seat",
            pos=[0, 0, 0.004 + layout.egg_ring_height + seat],
            size=[0.003, 0, 0],
            group=4,
        )
    egg = world.add_body(name="egg", pos=[*layout.egg_start, 0.004 + layout.egg_ring_height + seat + 0.0005])
    egg.add_freejoint(name="egg_free")
    # condim 6 + rolling friction EGG_ROLLING_FRICTION: without them the symmetric ellipsoid rolls on like a
    # cylinder (~40 cm, off the table) where a real egg stops within a few cm (docs/sim.md "Egg rolling resistance").
    egg.add_geom(
        name="egg_shell",
        type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
        size=list(layout.egg_radii),
        contype=OBJECT,
        conaffinity=STATIC | OBJECT | GRIPPER,
        mass=0.06,
        rgba=[0.96, 0.9, 0.78, 1],
        friction=[0.8, 0.005, EGG_ROLLING_FRICTION],
        condim=6,
        solref=[0.01, 1.0],
    )


def build_spec(
    layout: SceneLayout = SceneLayout(),
    gripper: GripperParams = GripperParams(),
    with_scene: bool = True,
    timestep: float = 0.0025,
    image_size: tuple[int, int] = (96, 128),
) -> mujoco.MjSpec:
    """The full rig (``with_scene=False``: arm + gripper only, e.g. for IK)."""
    kin = load_piper_kinematics()
    spec = mujoco.MjSpec()
    spec.modelname = "piper_pika_latchbox" if with_scene else "piper_pika"
    spec.compiler.degree = False  # every angle in this file is in radians
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = float(kin["options"]["impratio"])
    spec.visual.global_.offheight = max(480, image_size[0])
    spec.visual.global_.offwidth = max(640, image_size[1])
    spec.visual.quality.offsamples = 0  # no multisampling: 4x faster software (Mesa) rendering on CPU hosts
    link6 = _add_piper_arm(spec, kin)
    _add_pika_gripper(spec, link6, gripper)
    if with_scene:
        _add_scene(spec, layout)
    for side in PADS:
        for row in range(TAXEL_ROWS):
            for col in range(TAXEL_COLS):
                # force + pos (intprm dataspec bits 2|16), reduce=netforce (3), one synthetic contact.
                spec.add_sensor(
                    name=f"{side}_pad_tx_{row}_{col}",
                    type=mujoco.mjtSensor.mjSENS_CONTACT,
                    objtype=mujoco.mjtObj.mjOBJ_GEOM,
                    objname=f"{side}_pad_tx_{row}_{col}",
                    intprm=[2 | 16, 3, 1],
                )
    return spec


def build_model(**kwargs) -> mujoco.MjModel:
    return build_spec(**kwargs).compile()

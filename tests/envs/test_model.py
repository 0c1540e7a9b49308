"""The MjSpec rig carries the Piper numbers and is named like the robot."""

import hashlib
import json

import mujoco
import numpy as np
import pytest

from lerobot_torl.envs.model import (
    ARM_JOINTS,
    CAMERAS,
    GRIPPER_MAX_OPENING,
    PAD_LENGTH,
    PAD_WIDTH,
    TAXEL_COLS,
    TAXEL_ROWS,
    build_model,
    load_piper_kinematics,
)

# sha256 of the published AgileX Piper numbers (MIT-licensed source) as canonical JSON (sorted keys): the packaged
# copy must stay those numbers, and the package and its tests read nothing outside the repository.
PUBLISHED_KINEMATICS_SHA256 = "b1769a0e3f09fb50a770af704fb16a98817e0d814bbd1f5b697e66b1dc50431e"


@pytest.fixture(scope="module")
def model():
    return build_model()


def test_packaged_kinematics_match_the_published_numbers():
    packaged = load_piper_kinematics()
    assert (
        hashlib.sha256(json.dumps(packaged, sort_keys=True).encode()).hexdigest()
        == PUBLISHED_KINEMATICS_SHA256
    )
    assert packaged["home_qpos"] == [0, 1.57, -1.3485, 0, 0, 0]


def test_arm_joints_inertials_and_actuators(model):
    kin = load_piper_kinematics()
    by_body = {link["body"]: link for link in kin["links"]}
    for link in kin["links"]:
        body = model.body(link["body"])
        assert body.mass[0] == pytest.approx(link["inertial"]["mass"])
        np.testing.assert_allclose(body.pos, link["pos"], atol=1e-9)
        assert model.body_gravcomp[body.id] == 1.0
    for name in ARM_JOINTS:
        joint = model.joint(name)
        link = next(b for b in by_body.values() if b["joint"] and b["joint"]["name"] == name)
        np.testing.assert_allclose(joint.range, link["joint"]["range"])
        assert joint.frictionloss[0] == pytest.approx(kin["joint_defaults"]["frictionloss"])
        actuator = model.actuator(name)
        assert actuator.gainprm[0] == kin["position_actuators"][name]["kp"]
        assert actuator.biasprm[2] == -kin["position_actuators"][name]["kv"]
        np.testing.assert_allclose(actuator.forcerange, kin["position_actuators"]["forcerange"])
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and model.opt.impratio == 10


def test_gripper_pads_taxels_and_cameras(model):
    np.testing.assert_allclose(model.actuator("gripper").ctrlrange, [0.0, GRIPPER_MAX_OPENING])
    for pad in ("left", "right"):
        taxels = [model.geom(f"{pad}_pad_tx_{r}_{c}") for r in range(TAXEL_ROWS) for c in range(TAXEL_COLS)]
        xs = [g.pos[0] for g in taxels]
        ys = [g.pos[1] for g in taxels]
        # The taxel grid covers the 21 x 18.5 mm pad at the real pitch.
        assert max(xs) - min(xs) == pytest.approx(PAD_LENGTH * (TAXEL_ROWS - 1) / TAXEL_ROWS)
        assert max(ys) - min(ys) == pytest.approx(PAD_WIDTH * (TAXEL_COLS - 1) / TAXEL_COLS)
        assert model.sensor(f"{pad}_pad_tx_3_2").type == mujoco.mjtSensor.mjSENS_CONTACT
        assert model.site(f"{pad}_pad_ft") is not None
    assert model.nsensor == 2 * TAXEL_ROWS * TAXEL_COLS
    assert {model.camera(i).name for i in range(model.ncam)} == set(CAMERAS)

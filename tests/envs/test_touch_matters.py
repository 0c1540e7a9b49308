"""Touch must matter in the twin: the open-loop oracle (the expert blind to its fingertips) loses scenes the
force-servoing expert wins (docs/sim.md "Does touch matter?", benchmarks/bench_touch.py)."""

import numpy as np
import pytest

from lerobot_torl.envs.cli import run_episode
from lerobot_torl.envs.expert import Imperfection, ScriptedExpert
from lerobot_torl.envs.model import GripperParams

# From benchmarks/bench_touch.py: 5000 has a jaw near the compiled one (both win), 5013 a stiff one (touch
# decides on every subtask).
SEEDS = (5000, 5013)


@pytest.mark.slow
@pytest.mark.parametrize("task", ["coffee_cup", "latch", "egg"])
def test_open_loop_oracle_loses_a_scene_the_force_servo_wins(make_env, task):
    env = make_env(task)  # randomised physics and start poses, sensor realism on, as recorded
    expert = ScriptedExpert(task, Imperfection.none())
    oracle = ScriptedExpert(task, Imperfection.none(), force_feedback=False)
    outcomes = [(run_episode(env, expert, seed), run_episode(env, oracle, seed)) for seed in SEEDS]
    summary = {
        seed: (e["is_success"], o["failure"] or ("success" if o["is_success"] else "timeout"))
        for seed, (e, o) in zip(SEEDS, outcomes)
    }
    assert any(e["is_success"] and not o["is_success"] for e, o in outcomes), (
        f"{task}: vision was enough {summary}"
    )
    assert any(o["is_success"] for _, o in outcomes), f"{task}: the oracle's plan itself is broken {summary}"


def test_oracle_never_reads_the_fingertips(make_env):
    env = make_env("latch")
    rng = np.random.default_rng(0)

    def actions(scramble: bool) -> np.ndarray:
        oracle = ScriptedExpert("latch", Imperfection.none(), force_feedback=False)
        obs, _ = env.reset(seed=SEEDS[0])
        oracle.reset(SEEDS[0])
        trace = []
        for _ in range(60):  # through approach, grasp and into the flip
            if scramble:
                obs = dict(obs, wrench=rng.normal(0.0, 20.0, 12).astype(np.float32))
            trace.append(oracle.act(obs))
            obs, *_ = env.step(trace[-1])
        return np.array(trace)

    np.testing.assert_array_equal(actions(False), actions(True))


def test_jaw_is_hidden_variation_and_nominal_without_randomisation(make_env):
    nominal = make_env("egg", randomize=False)
    nominal.reset(seed=SEEDS[1])
    assert nominal.physics.params.jaw_stiffness == GripperParams().kp
    assert nominal.physics.params.jaw_zero_offset == 0.0
    env = make_env("egg")
    rand = env.task_logic.randomization
    stiffness = []
    for seed in SEEDS:
        env.reset(seed=seed)
        params = env.physics.params
        lo, hi = rand.jaw_stiffness_scale
        assert lo * GripperParams().kp <= params.jaw_stiffness <= hi * GripperParams().kp
        assert rand.jaw_zero_offset[0] <= params.jaw_zero_offset <= rand.jaw_zero_offset[1]
        stiffness.append(params.jaw_stiffness)
    assert stiffness[0] != stiffness[1]


@pytest.mark.slow
def test_pad_torques_tell_where_the_cup_sits_in_the_grasp():
    # what the cup's 2-4 mm holder clearance asks the carry to correct, and vision sees only partly
    from benchmarks.bench_grasp_touch import TORQUE_CHANNELS, carried_grasps, leave_one_out_readout_error
    from lerobot_torl.data.schema import WRENCH_NAMES

    offsets, wrenches = carried_grasps(range(2000, 2010), grasp_offset=0.012)
    assert len(offsets) == 10
    spread = offsets.std(axis=0)
    assert (spread > 0.001).all()  # the grasps really are off centre (the clean expert's: 0.4 mm)
    torques = wrenches[:, [WRENCH_NAMES.index(n) for n in TORQUE_CHANNELS]]
    error = leave_one_out_readout_error(torques, offsets)
    assert (error < 0.5 * spread).all(), f"readout error {error} m against the offsets' spread {spread} m"

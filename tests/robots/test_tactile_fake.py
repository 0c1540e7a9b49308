"""Tactile interface and backends (fake, sim, tacta adapter, replay) — no hardware."""

from __future__ import annotations

import sys
import textwrap

import numpy as np
import pytest

from lerobot_torl.config_errors import ConfigError
from lerobot_torl.robots.tactile import (
    FakeTactileConfig,
    ReplayTactileConfig,
    SimTactileConfig,
    StaleTactileError,
    TactaSensorConfig,
    TactileError,
    make_tactile_sensor,
)
from tests.helpers.torl_testing import wait_until


@pytest.fixture
def fake_pad():
    sensor = make_tactile_sensor(FakeTactileConfig(fz=4.8), "left")
    sensor.connect()
    yield sensor
    sensor.disconnect()


def test_fake_pad_frames_have_schema_shapes_and_wrench(fake_pad):
    frame = fake_pad.read()
    assert frame.taxels.shape == (8, 6, 3) and frame.taxels.dtype == np.float32
    assert frame.wrench.shape == (6,)
    np.testing.assert_allclose(frame.taxels[..., 2].sum(), 4.8, rtol=1e-5)
    np.testing.assert_allclose(frame.wrench[:3], [0, 0, 4.8], atol=1e-5)
    # uniform pressure about the pad centre: no torque
    np.testing.assert_allclose(frame.wrench[3:], 0.0, atol=1e-6)


def test_blocking_read_returns_a_newer_sample_each_time(fake_pad):
    first = fake_pad.read()
    second = fake_pad.read()
    assert second.t > first.t


def test_async_read_returns_latest_unconsumed(fake_pad):
    first = fake_pad.async_read()
    assert wait_until(lambda: len([f for f in fake_pad._history if f.t > first.t]) >= 3)
    second = fake_pad.async_read()
    # several samples arrived meanwhile: async_read skips to the newest, never replays an old one
    assert second.t > first.t
    assert second.t >= [f.t for f in fake_pad._history if f.t > first.t][2]


def test_read_before_returns_latest_sample_not_after_query(fake_pad):
    assert wait_until(lambda: len(fake_pad._history) > 5)
    frames = list(fake_pad._history)
    query = (frames[2].t + frames[3].t) / 2
    assert fake_pad.read_before(query).t == frames[2].t
    assert fake_pad.read_before(frames[3].t).t == frames[3].t
    with pytest.raises(StaleTactileError):
        fake_pad.read_before(frames[0].t - 1.0)


def test_staleness_threshold_is_the_configured_age(fake_pad):
    newest = fake_pad.latest().t
    limit = fake_pad.config.stale_after_s
    assert limit <= 0.1
    assert not fake_pad.is_stale(now=newest + limit * 0.9)
    assert fake_pad.is_stale(now=newest + limit * 1.1)


def test_frozen_sensor_turns_stale_and_fresh_refuses(fake_pad):
    fake_pad.freeze()
    assert wait_until(lambda: fake_pad.is_stale())
    with pytest.raises(StaleTactileError, match="ms old"):
        fake_pad.fresh()
    fake_pad.freeze(False)
    assert wait_until(lambda: not fake_pad.is_stale())
    assert fake_pad.fresh().wrench[2] == pytest.approx(4.8, rel=1e-5)


def test_failed_reader_is_stale_immediately(fake_pad):
    fake_pad.fail("cable pulled")
    assert wait_until(lambda: fake_pad._error is not None)
    assert fake_pad.is_stale(now=fake_pad.latest().t)  # even at the newest sample's own time
    with pytest.raises(StaleTactileError, match="cable pulled"):
        fake_pad.fresh()


def test_tare_subtracts_the_unloaded_reading(fake_pad):
    fake_pad.zero(duration_s=0.05)
    np.testing.assert_allclose(fake_pad.latest().wrench, 0.0, atol=1e-5)
    fake_pad.set_force(fz=7.0)
    assert wait_until(lambda: abs(fake_pad.latest().wrench[2] - 2.2) < 1e-4)
    taxel_offset, wrench_offset = fake_pad.offset
    assert wrench_offset[2] == pytest.approx(4.8, rel=1e-5)


def test_config_rejects_slow_stale_detection():
    with pytest.raises(ConfigError, match="100 ms"):
        FakeTactileConfig(stale_after_s=0.5)
    with pytest.raises(ConfigError, match="sample period"):
        FakeTactileConfig(fps=10, stale_after_s=0.05)


def test_connect_failure_is_reported(tmp_path):
    sensor = make_tactile_sensor(FakeTactileConfig(fail_on_connect=True), "right")
    with pytest.raises(TactileError, match="right"):
        sensor.connect()
    assert not sensor.is_connected


class PadsSource:
    def __init__(self):
        self.calls = 0

    def read_pads(self):
        self.calls += 1
        left = np.zeros((8, 6, 3), np.float32)
        left[0, 0, 2] = 1.5
        return {
            "left": (left, np.array([0, 0, 1.5, 0, 0, 0.01])),
            "right": (np.ones((8, 6, 3)), np.arange(6.0)),
        }


def test_sim_backend_reads_pads_from_any_source():
    source = PadsSource()
    left = make_tactile_sensor(SimTactileConfig(), "left", source=source)
    right = make_tactile_sensor(SimTactileConfig(), "right", source=source)
    left.connect()
    right.connect()
    try:
        assert left.read().taxels[0, 0, 2] == pytest.approx(1.5)
        np.testing.assert_allclose(right.read().wrench, np.arange(6.0))
        assert source.calls >= 2
    finally:
        left.disconnect()
        right.disconnect()


def test_sim_backend_resolves_a_module_attribute(tmp_path, monkeypatch):
    (tmp_path / "torl_fake_sim_source.py").write_text(
        "import numpy as np\n"
        "class S:\n"
        "    def read_pads(self):\n"
        "        return {'left': (np.full((8, 6, 3), 0.1), np.full(6, 2.0)), 'right': (np.zeros((8, 6, 3)), np.zeros(6))}\n"
        "make = S\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    sensor = make_tactile_sensor(SimTactileConfig(source="torl_fake_sim_source:make"), "left")
    sensor.connect()
    try:
        np.testing.assert_allclose(sensor.read().wrench, 2.0)
    finally:
        sensor.disconnect()
    with pytest.raises(TactileError, match="read_pads"):
        make_tactile_sensor(SimTactileConfig(), "left", source=object()).connect()


def test_tacta_without_sdk_says_what_to_install():
    sensor = make_tactile_sensor(
        TactaSensorConfig(device="/dev/tacta_left", sdk_module="no_such_tacta_sdk"), "left"
    )
    with pytest.raises(TactileError, match="no_such_tacta_sdk.*TactaDevice"):
        sensor.connect()
    with pytest.raises(TactileError, match="no device"):
        make_tactile_sensor(TactaSensorConfig(), "left").connect()


def test_tacta_adapter_drives_a_vendor_shim(tmp_path, monkeypatch):
    (tmp_path / "torl_fake_tacta_shim.py").write_text(
        textwrap.dedent("""
        import time
        import numpy as np
        opened = []
        class TactaDevice:
            def __init__(self, device, baud_rate):
                self.device, self.baud_rate = device, baud_rate
            def open(self):
                opened.append(self.device)
            def close(self):
                opened.remove(self.device)
            def read_frame(self, timeout_s):
                time.sleep(0.005)
                return {"taxels": np.full((8, 6, 3), -0.5), "wrench": [0, 0, -24.0, 0, 0, 0], "timestamp": 12.5}
    """)
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    config = TactaSensorConfig(device="/dev/tacta_left", sdk_module="torl_fake_tacta_shim", force_sign=-1.0)
    sensor = make_tactile_sensor(config, "left")
    sensor.connect()
    shim = sys.modules["torl_fake_tacta_shim"]
    try:
        frame = sensor.read()
        assert shim.opened == ["/dev/tacta_left"]
        assert frame.wrench[2] == pytest.approx(24.0)  # reaction force flipped to the project sign
        assert frame.taxels[0, 0, 0] == pytest.approx(0.5)
        assert frame.device_t == 12.5
    finally:
        sensor.disconnect()
    assert shim.opened == []


def _write_dataset(root, n=40):
    from lerobot_torl.data import schema
    from lerobot_torl.data.io import DatasetWriter

    options = schema.SchemaOptions(cameras=(), use_videos=False, include_taxels=True)
    with DatasetWriter(root, "local/replay_test", options) as writer:
        for i in range(n):
            wrench = np.zeros(12, np.float32)
            wrench[2] = i  # left.fz = frame index
            wrench[8] = -i  # right.fz
            taxels = {"left": np.full((8, 6, 3), i, np.float32), "right": np.zeros((8, 6, 3), np.float32)}
            writer.add_frame(
                schema.Frame(state=np.zeros(7), wrench=wrench, action=np.zeros(7), taxels=taxels), task="t"
            )
        writer.save_episode()


def test_replay_plays_recorded_wrench_and_taxels_per_pad(tmp_path):
    root = tmp_path / "ds"
    _write_dataset(root)
    left = make_tactile_sensor(ReplayTactileConfig(root=root), "left")
    right = make_tactile_sensor(ReplayTactileConfig(root=root), "right")
    left.connect()
    right.connect()
    try:
        assert left.num_samples == 40
        indices = []
        for _ in range(15):  # 0.15 s at 100 Hz spans 3 recorded rows at 20 fps
            frame = left.read()
            index = frame.device_t * 20  # dataset fps 20
            assert frame.wrench[2] == pytest.approx(round(index))
            assert frame.taxels[3, 3, 1] == pytest.approx(round(index))
            indices.append(round(index))
        assert indices == sorted(indices) and len(set(indices)) > 1  # it plays forward in time
        assert right.read().wrench[2] <= 0.0
    finally:
        left.disconnect()
        right.disconnect()


def test_replay_without_loop_goes_stale_at_the_end(tmp_path):
    root = tmp_path / "ds"
    _write_dataset(root, n=2)  # 0.1 s of data
    sensor = make_tactile_sensor(ReplayTactileConfig(root=root, loop=False), "left")
    sensor.connect()
    try:
        assert wait_until(lambda: sensor.is_stale())
    finally:
        sensor.disconnect()


def test_replay_errors_name_the_file_and_column(tmp_path):
    with pytest.raises(TactileError, match="info.json"):
        make_tactile_sensor(ReplayTactileConfig(root=tmp_path), "left").connect()
    with pytest.raises(TactileError, match="root"):
        make_tactile_sensor(ReplayTactileConfig(), "left").connect()
    root = tmp_path / "ds"
    _write_dataset(root, n=3)
    with pytest.raises(TactileError, match="episode 7 not found"):
        make_tactile_sensor(ReplayTactileConfig(root=root, episode=7), "left").connect()


def test_sim_backend_reads_the_latchbox_twin():
    from lerobot_torl.envs.latchbox_env import LatchBoxEnv

    env = LatchBoxEnv(obs_type="pixels_agent_pos", cameras=(), include_tactile=True, render_mode=None)
    env.reset(seed=0)
    pads = {pad: make_tactile_sensor(SimTactileConfig(), pad, source=env) for pad in ("left", "right")}
    for sensor in pads.values():
        sensor.connect()
    try:
        stream = env.unwrapped.physics.stream
        left, right = pads["left"].read(), pads["right"].read()
        assert left.taxels.shape == (8, 6, 3)
        np.testing.assert_allclose(left.wrench, stream.wrench[:6], atol=1e-6)
        np.testing.assert_allclose(right.taxels, stream.taxels[1], atol=1e-6)
    finally:
        for sensor in pads.values():
            sensor.disconnect()
        env.close()


def test_wait_fresh_rides_out_a_momentary_gap_but_not_a_dead_pad(fake_pad):
    import threading

    fake_pad.freeze()
    assert wait_until(lambda: fake_pad.is_stale())
    stale_t = fake_pad.latest().t
    threading.Timer(0.02, fake_pad.freeze, args=(False,)).start()
    frame = fake_pad.wait_fresh(timeout_s=2.0)  # the gap closes while waiting
    assert frame.t > stale_t and frame.wrench[2] == pytest.approx(4.8, rel=1e-5)
    fake_pad.freeze()
    assert wait_until(lambda: fake_pad.is_stale())
    with pytest.raises(StaleTactileError):
        fake_pad.wait_fresh()  # default wait: stale_after_s

"""``TorlReferenceSide`` on a real (small, untrained) ``torl_reference`` checkpoint built by LeRobot's factory."""

import numpy as np
import pytest

from lerobot_torl.rl.config import ContextDims
from lerobot_torl.rl.reference import TorlReferenceSide

from .conftest import sim_like_observation


def test_reference_side_gives_a_full_query_from_one_reference_call(small_reference, monkeypatch):
    from lerobot_torl.data.processor_steps import WRENCH_HISTORY

    policy_dir, tok_dir, width = small_reference
    obs = sim_like_observation(np.random.default_rng(0))
    with pytest.raises(ValueError, match="token encoder"):
        TorlReferenceSide(str(policy_dir), ContextDims(z_vla=width), "flip the latch", None).query(obs)
    side = TorlReferenceSide(str(policy_dir), ContextDims(z_vla=width), "flip the latch", str(tok_dir))
    calls = []
    original = side.policy.reference_query

    def recording(batch, **kw):
        result = original(batch, **kw)
        calls.append((batch, result))
        return result

    monkeypatch.setattr(side.policy, "reference_query", recording)
    query = side.query(obs).validated(ContextDims(z_vla=width))
    assert len(calls) == 1  # one reference forward per query
    batch, result = calls[0]
    np.testing.assert_allclose(query.a_ref, result.actions_absolute[0, :10].numpy(), rtol=1e-6)
    np.testing.assert_allclose(query.w_ref, result.wrench_future[0, :10].numpy(), rtol=1e-6)
    np.testing.assert_allclose(query.z_vla, result.z_vla[0].numpy(), rtol=1e-6)
    np.testing.assert_array_equal(query.wrench_history, obs["wrench_history"])
    scale = side.policy.wrench_scale.reshape(-1).numpy()
    np.testing.assert_allclose(
        batch[WRENCH_HISTORY][0].numpy(), (obs["wrench_history"] - obs["wrench"]) / scale, rtol=1e-5
    )


def test_reference_execution_settings_are_named_as_unused_inside_stage_ii(small_reference, tmp_path, caplog):
    import json
    import shutil

    policy_dir, tok_dir, width = small_reference
    with caplog.at_level("WARNING"):
        TorlReferenceSide(str(policy_dir), ContextDims(z_vla=width), "flip the latch", str(tok_dir))
    assert "not used by Stage II" not in caplog.text
    replanning = tmp_path / "replanning"
    shutil.copytree(policy_dir, replanning)
    config = json.loads((replanning / "config.json").read_text())
    config["contact_n_action_steps"] = 5
    (replanning / "config.json").write_text(json.dumps(config))
    with caplog.at_level("WARNING"):
        TorlReferenceSide(str(replanning), ContextDims(z_vla=width), "flip the latch", str(tok_dir))
    assert "not used by Stage II" in caplog.text and "'contact_n_action_steps': 5" in caplog.text

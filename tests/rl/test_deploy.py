"""The deployable ``torl`` policy: reference -> route -> refiner or base, K-step receding horizon."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from lerobot_torl.config_errors import ConfigError
from lerobot_torl.rl.config import ContextDims, LearnerConfig, RefinerConfig
from lerobot_torl.rl.refiner.learner import Learner

from .conftest import sim_like_observation


def refiner_checkpoint(path, z_vla):
    cfg = RefinerConfig(
        dims=ContextDims(z_vla=z_vla), hidden_dim=32, actor_layers=2, critic_layers=2, group_embed_dim=16
    )
    return Learner(cfg, LearnerConfig()).save_checkpoint(path)


def lerobot_batch(obs):
    batch = {
        "observation.state": torch.as_tensor(obs["agent_pos"])[None],
        "observation.wrench": torch.as_tensor(obs["wrench"])[None],
        "task": ["flip the latch"],
    }
    for cam, image in obs["pixels"].items():
        batch[f"observation.images.{cam}"] = torch.as_tensor(image).permute(2, 0, 1)[None].float() / 255.0
    return batch


def run_recording_queries(cfg, directory, steps: int):
    """Save and load ``cfg`` as a ``torl`` policy, run it ``steps`` steps on sim-like observations; return the policy,
    the reference queries it made and the actions it took."""
    from lerobot_torl.policies.torl.modeling_torl import TorlPolicy, save_torl_policy

    saved = save_torl_policy(directory, cfg)
    policy = TorlPolicy.from_pretrained(saved)
    policy.reset()
    rng = np.random.default_rng(0)
    queries = []
    original = policy.reference.query_lerobot
    policy.reference.query_lerobot = lambda raw, history: (
        queries.append(original(raw, history)) or queries[-1]
    )
    actions = np.stack(
        [policy.select_action(lerobot_batch(sim_like_observation(rng)))[0].numpy() for _ in range(steps)]
    )
    return policy, queries, actions


@pytest.mark.parametrize("route", ["latch_lock", "base"])
def test_torl_policy_queries_every_k_steps_and_executes_the_routed_chunk(small_reference, tmp_path, route):
    from lerobot_torl.policies.torl.configuration_torl import TorlConfig
    from lerobot_torl.rl.refiner.context import stack_queries
    from lerobot_torl.rl.refiner.learner import load_actor, policy_chunk

    policy_dir, tok_dir, width = small_reference
    refiner = refiner_checkpoint(tmp_path / "refiner", width)
    cfg = TorlConfig(
        reference_path=str(policy_dir),
        token_encoder_path=str(tok_dir),
        refiners={"latch_lock": str(refiner)},
        fixed_route=route,
    )
    policy, queries, actions = run_recording_queries(cfg, tmp_path / "torl", 12)
    assert json.loads((tmp_path / "torl" / "config.json").read_text())["type"] == "torl"
    assert len(queries) == 2 and int(policy.queries) == 2  # steps 0 and 10
    first = queries[0].validated(ContextDims(z_vla=width))
    if route == "base":
        expected = first.a_ref
    else:
        actor, normalizer, _ = load_actor(refiner)
        expected = policy_chunk(actor, normalizer, stack_queries([first]))[0].numpy()
        assert not np.allclose(expected, first.a_ref)
    np.testing.assert_allclose(actions[:10], expected, rtol=1e-5, atol=1e-6)
    assert policy.route_counts == {route: 2}
    # the second query saw the wrench of the 10 steps in between through its history
    assert not np.allclose(queries[1].wrench_history, queries[0].wrench_history)


def test_the_base_route_can_run_the_reference_chunk_for_several_queries(small_reference, tmp_path):
    """K = 5, --policy.base_chunk_steps=10 (the small reference's whole chunk): the base executes the first
    query's chunk for 10 steps, although the reference is still queried every K steps (the estimator routes
    on each), then the third query's."""
    from lerobot_torl.policies.torl.configuration_torl import TorlConfig

    policy_dir, tok_dir, _ = small_reference
    cfg = TorlConfig(
        reference_path=str(policy_dir), token_encoder_path=str(tok_dir), chunk_steps=5, base_chunk_steps=10
    )
    policy, queries, actions = run_recording_queries(cfg, tmp_path / "torl", 12)
    assert len(queries) == 3 and policy.route_counts == {"base": 3}  # steps 0, 5 and 10
    assert queries[0].a_plan.shape == (10, 7) and queries[0].w_plan.shape == (10, 12)
    np.testing.assert_allclose(actions[:10], queries[0].a_plan, rtol=1e-5, atol=1e-6)
    assert not np.allclose(actions[5:10], queries[1].a_ref)  # the second query's chunk was not executed
    np.testing.assert_allclose(actions[10:], queries[2].a_plan[:2], rtol=1e-5, atol=1e-6)


def test_a_refiner_refines_the_base_plans_a_ref(small_reference, tmp_path):
    """K = 5, base_chunk_steps = 10, the refiner's route: the second query's context holds the first query's
    steps 5-9 (the plan the base would be executing) as A_ref and W_ref, not the second query's own chunk."""
    import dataclasses

    from lerobot_torl.policies.torl.configuration_torl import TorlConfig
    from lerobot_torl.rl.refiner.context import stack_queries
    from lerobot_torl.rl.refiner.learner import load_actor, policy_chunk

    policy_dir, tok_dir, width = small_reference
    dims = ContextDims(z_vla=width, chunk=5)
    cfg_refiner = RefinerConfig(dims=dims, hidden_dim=32, actor_layers=2, critic_layers=2, group_embed_dim=16)
    refiner = Learner(cfg_refiner, LearnerConfig()).save_checkpoint(tmp_path / "refiner")
    cfg = TorlConfig(
        reference_path=str(policy_dir),
        token_encoder_path=str(tok_dir),
        refiners={"latch_lock": str(refiner)},
        fixed_route="latch_lock",
        chunk_steps=5,
        base_chunk_steps=10,
    )
    policy, queries, actions = run_recording_queries(cfg, tmp_path / "torl", 10)
    assert len(queries) == 2
    first, second = (q.validated(dims) for q in queries)
    planned = dataclasses.replace(second, a_ref=first.a_plan[5:10], w_ref=first.w_plan[5:10])
    assert not np.allclose(planned.a_ref, second.a_ref)
    actor, normalizer, _ = load_actor(refiner)
    expected = policy_chunk(actor, normalizer, stack_queries([planned]))[0].numpy()
    np.testing.assert_allclose(actions[5:], expected, rtol=1e-5, atol=1e-6)


def test_base_chunk_steps_must_be_a_multiple_of_k():
    from lerobot_torl.policies.torl.configuration_torl import TorlConfig

    with pytest.raises(ConfigError, match="--policy.base_chunk_steps=15 must be a positive multiple"):
        TorlConfig(reference_path="x", base_chunk_steps=15)


def test_fixed_route_must_have_a_refiner():
    from lerobot_torl.policies.torl.configuration_torl import TorlConfig

    with pytest.raises(ConfigError, match="fixed_route"):
        TorlConfig(reference_path="x", fixed_route="latch_lock")


@pytest.mark.slow
def test_lerobot_eval_runs_the_torl_policy_on_the_twin(small_reference, tmp_path):
    from lerobot_torl.policies.torl.configuration_torl import TorlConfig
    from lerobot_torl.policies.torl.modeling_torl import save_torl_policy

    policy_dir, tok_dir, width = small_reference
    refiner = refiner_checkpoint(tmp_path / "refiner", width)
    saved = save_torl_policy(
        tmp_path / "torl",
        TorlConfig(
            reference_path=str(policy_dir),
            token_encoder_path=str(tok_dir),
            refiners={"latch_lock": str(refiner)},
            fixed_route="latch_lock",
        ),
    )
    out = tmp_path / "eval"
    cmd = [
        str(Path(sys.executable).parent / "lerobot-eval"),
        f"--policy.path={saved}",
        "--env.type=torl_latchbox",
        "--env.task=latch",
        "--env.observation_height=48",
        "--env.observation_width=64",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        "--eval.use_async_envs=false",
        f"--output_dir={out}",
    ]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-4000:]
    overall = json.loads((out / "eval_info.json").read_text())["overall"]
    assert overall["n_episodes"] == 1  # an untrained reference: the score itself is not the point here


def test_latchbox_env_config_with_a_torl_reference(small_reference):
    """--env.type=torl_latchbox --env.reference_path=...: z_vla width from the token encoder, one real query."""
    from lerobot_torl.rl.online.cli import LatchboxEnvConfig

    policy_dir, tok_dir, width = small_reference
    with pytest.raises(ValueError, match="z_vla_dim=7"):
        LatchboxEnvConfig(
            task="latch",
            reference_path=str(policy_dir),
            token_encoder_path=str(tok_dir),
            z_vla_dim=7,
            routing="ground_truth",
        ).build("latch_lock")
    with pytest.raises(ValueError, match="token_encoder_path"):
        LatchboxEnvConfig(task="latch", reference_path=str(policy_dir), routing="ground_truth").build(
            "latch_lock"
        )
    env, reference, dims = LatchboxEnvConfig(
        task="latch",
        reference_path=str(policy_dir),
        token_encoder_path=str(tok_dir),
        observation_height=16,
        observation_width=20,
        routing="ground_truth",
    ).build("latch_lock")
    assert dims.z_vla == width
    obs = env.reset(seed=0)
    reference.reset()
    query = reference.query(obs).validated(dims)
    np.testing.assert_allclose(query.proprio, obs["agent_pos"], rtol=1e-6)
    _, outcome = env.execute(query.a_ref)
    assert outcome.executed.shape[1] == 7
    env.close()


def deployed_policy(small_reference, tmp_path, device="cpu"):
    """A ``torl`` policy with every part: reference + token encoder, estimator (z_vla stream on), one refiner."""
    from lerobot_torl.data.schema import DEFAULT_STAGE_LABELS
    from lerobot_torl.policies.torl.configuration_torl import TorlConfig
    from lerobot_torl.policies.torl.modeling_torl import TorlPolicy, save_torl_policy
    from lerobot_torl.rl.config import EstimatorConfig
    from lerobot_torl.rl.stage.estimator import StageEstimator, save_estimator

    policy_dir, tok_dir, width = small_reference
    estimator = save_estimator(
        StageEstimator(
            EstimatorConfig(
                stage_labels=tuple(DEFAULT_STAGE_LABELS),
                d_model=16,
                num_layers=1,
                num_heads=2,
                dims=ContextDims(z_vla=width),
            )
        ),
        tmp_path / "estimator",
    )
    cfg = TorlConfig(
        reference_path=str(policy_dir),
        token_encoder_path=str(tok_dir),
        estimator_path=str(estimator),
        refiners={"latch_lock": str(refiner_checkpoint(tmp_path / "refiner", width))},
        device=device,
    )
    return TorlPolicy.from_pretrained(save_torl_policy(tmp_path / "torl", cfg))


def test_every_part_of_the_policy_follows_its_to(small_reference, tmp_path):
    """The parts live outside the policy's module tree (referenced by path); lerobot-eval moves the policy with
    .to(device), so .to must reach each of them. A dtype change shows it on a CPU-only machine."""
    policy = deployed_policy(small_reference, tmp_path)
    parts = policy.parts()
    assert len(parts) == 5  # reference policy, token encoder, estimator, refiner actor, refiner normaliser
    policy.to(torch.float64)
    for module in parts:
        tensors = [t for t in (*module.parameters(), *module.buffers()) if t.is_floating_point()]
        assert tensors and all(t.dtype == torch.float64 for t in tensors), type(module).__name__
    assert policy.reference.device == str(policy.queries.device)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_the_policy_runs_every_part_on_the_requested_cuda_device(small_reference, tmp_path):
    policy = deployed_policy(small_reference, tmp_path, device="cuda")
    assert all(t.device.type == "cuda" for m in policy.parts() for t in m.parameters())
    policy.reset()
    rng = np.random.default_rng(0)
    batch = {
        k: v.cuda() if isinstance(v, torch.Tensor) else v
        for k, v in lerobot_batch(sim_like_observation(rng)).items()
    }
    action = policy.select_action(batch)
    assert action.shape == (1, 7) and action.device.type == "cuda" and int(policy.queries) == 1


def test_a_bundled_policy_moves_with_its_parts(small_reference, tmp_path):
    """torl-deploy --bundle=true: the parts are copied into the policy directory and config.json names them (and the
    reference) relative to it, so the tree (e.g. models/) loads from wherever it is copied to."""
    import shutil

    from lerobot_torl.policies.torl.cli import main as deploy_main
    from lerobot_torl.policies.torl.modeling_torl import TorlPolicy
    from lerobot_torl.rl.refiner.context import stack_queries
    from lerobot_torl.rl.refiner.learner import load_actor, policy_chunk

    policy_dir, tok_dir, width = small_reference
    tree = tmp_path / "models"
    shutil.copytree(policy_dir, tree / "reference")
    refiner = refiner_checkpoint(tmp_path / "online_run" / "checkpoints" / "000100", width)
    assert (
        deploy_main(
            [
                f"--reference_path={tree / 'reference'}",
                f"--token_encoder_path={tok_dir}",
                f'--refiners={{"latch_lock": "{tmp_path / "online_run"}"}}',
                "--fixed_route=latch_lock",
                "--bundle=true",
                f"--output_dir={tree / 'refined'}",
            ]
        )
        == 0
    )
    saved = json.loads((tree / "refined" / "config.json").read_text())
    assert saved["reference_path"] == "../reference"
    assert saved["token_encoder_path"] == "parts/token_encoder"
    assert saved["refiners"] == {"latch_lock": "parts/refiners/latch_lock"}
    assert (tree / "refined" / "parts" / "refiners" / "latch_lock" / "learner_state.json").is_file()
    assert not (tree / "refined" / "parts" / "refiners" / "latch_lock" / "optimizer.safetensors").exists()
    assert (refiner / "optimizer.safetensors").is_file()  # copied, not moved
    moved = tmp_path / "elsewhere" / "models"
    shutil.move(tree, moved)
    shutil.rmtree(tmp_path / "online_run")  # nothing outside the tree is read any more
    policy = TorlPolicy.from_pretrained(moved / "refined")
    assert policy.config.reference_path == "../reference"  # the loaded config still says what the file says
    assert policy.reference is not None and "latch_lock" in policy.refiners
    policy.reset()
    queries = []
    original = policy.reference.query_lerobot
    policy.reference.query_lerobot = lambda raw, history: (
        queries.append(original(raw, history)) or queries[-1]
    )
    action = policy.select_action(lerobot_batch(sim_like_observation(np.random.default_rng(0))))[0].numpy()
    assert policy.route_counts == {"latch_lock": 1}
    actor, normalizer, _ = load_actor(moved / "refined" / "parts" / "refiners" / "latch_lock")
    expected = policy_chunk(
        actor, normalizer, stack_queries([queries[0].validated(ContextDims(z_vla=width))])
    )
    np.testing.assert_allclose(
        action, expected[0, 0].numpy(), rtol=1e-5, atol=1e-6
    )  # the bundled refiner acts


def test_paths_given_relative_to_the_working_directory_are_saved_so_the_policy_loads(
    small_reference, tmp_path, monkeypatch
):
    """A command-line path is relative to where torl-deploy runs, a config.json path to the policy directory: the
    unbundled policy names its parts absolutely, the bundled one relative to itself, and both load from elsewhere."""
    import shutil

    from lerobot_torl.policies.torl.cli import main as deploy_main
    from lerobot_torl.policies.torl.modeling_torl import TorlPolicy

    policy_dir, tok_dir, width = small_reference
    shutil.copytree(policy_dir, tmp_path / "reference")
    shutil.copytree(tok_dir, tmp_path / "token_encoder")
    refiner_checkpoint(tmp_path / "online_run" / "checkpoints" / "000100", width)
    monkeypatch.chdir(tmp_path)
    common = [
        "--reference_path=reference",
        "--token_encoder_path=token_encoder",
        '--refiners={"latch_lock": "online_run"}',
        "--fixed_route=latch_lock",
    ]
    assert deploy_main([*common, "--output_dir=plain"]) == 0
    assert deploy_main([*common, "--bundle=true", "--output_dir=bundled"]) == 0
    plain = json.loads((tmp_path / "plain" / "config.json").read_text())
    assert plain["reference_path"] == str(tmp_path / "reference")
    assert plain["token_encoder_path"] == str(tmp_path / "token_encoder")
    # a torl-online run directory is named by its newest checkpoint
    assert plain["refiners"] == {"latch_lock": str(tmp_path / "online_run" / "checkpoints" / "000100")}
    assert json.loads((tmp_path / "bundled" / "config.json").read_text())["reference_path"] == "../reference"
    monkeypatch.chdir(tmp_path / "plain")  # from another working directory
    for name in ("plain", "bundled"):
        policy = TorlPolicy.from_pretrained(tmp_path / name)
        assert policy.reference is not None and "latch_lock" in policy.refiners
    with pytest.raises(ConfigError, match="is inside --output_dir"):
        deploy_main(["--reference_path=../reference", "--output_dir=..", "--fixed_route=base"])

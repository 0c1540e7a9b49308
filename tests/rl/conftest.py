import numpy as np
import pytest
import torch

from lerobot_torl.rl.config import ContextDims, LearnerConfig, RefinerConfig
from lerobot_torl.rl.refiner.context import ReferenceQuery
from tests.helpers.policy_helpers import SMALL  # the small reference the policy tests build

torch.set_num_threads(1)

SMALL_DIMS = ContextDims(z_vla=8)


def small_refiner(variant: str = "torl", **kw) -> RefinerConfig:
    return RefinerConfig(
        dims=SMALL_DIMS,
        hidden_dim=32,
        actor_layers=2,
        critic_layers=2,
        group_embed_dim=16,
        variant=variant,
        **kw,
    )


def random_query(rng: np.random.Generator, dims: ContextDims = SMALL_DIMS) -> ReferenceQuery:
    return ReferenceQuery(
        z_vla=rng.normal(size=dims.z_vla),
        proprio=rng.normal(size=dims.proprio),
        a_ref=rng.normal(size=(dims.chunk, dims.action)),
        w_ref=rng.normal(size=(dims.chunk, dims.wrench)),
        wrench=rng.normal(size=dims.wrench),
        wrench_history=rng.normal(size=(dims.history, dims.wrench)),
    )


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture
def learner_cfg():
    return LearnerConfig(batch_size=16)


def sim_like_observation(rng, image_shape=(16, 20, 3)):
    return {
        "agent_pos": rng.normal(0, 0.1, 7).astype(np.float32),
        "wrench": rng.normal(0, 1.0, 12).astype(np.float32),
        "wrench_history": rng.normal(0, 1.0, (10, 12)).astype(np.float32),
        "pixels": {
            cam: rng.integers(0, 255, image_shape, dtype=np.uint8) for cam in ("global", "fisheye", "wrist")
        },
    }


@pytest.fixture(scope="session")
def small_reference(synthetic_dataset, tmp_path_factory):
    """A real (untrained) small ``torl_reference`` checkpoint built by LeRobot's factory, plus a token
    encoder of matching width: (policy_dir, token_encoder_dir, z_vla width)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    from lerobot_torl.policies.torl_reference.configuration_torl_reference import TorlReferenceConfig
    from lerobot_torl.policies.torl_reference.token_encoder import TokenEncoderConfig, VLATokenEncoder
    from lerobot_torl.rl.reference import TorlReferenceSide

    torch.manual_seed(0)
    meta = LeRobotDatasetMetadata("local/synthetic", root=synthetic_dataset)
    cfg = TorlReferenceConfig(**SMALL)
    policy = make_policy(cfg, ds_meta=meta)
    pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    out = tmp_path_factory.mktemp("reference")
    for part in (policy, pre, post):
        part.save_pretrained(out / "policy")
    side = TorlReferenceSide(str(out / "policy"), ContextDims(z_vla=8), "flip the latch", None)
    shapes = []
    original = side.policy.reference_query
    side.policy.reference_query = lambda batch, **kw: (
        shapes.append(original(batch, **kw).prefix_hidden.shape) or original(batch, **kw)
    )
    with pytest.raises(ValueError, match="token encoder"):
        side.query(sim_like_observation(np.random.default_rng(0)))
    _, n, d = shapes[0]
    VLATokenEncoder(
        TokenEncoderConfig(d_vl=d, max_len=n, d_model=32, num_layers=1, num_heads=2, decoder_hidden=32)
    ).save(out / "tok")
    return out / "policy", out / "tok", d

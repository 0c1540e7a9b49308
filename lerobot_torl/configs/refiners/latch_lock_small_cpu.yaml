# NOT the paper's size: a small latch_lock refiner for CPU-budget runs (docs/online.md "Measured").
# The paper's Latch refiner is latch_lock.yaml (hidden 256, 4/4 layers).
stage: latch_lock
hidden_dim: 64
actor_layers: 2
critic_layers: 2
group_embed_dim: 32
variant: torl

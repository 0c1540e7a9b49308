# Stage-specific refiner for latch_lock [paper Table 5: actor/critic layers 4/4, hidden 256].
stage: latch_lock
hidden_dim: 256
actor_layers: 4
critic_layers: 4
group_embed_dim: 128
variant: torl

# Stage-specific refiner for cup_insert [paper Table 5: actor/critic layers 3/3, hidden 256].
stage: cup_insert
hidden_dim: 256
actor_layers: 3
critic_layers: 3
group_embed_dim: 128
variant: torl

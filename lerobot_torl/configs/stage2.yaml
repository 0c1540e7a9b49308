# Stage II online refinement: the paper's Table 5 (TORL-VLA appendix A.3.4) plus marked decisions.
learner:
  gamma: 0.99
  tau: 0.005
  utd_ratio: 5            # updates per collected chunk
  actor_update_every: 2   # critic every learner step, actor every 2
  c_int: 1.0              # Q_ic target on policy-to-human boundary chunks = -c_int
  rho_int: 0.5            # intervention-dominated if human step fraction >= rho_int
  lambda_ic: 1.0          # [decision]
  beta: 1.0               # [decision]
  batch_size: 256         # [decision]
  actor_lr: 0.0003        # [decision]
  critic_lr: 0.0003       # [decision]
  grad_clip_norm: 40.0    # [decision]
schedule:
  warmup_chunks: 300
  warmup_updates: 5000
  snapshot_every: 100
  checkpoint_every: 1000
  total_chunks: 5000      # [decision] collection budget after warmup
estimator:
  window: 8               # [decision] last 8 chunks
  d_model: 64             # [decision]
  num_layers: 2           # [decision]
  num_heads: 4            # [decision]
  confidence_threshold: 0.9
  consecutive_chunks: 2

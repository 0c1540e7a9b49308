# torl-online's learner and schedule settings in its own config layout (TorlOnlineConfig), read by draccus:
#   torl-online --config_path=configs/stage2.yaml --env.type=... [flags; a flag given here wins over the file]
# The paper's Table 5 (TORL-VLA appendix A.3.4) plus marked decisions. These are also the dataclass defaults
# (lerobot_torl/rl/config.py), what torl-online uses without --config_path: copy this file and edit it to run
# with other settings. Any torl-online flag can be a key (stage: latch_lock, env: {type: toy_latch}, ...).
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
  bf16_matmul: false      # [decision] true: bfloat16 autocast in the learner (faster, ~3 digits per matmul)
schedule:
  warmup_chunks: 300
  warmup_updates: 5000
  snapshot_every: 100
  checkpoint_every: 1000
  total_chunks: 5000      # [decision] collection budget after warmup

# Stage estimator (EstimatorConfig, lerobot_torl/rl/config.py): what torl-stage train starts from
# (load_estimator_config; the label names, widths and z_vla stream come from the data and flags).
window: 8               # [decision] last 8 chunks
d_model: 64             # [decision]
num_layers: 2           # [decision]
num_heads: 4            # [decision]
confidence_threshold: 0.9
consecutive_chunks: 2

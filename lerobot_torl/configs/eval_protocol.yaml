# The paper's evaluation protocol (method §6) as run in the sim twin by `torl-eval protocol`.
# Scoring seeds start at first_seed and never overlap the seeds used to generate training data
# (torl-sim record --seed=N and torl-online draw seeds below 1,000,000): the held-out split.
scoring:
  first_seed: 1000000        # task k uses seeds first_seed + 10000*k + [0, trials)
  trials: 30                 # autonomous trials per method and task [paper]
  reset_time_s: 30.0         # scene reset between full-task trials, counted in the time budget
  throughput_window_s: 3600  # full-task successes inside a fixed 60-minute window [paper]

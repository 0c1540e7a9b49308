"""Evaluation: the paper's 30-trial protocol in the sim twin, time-bounded throughput, latency, plots."""

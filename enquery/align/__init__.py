"""Policy alignment by relabelling pi_raw's replay buffer with a learned reward (paper: "Policy
Alignment"): r* = lambda * R_hat(s, a) + (1 - lambda) * r, then batch TD3 updates, no new
environment interaction."""

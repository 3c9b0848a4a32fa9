"""Closed loops: one rollout (Euler, RK4), batched rollouts in compiled loops, per-run metrics."""

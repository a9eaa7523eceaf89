"""Reinforcement-learning agents (stable-baselines3) as controllers of the loop (rl), and the SNN
beside them on the same targets (rl_compare)."""

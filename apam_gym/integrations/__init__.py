"""Adapters to other libraries: stable-baselines3's VecEnv and command layer, the rl-baselines3-zoo hook."""

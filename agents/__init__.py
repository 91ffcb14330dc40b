"""PPO baselines for ShearBand-v0 (stable-baselines3, torch)."""

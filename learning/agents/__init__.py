"""The learning algorithms: DDPG (with heads and HER), PPO, and Stable-Baselines3 peers."""

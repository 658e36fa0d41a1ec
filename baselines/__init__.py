"""RL baselines for vservo-gym (Stable-Baselines3): env adapters (:mod:`baselines.common`),
training (:mod:`baselines.train`) and the agent loader (:mod:`baselines.zoo`).

``from baselines.zoo import load; agent = load("ppo")`` gives a policy on raw observations.
"""
__all__ = ["common", "zoo", "train"]

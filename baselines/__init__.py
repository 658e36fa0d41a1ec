"""RL baselines for vservo-gym (Stable-Baselines3): training envs (:mod:`baselines.common`),
training (:mod:`baselines.train`), imitation, sweeps, curves and the comparison notebook.  The reusable pieces (observation,
SB3 adapter, agent loader, shipped agents) are in the installed package, :mod:`vservo_gym.rl`.

``from vservo_gym.rl.zoo import load; agent = load("ppo_park", "baselines/candidates/ppo_park.zip")`` gives a policy on raw observations.
"""
__all__ = ["common", "train"]

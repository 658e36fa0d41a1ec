"""Reinforcement learning with vservo-gym: the agents' loaders and the Stable-Baselines3 adapter.

Needs the ``rl`` extra (``pip install 'vservo-gym[rl]'``: torch, Stable-Baselines3); importing
this package does not import them, the names that need them load :mod:`vservo_gym.rl.sb3` on
first use.

* :mod:`vservo_gym.rl.obs`: :class:`ObsSpec` (the flat observation of an agent),
  :class:`AgentInputs` (an agent's inputs with their memory: the one object that training,
  validation, evaluation and imitation build them with), :class:`CommandTracker`,
  :class:`ParkingRLWrapper`; :mod:`vservo_gym.rl.motion`: :class:`MotionTracker` (the paper's
  motion estimate as 4 inputs).
* :mod:`vservo_gym.rl.zoo`: :func:`load` (a shipped agent by name, or a file: ``load("ppo_park",
  "baselines/candidates/ppo_park.zip")``; 0.6.0 ships none, since none parks 90 % on v1),
  :class:`Agent` (``predict`` on the raw env observation, returns ``(v, w)``),
  :func:`save_sidecar`, :func:`evaluate`, :data:`AGENTS_DIR`.
* :mod:`vservo_gym.rl.sb3`: :class:`SB3VecEnv` (the native vector env as an SB3 ``VecEnv``),
  :func:`make_vec_env`, :func:`agent_vec_env`, :class:`MirrorPolicy`.
* :mod:`vservo_gym.rl.safe_io`: loading SB3 files without unpickling.

Training with SB3 on the native vector env (``PPO(..., SB3VecEnv(envs))``)::

    >>> import gymnasium as gym, vservo_gym
    >>> from stable_baselines3 import PPO
    >>> from vservo_gym.rl import SB3VecEnv
    >>> envs = gym.make_vec("vservo/ParkingBenchmark-v1", num_envs=4, vectorization_mode="vector_entry_point")
    >>> model = PPO("MlpPolicy", SB3VecEnv(envs), n_steps=16, batch_size=64).learn(64)

An agent's ``model`` acts on *normalized* flat observations (its ``VecNormalize``
statistics are in the sidecar; :meth:`Agent.predict` applies them to raw observations).
SB3 tools take the model with :func:`agent_vec_env`, which wraps the adapter in a frozen
``VecNormalize`` with those statistics (rewards are the env's)::

    >>> from stable_baselines3.common.evaluation import evaluate_policy
    >>> from vservo_gym.rl import agent_vec_env, load
    >>> agent = load("ppo_park", "baselines/candidates/ppo_park.zip")  # in a clone of the repository
    >>> envs = gym.make_vec("vservo/ParkingBenchmark-v1", num_envs=2, vectorization_mode="vector_entry_point")
    >>> mean_return, std_return = evaluate_policy(agent.model, agent_vec_env(agent, envs), n_eval_episodes=2)
"""
from __future__ import annotations

from typing import Any

from vservo_gym.rl.motion import MotionTracker
from vservo_gym.rl.obs import AgentInputs, CommandTracker, ObsSpec, ParkingRLWrapper
from vservo_gym.rl.zoo import AGENTS_DIR, Agent, evaluate, load, save_sidecar, shipped_agents

__all__ = ["ObsSpec", "AgentInputs", "CommandTracker", "MotionTracker", "ParkingRLWrapper", "Agent", "load", "save_sidecar", "evaluate",
           "shipped_agents", "AGENTS_DIR", "SB3VecEnv", "MirrorPolicy", "make_vec_env", "agent_vec_env"]

_SB3_NAMES = ("SB3VecEnv", "MirrorPolicy", "make_vec_env", "single_env_fn", "agent_vec_env")


def __getattr__(name: str) -> Any:  # the names that need torch and SB3, imported on first use
    if name in _SB3_NAMES:
        from vservo_gym.rl import sb3

        return getattr(sb3, name)
    raise AttributeError(f"module 'vservo_gym.rl' has no attribute {name!r}")

"""Collection rules and shared fixtures.

* The RL layer's doctests need the ``rl`` extra (torch, Stable-Baselines3).
* ``jit_warm_up`` (session, autouse): compiles or loads the numba kernels once per process
  (each xdist worker), so that the first test of a worker does not carry that time in its
  duration, and a slow test shows up as itself.
* ``config``: the default env config (what ``gym.make("vservo/Parking-v1")`` builds).

The rollout helper and the scene sampler are in ``tests/helpers.py``.
"""
import importlib.util

import pytest

collect_ignore_glob = [] if importlib.util.find_spec("stable_baselines3") else ["vservo_gym/rl/*.py"]


@pytest.fixture(scope="session", autouse=True)
def jit_warm_up() -> None:
    """One step of a single env and of the native vector env, and one prediction of the
    analytic policy (its compiled motion estimator): the kernels nearly every test uses."""
    import gymnasium as gym
    import numpy as np

    import vservo_gym  # noqa: F401  (registers the envs)
    from vservo_gym.policies import AnalyticPolicy

    env = gym.make("vservo/Parking-v1")
    obs, _ = env.reset(seed=0)
    env.step(AnalyticPolicy(action_space=env.action_space).predict(obs)[0])
    envs = gym.make_vec("vservo/Parking-v1", num_envs=2, vectorization_mode="vector_entry_point")
    obs, _ = envs.reset(seed=0)
    envs.step(AnalyticPolicy(action_space=envs.single_action_space).predict(obs, episode_start=np.ones(2, bool))[0])
    env.close()
    envs.close()


@pytest.fixture
def config():
    """The default :class:`vservo_gym.sim.ParkingConfig` (a fresh one per test)."""
    from vservo_gym.sim import ParkingConfig

    return ParkingConfig()
